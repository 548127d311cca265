//! The global search's 2-D grid strategy (the paper's section 2), for a planar 2-joint
//! arm: branch and bound over grid paths ([`crate::plan::search::grid`]) for candidates
//! in distinct tubes, their t3 and t4 on the smoothed grid path against the upper bound
//! t_u = best + eps (eps from a sensitivity test, section 2.5), then local optimisation
//! of each kept candidate (section 2.6): a clamped cubic B-spline whose interior control
//! points are the variables, cost = t4 of the phase-plane solver plus penalties on
//! link-obstacle approach and on the joint limits, minimised by Nelder-Mead (argmin),
//! the number of control points increased until T stops improving. The best clear local
//! optimum is the plan, refined (with `refine`) by the direct transcription.

use crate::base::dynamics::Dynamics;
use crate::base::model::Chain;
use crate::base::path::BSpline;
use crate::error::{Error, Result};
use crate::plan::common::arcs::Arcs;
use crate::plan::common::{Problem, Setting, State};
use crate::plan::direct::optimal::{self, Optimal, OptimalOptions, Seed};
use crate::plan::direct::Trajectory;
use crate::plan::indirect::pmp::{self, Extremal};
use crate::plan::path::{self as phase, PhaseOptions, PhaseSolution};
use crate::plan::search::edges::segment_clear;
use crate::plan::search::grid::{
    polyline_distance, walled_off, Grid, GridOptions, GridPath, SearchStats, MAX_TUBES,
};
pub use crate::plan::search::spline::Optimised;
use crate::plan::search::spline::{
    path_bounds, path_gap, polyline, sensitivity, smoothed, Local, SplineOptions, DROP_RATIO,
};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Settings of the 2-D grid strategy; the clearance to keep is the problem's margin.
#[derive(Clone, Debug)]
pub struct GlobalOptions {
    /// Joint-space box (rad); default: the model's joint limits.
    pub bounds: Option<[[f64; 2]; 2]>,
    /// Grid spacing per joint (rad).
    pub spacing: [f64; 2],
    /// Largest turn between grid edges (degrees).
    pub turn_limit_deg: f64,
    /// Tube radius D_max around a candidate (rad): grid paths inside it are discarded.
    pub tube_rad: f64,
    /// Most candidates to search for (each in its own tube).
    pub max_candidates: usize,
    /// Control points of the B-spline: first and last stage.
    pub control_points: [usize; 2],
    /// Also accept the goal with psi +- 2 pi (the same arm pose).
    pub same_pose: bool,
    /// Extra clearance the obstacle penalty asks for beyond the problem's margin (m).
    pub buffer: f64,
    /// Phase-plane grid inside the local optimisation.
    pub opt_grid: usize,
    /// Upper-bound slack (s); default: from the sensitivity test.
    pub epsilon: Option<f64>,
    /// Cost evaluations per Nelder-Mead run, at most.
    pub max_evaluations: u64,
    /// The direct transcription after the search (None: the B-spline motion is the plan).
    pub refine: Option<OptimalOptions>,
    /// Halvings of the grid spacing tried where no grid path exists and none is proved
    /// impossible.
    pub grid_halvings: usize,
}

impl GlobalOptions {
    /// The local optimisation's settings.
    pub fn spline(&self) -> SplineOptions {
        SplineOptions {
            control_points: self.control_points,
            buffer: self.buffer,
            opt_grid: self.opt_grid,
            max_evaluations: self.max_evaluations,
        }
    }
}

impl Default for GlobalOptions {
    fn default() -> Self {
        GlobalOptions {
            bounds: None,
            spacing: [0.25, 0.25],
            turn_limit_deg: 45.0,
            tube_rad: 0.6,
            max_candidates: 4,
            control_points: [5, 11],
            same_pose: false,
            buffer: 0.01,
            opt_grid: 200,
            epsilon: None,
            max_evaluations: 3000,
            refine: Some(OptimalOptions::default()),
            grid_halvings: 2,
        }
    }
}

