//! The global search among obstacles (the paper's section 2), for a planar 2-joint arm:
//! branch and bound over grid paths ([`super::grid`]) for candidates in distinct tubes,
//! their t3 and t4 on the smoothed grid path against the upper bound t_u = best + eps
//! (eps from a sensitivity test, section 2.5), then local optimisation of each kept
//! candidate (section 2.6): a clamped cubic B-spline whose interior control points are
//! the variables, cost = t4 of the phase-plane solver plus penalties on link-obstacle
//! approach and on the joint limits, minimised by Nelder-Mead (argmin), the number of
//! control points increased until T stops improving. The best clear local optimum is
//! the plan.

use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::Chain;
use crate::base::path::{bspline_basis, BSpline, JointPath};
use crate::error::{Error, Result};
use crate::plan::direct::{State, Trajectory};
use crate::plan::grid::{
    polyline_distance, walled_off, Grid, GridOptions, GridPath, SearchStats, MAX_TUBES,
};
use crate::plan::optimal::{self, Optimal, OptimalOptions, Seed};
use crate::plan::phase::{self, PhaseOptions, PhaseSolution};
use crate::plan::pmp::{self, Extremal};
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Settings of the global search.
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
    /// Required link-obstacle clearance (m).
    pub margin: f64,
    /// Extra clearance the obstacle penalty asks for beyond the margin (m).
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
            margin: 0.0,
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
/// `not timed: ...`, `merged into candidate K`, `dropped: ...`).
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

/// A local optimum.
#[derive(Clone, Debug, Serialize)]
pub struct Optimised {
    pub control_points: Vec<[f64; 2]>,
    /// T at the last stage (s), on the optimiser's phase-plane grid.
    #[serde(rename = "T")]
    pub t: f64,
    /// (control points, T) per stage.
    pub stages: Vec<(usize, f64)>,
    pub evaluations: u64,
    /// Smallest exact link-obstacle clearance along the path (m); infinite without obstacles.
    pub min_clearance: f64,
    /// Each stage's optimum: control points and T (s) (fallbacks for the final solve).
    #[serde(skip)]
    pub history: Vec<(Vec<[f64; 2]>, f64)>,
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
    pub refined: Option<std::result::Result<Optimal<2, Extremal>, String>>,
    /// The grid spacing that found the candidates (rad), and the coarser ones that found
    /// no path before it.
    pub spacing: [f64; 2],
    pub coarser_spacings: Vec<[f64; 2]>,
}

/// The arm, its obstacles and limits: what the cost of a path needs.
pub struct World<'a> {
    pub chain: &'a Chain<2>,
    pub radii: &'a [f64],
    pub obstacles: &'a [Obstacle],
}

