//! From a scenario file to a [`Scenario`]: one function per section, each returning what
//! it parsed and adding what is wrong to one list of problems, so that a user sees every
//! problem of a file at once.

use super::file::*;
use super::{GivenPath, MustFailCheck, Planner, Scenario};
use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::{AnyChain, ArmSpec, State};
use crate::base::path::{check_limits, BSpline, CubicSpline};
use crate::base::schedule::Schedule;
use crate::base::units::Angle;
use crate::error::{Error, Result};
use crate::plan::common::structure::Structure;
use crate::plan::global::GlobalOptions;
use crate::plan::path::PhaseOptions;
use crate::sim::{EngineConfig, EngineKind, Integrator};
use std::path::Path;

/// The problems of one file: `field `F` = V: why`, and free-form lines.
#[derive(Default)]
struct Problems(Vec<String>);

impl Problems {
    fn bad(&mut self, field: impl std::fmt::Display, value: impl std::fmt::Display, why: &str) {
        self.0.push(format!("field `{field}` = {value}: {why}"));
    }
    fn push(&mut self, line: String) {
        self.0.push(line);
    }
    /// Each number that must be finite and > 0.
    fn positive(&mut self, items: &[(&str, f64)]) {
        for (k, v) in items {
            if !(v.is_finite() && *v > 0.0) {
                self.bad(k, v, "must be finite and > 0");
            }
        }
    }
}

impl Scenario {
    /// Reads and parses a scenario file. The error lists every problem found.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file: ScenarioFile = toml::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        parse(path, file)
    }
}

fn parse(path: &Path, file: ScenarioFile) -> Result<Scenario> {
    let mut p = Problems::default();
    let dir = path.parent().unwrap_or(Path::new("."));
    name(&file.name, &mut p);
    let model_path = dir.join(&file.model);
    let spec = match ArmSpec::from_file(&model_path) {
        Ok(s) => Some(s),
        Err(e) => {
            p.bad(
                "model",
                format!("{:?}", file.model.display().to_string()),
                &format!("cannot load the model: {e}"),
            );
            None
        }
    };
    // Without `mjcf`, MuJoCo gets the model generated from the arm's file.
    let mjcf = file.mjcf.as_ref().map(|m| dir.join(m));
    if let Some(m) = mjcf.as_ref().filter(|m| !m.is_file()) {
        if file.engines.mujoco.enabled {
            p.bad(
                "mjcf",
                format!("{:?}", m.display().to_string()),
                "no such file (MuJoCo needs the arm's MJCF; leave `mjcf` out to generate it \
                 from the model, or disable engines.mujoco)",
            );
        }
    }
    let dof = spec.as_ref().map_or(2, |s| s.dof());
    for (name, st) in [("start", &file.start), ("goal", &file.goal)] {
        if let Some(st) = st {
            state(name, st, dof, spec.as_ref(), &mut p);
        }
    }
    let start = file
        .start
        .as_ref()
        .map_or_else(|| State::at_rest(&vec![0.0; dof]), |s| s.state());
    let goal = file.goal.as_ref().map(|g| g.state());
    let chain = spec.as_ref().and_then(|s| s.any_chain().ok());
    let margin = file.clearance_margin_m;
    if !(margin.is_finite() && margin >= 0.0) {
        p.bad("clearance_margin_m", margin, "must be finite and >= 0");
    }
    let planned = planner(&file, dir, dof, chain.as_ref(), start, goal, &mut p);
    let obstacles = obstacles(&file.obstacles, &mut p);
    let (start, goal) = planned.as_ref().map_or(
        (
            file_start(&file, dof),
            file.goal.as_ref().map(|g| g.state()),
        ),
        |x| (x.1.clone(), x.2.clone()),
    );
    if let (Some(spec), Some(chain)) = (&spec, &chain) {
        overlaps(spec, chain, &file.obstacles, &start, goal.as_ref(), &mut p);
    }
    let engines = engines(&file, &mut p);
    let tie_structure = expect(&file, &mut p);
    let must_fail = must_fail(&file.expect, &engines, &mut p);
    if !p.0.is_empty() {
        return Err(Error::Rejected {
            path: path.to_path_buf(),
            problems: p.0,
        });
    }
    // No problems: the model loaded and the planner resolved.
    let (Some(spec), Some(chain), Some((planner, _, _))) = (spec, chain, planned) else {
        return Err(Error::Parse {
            path: path.to_path_buf(),
            message: "the model or the planner did not resolve".into(),
        });
    };
    Ok(Scenario {
        path: path.to_path_buf(),
        name: file.name.clone(),
        description: file.description.clone(),
        model: model_path,
        spec,
        chain,
        mjcf,
        start,
        goal,
        planner,
        obstacles,
        margin,
        engines,
        tolerances: file.tolerances.clone(),
        expect: file.expect.clone(),
        tie_structure,
        must_fail,
    })
}