/// What the search made of a candidate (in reports, `kept`, `bounded_t3`, `bounded_t4`,
/// `not timed: ...`, `merged into candidate K`, `dropped: ...`, `dropped unoptimised: ...`).
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Kept: its winding's first, or under the upper bound.
    Kept,
    /// Bounded out: its t3 exceeds the upper bound.
    BoundedT3,
    /// Bounded out: its t4 exceeds the upper bound.
    BoundedT4,
    /// The phase plane could not time its smoothed path.
    NotTimed(String),
    /// Its first local optimum lies in the tube of candidate K's.
    MergedInto(usize),
    /// Its first local optimum (s) is over [`DROP_RATIO`] times the best's.
    Dropped(f64),
    /// Its goal winding's free optimum (s), a lower bound on its local optimum, is over
    /// [`DROP_RATIO`] times the best first local optimum: not optimised.
    Beyond(f64),
}

impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Verdict::Kept => f.write_str("kept"),
            Verdict::BoundedT3 => f.write_str("bounded_t3"),
            Verdict::BoundedT4 => f.write_str("bounded_t4"),
            Verdict::NotTimed(e) => write!(f, "not timed: {e}"),
            Verdict::MergedInto(j) => write!(f, "merged into candidate {j}"),
            Verdict::Dropped(c) => write!(
                f,
                "dropped: {c:.4} s after the first stage, over {DROP_RATIO} x the best"
            ),
            Verdict::Beyond(b) => write!(
                f,
                "dropped unoptimised: its winding's free optimum {b:.4} s is over \
                 {DROP_RATIO} x the best first stage"
            ),
        }
    }
}

impl Serialize for Verdict {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// What became of a candidate grid path.
#[derive(Clone, Debug, Serialize)]
pub struct Candidate {
    /// The grid path's nodes (rad) and its polyline bounds t1, t2 (s).
    pub grid_path: GridPath,
    /// t1 <= t2 <= t3 <= t4 on the smoothed grid path (B-spline through its nodes) (s).
    pub bounds: [f64; 4],
    /// What the search made of it.
    pub verdict: Verdict,
    /// The goal this candidate ends at (rad).
    pub goal: [f64; 2],
    pub optimised: Option<Optimised>,
}

/// Seconds spent per stage.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Stages {
    pub grid_s: f64,
    pub search_s: f64,
    pub optimise_s: f64,
    pub final_s: f64,
    /// The certified free optima and the direct transcription with its refinement.
    pub refine_s: f64,
}

/// The global plan and everything the search found on the way.
#[derive(Clone, Debug, Serialize)]
pub struct GlobalPlan {
    /// The optimised path.
    #[serde(skip)]
    pub path: BSpline<2>,
    #[serde(skip)]
    pub solution: PhaseSolution,
    pub candidates: Vec<Candidate>,
    /// Index of the candidate that won.
    pub best: usize,
    pub search: SearchStats,
    /// The upper-bound slack (s) and whether it came from the sensitivity test.
    pub epsilon: f64,
    pub epsilon_from_sensitivity: bool,
    /// The final upper bound t_u (s).
    pub upper_bound: f64,
    /// V_max of the t1 test (rad/s).
    pub v_max: f64,
    pub stages: Stages,
    /// Grid nodes (rad) and whether each is free of the obstacles.
    #[serde(skip)]
    pub nodes: Vec<([f64; 2], bool)>,
    /// The goal the plan ends at (rad).
    pub goal: [f64; 2],
    /// Local optima passed over because the full-accuracy solve failed on them.
    pub final_fallbacks: Vec<String>,
    /// The certified bang-bang optimum of each allowed goal winding, obstacles ignored
    /// (from rest at the origin).
    #[serde(skip)]
    pub free_optima: Vec<Extremal>,
    /// The refined motion, or why the refinement failed (None: not asked for).
    #[serde(skip)]
    pub refined: Option<std::result::Result<Optimal<2>, std::sync::Arc<Error>>>,
    /// The grid spacing that found the candidates (rad), and the coarser ones that found
    /// no path before it.
    pub spacing: [f64; 2],
    pub coarser_spacings: Vec<[f64; 2]>,
}