impl World<'_> {
    fn clearance(&self, q: [f64; 2]) -> f64 {
        arm_clearance(&self.chain.joint_positions(&q), self.radii, self.obstacles)
            .unwrap_or(f64::INFINITY)
    }
    /// The obstacle nearest to the arm at `q` (index) and its clearance (m).
    fn nearest_obstacle(&self, q: [f64; 2]) -> Option<(usize, f64)> {
        let joints = self.chain.joint_positions(&q);
        self.obstacles
            .iter()
            .enumerate()
            .map(|(k, o)| {
                let c = arm_clearance(&joints, self.radii, std::slice::from_ref(o))
                    .unwrap_or(f64::INFINITY);
                (k, c)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
    /// Whether the straight joint-space segment from `a` to `b` keeps `margin` (m), by the
    /// rule the grid's edges follow.
    fn segment_clear(&self, a: [f64; 2], b: [f64; 2], margin: f64) -> bool {
        self.obstacles.is_empty()
            || crate::plan::grid::segment_keeps_margin(
                a,
                b,
                [self.clearance(a), self.clearance(b)],
                margin,
                crate::plan::grid::clearance_lipschitz(self.chain),
                |q| self.clearance(q),
            )
    }

    /// Smallest clearance over `samples` points of a path (m).
    pub fn path_clearance(&self, path: &dyn JointPath<2>, samples: usize) -> f64 {
        if self.obstacles.is_empty() {
            return f64::INFINITY;
        }
        (0..=samples)
            .map(|k| self.clearance(path.eval(k as f64 / samples as f64)[0]))
            .fold(f64::INFINITY, f64::min)
    }
}

/// Points along a polyline at `n + 1` equal arc-length steps.
fn resample(points: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let mut cum = vec![0.0];
    for w in points.windows(2) {
        let d = ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt();
        cum.push(cum.last().expect("nonempty") + d);
    }
    let total = *cum.last().expect("nonempty");
    (0..=n)
        .map(|k| {
            let s = total * k as f64 / n as f64;
            let i = cum.partition_point(|&c| c <= s).clamp(1, cum.len() - 1) - 1;
            let seg = cum[i + 1] - cum[i];
            let t = if seg > 0.0 { (s - cum[i]) / seg } else { 0.0 };
            let (a, b) = (points[i], points[(i + 1).min(points.len() - 1)]);
            [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
        })
        .collect()
}

/// Least-squares fit of a clamped cubic B-spline with `n` control points to `target`
/// (points at equal lambda steps), its ends fixed at the target's ends.
fn fit(target: &[[f64; 2]], n: usize) -> Vec<[f64; 2]> {
    let k = target.len() - 1;
    let (a, b) = (target[0], target[k]);
    let m = n - 2;
    let mut ata = nalgebra::DMatrix::<f64>::zeros(m, m);
    let mut atb = nalgebra::DMatrix::<f64>::zeros(m, 2);
    for (s, p) in target.iter().enumerate() {
        let w = bspline_basis(n, s as f64 / k as f64);
        let r = [
            p[0] - w[0] * a[0] - w[n - 1] * b[0],
            p[1] - w[0] * a[1] - w[n - 1] * b[1],
        ];
        for i in 0..m {
            for j in 0..m {
                ata[(i, j)] += w[i + 1] * w[j + 1];
            }
            atb[(i, 0)] += w[i + 1] * r[0];
            atb[(i, 1)] += w[i + 1] * r[1];
        }
    }
    let x = ata
        .cholesky()
        .map(|c| c.solve(&atb))
        .unwrap_or_else(|| nalgebra::DMatrix::zeros(m, 2));
    let mut out = vec![a];
    out.extend((0..m).map(|i| [x[(i, 0)], x[(i, 1)]]));
    out.push(b);
    out
}

/// The cost of a B-spline path for the local optimisation.
struct PathCost<'a> {
    world: &'a World<'a>,
    start: [f64; 2],
    goal: [f64; 2],
    opts: &'a GlobalOptions,
    evaluations: std::sync::atomic::AtomicU64,
}

/// Bisection steps of the phase plane inside the optimiser: events placed to 2^-24 of a
/// grid step (the final solve uses the default 46).
const OPT_BISECTIONS: usize = 24;
/// A candidate whose first-stage cost exceeds the best one's by this factor is dropped.
const DROP_RATIO: f64 = 1.1;
/// The cost of a path that cannot be timed (s): far above any motion here.
const UNTIMED: f64 = 1e3;
/// Penalty weights: per clearance sample (s/m^2) and per joint-limit sample (s/rad^2).
const W_OBSTACLE: f64 = 1e3;
const W_LIMIT: f64 = 1e2;
/// Samples of the penalties along lambda.
const PENALTY_SAMPLES: usize = 120;
/// |df/dlambda| below this fraction of the control polygon's length is penalised.
const MIN_SPEED: f64 = 0.2;
/// Distance inside a joint limit that the penalty keeps clear (rad).
const LIMIT_BUFFER: f64 = 0.02;

impl PathCost<'_> {
    fn control(&self, x: &[f64]) -> Vec<[f64; 2]> {
        let mut c = vec![self.start];
        c.extend(x.chunks(2).map(|p| [p[0], p[1]]));
        c.push(self.goal);
        c
    }
    /// (cost, T) of the path with interior control points `x` (s).
    fn eval(&self, x: &[f64]) -> (f64, f64) {
        self.evaluations
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let Ok(path) = BSpline::new(self.control(x)) else {
            return (UNTIMED, f64::NAN);
        };
        let mut pen = 0.0;
        let lim = self.world.chain.position_limits;
        let length = {
            let c = &path.control;
            c.windows(2)
                .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
                .sum::<f64>()
        };
        for s in 0..=PENALTY_SAMPLES {
            let [q, fd, _] = path.eval(s as f64 / PENALTY_SAMPLES as f64);
            // Regularity: |f'| far below its mean is a cusp in the making, where the
            // phase-plane grid would undercount T (the optimiser would exploit it).
            let speed = (fd[0] * fd[0] + fd[1] * fd[1]).sqrt();
            let low = (MIN_SPEED * length - speed).max(0.0);
            pen += W_LIMIT * low * low;
            if !self.world.obstacles.is_empty() {
                let c = self.world.clearance(q);
                let d = (self.opts.margin + self.opts.buffer - c).max(0.0);
                pen += W_OBSTACLE * d * d;
            }
            for i in 0..2 {
                let over = (q[i] - (lim[i][1] - LIMIT_BUFFER))
                    .max(lim[i][0] + LIMIT_BUFFER - q[i])
                    .max(0.0);
                pen += W_LIMIT * over * over;
            }
        }
        let opts = PhaseOptions {
            grid: self.opts.opt_grid,
            tol: f64::INFINITY,
            max_refinements: 0,
            bisections: OPT_BISECTIONS,
            ..Default::default()
        };
        match phase::solve(self.world.chain, &path, &opts) {
            // The reachability fallback is first order: at the optimiser's coarse grid its T
            // can come out below the converged one, which the optimiser would exploit.
            Ok(sol) if sol.method == phase::Method::SwitchingPoints => {
                (sol.t_final + pen, sol.t_final)
            }
            _ => (UNTIMED + pen, f64::NAN),
        }
    }
}

impl argmin::core::CostFunction for PathCost<'_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.eval(x).0)
    }
}