fn file_start(file: &ScenarioFile, dof: usize) -> State {
    file.start
        .as_ref()
        .map_or_else(|| State::at_rest(&vec![0.0; dof]), |s| s.state())
}

fn name(name: &str, p: &mut Problems) {
    if name.trim().is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        p.bad(
            "name",
            format!("{name:?}"),
            "must be non-empty and use only letters, digits, _ and - (it names the output files)",
        );
    }
}

/// A start or goal state: its lengths, finiteness and the model's joint limits.
fn state(name: &str, s: &StateSpec, dof: usize, spec: Option<&ArmSpec>, p: &mut Problems) {
    if s.q_rad.len() != dof {
        p.bad(
            format!("{name}.q_rad"),
            format!("{:?}", s.q_rad.iter().map(|a| a.0).collect::<Vec<_>>()),
            &format!("needs {dof} joint angles"),
        );
    }
    for (i, a) in s.q_rad.iter().enumerate() {
        if !a.0.is_finite() {
            p.bad(format!("{name}.q_rad[{i}]"), a.0, "must be finite");
        }
    }
    if let Some(qd) = &s.qd_rad_s {
        if qd.len() != dof {
            p.bad(
                format!("{name}.qd_rad_s"),
                format!("{qd:?}"),
                &format!("needs {dof} joint rates"),
            );
        }
        for (i, v) in qd.iter().enumerate() {
            if !v.is_finite() {
                p.bad(format!("{name}.qd_rad_s[{i}]"), v, "must be finite");
            }
        }
    }
    if let Some(spec) = spec {
        for (i, (a, l)) in s.q_rad.iter().zip(&spec.links).enumerate() {
            if let Some([lo, hi]) = l.position_limits_rad {
                if a.0.is_finite() && !(lo..=hi).contains(&a.0) {
                    p.bad(
                        format!("{name}.q_rad[{i}]"),
                        a.0,
                        &format!(
                            "outside the model's joint limits [{lo}, {hi}] rad (links[{i}].position_limits_rad)"
                        ),
                    );
                }
            }
        }
    }
}

/// A planner that plans rest to rest: a goal, and both ends at rest.
fn rest_to_rest(who: &str, start: &State, goal: Option<&State>, p: &mut Problems) {
    match goal {
        None => p.bad("goal", "(missing)", &format!("the {who} needs a goal")),
        Some(g) if g.qd.iter().any(|v| *v != 0.0) => p.bad(
            "goal.qd_rad_s",
            format!("{:?}", g.qd),
            &format!("the {who} plans rest to rest"),
        ),
        _ => {}
    }
    if start.qd.iter().any(|v| *v != 0.0) {
        p.bad(
            "start.qd_rad_s",
            format!("{:?}", start.qd),
            &format!("the {who} plans rest to rest"),
        );
    }
}

/// A path of `N` joints by `waypoints` (a CSV) or `control_points`: built, or the problem.
fn given_path<const N: usize>(
    dir: &Path,
    waypoints: &Option<std::path::PathBuf>,
    control_points: &Option<Vec<Vec<crate::base::units::Angle>>>,
    p: &mut Problems,
) -> Option<(GivenPath, &'static str)> {
    match (waypoints, control_points) {
        (Some(w), None) => match CubicSpline::<N>::from_csv(&dir.join(w)) {
            Ok(sp) => Some((GivenPath::spline(sp), "planner.waypoints")),
            Err(e) => {
                p.bad(
                    "planner.waypoints",
                    format!("{:?}", w.display().to_string()),
                    &e.to_string(),
                );
                None
            }
        },
        (None, Some(c)) => {
            if let Some((k, row)) = c.iter().enumerate().find(|(_, q)| q.len() != N) {
                let row: Vec<f64> = row.iter().map(|a| a.0).collect();
                p.bad(
                    format!("planner.control_points[{k}]"),
                    format!("{row:?}"),
                    &format!("needs {N} joint angles, one per joint of the arm"),
                );
                return None;
            }
            let c: Vec<[f64; N]> = c.iter().map(|q| std::array::from_fn(|j| q[j].0)).collect();
            match BSpline::new(c.clone()) {
                Ok(b) => Some((GivenPath::bspline(b), "planner.control_points")),
                Err(e) => {
                    p.bad("planner.control_points", format!("{c:?}"), &e.to_string());
                    None
                }
            }
        }
        _ => None,
    }
}

