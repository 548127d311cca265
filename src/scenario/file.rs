//! The scenario file as written (TOML, serde): what to plan, which engines replay it,
//! and how to judge it. [`super::Scenario`] is what a file becomes once parsed.

use crate::base::geometry::Obstacle;
use crate::base::units::Angle;
use crate::sim::EngineKind;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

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
        control_points: Option<Vec<Vec<Angle>>>,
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
        /// Grid spacing per joint (rad), one per joint; default 0.25 on every joint.
        #[serde(default)]
        spacing_rad: Option<Vec<f64>>,
        /// Joint-space box `[[phi_lo, phi_hi], [psi_lo, psi_hi]]` (one range per joint);
        /// default: the joint limits.
        #[serde(default)]
        box_rad: Option<Vec<[Angle; 2]>>,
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
        control_points: Option<Vec<Vec<Angle>>>,
        /// Also plan to psi_b +- 2 pi (the same arm pose) and keep the fastest.
        #[serde(default)]
        same_pose: bool,
        /// Pin the structure down exactly (switch and touch times) where it is bang-bang.
        #[serde(default = "yes")]
        exact: bool,
        /// IPOPT iterations per solve, at most.
        #[serde(default = "default_refine_iterations")]
        max_iterations: usize,
        /// Extra clearance the refined motion keeps beyond `clearance_margin_m` (m): room
        /// for the engines' integration error.
        #[serde(default = "default_contact_buffer")]
        contact_buffer_m: f64,
    },
}

fn yes() -> bool {
    true
}

fn default_halvings() -> usize {
    2
}
fn default_contact_buffer() -> f64 {
    crate::plan::direct::optimal::OptimalOptions::default().buffer
}
fn default_refine_iterations() -> usize {
    500
}

/// The options of [`crate::plan::direct::optimal::optimise`] from a planner's settings.
pub fn refine_options(
    contact_buffer_m: f64,
    max_iterations: usize,
    exact: bool,
) -> crate::plan::direct::optimal::OptimalOptions {
    let mut o = crate::plan::direct::optimal::OptimalOptions {
        buffer: contact_buffer_m,
        exact,
        ..Default::default()
    };
    o.refine.direct.solver.max_iterations = max_iterations;
    o
}

impl PlannerSpec {
    /// The refinement options of a global or optimal planner (None: not refined).
    pub fn refinement(&self) -> Option<crate::plan::direct::optimal::OptimalOptions> {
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

/// The grid spacing on every joint where `spacing_rad` is not given (rad).
pub const DEFAULT_SPACING_RAD: f64 = 0.25;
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

/// One engine's replay settings; `enabled = false` leaves it out of the scenario. A field
/// left out takes its value from [`EngineSpec::default`].
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct EngineSpec {
    pub enabled: bool,
    /// Largest step (s); steps are cut at every switch. Default: the engine's own.
    pub dt_s: Option<f64>,
    /// MuJoCo only: rk4 | euler | implicit.
    pub integrator: Option<String>,
    /// Rapier only: solver substeps.
    pub substeps: Option<usize>,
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

/// Which engines replay the plan; each defaults to on with its own defaults.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnginesSpec {
    pub reference: EngineSpec,
    pub mujoco: EngineSpec,
    pub rapier: EngineSpec,
}

impl EnginesSpec {
    /// One engine's settings as written.
    pub fn get(&self, kind: EngineKind) -> &EngineSpec {
        match kind {
            EngineKind::Reference => &self.reference,
            EngineKind::Mujoco => &self.mujoco,
            EngineKind::Rapier => &self.rapier,
        }
    }
}

pub use crate::check::expect::{EngineTolerances, Expect, MustFail, TieSpec, Tolerances};

/// A scenario file as written.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Arm model (TOML), relative to the scenario file.
    pub model: PathBuf,
    /// MJCF for MuJoCo; default: generated from the model (`toparm mjcf`).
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