/// Nelder-Mead from `x0` with initial steps `step` (rad).
fn nelder_mead(cost: &PathCost, x0: Vec<f64>, step: f64, max_evals: u64) -> Vec<f64> {
    use argmin::core::{Executor, State};
    use argmin::solver::neldermead::NelderMead;
    let mut simplex = vec![x0.clone()];
    for i in 0..x0.len() {
        let mut v = x0.clone();
        v[i] += step;
        simplex.push(v);
    }
    let solver = NelderMead::new(simplex)
        .with_sd_tolerance(1e-6)
        .expect("positive tolerance");
    // One iteration costs one to n + 2 evaluations; the cap below is on iterations.
    let run = Executor::new(PathCostRef(cost), solver)
        .configure(|s| s.max_iters(max_evals / 2))
        .run();
    match run {
        Ok(r) => r.state().get_best_param().cloned().unwrap_or(x0),
        Err(_) => x0,
    }
}

/// Nelder-Mead restarted from its own optimum with a fresh simplex of half the size,
/// until a restart gains less than 1e-4 of the cost (a collapsed simplex is Nelder-Mead's
/// usual way of stalling): at most `restarts` restarts.
fn nelder_mead_restarts(
    cost: &PathCost,
    x0: Vec<f64>,
    step: f64,
    max_evals: u64,
    restarts: usize,
) -> Vec<f64> {
    let mut x = nelder_mead(cost, x0, step, max_evals);
    let mut c = cost.eval(&x).0;
    let mut step = step;
    for _ in 0..restarts {
        step *= 0.5;
        let y = nelder_mead(cost, x.clone(), step, max_evals);
        let cy = cost.eval(&y).0;
        let gain = c - cy;
        if cy < c {
            x = y;
            c = cy;
        }
        if gain < 1e-4 * c {
            break;
        }
    }
    x
}

/// `&PathCost` as an argmin problem (the executor takes its problem by value).
struct PathCostRef<'a, 'b>(&'a PathCost<'b>);
impl argmin::core::CostFunction for PathCostRef<'_, '_> {
    type Param = Vec<f64>;
    type Output = f64;
    fn cost(&self, x: &Vec<f64>) -> std::result::Result<f64, argmin::core::Error> {
        Ok(self.0.eval(x).0)
    }
}