/// A path planner's path for an `N`-joint arm, checked against the joint limits and the
/// scenario's start and goal, and the start and goal it implies: the path's ends, at the
/// path speeds `mu` (start, end) unless the file gives them.
#[allow(clippy::too_many_arguments)]
fn path_ends<const N: usize>(
    file: &ScenarioFile,
    dir: &Path,
    (waypoints, control_points): PathFields,
    chain: &AnyChain,
    (start, goal): (State, Option<State>),
    mu: (f64, f64),
    p: &mut Problems,
) -> Option<(GivenPath, State, Option<State>)> {
    let (path, _) = given_path::<N>(dir, waypoints, control_points, p)?;
    let chain = chain.typed::<N>()?;
    let f = path.get::<N>()?;
    if let Err(e) = check_limits(f, &chain.position_limits, "planner path") {
        p.push(e.to_string());
    }
    let [f0, d0, _] = f.eval(0.0);
    let [f1, ..] = f.eval(1.0);
    if let Some(st) = &file.start {
        if !same_q(&st.state().q, &f0) {
            p.push(format!(
                "field `start.q_rad` = {:?}: the path starts at {f0:?}",
                st.state().q
            ));
        }
    }
    if let Some(g) = &file.goal {
        if !same_q(&g.state().q, &f1) {
            p.push(format!(
                "field `goal.q_rad` = {:?}: the path ends at {f1:?}",
                g.state().q
            ));
        }
    }
    // The path's ends are the start and the goal (at rest unless a speed is
    // given: then the goal is the end pose, and the engines' speeds are compared
    // with the plan's).
    let start = if file.start.is_none() {
        State {
            q: f0.to_vec(),
            qd: d0.iter().map(|v| v * mu.0).collect(),
        }
    } else {
        start
    };
    let goal = if file.goal.is_none() && mu.1 == 0.0 {
        Some(State::at_rest(&f1))
    } else {
        goal
    };
    Some((path, start, goal))
}

/// A path planner's `waypoints` and `control_points` fields, as written.
type PathFields<'a> = (
    &'a Option<std::path::PathBuf>,
    &'a Option<Vec<Vec<crate::base::units::Angle>>>,
);

/// Whether joint angles `a` and `b` are the same pose (within 1e-9 rad).
fn same_q(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
}

/// The optimal planner's seed path of an `N`-joint arm, where the file gives one that
/// runs from the start to the goal.
fn seed_path<const N: usize>(
    dir: &Path,
    (waypoints, control_points): PathFields,
    start: &State,
    goal: Option<&State>,
    p: &mut Problems,
) -> Option<GivenPath> {
    let (path, field) = given_path::<N>(dir, waypoints, control_points, p)?;
    let (g, f) = (goal?, path.get::<N>()?);
    let (first, last) = (f.eval(0.0)[0], f.eval(1.0)[0]);
    if !same_q(&start.q, &first) || !same_q(&g.q, &last) {
        p.bad(
            field,
            format!("{:?}", path.points()),
            &format!(
                "the seed path must run from the start {:?} to the goal {:?} (it runs from \
                 {first:?} to {last:?})",
                start.q, g.q
            ),
        );
        return None;
    }
    Some(path)
}

/// What a planner is resolved from: the file, its folder, the arm's joint count and
/// chain.
struct Ctx<'a> {
    file: &'a ScenarioFile,
    dir: &'a Path,
    dof: usize,
    chain: Option<&'a AnyChain>,
}

/// The start and the goal.
type Ends = (State, Option<State>);

/// The resolved planner, and the start and goal it implies.
type Resolved = Option<(Planner, State, Option<State>)>;

/// The planner, resolved, and the start and goal it implies (a path planner's ends):
/// one function per `planner.kind`.
fn planner(
    file: &ScenarioFile,
    dir: &Path,
    dof: usize,
    chain: Option<&AnyChain>,
    start: State,
    goal: Option<State>,
    p: &mut Problems,
) -> Resolved {
    let c = Ctx {
        file,
        dir,
        dof,
        chain,
    };
    let ends = (start, goal);
    match &file.planner {
        PlannerSpec::BangBang {
            structure,
            same_pose,
        } => bang_bang(dof, structure.as_deref(), *same_pose, ends, p),
        PlannerSpec::Schedule { file: f } => schedule(&c, f, ends, p),
        PlannerSpec::Path { .. } => path(&c, ends, p),
        PlannerSpec::Global { .. } => global(&c, ends, p),
        PlannerSpec::Optimal { .. } => optimal(&c, ends, p),
    }
}