/// Most samples of a candidate's seed: 25 per interval of the coarse mesh of 40 it
/// seeds. The phase plane's profile has up to 64 055 samples on the suite's B-splines,
/// each torque a bisection of the time integral (1.1 s of `global_around`'s 3.3 s).
const SEED_SAMPLES: usize = 1000;

/// The direct transcription seeded by every candidate's local optimum and every free
/// optimum, refined and pinned down ([`optimal::optimise`]).
fn refine(
    setting: &Setting<2>,
    candidates: &[Candidate],
    free_optima: &[Extremal],
    opts: &OptimalOptions,
) -> Result<Optimal<2>> {
    let (chain, start) = (setting.chain, setting.start.q);
    let mut seeds = vec![];
    for (k, c) in candidates.iter().enumerate() {
        let Some(o) = &c.optimised else { continue };
        let Ok(path) = BSpline::new(o.control_points.clone()) else {
            continue;
        };
        if let Ok(sol) = phase::solve(chain, &path, &PhaseOptions::default()) {
            let trajectory = Trajectory::from_phase_samples(chain, &path, &sol, SEED_SAMPLES);
            seeds.push(Seed {
                label: format!("candidate {k}: B-spline, T = {:.6} s", sol.t_final),
                goal: State::rest(c.goal),
                trajectory,
                bound: winding_bound(free_optima, c.goal),
                floor: sol.t_final * (1.0 - optimal::LOCAL_GAIN),
                extremal: None,
            });
        }
    }
    let limits = chain.position_limits();
    for e in free_optima {
        // A winding that no grid path reaches may still hold the optimum: the grid misses
        // a narrow passage that the transcription, seeded by the free optimum, finds. Only
        // a winding proved walled off within the joint limits is left out.
        let g = e.rest_goal().q();
        let proved_off = || {
            limits.iter().flatten().all(|v| v.is_finite())
                && walled_off(setting, limits, &[g]).is_some()
        };
        if !candidates.iter().any(|c| c.goal == g) && proved_off() {
            continue;
        }
        if let Ok(sched) = e.schedule(chain) {
            seeds.push(Seed {
                label: format!(
                    "free optimum {} to psi_b = {}, T = {:.6} s",
                    e.structure,
                    crate::plan::common::structure::fmt_angle(e.rest_goal().psi_b),
                    e.t_final
                ),
                goal: State::rest(g),
                trajectory: Trajectory::from_schedule(chain, &sched, State::rest(start), 1e-3),
                bound: e.t_final,
                floor: 0.0,
                extremal: Some(sched),
            });
        }
    }
    // A structure that is one of the free optima to the same goal is that extremal,
    // already certified: shooting it again from a direct solution's switch times can
    // fail (a seeded layout's `u1=+-,u2=-+-+`: line search failed at residual 0.11).
    let shoot = optimal::pmp_free_exact(chain, setting.start);
    let free = |st: &Arcs, t: f64, goal: &State<[f64; 2]>| -> Option<optimal::FreeExact> {
        let known = free_optima
            .iter()
            .find(|e| e.rest_goal().q() == goal.q && e.structure == st.structure());
        match known {
            Some(e) if setting.start == State::rest([0.0, 0.0]) => {
                Some(e.schedule(chain).map(|sched| (sched, e.t_final, e.clone())))
            }
            _ => shoot(st, t, goal),
        }
    };
    optimal::optimise(setting, &seeds, opts, &free)
}

/// The 2-D grid strategy: the branch and bound over grid paths, each candidate's local
/// optimisation, and (with `refine`) the direct transcription seeded by them.
impl super::Strategy<2> for GlobalOptions {
    type Plan = GlobalPlan;
    fn plan(&self, problem: &Problem<2>, progress: &(dyn Fn(&str) + Sync)) -> Result<GlobalPlan> {
        plan(problem, self, progress)
    }
}