/// A local optimisation in progress: stage by stage in the number of control points.
struct Local {
    start: [f64; 2],
    goal: [f64; 2],
    /// Points at equal lambda steps that the next stage's first spline is fitted to.
    target: Vec<[f64; 2]>,
    next: usize,
    best: Option<(Vec<[f64; 2]>, f64, f64)>,
    stages: Vec<(usize, f64)>,
    /// Each stage's optimum: control points and T (s).
    history: Vec<(Vec<[f64; 2]>, f64)>,
    evaluations: u64,
    /// Consecutive stages that gained less than 1e-3 of the cost.
    stalls: usize,
}

impl Local {
    /// Starts from a grid path's polyline (ends at the exact start and goal).
    fn new(points: &[[f64; 2]], opts: &GlobalOptions) -> Local {
        Local {
            start: points[0],
            goal: *points.last().expect("nonempty"),
            target: resample(points, 200),
            next: opts.control_points[0].max(4),
            best: None,
            stages: vec![],
            history: vec![],
            evaluations: 0,
            stalls: 0,
        }
    }

    /// Whether another stage is due: T still improving and control points left.
    fn active(&self, opts: &GlobalOptions) -> bool {
        self.stalls < 2 && self.next <= opts.control_points[1].max(opts.control_points[0].max(4))
    }

    /// One stage: fit `next` control points to the target, minimise, keep the best.
    fn stage(&mut self, world: &World, opts: &GlobalOptions) {
        let cost = PathCost {
            world,
            start: self.start,
            goal: self.goal,
            opts,
            evaluations: 0.into(),
        };
        let n = self.next;
        let c0 = fit(&self.target, n);
        let x0: Vec<f64> = c0[1..n - 1].iter().flat_map(|p| [p[0], p[1]]).collect();
        let step = if self.stages.is_empty() { 0.2 } else { 0.05 };
        let x = nelder_mead_restarts(&cost, x0, step, opts.max_evaluations, 2);
        let (c, t) = cost.eval(&x);
        self.stages.push((n, t));
        self.history.push((cost.control(&x), t));
        let gain = self.best.as_ref().map_or(f64::INFINITY, |b| b.1 - c);
        if gain > 0.0 {
            self.best = Some((cost.control(&x), c, t));
        }
        self.stalls = if gain < 1e-3 * c { self.stalls + 1 } else { 0 };
        // The next stage starts from the best optimum so far, sampled at equal lambda
        // steps (its own parameter, which the next spline's uniform knots follow).
        if let Some(Ok(p)) = self.best.as_ref().map(|b| BSpline::new(b.0.clone())) {
            self.target = (0..=200).map(|k| p.eval(k as f64 / 200.0)[0]).collect();
        }
        self.next += 1;
        self.evaluations += cost.evaluations.into_inner();
    }

    fn cost(&self) -> f64 {
        self.best.as_ref().map_or(f64::INFINITY, |b| b.1)
    }

    /// The best stage's optimum (None before any stage ran).
    fn finish(self, world: &World) -> Option<Optimised> {
        let (control_points, _, t) = self.best?;
        let min_clearance = BSpline::new(control_points.clone())
            .map(|p| world.path_clearance(&p, 4000))
            .unwrap_or(f64::NEG_INFINITY);
        Some(Optimised {
            control_points,
            t,
            stages: self.stages,
            history: self.history,
            evaluations: self.evaluations,
            min_clearance,
        })
    }
}

/// The largest distance from a point of path `a` to path `b` (rad), both sampled.
fn path_gap(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let pa = BSpline::new(a.to_vec());
    let pb = BSpline::new(b.to_vec());
    let (Ok(pa), Ok(pb)) = (pa, pb) else {
        return f64::INFINITY;
    };
    let sb: Vec<[f64; 2]> = (0..=100).map(|k| pb.eval(k as f64 / 100.0)[0]).collect();
    (0..=100)
        .map(|k| polyline_distance(pa.eval(k as f64 / 100.0)[0], &sb))
        .fold(0.0, f64::max)
}