/// Refuses a 2-link method (`kind`) on an arm of another joint count.
fn two_link(p: &mut Problems, dof: usize, kind: &str, what: &str) {
    if dof != 2 {
        p.bad(
            "planner.kind",
            format!("\"{kind}\""),
            &format!(
                "{what}, and the model has {dof} links: use planner.kind = \"optimal\" \
                 (point to point) or \"path\" (along a path), which serve any arm"
            ),
        );
    }
}

/// The refinement's settings shared by the global and the optimal planner.
fn refinement(p: &mut Problems, buffer: f64, iterations: usize) {
    if !(buffer.is_finite() && buffer >= 0.0) {
        p.push(format!(
            "field `planner.contact_buffer_m` = {buffer}: must be finite and >= 0"
        ));
    }
    if iterations == 0 {
        p.push("field `planner.max_iterations` = 0: IPOPT needs at least one iteration".into());
    }
}

/// A `bang_bang` planner: the 2-link arm's certified extremals, rest to rest from the
/// origin.
fn bang_bang(
    dof: usize,
    structure: Option<&str>,
    same_pose: bool,
    (start, goal): Ends,
    p: &mut Problems,
) -> Resolved {
    two_link(
        p,
        dof,
        "bang_bang",
        "the bang-bang planner is for 2-link arms",
    );
    match &goal {
        None => p.bad("goal", "(missing)", "the bang-bang planner needs a goal"),
        Some(g) if g.qd.iter().any(|v| *v != 0.0) => p.bad(
            "goal.qd_rad_s",
            format!("{:?}", g.qd),
            "the bang-bang planner plans rest to rest",
        ),
        _ => {}
    }
    if start.q.iter().chain(&start.qd).any(|v| *v != 0.0) {
        p.bad(
            "start",
            format!("{:?}", start.interleaved()),
            "the bang-bang planner starts at rest at the origin",
        );
    }
    let structure = match structure.map(|s| Structure::parse_bang_bang(s, 2)) {
        Some(Ok(s)) => Some(s),
        Some(Err(e)) => {
            p.bad(
                "planner.structure",
                format!("{:?}", structure.unwrap_or("")),
                &e.to_string(),
            );
            return None;
        }
        None => None,
    };
    Some((
        Planner::BangBang {
            structure,
            same_pose,
        },
        start,
        goal,
    ))
}

/// A `schedule` planner: a CSV replayed as given.
fn schedule(c: &Ctx, f: &Path, (start, goal): Ends, p: &mut Problems) -> Resolved {
    let (dir, dof) = (c.dir, c.dof);
    let path = dir.join(f);
    let shown = format!("{:?}", f.display().to_string());
    if !path.is_file() {
        p.bad("planner.file", shown, "no such file");
        return None;
    }
    // One torque column per joint; not clipped: the torque checks judge what the
    // file asks for.
    match Schedule::read_csv(&path, &vec![f64::INFINITY; dof]) {
        Ok(schedule) => Some((
            Planner::Schedule {
                file: path,
                schedule,
            },
            start,
            goal,
        )),
        Err(e) => {
            p.bad("planner.file", shown, &e.to_string());
            None
        }
    }
}

/// A `path` planner: the phase-plane optimum along a spline through waypoints or
/// control points; the path's ends are the start and goal.
fn path(c: &Ctx, (start, goal): Ends, p: &mut Problems) -> Resolved {
    let PlannerSpec::Path {
        waypoints,
        control_points,
        grid,
        tol_s,
        resolution_s,
        mu_start,
        mu_end,
    } = &c.file.planner
    else {
        return None;
    };
    let (file, dir, dof, chain) = (c.file, c.dir, c.dof, c.chain);
    if *grid < 4 {
        p.bad("planner.grid", grid, "needs at least 4 steps");
    }
    p.positive(&[
        ("planner.tol_s", *tol_s),
        ("planner.resolution_s", *resolution_s),
    ]);
    for (k, v) in [("planner.mu_start", *mu_start), ("planner.mu_end", *mu_end)] {
        if !(v.is_finite() && v >= 0.0) {
            p.bad(k, v, "must be finite and >= 0");
        }
    }
    if waypoints.is_some() == control_points.is_some() {
        p.bad(
            "planner",
            "{..}",
            "a path planner needs exactly one of `waypoints` and `control_points`",
        );
        return None;
    }
    let (path, start, goal) = crate::with_dof!(dof, N => path_ends::<N>(
        file, dir, (waypoints, control_points), chain?, (start, goal), (*mu_start, *mu_end), p
    ), else None)?;
    Some((
        Planner::Path {
            path,
            options: PhaseOptions {
                grid: *grid,
                tol: *tol_s,
                mu_start: *mu_start,
                mu_end: *mu_end,
                ..Default::default()
            },
            resolution_s: *resolution_s,
        },
        start,
        goal,
    ))
}