/// The global plan of `problem`, from rest to rest among its obstacles. `progress` hears
/// each stage as it starts. Where no grid path exists at `opts.spacing` and no proof
/// shows that none exists at all, the grid is halved up to `opts.grid_halvings` times.
fn plan(
    problem: &Problem<2>,
    opts: &GlobalOptions,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<GlobalPlan> {
    let mut o = opts.clone();
    let mut coarser: Vec<[f64; 2]> = vec![];
    loop {
        match plan_at(problem, &o, progress, coarser.is_empty()) {
            Err(Error::NoPath(m))
                if m.contains(AT_THIS_RESOLUTION) && coarser.len() < opts.grid_halvings =>
            {
                coarser.push(o.spacing);
                o.spacing = o.spacing.map(|h| 0.5 * h);
                progress("grid (halved)");
            }
            Err(Error::NoPath(m)) if !coarser.is_empty() => {
                return Err(Error::NoPath(format!(
                    "{m} (also tried the coarser spacings {coarser:?} rad)"
                )))
            }
            Ok(mut g) => {
                g.spacing = o.spacing;
                g.coarser_spacings = coarser;
                return Ok(g);
            }
            Err(e) => return Err(e),
        }
    }
}

/// The words of the "no path at this resolution" error (a finer grid may find one).
const AT_THIS_RESOLUTION: &str = "no collision-free path at this resolution";

/// [`plan`] at one grid spacing, stage by stage; `prove`: on failure, try to prove that
/// no path exists.
fn plan_at(
    problem: &Problem<2>,
    opts: &GlobalOptions,
    progress: &(dyn Fn(&str) + Sync),
    prove: bool,
) -> Result<GlobalPlan> {
    let setting = &problem.setting;
    let (chain, start, goal) = (setting.chain, setting.start.q, problem.goal.q);
    let bounds = check_inputs(problem, opts)?;
    let t0 = Instant::now();
    progress("grid");
    let grid = Grid::new(
        setting,
        &GridOptions {
            bounds,
            spacing: opts.spacing,
            turn_limit_deg: opts.turn_limit_deg,
        },
    );
    let mut stats = SearchStats {
        nodes: grid.count(),
        ..Default::default()
    };
    (stats.free_nodes, stats.edges, stats.free_edges) = grid.free_counts(setting.margin);
    let mut stages = Stages {
        grid_s: t0.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let start_node = grid.nearest(start).ok_or_else(|| {
        Error::invalid(CTX, "start", format!("{start:?}"), "outside the grid's box")
    })?;
    let limits = chain.position_limits();
    let goals = crate::plan::common::structure::windings(goal, opts.same_pose, limits);
    let no_path = |why: String| no_path(setting, &goals, opts, prove, why, progress);
    let goal_nodes = join_goals(setting, &grid, &goals);
    if goal_nodes.is_empty() {
        return Err(no_path(format!(
            "the goal {goal:?} has no free grid node within the box (spacing {:?} rad)",
            opts.spacing
        )));
    }
    let t1 = Instant::now();
    progress("branch and bound");
    let (mut candidates, upper, epsilon) = branch_and_bound(
        chain,
        &grid,
        start,
        start_node,
        &goal_nodes,
        opts,
        &mut stats,
    );
    stages.search_s = t1.elapsed().as_secs_f64();
    if candidates.is_empty() {
        return Err(no_path(format!(
            "no grid path joins the start and the goal (spacing {:?} rad, turn limit {} deg, \
             margin {} m)",
            opts.spacing, opts.turn_limit_deg, setting.margin
        )));
    }
    // The certified free optimum of every winding bounds the candidates to it and seeds
    // the refinement, collide or not.
    let free_optima = if start == [0.0, 0.0] {
        progress("free optima");
        free_optima(chain, &goals)
    } else {
        vec![]
    };
    let t2 = Instant::now();
    progress("local optimisation");
    local_optimisation(setting, &mut candidates, opts, &free_optima);
    stages.optimise_s = t2.elapsed().as_secs_f64();
    let t3 = Instant::now();
    progress("final solve");
    let (best, path, solution, failures) = final_solve(setting, &candidates)?;
    stages.final_s = t3.elapsed().as_secs_f64();
    let t4 = Instant::now();
    let refined = match opts.refine.as_ref() {
        None => None,
        Some(ro) => {
            progress("refinement");
            // The safety net ends the plan; any other failure falls back to the search's.
            match refine(setting, &candidates, &free_optima, ro) {
                Err(e @ Error::TimeLimit(_)) => return Err(e),
                r => Some(r.map_err(std::sync::Arc::new)),
            }
        }
    };
    stages.refine_s = t4.elapsed().as_secs_f64();
    Ok(GlobalPlan {
        free_optima,
        refined,
        spacing: opts.spacing,
        coarser_spacings: vec![],
        final_fallbacks: failures,
        goal: candidates[best].goal,
        path,
        solution,
        best,
        search: stats,
        epsilon: epsilon.unwrap_or(0.0),
        epsilon_from_sensitivity: opts.epsilon.is_none(),
        upper_bound: upper,
        v_max: grid.v_max,
        stages,
        nodes: (0..grid.count())
            .map(|i| (grid.point(i), grid.clearance[i] >= setting.margin))
            .collect(),
        candidates,
    })
}

/// Errors name the global planner.
const CTX: &str = "global planner";

/// The start and the goal at rest and clear of the obstacles, the spacing positive; the
/// grid's box.
fn check_inputs(problem: &Problem<2>, opts: &GlobalOptions) -> Result<[[f64; 2]; 2]> {
    for (name, x) in [("start", problem.start), ("goal", problem.goal)] {
        if x.qd.iter().any(|v| *v != 0.0) {
            return Err(Error::invalid(
                CTX,
                name,
                format!("{:?} rad/s", x.qd),
                "the grid search plans from rest to rest",
            ));
        }
        let q = x.q;
        if let Some((k, c)) = problem.nearest_obstacle(q) {
            if c < problem.margin {
                return Err(Error::invalid(
                    CTX,
                    name,
                    format!("{q:?} rad"),
                    format!(
                        "the arm there is {c:.4} m from obstacles[{k}], inside the margin {} m",
                        problem.margin
                    ),
                ));
            }
        }
    }
    if !(opts.spacing.iter().all(|h| h.is_finite() && *h > 0.0)) {
        return Err(Error::invalid(
            CTX,
            "spacing_rad",
            format!("{:?}", opts.spacing),
            "must be > 0",
        ));
    }
    let bounds = opts.bounds.unwrap_or(problem.chain.position_limits());
    if bounds.iter().flatten().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            CTX,
            "box_rad",
            format!("{bounds:?}"),
            "needs a finite box where the model has no joint limits",
        ));
    }
    Ok(bounds)
}