/// Control points of the smoothed grid path.
pub const SMOOTH_POINTS: usize = 6;

/// The smoothed grid path: the least-squares clamped cubic B-spline with
/// [`SMOOTH_POINTS`] control points through the polyline (by arc length), its ends at the
/// exact start and goal. A B-spline on the grid nodes themselves would keep the
/// staircase of 45-degree turns, whose t4 says more about the grid than the route.
fn smoothed(points: &[[f64; 2]], start: [f64; 2], goal: [f64; 2]) -> Vec<[f64; 2]> {
    fit(
        &resample(&polyline(points, start, goal), 200),
        SMOOTH_POINTS,
    )
}

/// A grid path's polyline from the exact start to the exact goal (the goal joins the
/// grid at the path's last node).
fn polyline(points: &[[f64; 2]], start: [f64; 2], goal: [f64; 2]) -> Vec<[f64; 2]> {
    let mut c = points.to_vec();
    c[0] = start;
    if c.last() != Some(&goal) {
        c.push(goal);
    }
    c
}

/// The sensitivity test of section 2.5: the largest change of t4 (s) when the smoothed
/// grid path (control points `control`, t4 = `t4`) moves sideways by up to half a grid
/// step, smoothly (a half sine along the path, zero at its ends), in 8 directions.
fn sensitivity(chain: &Chain<2>, control: &[[f64; 2]], t4: f64, spacing: [f64; 2]) -> f64 {
    let n = control.len();
    let mut worst = 0.0f64;
    for k in 0..8 {
        let a = k as f64 * std::f64::consts::FRAC_PI_4;
        let d = [0.5 * spacing[0] * a.cos(), 0.5 * spacing[1] * a.sin()];
        let c: Vec<[f64; 2]> = control
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let w = (std::f64::consts::PI * i as f64 / (n - 1) as f64).sin();
                [p[0] + w * d[0], p[1] + w * d[1]]
            })
            .collect();
        if let Ok(b) = path_bounds(chain, c, 1000) {
            worst = worst.max((b[3] - t4).abs());
        }
    }
    worst
}

/// t1..t4 of a path (s), or why it cannot be timed.
fn path_bounds(chain: &Chain<2>, control: Vec<[f64; 2]>, grid: usize) -> Result<[f64; 4]> {
    let p = BSpline::new(control)?;
    let opts = PhaseOptions {
        grid,
        tol: f64::INFINITY,
        max_refinements: 0,
        ..Default::default()
    };
    let sol = phase::solve(chain, &p, &opts)?;
    Ok(phase::lower_bounds(chain, &p, &sol))
}

/// The direct transcription seeded by every candidate's local optimum and every free
/// optimum, refined and pinned down ([`optimal::optimise`]).
fn refine(
    world: &World,
    start: [f64; 2],
    candidates: &[Candidate],
    free_optima: &[Extremal],
    margin: f64,
    opts: &OptimalOptions,
) -> Result<Optimal<2, Extremal>> {
    let chain = world.chain;
    let mut seeds = vec![];
    for (k, c) in candidates.iter().enumerate() {
        let Some(o) = &c.optimised else { continue };
        let Ok(path) = BSpline::new(o.control_points.clone()) else {
            continue;
        };
        if let Ok(sol) = phase::solve(chain, &path, &PhaseOptions::default()) {
            seeds.push(Seed {
                label: format!("candidate {k}: B-spline, T = {:.6} s", sol.t_final),
                goal: State::rest(c.goal),
                trajectory: Trajectory::from_phase(chain, &path, &sol),
            });
        }
    }
    for e in free_optima {
        // A winding that no grid path reaches is walled off (or beyond this grid): its
        // free optimum cannot lead to a clear motion there.
        let g = [e.goal.phi_b, e.goal.psi_b];
        if !candidates.iter().any(|c| c.goal == g) {
            continue;
        }
        if let Ok(sched) = e.schedule(chain) {
            seeds.push(Seed {
                label: format!(
                    "free optimum {} to psi_b = {}, T = {:.6} s",
                    e.structure,
                    crate::plan::structure::fmt_angle(e.goal.psi_b),
                    e.t_final
                ),
                goal: State::rest([e.goal.phi_b, e.goal.psi_b]),
                trajectory: Trajectory::from_schedule(chain, &sched, State::rest(start), 1e-3),
            });
        }
    }
    let setting = optimal::Setting {
        chain,
        radii: world.radii,
        obstacles: world.obstacles,
        margin,
        start: State::rest(start),
    };
    optimal::optimise(
        &setting,
        &seeds,
        opts,
        &optimal::pmp_free_exact(chain, setting.start),
    )
}

