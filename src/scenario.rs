//! Scenario files (TOML): what to plan, which engines replay it, and how to judge it.
//!
//! Paths inside a scenario (model, MJCF, schedule) are relative to the scenario file.
//! Loading collects every problem of a file before it fails, so a user fixes them all
//! at once; `load_all` does the same across files.

use crate::base::geometry::Obstacle;
use crate::base::model::ArmSpec;
use crate::base::units::Angle;
use crate::error::{Error, Result};
use crate::plan::structure::Structure;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// A joint-space state: angles (rad) and rates (rad/s, default zero: at rest).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StateSpec {
    pub q_rad: Vec<Angle>,
    #[serde(default)]
    pub qd_rad_s: Option<Vec<f64>>,
}

impl StateSpec {
    pub fn state(&self) -> crate::base::model::State {
        let q: Vec<f64> = self.q_rad.iter().map(|a| a.0).collect();
        let qd = self.qd_rad_s.clone().unwrap_or_else(|| vec![0.0; q.len()]);
        crate::base::model::State { q, qd }
    }
}

/// The planner and its options.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PlannerSpec {
    /// The indirect method: certified bang-bang extremals by shooting (rest to rest).
    BangBang {
        /// One arc structure, e.g. `"u1=+-+-,u2=-+"`; default: every candidate, best kept.
        #[serde(default)]
        structure: Option<String>,
        /// Also plan to psi_b +- 2 pi (the same arm pose) and keep the fastest.
        #[serde(default)]
        same_pose: bool,
    },
    /// No planning: replay a schedule CSV (`start_s,end_s,u1_Nm,u2_Nm`) as given. Its
    /// torques are not clipped to the limits: the torque check judges them.
    Schedule { file: PathBuf },
    /// The time-optimal motion along a given path (phase-plane method): a cubic spline
    /// through a waypoint CSV (`phi_rad,psi_rad`), or a clamped cubic B-spline by control
    /// points. Start and goal are the path's ends.
    Path {
        #[serde(default)]
        waypoints: Option<PathBuf>,
        #[serde(default)]
        control_points: Option<Vec<[Angle; 2]>>,
        /// Integration steps over lambda on the first pass.
        #[serde(default = "default_grid")]
        grid: usize,
        /// Refine until T changes by less than this (s).
        #[serde(default = "default_tol")]
        tol_s: f64,
        /// Arc length of the replayed torque schedule (s).
        #[serde(default = "default_resolution")]
        resolution_s: f64,
        /// Path speeds dlambda/dt at the ends (1/s).
        #[serde(default)]
        mu_start: f64,
        #[serde(default)]
        mu_end: f64,
    },
    /// The global search among the obstacles (grid branch and bound, then B-spline
    /// local optimisation), rest to rest.
    Global {
        /// Grid spacing per joint (rad).
        #[serde(default = "default_spacing")]
        spacing_rad: [f64; 2],
        /// Joint-space box `[[phi_lo, phi_hi], [psi_lo, psi_hi]]`; default: the joint limits.
        #[serde(default)]
        box_rad: Option<[[Angle; 2]; 2]>,
        /// Largest turn between consecutive grid edges (degrees).
        #[serde(default = "default_turn")]
        turn_limit_deg: f64,
        /// Tube radius D_max (rad) around a candidate: grid paths inside it are discarded.
        #[serde(default = "default_tube")]
        tube_rad: f64,
        /// Most candidates searched for (at most 7).
        #[serde(default = "default_candidates")]
        max_candidates: usize,
        /// B-spline control points: the first and the last stage. Default [5, 11]; with
        /// `refine` [5, 5] (one stage: the B-spline motions only seed the refinement).
        #[serde(default)]
        control_points: Option<[usize; 2]>,
        /// Also accept the goal with psi_b +- 2 pi (the same arm pose).
        #[serde(default)]
        same_pose: bool,
        /// Phase-plane grid inside the local optimisation.
        #[serde(default = "default_opt_grid")]
        opt_grid: usize,
        /// Upper-bound slack (s); default: from the sensitivity test.
        #[serde(default)]
        epsilon_s: Option<f64>,
        /// Arc length of the replayed torque schedule (s).
        #[serde(default = "default_resolution")]
        resolution_s: f64,
        /// After the search, the direct transcription (IPOPT) and the exact structure:
        /// the plan is then the refined motion, the B-spline motion's T stays as T_search.
        /// Halvings of `spacing_rad` tried where no grid path exists and none is proved
        /// impossible (0: report "no collision-free path at this resolution" at once).
        #[serde(default = "default_halvings")]
        grid_halvings: usize,
        #[serde(default = "yes")]
        refine: bool,
        /// Extra clearance the refined motion keeps beyond `clearance_margin_m` (m): room
        /// for the engines' integration error.
        #[serde(default = "default_contact_buffer")]
        contact_buffer_m: f64,
        /// IPOPT iterations per solve, at most.
        #[serde(default = "default_refine_iterations")]
        max_iterations: usize,
        /// Pin the structure down exactly (switch and touch times) where it is bang-bang.
        #[serde(default = "yes")]
        exact: bool,
    },
    /// The direct transcription alone (IPOPT, multiple shooting), point to point and rest
    /// to rest, seeded from the straight joint-space line (and `waypoints` or
    /// `control_points` when given, a path from the start to the goal), then pinned down
    /// exactly where the optimum is bang-bang.
    Optimal {
        #[serde(default)]
        waypoints: Option<PathBuf>,
        #[serde(default)]
        control_points: Option<Vec<[Angle; 2]>>,
        /// Also plan to psi_b +- 2 pi (the same arm pose) and keep the fastest.
        #[serde(default)]
        same_pose: bool,
        /// Extra clearance the refined motion keeps beyond `clearance_margin_m` (m): room
        /// for the engines' integration error.
        #[serde(default = "default_contact_buffer")]
        contact_buffer_m: f64,
        /// IPOPT iterations per solve, at most.
        #[serde(default = "default_refine_iterations")]
        max_iterations: usize,
        /// Pin the structure down exactly (switch and touch times) where it is bang-bang.
        #[serde(default = "yes")]
        exact: bool,
    },
}