/// No grid path: prove, where the joint limits close the space (and `prove`), that no
/// finer grid would help either; else say what to try.
fn no_path(
    setting: &Setting<2>,
    goals: &[[f64; 2]],
    opts: &GlobalOptions,
    prove: bool,
    why: String,
    progress: &(dyn Fn(&str) + Sync),
) -> Error {
    let limits = setting.chain.position_limits();
    if prove && limits.iter().flatten().all(|v| v.is_finite()) {
        progress("proof of no path");
        if let Some(cell) = walled_off(setting, limits, goals) {
            return Error::NoPath(format!(
                "no collision-free path exists: the obstacles wall the goal{} off from \
                 the start within the joint limits (proved on {cell} rad cells: every \
                 motion between them crosses configurations within the margin {} m)",
                if goals.len() > 1 { "'s windings" } else { "" },
                setting.margin
            ));
        }
    }
    let hint = if opts.same_pose {
        "if a gap narrower than the grid exists, a finer `spacing_rad` may pass it"
    } else {
        "if a gap narrower than the grid exists, a finer `spacing_rad` may pass it; \
         `same_pose = true` also tries the goal's psi +- 2 pi (the same arm pose)"
    };
    Error::NoPath(format!("{AT_THIS_RESOLUTION}: {why}; {hint}"))
}