/// A `global` planner: the grid search among the obstacles; on a 3-link arm its grid
/// path seeds the direct planner.
fn global(c: &Ctx, (start, goal): Ends, p: &mut Problems) -> Resolved {
    let PlannerSpec::Global {
        spacing_rad,
        box_rad,
        turn_limit_deg,
        tube_rad,
        max_candidates,
        control_points,
        same_pose,
        opt_grid,
        epsilon_s,
        resolution_s,
        grid_halvings,
        refine,
        contact_buffer_m,
        max_iterations,
        exact,
    } = &c.file.planner
    else {
        return None;
    };
    let dof = c.dof;
    refinement(p, *contact_buffer_m, *max_iterations);
    if !(2..=3).contains(&dof) {
        p.bad(
            "planner.kind",
            "\"global\"",
            &format!(
                "the global search's grid serves 2- and 3-link arms, and the model \
                 has {dof} links: use planner.kind = \"optimal\" (the direct \
                 planner from the straight line, or from your `waypoints`)"
            ),
        );
    }
    rest_to_rest("global search", &start, goal.as_ref(), p);
    let (spacing, bounds) = grid_box(dof, spacing_rad.as_ref(), box_rad.as_ref(), &start, p);
    search_limits(
        *turn_limit_deg,
        *tube_rad,
        *max_candidates,
        *grid_halvings,
        p,
    );
    let stages = search_stages(*control_points, *refine, *opt_grid, *epsilon_s, p);
    p.positive(&[("planner.resolution_s", *resolution_s)]);
    if dof == 3 {
        // The 3-D grid seeds the direct transcription: the 2-link search's
        // candidates, tubes and B-spline stages do not apply.
        three_link_search(*refine, *same_pose, p);
        return Some((
            Planner::Optimal {
                seed: None,
                same_pose: false,
                options: refine_options(*contact_buffer_m, *max_iterations, *exact),
                grid: Some(crate::scenario::GridSpec {
                    spacing,
                    bounds,
                    turn_limit_deg: *turn_limit_deg,
                }),
            },
            start,
            goal,
        ));
    }
    // A wrong length is reported above; the options are then never used.
    let two = |v: &[f64]| {
        let first = v
            .first()
            .copied()
            .unwrap_or(crate::scenario::file::DEFAULT_SPACING_RAD);
        [first, v.get(1).copied().unwrap_or(first)]
    };
    let options = GlobalOptions {
        bounds: bounds
            .as_ref()
            .filter(|b| b.len() == 2)
            .map(|b| [b[0], b[1]]),
        spacing: two(&spacing),
        turn_limit_deg: *turn_limit_deg,
        tube_rad: *tube_rad,
        max_candidates: *max_candidates,
        control_points: stages,
        same_pose: *same_pose,
        opt_grid: *opt_grid,
        epsilon: *epsilon_s,
        refine: refine.then(|| refine_options(*contact_buffer_m, *max_iterations, *exact)),
        grid_halvings: *grid_halvings,
        ..Default::default()
    };
    Some((
        Planner::Global {
            options,
            resolution_s: *resolution_s,
        },
        start,
        goal,
    ))
}

