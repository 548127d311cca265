//! The solver's entry point ([`solve`]: passes on a grid refined until T settles) and
//! its result: the profile, the switching points, T, the torques and the schedule.

use super::integrate::{
    hermite, hermite_slope, locate, midpoint_coeffs, Node, Piece, Solver, NO_LEFT, TINY,
    ZERO_INERTIA_NODES,
};
use super::limits::{coeffs, Bounds, Coeffs};
use super::quadrature::{motion_time, quad_points};
use super::{path_error, PhaseOptions};
use crate::base::dynamics::Dynamics;
use crate::base::path::JointPath;
use crate::base::schedule::{Arc, Schedule};
use crate::error::{Error, Result};
use serde::Serialize;

/// What kind of switching point the profile passes through on the limit curve.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SwitchKind {
    /// The limit curve is smooth and the extremal touches it tangentially.
    Tangent,
    /// The limit curve jumps (a break of the path's curvature).
    Discontinuous,
    /// Some joint's M_i = 0: its bound no longer limits mu' (zero inertia).
    Singular,
    /// Deceleration meets acceleration below the limit curve (a plain bang-bang switch).
    Crossing,
    /// The motion reaches the limit curve and follows it (the curve is admissible there).
    Slide,
}

#[derive(Clone, Debug, Serialize)]
pub struct SwitchPoint {
    pub lambda: f64,
    pub mu: f64,
    pub kind: SwitchKind,
}

/// The time-optimal motion along a path.
#[derive(Clone, Debug, Serialize)]
pub struct PhaseSolution {
    /// Minimum time (s).
    #[serde(rename = "T")]
    pub t_final: f64,
    /// The grid (integration steps over [0, 1]) of the final pass.
    pub grid: usize,
    /// The tolerance asked for and |T(grid) - T(grid / 2)| achieved (s).
    pub tol: f64,
    pub t_change: f64,
    /// Whether `t_change <= tol` on the last pass (true for `tol = inf`, one pass asked).
    /// False: the `max_refinements` doublings ran out and `T` is the last pass's, not
    /// converged to `tol`.
    pub converged: bool,
    /// T on each pass: (grid, T).
    pub convergence: Vec<(usize, f64)>,
    pub switch_points: Vec<SwitchPoint>,
    /// Fraction of the motion's time with at least one actuator at its limit.
    pub saturated_fraction: f64,
    /// The limit curve on the final grid: (lambda, mu_max), mu_max may be infinite.
    #[serde(skip)]
    pub limit_curve: Vec<(f64, f64)>,
    /// The profile: (lambda, mu, t) samples.
    #[serde(skip)]
    pub profile: Vec<(f64, f64, f64)>,
    /// Times where the profile passes from one piece to the next (s).
    #[serde(skip)]
    pub junctions: Vec<f64>,
    /// Lower bounds t1 <= t2 <= t3 <= t4 = T (s): NaN until [`lower_bounds`] fills them.
    pub bounds: [f64; 4],
    #[serde(skip)]
    pub(super) pieces: Vec<Piece>,
    /// How the final pass found the profile.
    pub method: Method,
}

/// How a pass found the profile.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Method {
    /// Maximum acceleration and deceleration between switching points: exact to the
    /// integration error.
    SwitchingPoints,
    /// The reachability fallback (no switching point could be placed): first order.
    Reachability,
}