/// Each goal winding joins the grid at the nearest free node of the 3 x 3 around it
/// whose straight segment to the goal is clear: (node, goal).
fn join_goals(setting: &Setting<2>, grid: &Grid, goals: &[[f64; 2]]) -> Vec<(usize, [f64; 2])> {
    let margin = setting.margin;
    goals
        .iter()
        .filter_map(|&g| {
            let c = grid.nearest(g)?;
            let mut around: Vec<usize> = (0..8).filter_map(|k| grid.neighbour(c, k)).collect();
            around.push(c);
            around
                .into_iter()
                .filter(|&n| grid.clearance[n] >= margin)
                .filter(|&n| segment_clear(setting, grid.point(n), g))
                .min_by(|&a, &b| {
                    let d = |n: usize| {
                        let p = grid.point(n);
                        (p[0] - g[0]).powi(2) + (p[1] - g[1]).powi(2)
                    };
                    d(a).total_cmp(&d(b))
                })
                .map(|n| (n, g))
        })
        .collect()
}

/// Branch and bound over the grid's paths, winding by winding (the cheapest first, for an
/// early upper bound), each new candidate in a tube of its own: the candidates with
/// their verdicts, the final upper bound t_u (s) and the slack epsilon (s).
fn branch_and_bound(
    chain: &Chain<2>,
    grid: &Grid,
    start: [f64; 2],
    start_node: usize,
    goal_nodes: &[(usize, [f64; 2])],
    opts: &GlobalOptions,
    stats: &mut SearchStats,
) -> (Vec<Candidate>, f64, Option<f64>) {
    let mut upper = f64::INFINITY;
    let mut epsilon = opts.epsilon;
    let mut candidates: Vec<Candidate> = vec![];
    let max_candidates = opts.max_candidates.clamp(1, MAX_TUBES + 1);
    // Each goal winding is its own region: its grid paths never lie in another's tube.
    let mut windings: Vec<(usize, [f64; 2], Vec<f64>)> = goal_nodes
        .iter()
        .map(|&(n, q)| (n, q, grid.cost_to_go(&[n])))
        .collect();
    windings.sort_by(|a, b| a.2[start_node].total_cmp(&b.2[start_node]));
    for (goal_node, goal_q, h2) in &windings {
        let mut tubes: Vec<Vec<bool>> = vec![];
        for _ in 0..max_candidates {
            let Some(gp) = grid.search(
                start_node,
                &[*goal_node],
                &[*goal_q],
                h2,
                &tubes,
                upper,
                stats,
            ) else {
                break; // every remaining grid path is bounded out, or none is left
            };
            let control = smoothed(&gp.points, start, *goal_q);
            let (bounds4, verdict) = match path_bounds(chain, control.clone(), 1000) {
                Ok(b) => {
                    if epsilon.is_none() {
                        epsilon = Some(sensitivity(chain, &control, b[3], opts.spacing));
                    }
                    // The best path of each winding is that region's candidate (section
                    // 2.6); the bound discards the other paths.
                    let v = if tubes.is_empty() {
                        Verdict::Kept
                    } else if b[2] > upper {
                        Verdict::BoundedT3
                    } else if b[3] > upper {
                        Verdict::BoundedT4
                    } else {
                        Verdict::Kept
                    };
                    (b, v)
                }
                Err(e) => ([f64::NAN; 4], Verdict::NotTimed(e.to_string())),
            };
            if verdict == Verdict::Kept {
                upper = upper.min(bounds4[3] + epsilon.unwrap_or(0.0));
            }
            if tubes.len() < MAX_TUBES {
                tubes.push(
                    (0..grid.count())
                        .map(|i| polyline_distance(grid.point(i), &gp.points) <= opts.tube_rad)
                        .collect(),
                );
            }
            candidates.push(Candidate {
                grid_path: gp,
                bounds: bounds4,
                verdict,
                goal: *goal_q,
                optimised: None,
            });
        }
    }
    (candidates, upper, epsilon)
}