fn default_halvings() -> usize {
    2
}
fn default_contact_buffer() -> f64 {
    crate::plan::optimal::OptimalOptions::default().buffer
}
fn default_refine_iterations() -> usize {
    500
}

/// The options of [`crate::plan::optimal::optimise`] from a planner's settings.
pub fn refine_options(
    contact_buffer_m: f64,
    max_iterations: usize,
    exact: bool,
) -> crate::plan::optimal::OptimalOptions {
    let mut o = crate::plan::optimal::OptimalOptions {
        buffer: contact_buffer_m,
        exact,
        ..Default::default()
    };
    o.refine.direct.solver.max_iterations = max_iterations;
    o
}

impl PlannerSpec {
    /// The refinement options of a global or optimal planner (None: not refined).
    pub fn refinement(&self) -> Option<crate::plan::optimal::OptimalOptions> {
        match self {
            PlannerSpec::Global {
                refine: true,
                contact_buffer_m,
                max_iterations,
                exact,
                ..
            }
            | PlannerSpec::Optimal {
                contact_buffer_m,
                max_iterations,
                exact,
                ..
            } => Some(refine_options(*contact_buffer_m, *max_iterations, *exact)),
            _ => None,
        }
    }
}

fn default_spacing() -> [f64; 2] {
    [0.25, 0.25]
}
fn default_turn() -> f64 {
    45.0
}
fn default_tube() -> f64 {
    0.6
}
fn default_candidates() -> usize {
    4
}
/// The B-spline stages of a global search: as given, else [5, 11], or [5, 5] where the
/// refinement follows (its seeds need the homotopy class, not the last per cent).
pub fn search_control_points(given: Option<[usize; 2]>, refine: bool) -> [usize; 2] {
    given.unwrap_or(if refine { [5, 5] } else { [5, 11] })
}
fn default_opt_grid() -> usize {
    200
}

fn default_grid() -> usize {
    1000
}
fn default_tol() -> f64 {
    1e-6
}
fn default_resolution() -> f64 {
    1e-3
}

/// One engine's replay settings; `enabled = false` leaves it out of the scenario.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EngineSpec {
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Largest step (s); steps are cut at every switch. Default: the engine's own.
    #[serde(default)]
    pub dt_s: Option<f64>,
    /// MuJoCo only: rk4 | euler | implicit.
    #[serde(default)]
    pub integrator: Option<String>,
    /// Rapier only: solver substeps.
    #[serde(default)]
    pub substeps: Option<usize>,
}

fn yes() -> bool {
    true
}

impl Default for EngineSpec {
    fn default() -> Self {
        EngineSpec {
            enabled: true,
            dt_s: None,
            integrator: None,
            substeps: None,
        }
    }
}

/// The three engines of the harness.
pub const ENGINES: [&str; 3] = ["reference", "mujoco", "rapier"];

/// Which engines replay the plan; each defaults to on with its own defaults.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EnginesSpec {
    #[serde(default)]
    pub reference: EngineSpec,
    #[serde(default)]
    pub mujoco: EngineSpec,
    #[serde(default)]
    pub rapier: EngineSpec,
}

impl EnginesSpec {
    pub fn get(&self, name: &str) -> Option<&EngineSpec> {
        match name {
            "reference" => Some(&self.reference),
            "mujoco" => Some(&self.mujoco),
            "rapier" => Some(&self.rapier),
            _ => None,
        }
    }
    /// The enabled engines, in the harness's order.
    pub fn enabled(&self) -> Vec<&'static str> {
        ENGINES
            .into_iter()
            .filter(|e| self.get(e).is_some_and(|s| s.enabled))
            .collect()
    }
}

/// Per-engine tolerances; each missing one takes the measured default of
/// [`crate::harness::default_tolerance`].
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EngineTolerances {
    /// max |x(T) - x_plan(T)| over the state components (rad, rad/s).
    #[serde(default)]
    pub final_vs_plan: Option<f64>,
    /// max |x(T) - goal| (rad, rad/s).
    #[serde(default)]
    pub final_vs_goal: Option<f64>,
    /// max |x(T) - x_reference(T)| (rad, rad/s).
    #[serde(default)]
    pub final_vs_reference: Option<f64>,
    /// max |x(T) - x_mujoco(T)| (rad, rad/s): Rapier against MuJoCo.
    #[serde(default)]
    pub final_vs_mujoco: Option<f64>,
}

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerances {
    #[serde(default)]
    pub reference: EngineTolerances,
    #[serde(default)]
    pub mujoco: EngineTolerances,
    #[serde(default)]
    pub rapier: EngineTolerances,
}