/// Solves the path-constrained time-optimal motion: passes at `grid`, doubling it until
/// T changes by at most `opts.tol` or `opts.max_refinements` doublings ran; the last pass
/// either way, with [`PhaseSolution::converged`] saying which. Callers that seed or
/// bound (search, optimal) may use an unconverged pass; `toparm path` refuses it.
///
/// ```
/// use toparm::base::{model::ArmSpec, path::Line};
/// use toparm::plan::path::{self as phase, PhaseOptions};
///
/// let chain = ArmSpec::geering().chain::<2>()?;
/// let line = Line::new([0.0, 0.0], [1.0, -0.5])?;
/// let sol = phase::solve(&chain, &line, &PhaseOptions::default())?;
/// assert!(sol.converged && sol.t_final > 0.0);
/// // Rest to rest: the profile starts and ends at mu = 0.
/// assert_eq!(sol.profile.first().map(|p| p.1), Some(0.0));
/// # Ok::<(), toparm::Error>(())
/// ```
pub fn solve<const N: usize>(
    chain: &impl Dynamics<N>,
    path: &dyn JointPath<N>,
    opts: &PhaseOptions,
) -> Result<PhaseSolution> {
    let ctx = path.describe();
    if opts.grid < 4 {
        return Err(Error::invalid(
            &ctx,
            "grid",
            opts.grid,
            "needs at least 4 steps",
        ));
    }
    if opts.tol.is_nan() || opts.tol <= 0.0 {
        return Err(Error::invalid(&ctx, "tol", opts.tol, "must be > 0"));
    }
    for (name, v) in [("mu_start", opts.mu_start), ("mu_end", opts.mu_end)] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::invalid(&ctx, name, v, "must be finite and >= 0"));
        }
    }
    let mut grid = opts.grid;
    let mut convergence: Vec<(usize, f64)> = Vec::new();
    let mut last: Option<PhaseSolution> = None;
    for pass in 0..=opts.max_refinements {
        let sol = solve_at(chain, path, opts, grid, &ctx)?;
        convergence.push((grid, sol.t_final));
        let change = last.as_ref().map(|p| (p.t_final - sol.t_final).abs());
        let converged = opts.tol.is_infinite() || change.is_some_and(|c| c <= opts.tol);
        last = Some(PhaseSolution {
            t_change: change.unwrap_or(f64::NAN),
            converged,
            ..sol
        });
        if converged || pass == opts.max_refinements {
            break;
        }
        grid *= 2;
    }
    let mut s = last.expect("one pass");
    s.convergence = convergence;
    s.tol = opts.tol;
    Ok(s)
}

pub(super) fn solve_at<const N: usize>(
    chain: &impl Dynamics<N>,
    path: &dyn JointPath<N>,
    opts: &PhaseOptions,
    grid: usize,
    ctx: &str,
) -> Result<PhaseSolution> {
    let breaks = path.breaks();
    let Buffers {
        mut cr,
        mut scratch,
        mut br,
        mut bm,
    } = Buffers::<N>::take();
    let nodes = grid_nodes(chain, path, opts, grid, &breaks, &mut cr, &mut scratch);
    let umax = chain.torque_limits();
    let (left_at, lefts) = left_limits(chain, path, &nodes, &breaks);
    let cl = |k: usize| lefts.get(left_at[k]).map_or(&cr[k], |p| &p.0);
    let (across, stretch) = stretches(&nodes, &path.knots());
    let last = nodes.len() - 1;
    bm.extend((0..last).map(|k| {
        let c = (!across[k])
            .then(|| midpoint_coeffs(&nodes, &cr, cl(stretch[k].1), stretch[k], k))
            .flatten()
            .unwrap_or_else(|| coeffs(chain, &path.eval(0.5 * (nodes[k] + nodes[k + 1]))));
        Bounds::new(&c, &umax)
    }));
    br.extend(cr.iter().map(|c| Bounds::new(c, &umax)));
    let (limit, xm) = limit_curve(ctx, &nodes, &cr, &cl, &breaks, &umax)?;
    let sv = Solver {
        chain,
        path,
        umax,
        nodes,
        breaks,
        ctx: ctx.to_string(),
        cr,
        left_at,
        lefts,
        br,
        bm,
        frictionless: chain.frictionless(),
        xm,
        bisections: opts.bisections.max(1),
    };
    let (x0, x1) = end_speeds(&sv, opts, ctx)?;
    let (pieces, switches, method) = match sv.pass(x0, x1) {
        Ok((p, sw)) => (p, sw, Method::SwitchingPoints),
        Err(Error::Invalid { reason, .. }) if reason.contains("no switching point was found") => {
            let (p, sw) = sv.reachability(x0, x1)?;
            (p, sw, Method::Reachability)
        }
        Err(e) => return Err(e),
    };
    let q = motion_time(&sv, &pieces);
    if !q.time.is_finite() {
        return Err(path_error(
            ctx,
            "profile",
            q.time,
            "the motion does not reach the end (zero speed inside the path)".into(),
        ));
    }
    let t = [f64::NAN, f64::NAN, f64::NAN, q.time];
    let mut sol = PhaseSolution {
        t_final: t[3],
        grid,
        tol: opts.tol,
        t_change: f64::NAN,
        converged: false,
        convergence: Vec::new(),
        switch_points: switches,
        saturated_fraction: 0.0,
        limit_curve: limit,
        profile: q.samples,
        junctions: q.junctions,
        bounds: t,
        pieces,
        method,
    };
    sol.saturated_fraction = q.saturated_time / sol.t_final;
    Buffers {
        cr: sv.cr,
        scratch,
        br: sv.br,
        bm: sv.bm,
    }
    .give();
    Ok(sol)
}