/// The local optimisation of every kept candidate, with the tube rule on the optimised
/// paths: candidates whose first local optimum lies within D_max of a better one
/// converge to the same optimum (merged); one far behind the best is dropped; the
/// others go on stage by stage.
fn local_optimisation(
    setting: &Setting<2>,
    candidates: &mut [Candidate],
    opts: &GlobalOptions,
    free_optima: &[Extremal],
) {
    let locals: Vec<(usize, Local)> = candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| c.verdict == Verdict::Kept)
        .map(|(k, c)| {
            (
                k,
                Local::new(
                    &polyline(&c.grid_path.points, setting.start.q, c.goal),
                    &opts.spline(),
                ),
            )
        })
        .collect();
    let mut locals = first_stage(setting, candidates, locals, opts, free_optima);
    locals.sort_by(|a, b| a.1.cost().total_cmp(&b.1.cost()));
    let mut distinct: Vec<(usize, Local)> = vec![];
    for (k, l) in locals {
        let Some(mine) = l.best.as_ref().map(|b| &b.0) else {
            continue;
        };
        let twin = distinct.iter().find(|(_, d)| {
            d.goal == l.goal
                && d.best
                    .as_ref()
                    .is_some_and(|b| path_gap(mine, &b.0) <= opts.tube_rad)
        });
        let best_cost = distinct.first().map_or(f64::INFINITY, |d| d.1.cost());
        if let Some((j, _)) = twin {
            candidates[k].verdict = Verdict::MergedInto(*j);
            candidates[k].optimised = l.finish(setting);
        } else if l.cost() > DROP_RATIO * best_cost {
            // Later stages gained at most 8 % on the suite's paths (e.g. type 3: 1.0656 at
            // 4 control points, 0.9914 at 9); a first optimum this far behind stays behind.
            candidates[k].verdict = Verdict::Dropped(l.cost());
            candidates[k].optimised = l.finish(setting);
        } else {
            distinct.push((k, l));
        }
    }
    while distinct.iter().any(|(_, l)| l.active(&opts.spline())) {
        distinct
            .par_iter_mut()
            .filter(|(_, l)| l.active(&opts.spline()))
            .for_each(|(_, l)| l.stage(setting, &opts.spline()));
    }
    for (k, l) in distinct {
        candidates[k].optimised = l.finish(setting);
    }
}

/// A lower bound on T of every motion to `goal` (rad; s): the free optimum of that goal
/// winding (the fastest certified extremal of the minimum principle's structures, the
/// paper's optimum map), as the obstacles only take motions away; 0 where there is none.
fn winding_bound(free_optima: &[Extremal], goal: [f64; 2]) -> f64 {
    free_optima
        .iter()
        .find(|e| e.rest_goal().q() == goal)
        .map_or(0.0, |e| e.t_final)
}

/// How far below a path's T the local optimisation's cost may lie: its phase plane is
/// coarse (grid 200, one pass). The best candidates of the suite's global scenarios and
/// four seeded layouts cost at most 5.9e-4 less than their T at full accuracy
/// (`global_around`); 5e-2 leaves a factor 85.
const UNDERCOUNT: f64 = 5e-2;