impl Tolerances {
    pub fn get(&self, engine: &str) -> &EngineTolerances {
        match engine {
            "mujoco" => &self.mujoco,
            "rapier" => &self.rapier,
            _ => &self.reference,
        }
    }
}

/// A tie between the plan and another extremal (a boundary of the optimum map).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TieSpec {
    /// The other extremal's goal psi_b (rad); default the scenario's.
    #[serde(default)]
    pub psi_b_rad: Option<Angle>,
    /// Its arc structure.
    pub structure: String,
    /// |T_plan - T_other| must not exceed this (s).
    pub tol_s: f64,
}

/// A check that must fail (negative scenarios): where, and optionally why.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MustFail {
    /// The check's name, e.g. "clearance" or "torque" (see the README's table).
    pub check: String,
    /// The trials it must fail in ("plan" or engine names); default: `plan` for a plan
    /// check, every engine for an engine check, every trial for `plan` itself.
    #[serde(default)]
    pub trials: Option<Vec<String>>,
    /// A fragment the failing check's message must contain (the reason).
    #[serde(default)]
    pub reason: Option<String>,
}

/// What the scenario expects of the plan.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// The paper's printed T (s) and the allowed |T - paper T| (s).
    #[serde(default, rename = "T_s")]
    pub t_s: Option<f64>,
    #[serde(default, rename = "T_tol_s")]
    pub t_tol_s: Option<f64>,
    /// T must not exceed this (s): a claim of speed, e.g. against another planner's T.
    #[serde(default, rename = "T_max_s")]
    pub t_max_s: Option<f64>,
    /// The paper's printed switch times (s), per control, and the allowed error (s).
    #[serde(default)]
    pub switches_u1_s: Option<Vec<f64>>,
    #[serde(default)]
    pub switches_u2_s: Option<Vec<f64>>,
    #[serde(default)]
    pub switch_tol_s: Option<f64>,
    /// The paper's type of the plan's structure, e.g. "3" or "1'".
    #[serde(default, rename = "type")]
    pub paper_type: Option<String>,
    /// The psi_b (rad) the plan must end at (with `same_pose`, the winding that wins).
    #[serde(default)]
    pub psi_b_rad: Option<Angle>,
    #[serde(default)]
    pub tie: Option<TieSpec>,
    /// Global plans: T within this fraction above the certified bang-bang optimum
    /// between the same states (never below it).
    #[serde(default)]
    pub free_optimum_rel: Option<f64>,
    /// Global plans: the free (bang-bang) optimum must come closer to the obstacles than
    /// the margin (so that the search had to go around).
    #[serde(default)]
    pub free_optimum_collides: bool,
    /// Checks that must fail; every other check must pass.
    #[serde(default)]
    pub must_fail: Vec<MustFail>,
}

/// A scenario file as written.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Arm model (TOML), relative to the scenario file.
    pub model: PathBuf,
    /// MJCF for MuJoCo; default: the model's path with `.xml`.
    #[serde(default)]
    pub mjcf: Option<PathBuf>,
    /// Default: at rest at the origin.
    #[serde(default)]
    pub start: Option<StateSpec>,
    #[serde(default)]
    pub goal: Option<StateSpec>,
    pub planner: PlannerSpec,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// The smallest signed link-obstacle distance a replay may reach (m).
    #[serde(default)]
    pub clearance_margin_m: f64,
    #[serde(default)]
    pub engines: EnginesSpec,
    #[serde(default)]
    pub tolerances: Tolerances,
    #[serde(default)]
    pub expect: Expect,
}

/// A loaded, validated scenario with its paths resolved.
#[derive(Clone, Debug)]
pub struct Scenario {
    pub path: PathBuf,
    pub file: ScenarioFile,
    pub spec: ArmSpec,
    pub mjcf: PathBuf,
    pub start: crate::base::model::State,
    pub goal: Option<crate::base::model::State>,
    pub structure: Option<Structure>,
    pub tie_structure: Option<Structure>,
    /// For `planner.kind = "schedule"`: the file, resolved.
    pub schedule_file: Option<PathBuf>,
    /// For `planner.kind = "path"`: the waypoints, resolved (or the control points).
    pub path_points: Option<Vec<[f64; 2]>>,
    pub path_is_bspline: bool,
}

impl Scenario {
    pub fn name(&self) -> &str {
        &self.file.name
    }
    pub fn obstacles(&self) -> &[Obstacle] {
        &self.file.obstacles
    }
    /// Whether the planner is the global search.
    pub fn is_global(&self) -> bool {
        matches!(self.file.planner, PlannerSpec::Global { .. })
    }
    /// The global search's `box_rad` (rad), where the scenario sets one.
    pub fn box_rad(&self) -> Option<[[f64; 2]; 2]> {
        match &self.file.planner {
            PlannerSpec::Global {
                box_rad: Some(b), ..
            } => Some(b.map(|r| [r[0].0, r[1].0])),
            _ => None,
        }
    }
    /// The joint-space box the global search covers (rad): `box_rad`, else the joint
    /// limits.
    pub fn search_box(&self) -> Result<[[f64; 2]; 2]> {
        match self.box_rad() {
            Some(b) => Ok(b),
            None => Ok(self.spec.chain::<2>()?.position_limits),
        }
    }