/// The pass's nodes: `grid` equal steps, the path's breaks, and the zero-inertia points
/// with nodes at geometrically shrinking distances around them; `cr` gets the
/// coefficients at every node (`scratch` is the spare buffer it swaps with).
fn grid_nodes<const N: usize>(
    chain: &impl Dynamics<N>,
    path: &dyn JointPath<N>,
    opts: &PhaseOptions,
    grid: usize,
    breaks: &[f64],
    cr: &mut Vec<Coeffs<N>>,
    scratch: &mut Vec<Coeffs<N>>,
) -> Vec<f64> {
    let mut nodes: Vec<f64> = (0..=grid).map(|k| k as f64 / grid as f64).collect();
    nodes.extend(breaks.iter().copied());
    nodes.sort_by(f64::total_cmp);
    nodes.dedup_by(|a, b| (*a - *b).abs() < 1e-13);
    // Zero-inertia points become nodes too: the limit curve has a narrow dip there that
    // a curve could otherwise cross between two nodes unnoticed.
    cr.extend(nodes.iter().map(|&l| coeffs(chain, &path.eval(l))));
    let mut zeros = Vec::new();
    for (k, w) in cr.windows(2).enumerate() {
        for i in 0..N {
            let (a, b) = (w[0].m[i], w[1].m[i]);
            if a != 0.0 && b != 0.0 && (a > 0.0) != (b > 0.0) {
                let up = b > 0.0;
                let z = locate(nodes[k], nodes[k + 1], opts.bisections, |v| {
                    let m = coeffs(chain, &path.eval(v)).m[i];
                    ((m > 0.0) == up, if up { m } else { -m })
                });
                zeros.push(z);
            }
        }
    }
    if zeros.is_empty() {
        return nodes;
    }
    // Near a zero-inertia point that joint's bound on mu' varies like 1 / M_i: nodes
    // at geometrically shrinking distances keep RK4 accurate through it.
    let h = 1.0 / grid as f64;
    let mut extra: Vec<f64> = zeros.clone();
    for &z in &zeros {
        for k in 1..=ZERO_INERTIA_NODES {
            let d = h * 0.5f64.powi(k as i32);
            extra.extend([z - d, z + d].into_iter().filter(|v| *v > 0.0 && *v < 1.0));
        }
    }
    extra.sort_by(f64::total_cmp);
    // Merged into the sorted nodes; a point within 1e-13 of one before it is dropped.
    let (mut merged, mut mc) = (
        Vec::with_capacity(nodes.len() + extra.len()),
        std::mem::take(scratch),
    );
    mc.reserve(nodes.len() + extra.len());
    let (mut i, mut j) = (0, 0);
    while i < nodes.len() || j < extra.len() {
        let from_nodes = j >= extra.len() || (i < nodes.len() && nodes[i] <= extra[j]);
        let l = if from_nodes { nodes[i] } else { extra[j] };
        if merged.last().is_none_or(|&p: &f64| (l - p).abs() >= 1e-13) {
            merged.push(l);
            mc.push(if from_nodes {
                cr[i]
            } else {
                coeffs(chain, &path.eval(l))
            });
        }
        if from_nodes {
            i += 1;
        } else {
            j += 1;
        }
    }
    *scratch = std::mem::replace(cr, mc);
    scratch.clear();
    merged
}

/// The left-hand limits at the breaks (elsewhere the right-hand values serve): for each
/// node, its index into the list of left limits ([`NO_LEFT`] where none).
#[allow(clippy::type_complexity)]
fn left_limits<const N: usize>(
    chain: &impl Dynamics<N>,
    path: &dyn JointPath<N>,
    nodes: &[f64],
    breaks: &[f64],
) -> (Vec<usize>, Vec<(Coeffs<N>, Bounds<N>)>) {
    let mut left_at = vec![NO_LEFT; nodes.len()];
    let mut lefts: Vec<(Coeffs<N>, Bounds<N>)> = Vec::new();
    for (k, &l) in nodes.iter().enumerate() {
        if breaks.contains(&l) {
            left_at[k] = lefts.len();
            let c = coeffs(chain, &path.eval_left(l));
            lefts.push((c, Bounds::new(&c, &chain.torque_limits())));
        }
    }
    (left_at, lefts)
}