/// The global search's grid: its spacing per joint and its box, checked against the
/// arm's joint count and the start.
fn grid_box(
    dof: usize,
    spacing_rad: Option<&Vec<f64>>,
    box_rad: Option<&Vec<[Angle; 2]>>,
    start: &State,
    p: &mut Problems,
) -> (Vec<f64>, Option<Vec<[f64; 2]>>) {
    let spacing = spacing_rad
        .cloned()
        .unwrap_or_else(|| vec![crate::scenario::file::DEFAULT_SPACING_RAD; dof]);
    if spacing.len() != dof {
        p.bad(
            "planner.spacing_rad",
            format!("{spacing:?}"),
            &format!("needs one spacing per joint ({dof})"),
        );
    } else if !spacing.iter().all(|h| h.is_finite() && *h > 0.0) {
        p.bad(
            "planner.spacing_rad",
            format!("{spacing:?}"),
            "must be finite and > 0",
        );
    }
    let bounds: Option<Vec<[f64; 2]>> =
        box_rad.map(|b| b.iter().map(|r| [r[0].0, r[1].0]).collect());
    if let Some(b) = bounds.as_ref().filter(|b| b.len() != dof) {
        p.bad(
            "planner.box_rad",
            format!("{b:?}"),
            &format!("needs one [lo, hi] per joint ({dof})"),
        );
    }
    for (i, r) in bounds.iter().flatten().enumerate() {
        if !(r[0].is_finite() && r[1].is_finite() && r[0] < r[1]) {
            p.bad(
                format!("planner.box_rad[{i}]"),
                format!("[{}, {}]", r[0], r[1]),
                "must be finite with lo < hi",
            );
        } else if start.q.get(i).is_some_and(|q| !(r[0] <= *q && *q <= r[1])) {
            p.bad(
                format!("planner.box_rad[{i}]"),
                format!("[{}, {}]", r[0], r[1]),
                "must contain the start",
            );
        }
    }
    (spacing, bounds)
}

/// The global search's limits on its grid paths and candidates.
fn search_limits(
    turn_limit_deg: f64,
    tube_rad: f64,
    max_candidates: usize,
    grid_halvings: usize,
    p: &mut Problems,
) {
    if !(turn_limit_deg.is_finite() && (0.0..=180.0).contains(&turn_limit_deg)) {
        p.bad(
            "planner.turn_limit_deg",
            turn_limit_deg,
            "must be within [0, 180]",
        );
    }
    if !(tube_rad.is_finite() && tube_rad > 0.0) {
        p.bad("planner.tube_rad", tube_rad, "must be > 0");
    }
    if !(1..=crate::plan::search::grid::MAX_TUBES + 1).contains(&max_candidates) {
        p.bad(
            "planner.max_candidates",
            max_candidates,
            "must be within 1..=7",
        );
    }
    if grid_halvings > 4 {
        p.bad(
            "planner.grid_halvings",
            grid_halvings,
            "must be at most 4 (each halving makes the grid 4x larger)",
        );
    }
}

/// The B-spline stages of the global search (`control_points`), checked with the
/// local optimisation's grid and slack.
fn search_stages(
    control_points: Option<[usize; 2]>,
    refine: bool,
    opt_grid: usize,
    epsilon_s: Option<f64>,
    p: &mut Problems,
) -> [usize; 2] {
    let stages = search_control_points(control_points, refine);
    if stages[0] < 4 || stages[1] < stages[0] {
        p.bad(
            "planner.control_points",
            format!("{stages:?}"),
            "must be [first, last] with 4 <= first <= last",
        );
    }
    if opt_grid < 4 {
        p.bad("planner.opt_grid", opt_grid, "needs at least 4 steps");
    }
    if let Some(e) = epsilon_s {
        if !(e.is_finite() && e >= 0.0) {
            p.bad("planner.epsilon_s", e, "must be finite and >= 0");
        }
    }
    stages
}

/// What a 3-link arm's global search refuses: its grid path only seeds the direct
/// transcription.
fn three_link_search(refine: bool, same_pose: bool, p: &mut Problems) {
    if !refine {
        p.bad(
            "planner.refine",
            "false",
            "a 3-link arm's grid path only seeds the direct transcription",
        );
    }
    if same_pose {
        same_pose_refused(p);
    }
}

/// `same_pose` on an arm other than the 2-link one (its windings are that arm's).
fn same_pose_refused(p: &mut Problems) {
    p.bad(
        "planner.same_pose",
        "true",
        "the other windings of psi_b are the 2-link arm's",
    );
}

/// An `optimal` planner: the direct transcription alone, rest to rest, from the
/// straight line and the user's seed path.
fn optimal(c: &Ctx, (start, goal): Ends, p: &mut Problems) -> Resolved {
    let PlannerSpec::Optimal {
        waypoints,
        control_points,
        same_pose,
        contact_buffer_m,
        max_iterations,
        exact,
    } = &c.file.planner
    else {
        return None;
    };
    let (dir, dof) = (c.dir, c.dof);
    refinement(p, *contact_buffer_m, *max_iterations);
    rest_to_rest("optimal planner", &start, goal.as_ref(), p);
    if waypoints.is_some() && control_points.is_some() {
        p.bad(
            "planner",
            "{..}",
            "give at most one of `waypoints` and `control_points`",
        );
        return None;
    }
    if *same_pose && dof != 2 {
        same_pose_refused(p);
    }
    let kept = crate::with_dof!(dof, N => seed_path::<N>(
        dir, (waypoints, control_points), &start, goal.as_ref(), p
    ), else None);
    let options = refine_options(*contact_buffer_m, *max_iterations, *exact);
    Some((
        Planner::Optimal {
            seed: kept,
            same_pose: *same_pose,
            options,
            grid: None,
        },
        start,
        goal,
    ))
}