/// The global plan from `start` to `goal` among `world`'s obstacles. `progress` hears
/// each stage as it starts. Where no grid path exists at `opts.spacing` and no proof
/// shows that none exists at all, the grid is halved up to `opts.grid_halvings` times.
pub fn plan(
    world: &World,
    start: [f64; 2],
    goal: [f64; 2],
    opts: &GlobalOptions,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<GlobalPlan> {
    let mut o = opts.clone();
    let mut coarser: Vec<[f64; 2]> = vec![];
    loop {
        match plan_at(world, start, goal, &o, progress, coarser.is_empty()) {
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
    world: &World,
    start: [f64; 2],
    goal: [f64; 2],
    opts: &GlobalOptions,
    progress: &(dyn Fn(&str) + Sync),
    prove: bool,
) -> Result<GlobalPlan> {
    let chain = world.chain;
    let bounds = check_inputs(world, start, goal, opts)?;
    let t0 = Instant::now();
    progress("grid");
    let grid = Grid::new(
        chain,
        world.radii,
        world.obstacles,
        start,
        &GridOptions {
            bounds,
            spacing: opts.spacing,
            turn_limit_deg: opts.turn_limit_deg,
            margin: opts.margin,
        },
    );
    let mut stats = SearchStats {
        nodes: grid.count(),
        ..Default::default()
    };
    (stats.free_nodes, stats.edges, stats.free_edges) = grid.free_counts(opts.margin);
    let mut stages = Stages {
        grid_s: t0.elapsed().as_secs_f64(),
        ..Default::default()
    };
    let start_node = grid.nearest(start).ok_or_else(|| {
        Error::invalid(CTX, "start", format!("{start:?}"), "outside the grid's box")
    })?;
    let limits = chain.position_limits;
    let goals = crate::plan::structure::windings(goal, opts.same_pose, limits);
    let no_path = |why: String| no_path(world, start, &goals, opts, prove, why, progress);
    let goal_nodes = join_goals(world, &grid, &goals, opts.margin);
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
            opts.spacing, opts.turn_limit_deg, opts.margin
        )));
    }
    let t2 = Instant::now();
    progress("local optimisation");
    local_optimisation(world, start, &mut candidates, opts);
    stages.optimise_s = t2.elapsed().as_secs_f64();
    let t3 = Instant::now();
    progress("final solve");
    let (best, path, solution, failures) = final_solve(world, &candidates, opts)?;
    stages.final_s = t3.elapsed().as_secs_f64();
    let t4 = Instant::now();
    // The certified free optimum of every winding seeds the refinement, collide or not.
    let free_optima = if start == [0.0, 0.0] {
        progress("free optima");
        free_optima(chain, &goals)
    } else {
        vec![]
    };
    let refined = match opts.refine.as_ref() {
        None => None,
        Some(ro) => {
            progress("refinement");
            // The safety net ends the plan; any other failure falls back to the search's.
            match refine(world, start, &candidates, &free_optima, opts.margin, ro) {
                Err(e @ Error::TimeLimit(_)) => return Err(e),
                r => Some(r.map_err(|e| e.to_string())),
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
            .map(|i| (grid.point(i), grid.clearance[i] >= opts.margin))
            .collect(),
        candidates,
    })
}

/// Errors name the global planner.
const CTX: &str = "global planner";