/// Each interval's smooth stretch, its first and last node: stretches end at the path's
/// knots (a node there, or the interval across one, which has none). Also whether each
/// interval lies across a knot.
fn stretches(nodes: &[f64], knots: &[f64]) -> (Vec<bool>, Vec<(usize, usize)>) {
    let last = nodes.len() - 1;
    let (mut on_knot, mut across) = (vec![false; last + 1], vec![false; last]);
    let mut next = 0;
    for k in 0..=last {
        while next < knots.len() && knots[next] < nodes[k] - 1e-13 {
            if k > 0 {
                across[k - 1] = true;
            }
            next += 1;
        }
        if next < knots.len() && (knots[next] - nodes[k]).abs() <= 1e-13 {
            on_knot[k] = true;
            next += 1;
        }
    }
    let mut stretch = vec![(0, last); last];
    let mut first = 0;
    for k in 0..last {
        if on_knot[k] || (k > 0 && across[k - 1]) {
            first = k;
        }
        stretch[k].0 = first;
    }
    let mut end = last;
    for k in (0..last).rev() {
        if on_knot[k + 1] || (k + 1 < last && across[k + 1]) {
            end = k + 1;
        }
        stretch[k].1 = end;
    }
    (across, stretch)
}

/// The limit curve on the nodes: (lambda, mu_max) per node, and x_max per node (the
/// smaller side at a break). An error where the path stops or even rest is infeasible.
#[allow(clippy::type_complexity)]
fn limit_curve<'c, const N: usize>(
    ctx: &str,
    nodes: &[f64],
    cr: &[Coeffs<N>],
    cl: &dyn Fn(usize) -> &'c Coeffs<N>,
    breaks: &[f64],
    umax: &[f64; N],
) -> Result<(Vec<(f64, f64)>, Vec<f64>)> {
    let mut limit = Vec::with_capacity(nodes.len());
    let mut xm = Vec::with_capacity(nodes.len());
    for (k, &l) in nodes.iter().enumerate() {
        let c = cr[k];
        if c.m.iter().all(|m| *m == 0.0) {
            return Err(path_error(
                ctx,
                "lambda",
                format!("{l:.6}"),
                "df/dlambda = 0 for every joint: the path stops here".into(),
            ));
        }
        match c.x_max(umax) {
            Some(x) => {
                limit.push((l, x.sqrt()));
                xm.push(if breaks.contains(&l) {
                    x.min(cl(k).x_max(umax).unwrap_or(0.0))
                } else {
                    x
                });
            }
            None => {
                let worst = (0..N)
                    .max_by(|&a, &b| (c.s[a].abs() / umax[a]).total_cmp(&(c.s[b].abs() / umax[b])))
                    .expect("joints");
                return Err(path_error(
                    ctx,
                    "lambda",
                    format!("{l:.6}"),
                    format!(
                        "no speed is feasible here: holding the pose needs u{} = {:.4} N m against a limit of {} N m",
                        worst + 1,
                        c.s[worst],
                        umax[worst]
                    ),
                ));
            }
        }
    }
    Ok((limit, xm))
}

/// x = mu^2 at the start and the end, refused above the velocity limit curve.
fn end_speeds<M: Dynamics<N>, const N: usize>(
    sv: &Solver<M, N>,
    opts: &PhaseOptions,
    ctx: &str,
) -> Result<(f64, f64)> {
    let (x0, x1) = (opts.mu_start.powi(2), opts.mu_end.powi(2));
    if x0 > sv.xmax(0.0) {
        return Err(path_error(
            ctx,
            "mu_start",
            opts.mu_start,
            format!(
                "the path starts above the velocity limit curve: mu_max(0) = {:.6} 1/s",
                sv.xmax(0.0).sqrt()
            ),
        ));
    }
    if x1 > sv.xmax(1.0) {
        return Err(path_error(
            ctx,
            "mu_end",
            opts.mu_end,
            format!(
                "the path ends above the velocity limit curve: mu_max(1) = {:.6} 1/s",
                sv.xmax(1.0).sqrt()
            ),
        ));
    }
    Ok((x0, x1))
}