/// Each obstacle's shape; the valid ones.
fn obstacles(obs: &[Obstacle], p: &mut Problems) -> Vec<Obstacle> {
    let mut valid = vec![];
    for (i, o) in obs.iter().enumerate() {
        match o.validate(&format!("obstacles[{i}]")) {
            Ok(()) => valid.push(o.clone()),
            Err(e) => p.push(e.to_string()),
        }
    }
    valid
}

/// An obstacle that overlaps the arm at the start or the goal leaves no motion.
fn overlaps(
    spec: &ArmSpec,
    chain: &AnyChain,
    obs: &[Obstacle],
    start: &State,
    goal: Option<&State>,
    p: &mut Problems,
) {
    let radii = spec.radii();
    for (name, st) in [("start", Some(start)), ("goal", goal)] {
        let Some(st) = st else { continue };
        if st.q.len() != chain.dof() {
            continue;
        }
        let q = &st.q;
        let joints = chain.joint_positions(q);
        for (i, o) in obs.iter().enumerate() {
            if o.validate("").is_err() {
                continue;
            }
            let c =
                arm_clearance(&joints, &radii, std::slice::from_ref(o)).unwrap_or(f64::INFINITY);
            if c < 0.0 {
                p.push(format!(
                    "field `obstacles[{i}]` = {}: overlaps the arm at the {name} q = {q:?} rad \
                     (clearance {c:.4} m)",
                    serde_json::to_string(o).unwrap_or_default()
                ));
            }
        }
    }
}

/// An option that only some engines have.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EngineOption {
    /// MuJoCo's integrator.
    Integrator,
    /// Rapier's solver substeps.
    Substeps,
    /// MuJoCo's model file.
    Mjcf,
}

impl EngineOption {
    /// Its name in scenario files (`engines.<e>.<name>`) and as a flag (`--<name>`).
    pub fn name(self) -> &'static str {
        match self {
            EngineOption::Integrator => "integrator",
            EngineOption::Substeps => "substeps",
            EngineOption::Mjcf => "mjcf",
        }
    }
}

/// Why engine `kind` has no `option`, or None where it has it: the one rule behind
/// scenario files' `engines.<e>.*` and `toparm replay`'s flags.
pub fn engine_option_refused(kind: EngineKind, option: EngineOption) -> Option<&'static str> {
    use EngineOption::*;
    match (option, kind) {
        (Integrator | Mjcf, EngineKind::Mujoco) | (Substeps, EngineKind::Rapier) => None,
        (Integrator, _) => Some("only MuJoCo has an integrator choice"),
        (Substeps, _) => Some("only Rapier has substeps"),
        (Mjcf, _) => Some("only MuJoCo loads an MJCF model"),
    }
}

/// Why a step `dt` (s) is refused, or None: the rule of `engines.<e>.dt_s` and `--dt`.
pub fn dt_refused(dt: f64) -> Option<&'static str> {
    (!(dt.is_finite() && dt > 0.0 && dt <= 0.1)).then_some("must be finite, > 0 and <= 0.1 s")
}