/// The start and the goal clear of the obstacles, the spacing positive; the grid's box.
fn check_inputs(
    world: &World,
    start: [f64; 2],
    goal: [f64; 2],
    opts: &GlobalOptions,
) -> Result<[[f64; 2]; 2]> {
    for (name, q) in [("start", start), ("goal", goal)] {
        if let Some((k, c)) = world.nearest_obstacle(q) {
            if c < opts.margin {
                return Err(Error::invalid(
                    CTX,
                    name,
                    format!("{q:?} rad"),
                    format!(
                        "the arm there is {c:.4} m from obstacles[{k}], inside the margin {} m",
                        opts.margin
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
    let bounds = opts.bounds.unwrap_or(world.chain.position_limits);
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
    world: &World,
    start: [f64; 2],
    goals: &[[f64; 2]],
    opts: &GlobalOptions,
    prove: bool,
    why: String,
    progress: &(dyn Fn(&str) + Sync),
) -> Error {
    let limits = world.chain.position_limits;
    if prove && limits.iter().flatten().all(|v| v.is_finite()) {
        progress("proof of no path");
        if let Some(cell) = walled_off(
            world.chain,
            world.radii,
            world.obstacles,
            opts.margin,
            limits,
            start,
            goals,
        ) {
            return Error::NoPath(format!(
                "no collision-free path exists: the obstacles wall the goal{} off from \
                 the start within the joint limits (proved on {cell} rad cells: every \
                 motion between them crosses configurations within the margin {} m)",
                if goals.len() > 1 { "'s windings" } else { "" },
                opts.margin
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
fn join_goals(
    world: &World,
    grid: &Grid,
    goals: &[[f64; 2]],
    margin: f64,
) -> Vec<(usize, [f64; 2])> {
    goals
        .iter()
        .filter_map(|&g| {
            let c = grid.nearest(g)?;
            let mut around: Vec<usize> = (0..8).filter_map(|k| grid.neighbour(c, k)).collect();
            around.push(c);
            around
                .into_iter()
                .filter(|&n| grid.clearance[n] >= margin)
                .filter(|&n| world.segment_clear(grid.point(n), g, margin))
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
    world: &World,
    start: [f64; 2],
    candidates: &mut [Candidate],
    opts: &GlobalOptions,
) {
    let mut locals: Vec<(usize, Local)> = candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| c.verdict == Verdict::Kept)
        .map(|(k, c)| {
            (
                k,
                Local::new(&polyline(&c.grid_path.points, start, c.goal), opts),
            )
        })
        .collect();
    locals
        .par_iter_mut()
        .for_each(|(_, l)| l.stage(world, opts));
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
            candidates[k].optimised = l.finish(world);
        } else if l.cost() > DROP_RATIO * best_cost {
            // Later stages gained at most 8 % on the suite's paths (e.g. type 3: 1.0656 at
            // 4 control points, 0.9914 at 9); a first optimum this far behind stays behind.
            candidates[k].verdict = Verdict::Dropped(l.cost());
            candidates[k].optimised = l.finish(world);
        } else {
            distinct.push((k, l));
        }
    }
    while distinct.iter().any(|(_, l)| l.active(opts)) {
        distinct
            .par_iter_mut()
            .filter(|(_, l)| l.active(opts))
            .for_each(|(_, l)| l.stage(world, opts));
    }
    for (k, l) in distinct {
        candidates[k].optimised = l.finish(world);
    }
}

/// The fastest clear local optimum, timed at full accuracy; if that solve fails on it
/// (the phase plane's known gap), the next fastest stage optimum, and the failures said.
#[allow(clippy::type_complexity)]
fn final_solve(
    world: &World,
    candidates: &[Candidate],
    opts: &GlobalOptions,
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
        let c = world.path_clearance(&path, 4000);
        worst_clear = worst_clear.max(c);
        if c < opts.margin {
            continue;
        }
        match phase::solve(world.chain, &path, &PhaseOptions::default()) {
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
            opts.margin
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
            let goal = crate::plan::structure::Goal::new(g[0], g[1]).ok()?;
            pmp::solve_all(chain, &goal, &pmp::Options::default())
                .0
                .into_iter()
                .next()
        })
        .collect()
}