/// The first stage of every candidate's local optimisation, in the candidates' order.
/// A candidate's local optimum is a motion to its goal winding, no faster than that
/// winding's free optimum: the candidates whose bound alone cannot put them beyond
/// [`DROP_RATIO`] times the lowest go first, and of the others those whose bound lies
/// beyond that ratio of the best first local optimum are not optimised (they would be
/// dropped after it).
fn first_stage(
    setting: &Setting<2>,
    candidates: &mut [Candidate],
    locals: Vec<(usize, Local)>,
    opts: &GlobalOptions,
    free_optima: &[Extremal],
) -> Vec<(usize, Local)> {
    let bounds: Vec<f64> = candidates
        .iter()
        .map(|c| winding_bound(free_optima, c.goal))
        .collect();
    let bound = |k: usize| bounds[k];
    // The lowest known bound; a winding without a free optimum has none (0) and goes
    // first.
    let floor = locals
        .iter()
        .map(|(k, _)| bound(*k))
        .filter(|b| *b > 0.0)
        .fold(f64::INFINITY, f64::min);
    let (mut first, rest): (Vec<_>, Vec<_>) = locals
        .into_iter()
        .partition(|(k, _)| bound(*k) <= DROP_RATIO * floor);
    first
        .par_iter_mut()
        .for_each(|(_, l)| l.stage(setting, &opts.spline()));
    let best = first
        .iter()
        .map(|(_, l)| l.cost())
        .fold(f64::INFINITY, f64::min);
    let (beyond, mut rest): (Vec<_>, Vec<_>) = rest
        .into_iter()
        .partition(|(k, _)| bound(*k) * (1.0 - UNDERCOUNT) > DROP_RATIO * best);
    for (k, _) in beyond {
        candidates[k].verdict = Verdict::Beyond(bound(k));
    }
    rest.par_iter_mut()
        .for_each(|(_, l)| l.stage(setting, &opts.spline()));
    first.append(&mut rest);
    first.sort_by_key(|(k, _)| *k);
    first
}

/// The fastest clear local optimum, timed at full accuracy; if that solve fails on it
/// (the phase plane's known gap), the next fastest stage optimum, and the failures said.
#[allow(clippy::type_complexity)]
fn final_solve(
    setting: &Setting<2>,
    candidates: &[Candidate],
) -> Result<(usize, BSpline<2>, PhaseSolution, Vec<String>)> {
    let mut options: Vec<(usize, Vec<[f64; 2]>, f64)> = candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| c.verdict == Verdict::Kept)
        .filter_map(|(k, c)| c.optimised.as_ref().map(|o| (k, o)))
        .flat_map(|(k, o)| o.history.iter().map(move |(c, t)| (k, c.clone(), *t)))
        .filter(|(_, _, t)| t.is_finite())
        .collect();
    options.sort_by(|a, b| a.2.total_cmp(&b.2));
    let mut worst_clear = f64::NEG_INFINITY;
    let mut failures = vec![];
    for (k, control, _) in options {
        let path = BSpline::new(control)?;
        let c = setting.path_clearance(&path, 4000);
        worst_clear = worst_clear.max(c);
        if c < setting.margin {
            continue;
        }
        match phase::solve(setting.chain, &path, &PhaseOptions::default()) {
            Ok(sol) => return Ok((k, path, sol, failures)),
            Err(e) => failures.push(format!(
                "candidate {k} with {} control points: {e}",
                path.control.len()
            )),
        }
    }
    Err(if failures.is_empty() {
        Error::NoPath(format!(
            "no collision-free path found: the best local optimum comes within \
             {worst_clear:.4} m of an obstacle, below the margin {} m",
            setting.margin
        ))
    } else {
        Error::NoConvergence(format!(
            "the phase plane could not time any clear local optimum: {}",
            failures.join("; ")
        ))
    })
}

/// The certified bang-bang optimum to each goal winding from rest at the origin,
/// obstacles ignored.
fn free_optima(chain: &Chain<2>, goals: &[[f64; 2]]) -> Vec<Extremal> {
    goals
        .par_iter()
        .filter_map(|g| {
            let goal = crate::plan::common::structure::Goal::new(g[0], g[1]).ok()?;
            pmp::solve_all(chain, &goal, &pmp::Options::default())
                .0
                .into_iter()
                .next()
        })
        .collect()
}