/// The per-node coefficient vectors of a pass, kept for the next one on the same thread:
/// at grid 1000 on 6 joints they take about 1 MB, and fresh pages on every pass (glibc
/// returns the freed top of the heap) cost a fifth of its time in page faults.
#[derive(Default)]
pub(super) struct Buffers<const N: usize> {
    pub(super) cr: Vec<Coeffs<N>>,
    pub(super) scratch: Vec<Coeffs<N>>,
    pub(super) br: Vec<Bounds<N>>,
    pub(super) bm: Vec<Bounds<N>>,
}

thread_local! {
    /// One [`Buffers`] per joint count (as `Any`, since a thread local is not generic).
    static BUFFERS: std::cell::RefCell<Vec<Box<dyn std::any::Any>>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

impl<const N: usize> Buffers<N> {
    /// This thread's buffers for N joints (empty), or new ones.
    pub(super) fn take() -> Self {
        let kept = BUFFERS.with(|b| {
            let mut b = b.borrow_mut();
            let i = b.iter().position(|x| x.as_ref().is::<Self>())?;
            b.swap_remove(i).downcast::<Self>().ok()
        });
        kept.map(|b| *b).unwrap_or_default()
    }
    /// Keeps the buffers' memory for the next [`Buffers::take`].
    pub(super) fn give(mut self) {
        self.cr.clear();
        self.scratch.clear();
        self.br.clear();
        self.bm.clear();
        BUFFERS.with(|b| b.borrow_mut().push(Box::new(self)));
    }
}

/// The four lower bounds of the global search for the solved path, computed with one
/// quadrature so that t1 <= t2 <= t3 <= t4 holds exactly, not only in theory:
/// t1 = L / V_max (joint-space length over the largest joint-space speed on the limit
/// curve), t2 = integral of dlambda / mu_max, t3 = accelerate from rest, follow the limit
/// curve, decelerate to rest, t4 = the exact optimum (s).
pub fn lower_bounds<const N: usize>(
    chain: &impl Dynamics<N>,
    path: &dyn JointPath<N>,
    sol: &PhaseSolution,
) -> [f64; 4] {
    let pieces = &sol.pieces;
    let (f_start, f_end) = (&pieces[0], &pieces[pieces.len() - 1]);
    let mut t = [0.0f64; 4];
    let (mut length, mut vmax) = (0.0, 0.0f64);
    for p in pieces {
        for w in p.nodes.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b.l <= a.l {
                continue;
            }
            for (l, wt) in quad_points(a.l, b.l, a.x <= TINY, b.x <= TINY && a.x > TINY) {
                let x4 = hermite(&a, &b, l).max(0.0);
                let d = path.eval(l);
                let xm = coeffs(chain, &d)
                    .x_max(&chain.torque_limits())
                    .unwrap_or(0.0);
                let mut x3 = xm;
                if f_start.covers(l) {
                    x3 = x3.min(f_start.x(l).max(0.0));
                }
                if f_end.covers(l) {
                    x3 = x3.min(f_end.x(l).max(0.0));
                }
                // t4's profile never exceeds t3's: the same curves, below the limit.
                let x4 = x4.min(x3);
                let speed = d[1].iter().map(|v| v * v).sum::<f64>().sqrt();
                length += wt * speed;
                vmax = vmax.max(speed * xm.sqrt());
                t[1] += wt / xm.sqrt();
                t[2] += wt / x3.sqrt();
                t[3] += wt / x4.sqrt();
            }
        }
    }
    t[0] = length / vmax;
    t
}

