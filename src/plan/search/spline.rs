//! The local optimisation of a grid path (the paper's section 2.6): a clamped cubic
//! B-spline whose interior control points are the variables, cost = t4 of the
//! phase-plane solver plus penalties on link-obstacle approach and on the joint limits,
//! minimised by Nelder-Mead (argmin), stage by stage in the number of control points.

use crate::base::model::Chain;
use crate::base::path::{bspline_basis, BSpline, JointPath};
use crate::error::Result;
use crate::plan::common::Setting;
use crate::plan::path::{self as phase, PhaseOptions};
use crate::plan::search::grid::polyline_distance;
use serde::Serialize;

/// The settings of the local optimisation (a view of the global search's settings).
#[derive(Clone, Copy, Debug)]
pub struct SplineOptions {
    /// Control points of the B-spline: first and last stage.
    pub control_points: [usize; 2],
    /// Extra clearance the obstacle penalty asks for beyond the setting's margin (m).
    pub buffer: f64,
    /// Phase-plane grid inside the local optimisation.
    pub opt_grid: usize,
    /// Cost evaluations per Nelder-Mead run, at most.
    pub max_evaluations: u64,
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
    setting: &'a Setting<'a, 2>,
    start: [f64; 2],
    goal: [f64; 2],
    opts: &'a SplineOptions,
    evaluations: std::sync::atomic::AtomicU64,
}

/// Bisection steps of the phase plane inside the optimiser: events placed to 2^-24 of a
/// grid step (the final solve uses the default 46).
const OPT_BISECTIONS: usize = 24;
/// A candidate whose first-stage cost exceeds the best one's by this factor is dropped.
pub(crate) const DROP_RATIO: f64 = 1.1;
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
        let lim = self.setting.chain.position_limits;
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
            if !self.setting.obstacles.is_empty() {
                let c = self.setting.clearance(q);
                let d = (self.setting.margin + self.opts.buffer - c).max(0.0);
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
        match phase::solve(self.setting.chain, &path, &opts) {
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
pub(crate) struct Local {
    start: [f64; 2],
    pub(crate) goal: [f64; 2],
    /// Points at equal lambda steps that the next stage's first spline is fitted to.
    target: Vec<[f64; 2]>,
    next: usize,
    pub(crate) best: Option<(Vec<[f64; 2]>, f64, f64)>,
    stages: Vec<(usize, f64)>,
    /// Each stage's optimum: control points and T (s).
    history: Vec<(Vec<[f64; 2]>, f64)>,
    evaluations: u64,
    /// Consecutive stages that gained less than 1e-3 of the cost.
    stalls: usize,
}

impl Local {
    /// Starts from a grid path's polyline (ends at the exact start and goal).
    pub(crate) fn new(points: &[[f64; 2]], opts: &SplineOptions) -> Local {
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
    pub(crate) fn active(&self, opts: &SplineOptions) -> bool {
        self.stalls < 2 && self.next <= opts.control_points[1].max(opts.control_points[0].max(4))
    }

    /// One stage: fit `next` control points to the target, minimise, keep the best.
    pub(crate) fn stage(&mut self, setting: &Setting<2>, opts: &SplineOptions) {
        let cost = PathCost {
            setting,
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

    pub(crate) fn cost(&self) -> f64 {
        self.best.as_ref().map_or(f64::INFINITY, |b| b.1)
    }

    /// The best stage's optimum (None before any stage ran).
    pub(crate) fn finish(self, setting: &Setting<2>) -> Option<Optimised> {
        let (control_points, _, t) = self.best?;
        let min_clearance = BSpline::new(control_points.clone())
            .map(|p| setting.path_clearance(&p, 4000))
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
pub(crate) fn path_gap(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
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
pub(crate) fn smoothed(points: &[[f64; 2]], start: [f64; 2], goal: [f64; 2]) -> Vec<[f64; 2]> {
    fit(
        &resample(&polyline(points, start, goal), 200),
        SMOOTH_POINTS,
    )
}

/// A grid path's polyline from the exact start to the exact goal (the goal joins the
/// grid at the path's last node).
pub(crate) fn polyline(points: &[[f64; 2]], start: [f64; 2], goal: [f64; 2]) -> Vec<[f64; 2]> {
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
pub(crate) fn sensitivity(
    chain: &Chain<2>,
    control: &[[f64; 2]],
    t4: f64,
    spacing: [f64; 2],
) -> f64 {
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
pub(crate) fn path_bounds(
    chain: &Chain<2>,
    control: Vec<[f64; 2]>,
    grid: usize,
) -> Result<[f64; 4]> {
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