    /// Reads and validates a scenario file. The error lists every problem found.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file: ScenarioFile = toml::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::validate(path, file)
    }

    fn validate(path: &Path, file: ScenarioFile) -> Result<Self> {
        let ctx = path.display().to_string();
        let mut problems: Vec<String> = Vec::new();
        let mut bad = |field: String, value: String, reason: &str| {
            problems.push(format!("field `{field}` = {value}: {reason}"));
        };
        let dir = path.parent().unwrap_or(Path::new("."));
        if file.name.trim().is_empty()
            || !file
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            bad(
                "name".into(),
                format!("{:?}", file.name),
                "must be non-empty and use only letters, digits, _ and - (it names the output files)",
            );
        }
        let model_path = dir.join(&file.model);
        let spec = match ArmSpec::from_file(&model_path) {
            Ok(s) => Some(s),
            Err(e) => {
                bad(
                    "model".into(),
                    format!("{:?}", file.model.display().to_string()),
                    &format!("cannot load the model: {e}"),
                );
                None
            }
        };
        let mjcf = match &file.mjcf {
            Some(p) => dir.join(p),
            None => model_path.with_extension("xml"),
        };
        if file.engines.mujoco.enabled && !mjcf.is_file() {
            bad(
                "mjcf".into(),
                format!("{:?}", mjcf.display().to_string()),
                "no such file (MuJoCo needs the arm's MJCF; set `mjcf` or disable engines.mujoco)",
            );
        }
        let dof = spec.as_ref().map_or(2, |s| s.dof());
        let check_state = |name: &str, s: &StateSpec, bad: &mut dyn FnMut(String, String, &str)| {
            if s.q_rad.len() != dof {
                bad(
                    format!("{name}.q_rad"),
                    format!("{:?}", s.q_rad.iter().map(|a| a.0).collect::<Vec<_>>()),
                    &format!("needs {dof} joint angles"),
                );
            }
            for (i, a) in s.q_rad.iter().enumerate() {
                if !a.0.is_finite() {
                    bad(
                        format!("{name}.q_rad[{i}]"),
                        a.0.to_string(),
                        "must be finite",
                    );
                }
            }
            if let Some(qd) = &s.qd_rad_s {
                if qd.len() != dof {
                    bad(
                        format!("{name}.qd_rad_s"),
                        format!("{qd:?}"),
                        &format!("needs {dof} joint rates"),
                    );
                }
                for (i, v) in qd.iter().enumerate() {
                    if !v.is_finite() {
                        bad(
                            format!("{name}.qd_rad_s[{i}]"),
                            v.to_string(),
                            "must be finite",
                        );
                    }
                }
            }
            if let Some(spec) = &spec {
                for (i, (a, l)) in s.q_rad.iter().zip(&spec.links).enumerate() {
                    if let Some([lo, hi]) = l.position_limits_rad {
                        if a.0.is_finite() && !(lo..=hi).contains(&a.0) {
                            bad(
                                format!("{name}.q_rad[{i}]"),
                                a.0.to_string(),
                                &format!("outside the model's joint limits [{lo}, {hi}] rad (links[{i}].position_limits_rad)"),
                            );
                        }
                    }
                }
            }
        };
        if let Some(s) = &file.start {
            check_state("start", s, &mut bad);
        }
        if let Some(g) = &file.goal {
            check_state("goal", g, &mut bad);
        }
        let mut start = file
            .start
            .as_ref()
            .map_or_else(|| crate::base::model::State::rest(&vec![0.0; dof]), |s| s.state());
        let mut goal = file.goal.as_ref().map(|g| g.state());
        let mut structure = None;
        let mut schedule_file = None;
        let mut path_points = None;
        let mut path_is_bspline = false;
        match &file.planner {
            PlannerSpec::BangBang { structure: s, .. } => {
                if dof != 2 {
                    bad(
                        "planner.kind".into(),
                        "\"bang_bang\"".into(),
                        "the bang-bang planner is for 2-link arms",
                    );
                }
                match &goal {
                    None => bad(
                        "goal".into(),
                        "(missing)".into(),
                        "the bang-bang planner needs a goal",
                    ),
                    Some(g) => {
                        if g.qd.iter().any(|v| *v != 0.0) {
                            bad(
                                "goal.qd_rad_s".into(),
                                format!("{:?}", g.qd),
                                "the bang-bang planner plans rest to rest",
                            );
                        }
                    }
                }
                if start.q.iter().chain(&start.qd).any(|v| *v != 0.0) {
                    bad(
                        "start".into(),
                        format!("{:?}", start.interleaved()),
                        "the bang-bang planner starts at rest at the origin",
                    );
                }
                if let Some(s) = s {
                    match Structure::parse(s) {
                        Ok(v) => structure = Some(v),
                        Err(e) => bad("planner.structure".into(), format!("{s:?}"), &e.to_string()),
                    }
                }
            }
            PlannerSpec::Schedule { file: f } => {
                let p = dir.join(f);
                if !p.is_file() {
                    bad(
                        "planner.file".into(),
                        format!("{:?}", f.display().to_string()),
                        "no such file",
                    );
                }
                schedule_file = Some(p);
            }
            // Checked below, with the obstacles.
            PlannerSpec::Global { .. } | PlannerSpec::Optimal { .. } => {}
            PlannerSpec::Path {
                waypoints,
                control_points,
                grid,
                tol_s,
                resolution_s,
                mu_start,
                mu_end,
            } => {
                if *grid < 4 {
                    bad(
                        "planner.grid".into(),
                        grid.to_string(),
                        "needs at least 4 steps",
                    );
                }
                for (k, v) in [
                    ("planner.tol_s", *tol_s),
                    ("planner.resolution_s", *resolution_s),
                ] {
                    if !(v.is_finite() && v > 0.0) {
                        bad(k.into(), v.to_string(), "must be finite and > 0");
                    }
                }
                for (k, v) in [("planner.mu_start", *mu_start), ("planner.mu_end", *mu_end)] {
                    if !(v.is_finite() && v >= 0.0) {
                        bad(k.into(), v.to_string(), "must be finite and >= 0");
                    }
                }
                let pts: Option<Vec<[f64; 2]>> = match (waypoints, control_points) {
                    (Some(w), None) => {
                        let p = dir.join(w);
                        match crate::base::path::CubicSpline::<2>::from_csv(&p) {
                            Ok(sp) => Some(sp.points().to_vec()),
                            Err(e) => {
                                bad(
                                    "planner.waypoints".into(),
                                    format!("{:?}", w.display().to_string()),
                                    &e.to_string(),
                                );
                                None
                            }
                        }
                    }
                    (None, Some(c)) => {
                        let c: Vec<[f64; 2]> = c.iter().map(|p| [p[0].0, p[1].0]).collect();
                        match crate::base::path::BSpline::new(c.clone()) {
                            Ok(_) => Some(c),
                            Err(e) => {
                                bad(
                                    "planner.control_points".into(),
                                    format!("{c:?}"),
                                    &e.to_string(),
                                );
                                None
                            }
                        }
                    }
                    _ => {
                        bad(
                            "planner".into(),
                            "{..}".into(),
                            "a path planner needs exactly one of `waypoints` and `control_points`",
                        );
                        None
                    }
                };
                if let (Some(pts), Some(spec)) = (&pts, &spec) {
                    let is_b = control_points.is_some();
                    let path: Box<dyn crate::base::path::JointPath<2>> = if is_b {
                        Box::new(crate::base::path::BSpline::new(pts.clone()).expect("checked"))
                    } else {
                        Box::new(
                            crate::base::path::CubicSpline::new(pts.clone(), &ctx)
                                .expect("checked"),
                        )
                    };
                    if let Ok(chain) = spec.chain::<2>() {
                        if let Err(e) = crate::base::path::check_limits(
                            path.as_ref(),
                            &chain.position_limits,
                            "planner path",
                        ) {
                            problems.push(e.to_string());
                        }
                    }
                    let [f0, ..] = path.eval(0.0);
                    let [f1, ..] = path.eval(1.0);
                    let close = |a: &[f64], b: &[f64; 2]| {
                        a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
                    };
                    if let Some(st) = &file.start {
                        if !close(&st.state().q, &f0) {
                            problems.push(format!(
                                "field `start.q_rad` = {:?}: the path starts at {f0:?}",
                                st.state().q
                            ));
                        }
                    }
                    if let Some(g) = &file.goal {
                        if !close(&g.state().q, &f1) {
                            problems.push(format!(
                                "field `goal.q_rad` = {:?}: the path ends at {f1:?}",
                                g.state().q
                            ));
                        }
                    }
                    path_points = Some(pts.clone());
                    path_is_bspline = is_b;
                    // The path's ends are the start and the goal (at rest unless a speed
                    // is given: then the goal is the end pose and the engines' speeds
                    // are compared with the plan's).
                    if file.start.is_none() {
                        start = crate::base::model::State::rest(&f0);
                        if let Some(d) = Some(path.eval(0.0)[1]) {
                            start.qd = d.iter().map(|v| v * mu_start).collect();
                        }
                    }
                    if file.goal.is_none() && *mu_end == 0.0 {
                        goal = Some(crate::base::model::State::rest(&f1));
                    }
                }
            }
        }
        if let PlannerSpec::Global {
            contact_buffer_m,
            max_iterations,
            ..
        }
        | PlannerSpec::Optimal {
            contact_buffer_m,
            max_iterations,
            ..
        } = &file.planner
        {
            if !(contact_buffer_m.is_finite() && *contact_buffer_m >= 0.0) {
                problems.push(format!(
                    "field `planner.contact_buffer_m` = {contact_buffer_m}: must be finite and >= 0"
                ));
            }
            if *max_iterations == 0 {
                problems.push(
                    "field `planner.max_iterations` = 0: IPOPT needs at least one iteration".into(),
                );
            }
        }
        if let PlannerSpec::Optimal {
            waypoints,
            control_points,
            ..
        } = &file.planner
        {
            let mut bad = |field: String, value: String, reason: &str| {
                problems.push(format!("field `{field}` = {value}: {reason}"));
            };
            if dof != 2 {
                bad(
                    "planner.kind".into(),
                    "\"optimal\"".into(),
                    "the optimal planner serves 2-link arms in this version",
                );
            }
            match &goal {
                None => bad(
                    "goal".into(),
                    "(missing)".into(),
                    "the optimal planner needs a goal",
                ),
                Some(g) if g.qd.iter().any(|v| *v != 0.0) => bad(
                    "goal.qd_rad_s".into(),
                    format!("{:?}", g.qd),
                    "the optimal planner plans rest to rest",
                ),
                _ => {}
            }
            if start.qd.iter().any(|v| *v != 0.0) {
                bad(
                    "start.qd_rad_s".into(),
                    format!("{:?}", start.qd),
                    "the optimal planner plans rest to rest",
                );
            }
            let given: Option<(Vec<[f64; 2]>, bool, &str)> = match (waypoints, control_points) {
                (Some(_), Some(_)) => {
                    bad(
                        "planner".into(),
                        "{..}".into(),
                        "give at most one of `waypoints` and `control_points`",
                    );
                    None
                }
                (Some(w), None) => {
                    match crate::base::path::CubicSpline::<2>::from_csv(&dir.join(w)) {
                        Ok(sp) => Some((sp.points().to_vec(), false, "planner.waypoints")),
                        Err(e) => {
                            bad(
                                "planner.waypoints".into(),
                                format!("{:?}", w.display().to_string()),
                                &e.to_string(),
                            );
                            None
                        }
                    }
                }
                (None, Some(c)) => {
                    let c: Vec<[f64; 2]> = c.iter().map(|p| [p[0].0, p[1].0]).collect();
                    match crate::base::path::BSpline::new(c.clone()) {
                        Ok(_) => Some((c, true, "planner.control_points")),
                        Err(e) => {
                            bad(
                                "planner.control_points".into(),
                                format!("{c:?}"),
                                &e.to_string(),
                            );
                            None
                        }
                    }
                }
                (None, None) => None,
            };
            if let (Some((pts, is_b, field)), Some(g)) = (given, &goal) {
                let close =
                    |a: &[f64], b: &[f64; 2]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9);
                let (first, last) = (pts[0], pts[pts.len() - 1]);
                if !close(&start.q, &first) || !close(&g.q, &last) {
                    bad(
                        field.into(),
                        format!("{pts:?}"),
                        &format!(
                            "the seed path must run from the start {:?} to the goal {:?} (it runs from {first:?} to {last:?})",
                            start.q, g.q
                        ),
                    );
                } else {
                    path_points = Some(pts);
                    path_is_bspline = is_b;
                }
            }
        }
        if let PlannerSpec::Global {
            spacing_rad,
            box_rad,
            turn_limit_deg,
            tube_rad,
            max_candidates,
            control_points,
            opt_grid,
            epsilon_s,
            resolution_s,
            grid_halvings,
            ..
        } = &file.planner
        {
            let mut bad = |field: String, value: String, reason: &str| {
                problems.push(format!("field `{field}` = {value}: {reason}"));
            };
            if dof != 2 {
                bad(
                    "planner.kind".into(),
                    "\"global\"".into(),
                    "the global search is for 2-link arms",
                );
            }
            match &goal {
                None => bad(
                    "goal".into(),
                    "(missing)".into(),
                    "the global search needs a goal",
                ),
                Some(g) if g.qd.iter().any(|v| *v != 0.0) => bad(
                    "goal.qd_rad_s".into(),
                    format!("{:?}", g.qd),
                    "the global search plans rest to rest",
                ),
                _ => {}
            }
            if start.qd.iter().any(|v| *v != 0.0) {
                bad(
                    "start.qd_rad_s".into(),
                    format!("{:?}", start.qd),
                    "the global search plans rest to rest",
                );
            }
            if !spacing_rad.iter().all(|h| h.is_finite() && *h > 0.0) {
                bad(
                    "planner.spacing_rad".into(),
                    format!("{spacing_rad:?}"),
                    "must be finite and > 0",
                );
            }
            if let Some(b) = box_rad {
                for (i, r) in b.iter().enumerate() {
                    if !(r[0].0.is_finite() && r[1].0.is_finite() && r[0].0 < r[1].0) {
                        bad(
                            format!("planner.box_rad[{i}]"),
                            format!("[{}, {}]", r[0].0, r[1].0),
                            "must be finite with lo < hi",
                        );
                    } else if !(r[0].0 <= start.q[i] && start.q[i] <= r[1].0) {
                        bad(
                            format!("planner.box_rad[{i}]"),
                            format!("[{}, {}]", r[0].0, r[1].0),
                            "must contain the start",
                        );
                    }
                }
            }
            if !(turn_limit_deg.is_finite() && *turn_limit_deg >= 0.0 && *turn_limit_deg <= 180.0) {
                bad(
                    "planner.turn_limit_deg".into(),
                    turn_limit_deg.to_string(),
                    "must be within [0, 180]",
                );
            }
            if !(tube_rad.is_finite() && *tube_rad > 0.0) {
                bad(
                    "planner.tube_rad".into(),
                    tube_rad.to_string(),
                    "must be > 0",
                );
            }
            if !(1..=crate::plan::grid::MAX_TUBES + 1).contains(max_candidates) {
                bad(
                    "planner.max_candidates".into(),
                    max_candidates.to_string(),
                    "must be within 1..=7",
                );
            }
            if *grid_halvings > 4 {
                bad(
                    "planner.grid_halvings".into(),
                    grid_halvings.to_string(),
                    "must be at most 4 (each halving makes the grid 4x larger)",
                );
            }
            let control_points = search_control_points(*control_points, true);
            if control_points[0] < 4 || control_points[1] < control_points[0] {
                bad(
                    "planner.control_points".into(),
                    format!("{control_points:?}"),
                    "must be [first, last] with 4 <= first <= last",
                );
            }
            if *opt_grid < 4 {
                bad(
                    "planner.opt_grid".into(),
                    opt_grid.to_string(),
                    "needs at least 4 steps",
                );
            }
            if let Some(e) = epsilon_s {
                if !(e.is_finite() && *e >= 0.0) {
                    bad(
                        "planner.epsilon_s".into(),
                        e.to_string(),
                        "must be finite and >= 0",
                    );
                }
            }
            if !(resolution_s.is_finite() && *resolution_s > 0.0) {
                bad(
                    "planner.resolution_s".into(),
                    resolution_s.to_string(),
                    "must be finite and > 0",
                );
            }
        }
        let mut valid_obstacles = Vec::new();
        for (i, o) in file.obstacles.iter().enumerate() {
            match o.validate(&format!("obstacles[{i}]")) {
                Ok(()) => valid_obstacles.push((i, o)),
                Err(e) => problems.push(e.to_string()),
            }
        }
        // An obstacle that overlaps the arm at the start or the goal leaves no motion.
        if let Some(spec) = &spec {
            if let Ok(chain) = spec.chain::<2>() {
                let radii = spec.radii();
                for (name, st) in [("start", Some(&start)), ("goal", goal.as_ref())] {
                    let Some(st) = st else { continue };
                    let Ok(q) = <[f64; 2]>::try_from(st.q.as_slice()) else {
                        continue;
                    };
                    let joints = chain.joint_positions(&q);
                    for &(i, o) in &valid_obstacles {
                        let c = crate::base::geometry::arm_clearance(
                            &joints,
                            &radii,
                            std::slice::from_ref(o),
                        )
                        .unwrap_or(f64::INFINITY);
                        if c < 0.0 {
                            problems.push(format!(
                                "field `obstacles[{i}]` = {}: overlaps the arm at the {name} \
                                 q = {q:?} rad (clearance {c:.4} m)",
                                serde_json::to_string(o).unwrap_or_default()
                            ));
                        }
                    }
                }
            }
        }
        let mut bad = |field: String, value: String, reason: &str| {
            problems.push(format!("field `{field}` = {value}: {reason}"));
        };
        if !(file.clearance_margin_m.is_finite() && file.clearance_margin_m >= 0.0) {
            bad(
                "clearance_margin_m".into(),
                file.clearance_margin_m.to_string(),
                "must be finite and >= 0",
            );
        }
        for e in ENGINES {
            let s = file.engines.get(e).expect("known engine");
            if let Some(dt) = s.dt_s {
                if !(dt.is_finite() && dt > 0.0 && dt <= 0.1) {
                    bad(
                        format!("engines.{e}.dt_s"),
                        dt.to_string(),
                        "must be finite, > 0 and <= 0.1 s",
                    );
                }
            }
            if s.integrator.is_some() && e != "mujoco" {
                bad(
                    format!("engines.{e}.integrator"),
                    format!("{:?}", s.integrator),
                    "only MuJoCo has an integrator choice",
                );
            }
            if let Some(i) = &s.integrator {
                if e == "mujoco"
                    && !["rk4", "euler", "implicit"].contains(&i.to_ascii_lowercase().as_str())
                {
                    bad(
                        format!("engines.{e}.integrator"),
                        format!("{i:?}"),
                        "must be rk4, euler or implicit",
                    );
                }
            }
            if let Some(n) = s.substeps {
                if e != "rapier" {
                    bad(
                        format!("engines.{e}.substeps"),
                        n.to_string(),
                        "only Rapier has substeps",
                    );
                } else if !(1..=1000).contains(&n) {
                    bad(
                        format!("engines.{e}.substeps"),
                        n.to_string(),
                        "must be 1 ..= 1000",
                    );
                }
            }
            let t = file.tolerances.get(e);
            for (k, v) in [
                ("final_vs_plan", t.final_vs_plan),
                ("final_vs_goal", t.final_vs_goal),
                ("final_vs_reference", t.final_vs_reference),
                ("final_vs_mujoco", t.final_vs_mujoco),
            ] {
                if let Some(v) = v {
                    if !(v.is_finite() && v > 0.0) {
                        bad(
                            format!("tolerances.{e}.{k}"),
                            v.to_string(),
                            "must be finite and > 0",
                        );
                    }
                }
            }
        }
        let x = &file.expect;
        for (k, v) in [
            ("expect.T_s", x.t_s),
            ("expect.T_tol_s", x.t_tol_s),
            ("expect.T_max_s", x.t_max_s),
            ("expect.switch_tol_s", x.switch_tol_s),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    bad(k.into(), v.to_string(), "must be finite and > 0");
                }
            }
        }
        if x.t_s.is_some() != x.t_tol_s.is_some() {
            bad(
                "expect.T_tol_s".into(),
                format!("{:?}", x.t_tol_s),
                "expect.T_s and expect.T_tol_s go together",
            );
        }
        if (x.switches_u1_s.is_some() || x.switches_u2_s.is_some()) && x.switch_tol_s.is_none() {
            bad(
                "expect.switch_tol_s".into(),
                "(missing)".into(),
                "expected switch times need a tolerance",
            );
        }
        for (k, v) in [
            ("expect.switches_u1_s", &x.switches_u1_s),
            ("expect.switches_u2_s", &x.switches_u2_s),
        ] {
            for (i, t) in v.iter().flatten().enumerate() {
                if !(t.is_finite() && *t > 0.0) {
                    bad(format!("{k}[{i}]"), t.to_string(), "must be finite and > 0");
                }
            }
        }
        let mut tie_structure = None;
        if let Some(t) = &x.tie {
            if !(t.tol_s.is_finite() && t.tol_s > 0.0) {
                bad(
                    "expect.tie.tol_s".into(),
                    t.tol_s.to_string(),
                    "must be finite and > 0",
                );
            }
            match Structure::parse(&t.structure) {
                Ok(s) => tie_structure = Some(s),
                Err(e) => bad(
                    "expect.tie.structure".into(),
                    format!("{:?}", t.structure),
                    &e.to_string(),
                ),
            }
            if !matches!(file.planner, PlannerSpec::BangBang { .. }) {
                bad(
                    "expect.tie".into(),
                    "{..}".into(),
                    "a tie compares bang-bang extremals: needs planner.kind = \"bang_bang\"",
                );
            }
        }
        let checks = crate::harness::CHECKS;
        let mut trials: Vec<String> = vec!["plan".into()];
        trials.extend(file.engines.enabled().into_iter().map(String::from));
        for (i, m) in x.must_fail.iter().enumerate() {
            if !checks.contains(&m.check.as_str()) {
                bad(
                    format!("expect.must_fail[{i}].check"),
                    format!("{:?}", m.check),
                    &format!("unknown check; one of {}", checks.join(", ")),
                );
            }
            for t in m.trials.iter().flatten() {
                if !trials.contains(t) {
                    bad(
                        format!("expect.must_fail[{i}].trials"),
                        format!("{t:?}"),
                        &format!("not a trial of this scenario; one of {}", trials.join(", ")),
                    );
                }
            }
        }
        if !problems.is_empty() {
            return Err(Error::Other(format!(
                "{ctx}: {} problem{}:\n  {}",
                problems.len(),
                if problems.len() == 1 { "" } else { "s" },
                problems.join("\n  ")
            )));
        }
        Ok(Scenario {
            path: path.to_path_buf(),
            spec: spec.expect("no problems means the model loaded"),
            mjcf,
            start,
            goal,
            structure,
            tie_structure,
            schedule_file,
            path_points,
            path_is_bspline,
            file,
        })
    }
}