impl PhaseSolution {
    /// lambda, mu and mu' at time `t` (s) along the profile, and whether the piece
    /// accelerates.
    pub(super) fn at_time<const N: usize>(
        &self,
        chain: &impl Dynamics<N>,
        path: &dyn JointPath<N>,
        t: f64,
    ) -> (f64, f64, Option<bool>, Option<f64>) {
        // The profile clipped to the limit curve, as T counts it.
        let xc = |a: &Node, b: &Node, v: f64| {
            let x = hermite(a, b, v).max(0.0);
            x.min(
                coeffs(chain, &path.eval(v))
                    .x_max(&chain.torque_limits())
                    .unwrap_or(x),
            )
        };
        let p = &self.profile;
        let k = p.partition_point(|s| s.2 <= t).clamp(1, p.len() - 1) - 1;
        let (l0, l1) = (p[k].0, p[k + 1].0);
        // Solve t(lambda) = t on the interval by bisection with the exact integral.
        let piece = self
            .pieces
            .iter()
            .find(|pc| pc.covers(0.5 * (l0 + l1)))
            .expect("covered");
        let node = piece
            .nodes
            .partition_point(|n| n.l <= l0)
            .clamp(1, piece.nodes.len() - 1)
            - 1;
        let (a, b) = (piece.nodes[node], piece.nodes[node + 1]);
        let t_of = |l: f64| -> f64 {
            let pts = quad_points(a.l, l, a.x <= 1e-14, false);
            p[k].2
                + pts
                    .iter()
                    .map(|(v, w)| w / xc(&a, &b, *v).max(1e-300).sqrt())
                    .sum::<f64>()
        };
        let l = if t <= p[k].2 {
            l0
        } else {
            let (mut lo, mut hi) = (l0, l1);
            for _ in 0..50 {
                let m = 0.5 * (lo + hi);
                if t_of(m) < t {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            0.5 * (lo + hi)
        };
        let x = xc(&a, &b, l);
        let given = piece.given.then(|| 0.5 * hermite_slope(&a, &b, l));
        (l, x.sqrt(), (!piece.slide).then_some(piece.accel), given)
    }

    /// The torques (N m) at time `t`: at each instant the limiting joint is exactly at its
    /// bound (mu' = beta when accelerating, alpha when decelerating), clipped to the
    /// limits against round-off.
    pub fn torque_at<const N: usize>(
        &self,
        chain: &impl Dynamics<N>,
        path: &dyn JointPath<N>,
        t: f64,
    ) -> [f64; N] {
        let (l, mu, accel, given) = self.at_time(chain, path, t.clamp(0.0, self.t_final));
        let c = coeffs(chain, &path.eval(l));
        let (lo, hi) = c.accel_bounds(&chain.torque_limits(), mu);
        // On the limit curve (where the profile was clipped) the one acceleration left.
        let a = match (given, accel) {
            _ if lo >= hi => 0.5 * (lo + hi),
            (Some(a), _) => a.clamp(lo, hi),
            (None, Some(true)) => hi,
            (None, Some(false)) => lo,
            (None, None) => 0.5 * (lo + hi),
        };
        let u = c.torque(a, mu);
        std::array::from_fn(|i| u[i].clamp(-chain.torque_limits()[i], chain.torque_limits()[i]))
    }

    /// The torques as a piecewise-constant schedule with arcs of at most `dt` (s), each
    /// at its midpoint's torque.
    pub fn schedule<const N: usize>(
        &self,
        chain: &impl Dynamics<N>,
        path: &dyn JointPath<N>,
        dt: f64,
    ) -> Result<Schedule> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::invalid(
                "path schedule",
                "resolution_s",
                dt,
                "must be finite and > 0",
            ));
        }
        let n = (self.t_final / dt).ceil().max(1.0) as usize;
        let h = self.t_final / n as f64;
        // Arcs of at most dt, also cut where the profile switches between acceleration
        // and deceleration (the torques jump there), each at its midpoint's torque.
        let mut cuts: Vec<f64> = (0..n).map(|k| k as f64 * h).collect();
        cuts.extend(
            self.junctions
                .iter()
                .copied()
                .filter(|t| *t > 0.0 && *t < self.t_final),
        );
        cuts.sort_by(f64::total_cmp);
        cuts.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        cuts.push(self.t_final);
        // The reachability fallback's mu' changes from stage to stage (it rides the edge of
        // the reachable set): an arc takes the mean torque of 16 points, not one.
        let points = if self.method == Method::Reachability {
            16
        } else {
            1
        };
        let arcs = cuts
            .windows(2)
            .map(|w| {
                let mut u = [0.0; N];
                for j in 0..points {
                    let t = w[0] + (w[1] - w[0]) * (j as f64 + 0.5) / points as f64;
                    let v = self.torque_at(chain, path, t);
                    for i in 0..N {
                        u[i] += v[i] / points as f64;
                    }
                }
                Arc {
                    start: w[0],
                    end: w[1],
                    u: u.to_vec(),
                }
            })
            .collect();
        Schedule::new(arcs, &chain.torque_limits())
    }

    /// lambda at each profile sample with its mu and t (s).
    pub fn samples(&self) -> &[(f64, f64, f64)] {
        &self.profile
    }
}