/// The enabled engines with their settings, and each engine's tolerances checked.
fn engines(file: &ScenarioFile, p: &mut Problems) -> Vec<EngineConfig> {
    let mut out = vec![];
    for kind in EngineKind::ALL {
        let e = kind.name();
        let s = file.engines.get(kind);
        let mut cfg = EngineConfig::defaults(kind);
        if let Some(dt) = s.dt_s {
            if let Some(why) = dt_refused(dt) {
                p.bad(format!("engines.{e}.dt_s"), dt, why);
            }
            cfg.dt = dt;
        }
        if let Some(i) = &s.integrator {
            if let Some(why) = engine_option_refused(kind, EngineOption::Integrator) {
                p.bad(
                    format!("engines.{e}.integrator"),
                    format!("{:?}", s.integrator),
                    why,
                );
            } else if let Some(m) = cfg.mujoco_mut() {
                match i.parse::<Integrator>() {
                    Ok(v) => m.integrator = v,
                    Err(_) => p.bad(
                        format!("engines.{e}.integrator"),
                        format!("{i:?}"),
                        "must be rk4, euler or implicit",
                    ),
                }
            }
        }
        if let Some(n) = s.substeps {
            if let Some(why) = engine_option_refused(kind, EngineOption::Substeps) {
                p.bad(format!("engines.{e}.substeps"), n, why);
            } else if !(1..=1000).contains(&n) {
                p.bad(format!("engines.{e}.substeps"), n, "must be 1 ..= 1000");
            } else if let Some(r) = cfg.rapier_mut() {
                r.substeps = n;
            }
        }
        let t = file.tolerances.get(kind);
        for (k, v) in [
            ("final_vs_plan", t.final_vs_plan),
            ("final_vs_goal", t.final_vs_goal),
            ("final_vs_reference", t.final_vs_reference),
            ("final_vs_mujoco", t.final_vs_mujoco),
            ("position_ceiling_rad", t.position_ceiling_rad),
            ("velocity_ceiling_rad_s", t.velocity_ceiling_rad_s),
        ] {
            if let Some(v) = v {
                if !(v.is_finite() && v > 0.0) {
                    p.bad(format!("tolerances.{e}.{k}"), v, "must be finite and > 0");
                }
            }
        }
        if s.enabled {
            out.push(cfg);
        }
    }
    let t = &file.tolerances;
    for (k, v) in [
        ("position_ceiling_rad", t.position_ceiling_rad),
        ("velocity_ceiling_rad_s", t.velocity_ceiling_rad_s),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                p.bad(format!("tolerances.{k}"), v, "must be finite and > 0");
            }
        }
    }
    out
}

/// The expectations; the tie's structure, parsed.
fn expect(file: &ScenarioFile, p: &mut Problems) -> Option<Structure> {
    let x = &file.expect;
    for (k, v) in [
        ("expect.T_s", x.t_s),
        ("expect.T_tol_s", x.t_tol_s),
        ("expect.T_max_s", x.t_max_s),
        ("expect.switch_tol_s", x.switch_tol_s),
    ] {
        if let Some(v) = v {
            p.positive(&[(k, v)]);
        }
    }
    if x.t_s.is_some() != x.t_tol_s.is_some() {
        p.bad(
            "expect.T_tol_s",
            format!("{:?}", x.t_tol_s),
            "expect.T_s and expect.T_tol_s go together",
        );
    }
    if (x.switches_u1_s.is_some() || x.switches_u2_s.is_some()) && x.switch_tol_s.is_none() {
        p.bad(
            "expect.switch_tol_s",
            "(missing)",
            "expected switch times need a tolerance",
        );
    }
    for (k, v) in [
        ("expect.switches_u1_s", &x.switches_u1_s),
        ("expect.switches_u2_s", &x.switches_u2_s),
    ] {
        for (i, t) in v.iter().flatten().enumerate() {
            if !(t.is_finite() && *t > 0.0) {
                p.bad(format!("{k}[{i}]"), t, "must be finite and > 0");
            }
        }
    }
    let t = x.tie.as_ref()?;
    p.positive(&[("expect.tie.tol_s", t.tol_s)]);
    if !matches!(file.planner, PlannerSpec::BangBang { .. }) {
        p.bad(
            "expect.tie",
            "{..}",
            "a tie compares bang-bang extremals: needs planner.kind = \"bang_bang\"",
        );
    }
    match Structure::parse_bang_bang(&t.structure, 2) {
        Ok(s) => Some(s),
        Err(e) => {
            p.bad(
                "expect.tie.structure",
                format!("{:?}", t.structure),
                &e.to_string(),
            );
            None
        }
    }
}

/// The checks that must fail: known names, trials of this scenario.
fn must_fail(x: &Expect, engines: &[EngineConfig], p: &mut Problems) -> Vec<MustFailCheck> {
    let checks = crate::check::names();
    let mut trials: Vec<String> = vec!["plan".into()];
    trials.extend(engines.iter().map(|e| e.kind().name().to_string()));
    let mut out = vec![];
    for (i, m) in x.must_fail.iter().enumerate() {
        if !checks.contains(&m.check.as_str()) {
            p.bad(
                format!("expect.must_fail[{i}].check"),
                format!("{:?}", m.check),
                &format!("unknown check; one of {}", checks.join(", ")),
            );
        }
        for t in m.trials.iter().flatten() {
            if !trials.contains(t) {
                p.bad(
                    format!("expect.must_fail[{i}].trials"),
                    format!("{t:?}"),
                    &format!("not a trial of this scenario; one of {}", trials.join(", ")),
                );
            }
        }
        out.push(MustFailCheck {
            check: m.check.clone(),
            trials: m.trials.clone(),
            reason: m.reason.clone(),
        });
    }
    out
}