/// The scenario files named by `inputs`: files as given, folders' `*.toml` (not
/// recursive), sorted by path.
pub fn collect(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for p in inputs {
        if p.is_dir() {
            let rd = std::fs::read_dir(p).map_err(|source| Error::Io {
                path: p.clone(),
                source,
            })?;
            let mut v: Vec<PathBuf> = rd
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|f| f.is_file() && f.extension().is_some_and(|x| x == "toml"))
                .collect();
            v.sort();
            out.extend(v);
        } else if p.is_file() {
            out.push(p.clone());
        } else {
            return Err(Error::Io {
                path: p.clone(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder"),
            });
        }
    }
    Ok(out)
}

/// Loads every scenario; on any problem, one error listing every file's problems.
/// Scenario names must be unique (they name the output files).
pub fn load_all(paths: &[PathBuf]) -> Result<Vec<Scenario>> {
    let mut ok = Vec::new();
    let mut problems = Vec::new();
    let mut names: BTreeMap<String, PathBuf> = BTreeMap::new();
    for p in paths {
        match Scenario::from_file(p) {
            Ok(s) => {
                if let Some(prev) = names.insert(s.name().to_string(), p.clone()) {
                    problems.push(format!(
                        "{}: field `name` = {:?}: already used by {}",
                        p.display(),
                        s.name(),
                        prev.display()
                    ));
                }
                ok.push(s);
            }
            Err(e) => problems.push(e.to_string()),
        }
    }
    if problems.is_empty() {
        Ok(ok)
    } else {
        Err(Error::Other(format!(
            "{} of {} scenario files rejected, nothing was run:\n{}",
            problems.len(),
            paths.len(),
            problems.join("\n")
        )))
    }
}
