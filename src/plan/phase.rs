//! Path-constrained time-optimal motion: the phase-plane method (the paper's section 3).
//!
//! Along q = f(lambda), with mu = dlambda/dt, each joint's torque is (eq. 3.6)
//! `u_i = M_i mu' + Q_i mu^2 + R_i mu + S_i`, built here from the shared dynamics model
//! (mass matrix, Coriolis, viscous friction, gravity). The solver integrates x = mu^2
//! in lambda (`dx/dlambda = 2 mu'`) with RK4: maximum acceleration forward from the
//! start, maximum deceleration backward from the end and from every switching point on
//! the velocity limit curve (tangent, discontinuous, and zero-inertia points), and
//! takes the profile that these curves bound. T = integral of dlambda / mu (eq. 3.9).
//! The grid is refined until T changes by less than the tolerance.

use crate::base::model::Chain;
use crate::base::path::JointPath;
use crate::base::schedule::{Arc, Schedule};
use crate::error::{Error, Result};
use serde::Serialize;

/// Solver settings.
#[derive(Clone, Debug)]
pub struct PhaseOptions {
    /// Integration steps over lambda in [0, 1] on the first pass.
    pub grid: usize,
    /// Stop refining (doubling the grid) when T changes by less than this (s).
    /// `f64::INFINITY`: one pass at `grid`.
    pub tol: f64,
    /// Path speeds dlambda/dt at the start and the end (1/s); rest to rest by default.
    pub mu_start: f64,
    pub mu_end: f64,
    /// Most grid doublings.
    pub max_refinements: usize,
    /// Bisection steps that place events and switching points ([`BISECTIONS`]: 2^-46 of
    /// a grid step); fewer are faster where T need not be exact to the last digits.
    pub bisections: usize,
}

impl Default for PhaseOptions {
    fn default() -> Self {
        PhaseOptions {
            grid: 1000,
            tol: 1e-6,
            mu_start: 0.0,
            mu_end: 0.0,
            max_refinements: 6,
            bisections: BISECTIONS,
        }
    }
}

/// The coefficients of eq. 3.6 at one lambda, per joint (N m s^2, N m s^2, N m s, N m).
#[derive(Clone, Copy, Debug)]
pub struct Coeffs<const N: usize> {
    pub m: [f64; N],
    pub q: [f64; N],
    pub r: [f64; N],
    pub s: [f64; N],
}

/// Eq. 3.6's coefficients from the shared dynamics model ([`Chain::path_coeffs`]):
/// with q' = f' mu and q'' = f' mu' + f'' mu^2,
/// u = M f' mu' + (M f'' + C(f', f')) mu^2 + F f' mu + G.
pub fn coeffs<const N: usize>(chain: &Chain<N>, d: &[[f64; N]; 3]) -> Coeffs<N> {
    let [m, q, r, s] = chain.path_coeffs(&d[0], &d[1], &d[2]);
    Coeffs { m, q, r, s }
}

impl<const N: usize> Coeffs<N> {
    /// The bounds [alpha, beta] on mu' (1/s^2) at speed mu (1/s); alpha > beta means mu
    /// is above the limit curve. Joints with M_i = 0 do not bound mu'.
    pub fn accel_bounds(&self, umax: &[f64; N], mu: f64) -> (f64, f64) {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..N {
            if self.m[i] == 0.0 {
                continue;
            }
            let p = self.q[i] * mu * mu + self.r[i] * mu + self.s[i];
            let (a, b) = ((-umax[i] - p) / self.m[i], (umax[i] - p) / self.m[i]);
            lo = lo.max(a.min(b));
            hi = hi.min(a.max(b));
        }
        (lo, hi)
    }

    /// The torques (N m) for path acceleration `a` at speed `mu`.
    pub fn torque(&self, a: f64, mu: f64) -> [f64; N] {
        std::array::from_fn(|i| self.m[i] * a + self.q[i] * mu * mu + self.r[i] * mu + self.s[i])
    }

    /// The pairwise feasibility conditions g_ij(mu) = |M_i| v_j - |M_j| l_i >= 0 as
    /// quadratics (a, b, c) in mu, where l_i <= |M_i| mu' <= v_i are joint i's bounds
    /// multiplied through by |M_i|: continuous through M_i = 0, where they become joint
    /// i's velocity constraint. Written into `g`; returns how many (N (N - 1)).
    fn conditions(&self, umax: &[f64; N], g: &mut [[f64; 3]; MAX_CONDITIONS]) -> usize {
        let lv = |i: usize| -> ([f64; 3], [f64; 3]) {
            let (q, r, s) = (self.q[i], self.r[i], self.s[i]);
            if self.m[i] >= 0.0 {
                ([-q, -r, -umax[i] - s], [-q, -r, umax[i] - s])
            } else {
                ([q, r, s - umax[i]], [q, r, s + umax[i]])
            }
        };
        let bounds: [([f64; 3], [f64; 3]); N] = std::array::from_fn(lv);
        let mut n = 0;
        for i in 0..N {
            let li = bounds[i].0;
            for j in 0..N {
                if i == j {
                    continue;
                }
                let vj = bounds[j].1;
                let (mi, mj) = (self.m[i].abs(), self.m[j].abs());
                g[n] = std::array::from_fn(|k| mi * vj[k] - mj * li[k]);
                n += 1;
            }
        }
        n
    }

    /// The velocity limit x_max = mu_max^2 (1/s^2): the end of the feasible interval of
    /// mu that starts at 0. `None` when not even mu = 0 is feasible (the pose cannot be
    /// held); infinity when no constraint bounds mu.
    pub fn x_max(&self, umax: &[f64; N]) -> Option<f64> {
        if self.r.iter().all(|&r| r == 0.0) {
            return self.x_max_frictionless(umax);
        }
        self.x_max_general(umax)
    }

    /// [`Coeffs::x_max`] for any coefficients: every pairwise condition's roots.
    fn x_max_general(&self, umax: &[f64; N]) -> Option<f64> {
        assert!(N * (N - 1) <= MAX_CONDITIONS, "at most 6 joints");
        let mut g = [[0.0; 3]; MAX_CONDITIONS];
        let n = self.conditions(umax, &mut g);
        let g = &g[..n];
        // The feasible set's component at 0 ends where the first condition leaves its
        // own component at 0: each condition has at most two roots, so check each one's
        // intervals against itself alone. `None` where some condition fails at rest.
        let mut end = f64::INFINITY;
        for c in g {
            // At rest, as the old test read it: a NaN or infinite coefficient fails.
            let v0 = (c[0] * 0.0 + c[1]) * 0.0 + c[2];
            if v0.is_nan() || v0 < -1e-12 * (1.0 + c[2].abs()) {
                return None;
            }
        }
        for c in g {
            let val = |mu: f64| (c[0] * mu + c[1]) * mu + c[2];
            // Cheap skip (no square root): g >= 0 on all of [0, end] (at end, and at the
            // vertex where it lies inside) cannot end the component before `end`.
            if end.is_finite() && val(end) >= 0.0 {
                if c[0] <= 0.0 {
                    continue;
                }
                let v = -c[1] / (2.0 * c[0]);
                if !(v > 0.0 && v < end) || val(v) >= 0.0 {
                    continue;
                }
            }
            let ok = |mu: f64| val(mu) >= -1e-12 * (1.0 + c[2].abs());
            let (mut r, k) = quadratic_roots(c[0], c[1], c[2]);
            let r = &mut r[..k];
            if k == 2 && r[1] < r[0] {
                r.swap(0, 1);
            }
            let mut last = 0.0;
            let mut exit = f64::INFINITY;
            for &v in r.iter().filter(|&&v| v > 0.0) {
                if v != last && !ok(0.5 * (last + v)) {
                    exit = last;
                    break;
                }
                last = v;
            }
            if exit.is_infinite() && !ok(2.0 * last + 1.0) {
                exit = last;
            }
            end = end.min(exit);
        }
        Some(end * end)
    }
}

/// Eq. 3.6 divided through by M_i, for the bounds on mu' without a division: joint i
/// allows -u_i <= mu' + q_i mu^2 + r_i mu + s_i <= u_i, with u_i = umax_i / |M_i| (1/s^2)
/// and q, r, s the coefficients over M_i. A joint with M_i = 0 bounds nothing (u_i
/// infinite, the rest 0).
#[derive(Clone, Copy, Debug)]
struct Bounds<const N: usize> {
    u: [f64; N],
    q: [f64; N],
    r: [f64; N],
    s: [f64; N],
}

impl<const N: usize> Bounds<N> {
    fn new(c: &Coeffs<N>, umax: &[f64; N]) -> Self {
        let over = |v: &[f64; N]| -> [f64; N] {
            std::array::from_fn(|i| if c.m[i] == 0.0 { 0.0 } else { v[i] / c.m[i] })
        };
        Bounds {
            u: std::array::from_fn(|i| {
                if c.m[i] == 0.0 {
                    f64::INFINITY
                } else {
                    umax[i] / c.m[i].abs()
                }
            }),
            q: over(&c.q),
            r: over(&c.r),
            s: over(&c.s),
        }
    }

    /// [`Coeffs::accel_bounds`] from the divided coefficients.
    #[inline]
    fn accel(&self, mu: f64) -> (f64, f64) {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..N {
            let p = (self.q[i] * mu + self.r[i]) * mu + self.s[i];
            lo = lo.max(-self.u[i] - p);
            hi = hi.min(self.u[i] - p);
        }
        (lo, hi)
    }

    /// [`Bounds::accel`] at x = mu^2 without friction (R = 0): no square root.
    #[inline]
    fn accel_frictionless(&self, x: f64) -> (f64, f64) {
        let (mut lo, mut hi) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..N {
            let p = self.q[i] * x + self.s[i];
            lo = lo.max(-self.u[i] - p);
            hi = hi.min(self.u[i] - p);
        }
        (lo, hi)
    }
}

impl<const N: usize> Coeffs<N> {
    /// [`Coeffs::x_max`] where no joint has friction (R = 0): every condition is then
    /// a mu^2 + c, so of the pair g_ij, g_ji (whose a are opposite) only the one with a < 0
    /// can fail, where a mu^2 + c = 0 (a nearly zero bounds nothing, as in `quadratic_roots`).
    fn x_max_frictionless(&self, umax: &[f64; N]) -> Option<f64> {
        if !self
            .m
            .iter()
            .chain(&self.q)
            .chain(&self.s)
            .all(|v| v.is_finite())
        {
            return None;
        }
        // Joint i's bounds l_i <= |M_i| mu' <= v_i: the mu^2 coefficient (shared by both),
        // the two constants, and the mu coefficient (a signed zero).
        let mut side = [(0.0, 0.0, 0.0, 0.0); N];
        let mut am = [0.0; N];
        for i in 0..N {
            let (q, r, s) = (self.q[i], self.r[i], self.s[i]);
            side[i] = if self.m[i] >= 0.0 {
                (-q, -umax[i] - s, umax[i] - s, -r)
            } else {
                (q, s - umax[i], s + umax[i], r)
            };
            am[i] = self.m[i].abs();
        }
        let fails_at_rest = |c: f64| c < -1e-12 * (1.0 + c.abs());
        let (mut x, mut fails) = (f64::INFINITY, false);
        for i in 0..N {
            for j in i + 1..N {
                let (mi, mj, si, sj) = (am[i], am[j], side[i], side[j]);
                let a = mi * sj.0 - mj * si.0;
                let cij = mi * sj.2 - mj * si.1;
                let cji = mj * si.2 - mi * sj.1;
                fails |= fails_at_rest(cij) | fails_at_rest(cji);
                let (a, b, c) = if a < 0.0 {
                    (a, mi * sj.3 - mj * si.3, cij)
                } else {
                    (-a, mj * si.3 - mi * sj.3, cji)
                };
                // The positive root of a mu^2 + b mu + c, b = +-0, as `quadratic_roots`
                // computes it (its sign of zero picks the formula): the limit curve to the
                // last bit of the general method's (the phase plane's switch search on the
                // type-3 path of tests/phase.rs turns on such bits).
                let root = if a >= -1e-14 * c.abs() {
                    f64::INFINITY
                } else if c <= 0.0 {
                    0.0
                } else {
                    let q = -0.5 * (b + b.signum() * (b * b - 4.0 * a * c).sqrt());
                    if q < 0.0 {
                        q / a
                    } else {
                        c / q
                    }
                };
                x = x.min(root);
            }
        }
        (!fails).then_some(x * x)
    }
}

/// Room for the pairwise conditions of up to 6 joints.
const MAX_CONDITIONS: usize = 30;

/// Real roots of a mu^2 + b mu + c (stable formulas): the roots and how many.
fn quadratic_roots(a: f64, b: f64, c: f64) -> ([f64; 2], usize) {
    let scale = a.abs().max(b.abs()).max(c.abs());
    if scale == 0.0 {
        return ([0.0; 2], 0);
    }
    if a.abs() <= 1e-14 * scale {
        return if b != 0.0 {
            ([-c / b, 0.0], 1)
        } else {
            ([0.0; 2], 0)
        };
    }
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return ([0.0; 2], 0);
    }
    let q = -0.5 * (b + b.signum() * disc.sqrt());
    if q == 0.0 {
        return ([0.0; 2], 1);
    }
    ([q / a, c / q], 2)
}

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

/// One node of an integrated curve: lambda, x = mu^2, dx/dlambda.
#[derive(Clone, Copy, Debug)]
struct Node {
    l: f64,
    x: f64,
    s: f64,
}

/// A maximum-acceleration (`accel`) or maximum-deceleration piece, nodes ascending.
#[derive(Clone, Debug)]
struct Piece {
    nodes: Vec<Node>,
    accel: bool,
    /// On the limit curve itself, where it is an admissible trajectory.
    slide: bool,
    /// The acceleration is the profile's own slope (the reachability fallback's stages),
    /// not a bound.
    given: bool,
}

impl Piece {
    fn covers(&self, l: f64) -> bool {
        let (a, b) = (self.nodes[0].l, self.nodes[self.nodes.len() - 1].l);
        l >= a && l <= b
    }
    /// Cubic Hermite of x at `l` inside the piece.
    fn x(&self, l: f64) -> f64 {
        let n = &self.nodes;
        let k = n.partition_point(|v| v.l <= l).clamp(1, n.len() - 1) - 1;
        hermite(&n[k], &n[k + 1], l)
    }
}

fn hermite(a: &Node, b: &Node, l: f64) -> f64 {
    let h = b.l - a.l;
    if h <= 0.0 {
        return a.x;
    }
    let t = (l - a.l) / h;
    let (t2, t3) = (t * t, t * t * t);
    (2.0 * t3 - 3.0 * t2 + 1.0) * a.x
        + (t3 - 2.0 * t2 + t) * h * a.s
        + (-2.0 * t3 + 3.0 * t2) * b.x
        + (t3 - t2) * h * b.s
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
    pieces: Vec<Piece>,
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

/// Why a path cannot be traversed, or a solver failure, as a typed error.
fn path_error(ctx: &str, field: &str, value: impl std::fmt::Display, why: String) -> Error {
    Error::invalid(ctx, field, value, why)
}

struct Solver<'a, const N: usize> {
    chain: &'a Chain<N>,
    path: &'a dyn JointPath<N>,
    umax: [f64; N],
    nodes: Vec<f64>,
    breaks: Vec<f64>,
    ctx: String,
    /// Coefficients at the nodes (right-hand limits); x_max at the nodes (the smaller
    /// side at a break).
    cr: Vec<Coeffs<N>>,
    /// Per node, the index of its left-hand limits in `lefts` ([`NO_LEFT`] but at breaks).
    left_at: Vec<usize>,
    lefts: Vec<(Coeffs<N>, Bounds<N>)>,
    /// The coefficients divided through by M (right at the nodes, midpoints), for the
    /// integration.
    br: Vec<Bounds<N>>,
    bm: Vec<Bounds<N>>,
    /// No joint has friction: the bounds on mu' depend on mu^2 alone.
    frictionless: bool,
    xm: Vec<f64>,
    bisections: usize,
}

/// Outcome of one integrated curve.
enum Stop {
    End,
    Limit(f64),
    Stall(f64),
    Meets(f64, f64),
}

impl<'a, const N: usize> Solver<'a, N> {
    /// The coefficients at node k, left-hand limit.
    fn cl(&self, k: usize) -> &Coeffs<N> {
        self.lefts
            .get(self.left_at[k])
            .map_or(&self.cr[k], |p| &p.0)
    }
    fn bl(&self, k: usize) -> &Bounds<N> {
        self.lefts
            .get(self.left_at[k])
            .map_or(&self.br[k], |p| &p.1)
    }
    fn co(&self, l: f64, left: bool) -> Coeffs<N> {
        let d = if left {
            self.path.eval_left(l)
        } else {
            self.path.eval(l)
        };
        coeffs(self.chain, &d)
    }
    fn xmax(&self, l: f64) -> f64 {
        let a = self.co(l, false).x_max(&self.umax).unwrap_or(0.0);
        if self.breaks.contains(&l) {
            a.min(self.co(l, true).x_max(&self.umax).unwrap_or(0.0))
        } else {
            a
        }
    }
    /// dx/dlambda = 2 mu' at (l, x); `left`: the left-hand limit of the path at a break.
    fn slope(&self, l: f64, x: f64, accel: bool, left: bool) -> f64 {
        let (lo, hi) = self.co(l, left).accel_bounds(&self.umax, x.max(0.0).sqrt());
        2.0 * if accel { hi } else { lo }
    }
    fn slope_c(&self, c: &Bounds<N>, x: f64, accel: bool) -> f64 {
        let (lo, hi) = if self.frictionless {
            c.accel_frictionless(x.max(0.0))
        } else {
            c.accel(x.max(0.0).sqrt())
        };
        2.0 * if accel { hi } else { lo }
    }
    /// One RK4 step over the whole interval k (nodes k..k+1), forward or backward, with
    /// the cached coefficients.
    fn rk4_interval(&self, k: usize, forward: bool, x: f64, accel: bool) -> (f64, f64) {
        let h = self.nodes[k + 1] - self.nodes[k];
        let (c0, c1, h) = if forward {
            (&self.br[k], self.bl(k + 1), h)
        } else {
            (self.bl(k + 1), &self.br[k], -h)
        };
        let cm = &self.bm[k];
        let k1 = self.slope_c(c0, x, accel);
        let k2 = self.slope_c(cm, x + h / 2.0 * k1, accel);
        let k3 = self.slope_c(cm, x + h / 2.0 * k2, accel);
        let k4 = self.slope_c(c1, x + h * k3, accel);
        let xn = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        (xn, self.slope_c(c1, xn, accel))
    }
    /// One RK4 step from (l, x) to l + h (h may be negative).
    fn rk4(&self, l: f64, x: f64, h: f64, accel: bool) -> (f64, f64) {
        // The interval's upper end uses the path's left-hand limit (breaks are nodes).
        let (lo_end, hi_end) = if h > 0.0 { (l, l + h) } else { (l + h, l) };
        let side = |p: f64| p >= hi_end && p > lo_end;
        // Three distinct points: the coefficients at each once.
        let [b0, bh, b1] =
            [l, l + h / 2.0, l + h].map(|p| Bounds::new(&self.co(p, side(p)), &self.umax));
        let k1 = self.slope_c(&b0, x, accel);
        let k2 = self.slope_c(&bh, x + h / 2.0 * k1, accel);
        let k3 = self.slope_c(&bh, x + h / 2.0 * k2, accel);
        let k4 = self.slope_c(&b1, x + h * k3, accel);
        let xn = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        (xn, self.slope_c(&b1, xn, accel))
    }

    /// Integrates from (l0, x0) in direction `dir` (+1 forward, -1 backward) with
    /// maximum acceleration (`accel`) or deceleration, node to node, until the end of
    /// [0, 1], the limit curve, x = 0, or (with `profile`) meeting it from below.
    fn integrate(
        &self,
        l0: f64,
        x0: f64,
        dir: f64,
        accel: bool,
        profile: Option<&[Piece]>,
    ) -> (Vec<Node>, Stop) {
        let s0 = self.slope(l0, x0, accel, dir < 0.0 && self.breaks.contains(&l0));
        // The next node strictly beyond l0.
        let mut k = if dir > 0.0 {
            self.nodes.partition_point(|&v| v <= l0 + 1e-15)
        } else {
            self.nodes.partition_point(|&v| v < l0 - 1e-15)
        };
        // Room for every node up to the path's end that way: no reallocation on the way.
        let room = if dir > 0.0 { self.nodes.len() - k } else { k };
        let mut out = Vec::with_capacity(room + 2);
        out.push(Node {
            l: l0,
            x: x0,
            s: s0,
        });
        if dir > 0.0 && k >= self.nodes.len() {
            return (out, Stop::End);
        }
        if dir < 0.0 {
            if k == 0 {
                return (out, Stop::End);
            }
            k -= 1;
        }
        let (mut l, mut x) = (l0, x0);
        let mut on_node = self.nodes.binary_search_by(|v| v.total_cmp(&l0)).is_ok();
        loop {
            let target = self.nodes[k];
            let h = target - l;
            let (xn, sn) = if on_node {
                if dir > 0.0 {
                    self.rk4_interval(k - 1, true, x, accel)
                } else {
                    self.rk4_interval(k, false, x, accel)
                }
            } else {
                self.rk4(l, x, h, accel)
            };
            // RK4 can overshoot below x = 0 where the curve dives steeply; the exact curve
            // cannot cross 0 where mu' > 0 at rest, so redo such a step in substeps.
            let (xn, sn) = if xn < 0.0 && self.slope(target, 0.0, accel, dir > 0.0) * dir > 0.0 {
                let mut y = x;
                let m = 32;
                for j in 0..m {
                    let lj = l + h * j as f64 / m as f64;
                    y = self.rk4(lj, y, h / m as f64, accel).0.max(0.0);
                }
                (y, self.slope(target, y, accel, dir > 0.0))
            } else {
                (xn, sn)
            };
            let meets = |lt: f64, xt: f64| {
                profile
                    .and_then(|p| profile_x(p, lt))
                    .is_some_and(|px| xt >= px)
            };
            let event = if xn < 0.0 {
                Some(0)
            } else if meets(target, xn) {
                Some(1)
            } else if xn > self.xm[k] * (1.0 + 1e-12) {
                Some(2)
            } else {
                None
            };
            if let Some(kind) = event {
                // Locate the event within the step (as a fraction of it).
                let b = locate(0.0, 1.0, self.bisections, |m| {
                    let (xm, _) = self.rk4(l, x, m * h, accel);
                    let lm = l + m * h;
                    match kind {
                        0 => (xm < 0.0, -xm),
                        1 => {
                            let px = profile.and_then(|p| profile_x(p, lm));
                            (meets(lm, xm), px.map_or(-1.0, |px| xm - px))
                        }
                        _ => {
                            let top = self.xmax(lm) * (1.0 + 1e-12);
                            (xm > top, xm - top)
                        }
                    }
                });
                let (lh, (xh, sh)) = (l + b * h, self.rk4(l, x, b * h, accel));
                let xh = if kind == 0 { 0.0 } else { xh };
                out.push(Node {
                    l: lh,
                    x: xh,
                    s: sh,
                });
                return (
                    out,
                    match kind {
                        0 => Stop::Stall(lh),
                        1 => Stop::Meets(lh, xh),
                        _ => Stop::Limit(lh),
                    },
                );
            }
            out.push(Node {
                l: target,
                x: xn,
                s: sn,
            });
            l = target;
            x = xn;
            on_node = true;
            if dir > 0.0 {
                if k + 1 >= self.nodes.len() {
                    return (out, Stop::End);
                }
                k += 1;
            } else {
                if k == 0 {
                    return (out, Stop::End);
                }
                k -= 1;
            }
        }
    }

    /// The fallback when no switching point can be placed: reachability analysis on the
    /// nodes (as TOPP-RA does). Backward, the set of x at each node from which the end
    /// can still be reached with feasible mu' (an interval, its ends found by bisection);
    /// forward, the greatest feasible mu' that stays inside the next node's set. x is
    /// linear between nodes, mu' constant per interval and taken at its left node: first
    /// order in the grid, so T converges as 1/grid rather than to round-off.
    fn reachability(&self, x_start: f64, x_end: f64) -> Result<(Vec<Piece>, Vec<SwitchPoint>)> {
        let n = self.nodes.len();
        let bounds = |k: usize, x: f64| self.br[k].accel(x.max(0.0).sqrt());
        let mut sets = vec![(0.0f64, 0.0f64); n];
        sets[n - 1] = (x_end, x_end.min(self.xm[n - 1]));
        for k in (0..n - 1).rev() {
            let d = self.nodes[k + 1] - self.nodes[k];
            let (a, b) = sets[k + 1];
            let slack = 1e-12 * (1.0 + b);
            let ok = |x: f64| {
                let (lo, hi) = bounds(k, x);
                lo <= hi && x + 2.0 * d * lo <= b + slack && x + 2.0 * d * hi >= a - slack
            };
            let top = self.xm[k].min(1e12);
            let seed = std::iter::once(top)
                .chain((0..=64).map(|j| top * (64 - j) as f64 / 64.0))
                .find(|&x| ok(x));
            let Some(seed) = seed else {
                return Err(path_error(
                    &self.ctx,
                    "lambda",
                    format!("{:.6}", self.nodes[k]),
                    "no speed here can still reach the end (reachability analysis)".into(),
                ));
            };
            // The edge of the set between a feasible x (`g`) and an infeasible one.
            let edge = |mut g: f64, mut bad: f64| {
                for _ in 0..self.bisections {
                    let m = 0.5 * (g + bad);
                    if ok(m) {
                        g = m;
                    } else {
                        bad = m;
                    }
                }
                g
            };
            let hi_x = if ok(top) { top } else { edge(seed, top) };
            let lo_x = if ok(0.0) { 0.0 } else { edge(seed, 0.0) };
            sets[k] = (lo_x, hi_x);
        }
        if x_start > sets[0].1 * (1.0 + 1e-9) + 1e-15 || x_start < sets[0].0 * (1.0 - 1e-9) {
            return Err(path_error(
                &self.ctx,
                "mu_start",
                x_start.sqrt(),
                format!(
                    "the end cannot be reached from this start speed (reachable: mu in [{:.6}, {:.6}] 1/s)",
                    sets[0].0.sqrt(),
                    sets[0].1.sqrt()
                ),
            ));
        }
        let mut pieces = Vec::with_capacity(n - 1);
        let mut x = x_start;
        for k in 0..n - 1 {
            let d = self.nodes[k + 1] - self.nodes[k];
            let (lo, hi) = bounds(k, x);
            let (a, b) = sets[k + 1];
            let u = hi.min((b - x) / (2.0 * d)).max(lo);
            let xn = (x + 2.0 * d * u).clamp(a, b).max(0.0);
            let s = (xn - x) / d;
            pieces.push(Piece {
                nodes: vec![
                    Node {
                        l: self.nodes[k],
                        x,
                        s,
                    },
                    Node {
                        l: self.nodes[k + 1],
                        x: xn,
                        s,
                    },
                ],
                accel: u >= hi - 1e-9 * (1.0 + hi.abs()),
                slide: false,
                given: true,
            });
            x = xn;
        }
        Ok((pieces, Vec::new()))
    }

    /// Whether from (l, x) a short deceleration backward and acceleration forward both
    /// stay under the limit curve.
    fn can_switch_at(&self, l: f64, x: f64, d: f64) -> bool {
        let back = l - d >= 0.0 && {
            let (xb, _) = self.rk4(l, x, -d, false);
            xb >= 0.0 && xb <= self.xmax(l - d)
        };
        let fwd = l + d > 1.0 || {
            let (xf, _) = self.rk4(l, x, d, true);
            xf <= self.xmax(l + d)
        };
        (back || l - d < 0.0) && fwd
    }

    /// The on-curve tangency function: (slope of x_max)/2 - mu' on the curve.
    fn tangency(&self, l: f64) -> f64 {
        let e = 1e-7;
        let (a, b) = ((l - e).max(0.0), (l + e).min(1.0));
        let (xa, xb) = (self.xmax(a), self.xmax(b));
        let xm = self.xmax(l);
        if !(xa.is_finite() && xb.is_finite() && xm.is_finite()) {
            return f64::NAN;
        }
        let (lo, hi) = self
            .co(l, false)
            .accel_bounds(&self.umax, xm.sqrt() * (1.0 - 1e-12));
        (xb - xa) / (b - a) / 2.0 - 0.5 * (lo + hi)
    }

    /// The tangency function on the grid, from the cached limit curve (central
    /// differences); refined with [`Solver::tangency`] where it changes sign.
    fn tangency_at_node(&self, k: usize) -> f64 {
        let n = self.nodes.len();
        let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
        let (xa, xb, x) = (self.xm[a], self.xm[b], self.xm[k]);
        if !(xa.is_finite() && xb.is_finite() && x.is_finite()) {
            return f64::NAN;
        }
        let (lo, hi) = self.br[k].accel(x.sqrt() * (1.0 - 1e-12));
        (xb - xa) / (self.nodes[b] - self.nodes[a]) / 2.0 - 0.5 * (lo + hi)
    }

    /// The tolerance on the tangency function within which the limit curve counts as
    /// admissible (1/s^2): relative to the curve's acceleration.
    fn slide_tol(&self, a: f64) -> f64 {
        SLIDE_REL * (a.abs() + 1e-3)
    }

    /// Follows the limit curve from `lc` while its tangency function stays within the
    /// tolerance: the nodes on the curve and how the slide ends.
    fn slide(&self, lc: f64) -> Option<(Vec<Node>, SlideEnd)> {
        let xc = self.xmax(lc);
        if !xc.is_finite() {
            return None;
        }
        let (lo, hi) = self
            .co(lc, false)
            .accel_bounds(&self.umax, xc.sqrt() * (1.0 - 1e-12));
        let f = self.tangency(lc);
        if f.is_nan() || f.abs() > self.slide_tol(0.5 * (lo + hi)) {
            return None;
        }
        let mut nodes = vec![Node {
            l: lc,
            x: xc,
            s: lo + hi,
        }];
        let start = self.nodes.partition_point(|&v| v <= lc);
        for k in start..self.nodes.len() {
            let fk = self.tangency_at_node(k);
            let (lo, hi) = self.br[k].accel(self.xm[k].sqrt() * (1.0 - 1e-12));
            let tol = self.slide_tol(0.5 * (lo + hi));
            if fk.is_nan() || fk < -tol {
                let end = nodes.last().expect("nodes").l;
                return (nodes.len() > 1)
                    .then_some((nodes, SlideEnd::Blocked(end)))
                    .or(None);
            }
            nodes.push(Node {
                l: self.nodes[k],
                x: self.xm[k],
                s: lo + hi,
            });
            if fk > tol {
                return Some((
                    nodes,
                    SlideEnd::Leave(self.nodes[k], self.xm[k] * (1.0 - 1e-12)),
                ));
            }
        }
        Some((nodes, SlideEnd::End))
    }

    /// The first switching point after `after`: (lambda, x, kind).
    fn next_switch(&self, after: f64) -> Option<(f64, f64, SwitchKind)> {
        let start = self
            .nodes
            .partition_point(|&v| v <= after)
            .saturating_sub(1);
        let d = 0.25 / (self.nodes.len() as f64);
        let mut prev: Option<(f64, f64, usize)> = None;
        for k in start..self.nodes.len() {
            let l = self.nodes[k];
            let f = self.tangency_at_node(k);
            let mut cands: Vec<(f64, SwitchKind)> = Vec::new();
            if let Some((lp, fp, kp)) = prev {
                if fp < 0.0 && f >= 0.0 {
                    cands.push((
                        // Halving, not interpolation: the tangency function is a
                        // finite difference of the limit curve, noisy and broken at a
                        // sampled path's knots; interpolating picks another of its sign
                        // changes (the type-3 path in tests/phase.rs: T off by 1.2e-4).
                        bisect(lp, l, self.bisections, |v| self.tangency(v) >= 0.0),
                        SwitchKind::Tangent,
                    ));
                }
                for i in 0..N {
                    let (mp, mk) = (self.cr[kp].m[i], self.cl(k).m[i]);
                    if mp != 0.0 && (mp > 0.0) != (mk > 0.0) {
                        let up = mk > 0.0;
                        cands.push((
                            locate(lp, l, self.bisections, |v| {
                                let m = self.co(v, false).m[i];
                                ((m > 0.0) == up, if up { m } else { -m })
                            }),
                            SwitchKind::Singular,
                        ));
                    }
                }
            }
            if self.breaks.contains(&l) {
                cands.push((l, SwitchKind::Discontinuous));
            }
            cands.sort_by(|a, b| a.0.total_cmp(&b.0));
            // A zero-inertia point is also where the tangency function changes sign:
            // call it singular.
            let sing: Vec<f64> = cands
                .iter()
                .filter(|c| c.1 == SwitchKind::Singular)
                .map(|c| c.0)
                .collect();
            cands.retain(|c| {
                c.1 != SwitchKind::Tangent || !sing.iter().any(|z| (z - c.0).abs() < 1e-6)
            });
            for (ls, kind) in cands {
                if ls <= after {
                    continue;
                }
                let top = self.xmax(ls);
                if !top.is_finite() {
                    continue;
                }
                let x = if self.can_switch_at(ls, top * (1.0 - 1e-12), d) {
                    top * (1.0 - 1e-12)
                } else {
                    // The highest x on this lambda from which both directions are feasible.
                    let (mut a, mut b) = (0.0, top);
                    if !self.can_switch_at(ls, 0.0, d) {
                        continue;
                    }
                    for _ in 0..self.bisections {
                        let m = 0.5 * (a + b);
                        if self.can_switch_at(ls, m, d) {
                            a = m;
                        } else {
                            b = m;
                        }
                    }
                    a
                };
                // A switching point at rest would stop the motion: not a candidate. Nor is a
                // tangent point far below the curve: tangency is a property of the curve
                // itself, and where no x near it is feasible both ways the sign change of
                // the tangency function is not a switch (the type-3 path sampled every
                // 0.5 ms has one at its middle, lambda = 0.5, feasible only at mu = 8e-5).
                if x <= 1e-9 * top || (kind == SwitchKind::Tangent && x < TANGENT_DROP * top) {
                    continue;
                }
                return Some((ls, x, kind));
            }
            prev = Some((l, f, k));
        }
        None
    }

    /// One pass at the current grid: the pieces of the profile, ascending, and the
    /// switching points.
    fn pass(&self, x_start: f64, x_end: f64) -> Result<(Vec<Piece>, Vec<SwitchPoint>)> {
        let mut pieces: Vec<Piece> = Vec::new();
        let mut switches = Vec::new();
        let (mut l, mut x) = (0.0, x_start);
        loop {
            let (nodes, stop) = self.integrate(l, x, 1.0, true, None);
            pieces.push(Piece {
                nodes,
                accel: true,
                slide: false,
                given: false,
            });
            match stop {
                Stop::End => break,
                Stop::Stall(ls) => {
                    return Err(path_error(
                        &self.ctx,
                        "lambda",
                        format!("{ls:.6}"),
                        "the arm comes to rest here: even full torque cannot keep it moving along the path".into(),
                    ))
                }
                Stop::Meets(..) => unreachable!("no profile to meet going forward"),
                Stop::Limit(lc) => {
                    let mut after = lc;
                    // Where the limit curve is itself admissible (both bounds meet and
                    // its slope is the one acceleration left), the profile follows it.
                    if let Some((nodes, end)) = self.slide(lc) {
                        let first = nodes[0];
                        pieces.push(Piece {
                            nodes,
                            accel: true,
                            slide: true,
                            given: false,
                        });
                        switches.push(SwitchPoint {
                            lambda: first.l,
                            mu: first.x.sqrt(),
                            kind: SwitchKind::Slide,
                        });
                        match end {
                            SlideEnd::Leave(ll, xl) => {
                                l = ll;
                                x = xl;
                                continue;
                            }
                            SlideEnd::End => return self.finish(pieces, switches, x_end),
                            SlideEnd::Blocked(lb) => after = lb,
                        }
                    }
                    // Find a switching point from which a deceleration backward meets the
                    // profile so far.
                    loop {
                        let Some((ls, xs, kind)) = self.next_switch(after) else {
                            // None left: the final deceleration must meet the profile.
                            return self.finish(pieces, switches, x_end);
                        };
                        let (back, stop) = self.integrate(ls, xs, -1.0, false, Some(&pieces));
                        match stop {
                            Stop::Meets(lm, xm) => {
                                join_deceleration(&mut pieces, &mut switches, back, lm, xm);
                                switches.push(SwitchPoint { lambda: ls, mu: xs.sqrt(), kind });
                                l = ls;
                                x = xs;
                                break;
                            }
                            _ => after = ls,
                        }
                    }
                }
            }
        }
        self.finish(pieces, switches, x_end)
    }

    fn finish(
        &self,
        mut pieces: Vec<Piece>,
        mut switches: Vec<SwitchPoint>,
        x_end: f64,
    ) -> Result<(Vec<Piece>, Vec<SwitchPoint>)> {
        let (back, stop) = self.integrate(1.0, x_end, -1.0, false, Some(&pieces));
        match stop {
            Stop::Meets(lm, xm) => {
                join_deceleration(&mut pieces, &mut switches, back, lm, xm);
                switches.sort_by(|a, b| a.lambda.total_cmp(&b.lambda));
                Ok((pieces, switches))
            }
            Stop::Limit(l) => Err(path_error(
                &self.ctx,
                "lambda",
                format!("{l:.6}"),
                "the final deceleration meets the velocity limit curve and no switching point was found".into(),
            )),
            Stop::Stall(l) => Err(path_error(
                &self.ctx,
                "lambda",
                format!("{l:.6}"),
                "the final deceleration stalls: the end speed cannot be reached".into(),
            )),
            Stop::End => Err(path_error(
                &self.ctx,
                "mu_start",
                "the start",
                "the final deceleration never meets the motion from the start: the start speed is too high to stop in time".into(),
            )),
        }
    }
}

/// Appends a deceleration integrated backward (`back`, descending) that met the profile
/// at (lm, xm): the profile is cut there and the crossing recorded.
fn join_deceleration(
    pieces: &mut Vec<Piece>,
    switches: &mut Vec<SwitchPoint>,
    mut back: Vec<Node>,
    lm: f64,
    xm: f64,
) {
    truncate(pieces, lm);
    back.reverse();
    switches.push(SwitchPoint {
        lambda: lm,
        mu: xm.sqrt(),
        kind: SwitchKind::Crossing,
    });
    pieces.push(Piece {
        nodes: back,
        accel: false,
        slide: false,
        given: false,
    });
}

/// The smallest lambda in [a, b] where `pred` turns true (pred(b) true), by halving.
fn bisect(mut a: f64, mut b: f64, steps: usize, pred: impl Fn(f64) -> bool) -> f64 {
    for _ in 0..steps {
        let m = 0.5 * (a + b);
        if pred(m) {
            b = m;
        } else {
            a = m;
        }
    }
    b
}

/// The smallest point in [a, b] where `eval`'s verdict turns true (false at a, true at b)
/// to within (b - a) 2^-steps, as [`bisect`] finds it, but by the Illinois variant of
/// regula falsi on the continuous value `eval` also returns (positive where true): a few
/// evaluations instead of `steps` where the value is smooth. Where three steps fail to halve
/// the bracket the next one halves it: at most 4 `steps` evaluations.
fn locate(mut a: f64, mut b: f64, steps: usize, eval: impl Fn(f64) -> (bool, f64)) -> f64 {
    let tol = (b - a) * 0.5f64.powi(steps as i32);
    let (mut fa, mut fb) = (eval(a).1, eval(b).1);
    let mut side = 0i8;
    // Bracket widths of the last three steps: a step after three that did not halve it
    // is a halving step.
    let mut widths = [f64::INFINITY; 3];
    for it in 0..4 * steps {
        let w = b - a;
        let mid = 0.5 * (a + b);
        // Done at the tolerance, or where no float lies between the ends.
        if w <= tol || mid <= a || mid >= b {
            break;
        }
        let halve = w > 0.5 * widths[it % 3];
        widths[it % 3] = w;
        let secant = (a * fb - b * fa) / (fb - fa);
        // An infinite value (x_max = inf) gives a NaN secant: halve instead.
        let m = if !halve && fa < 0.0 && fb > 0.0 && secant.is_finite() {
            secant.clamp(a + 0.5 * tol, b - 0.5 * tol)
        } else {
            mid
        };
        let (hit, fm) = eval(m);
        if hit {
            b = m;
            fb = fm;
            if side < 0 {
                fa *= 0.5;
            }
            side = -1;
        } else {
            a = m;
            fa = fm;
            if side > 0 {
                fb *= 0.5;
            }
            side = 1;
        }
    }
    b
}

fn profile_x(pieces: &[Piece], l: f64) -> Option<f64> {
    pieces.iter().rev().find(|p| p.covers(l)).map(|p| p.x(l))
}

/// Slope dx/dlambda of the cubic Hermite on [a, b] at `l`.
fn hermite_slope(a: &Node, b: &Node, l: f64) -> f64 {
    let h = b.l - a.l;
    if h <= 0.0 {
        return a.s;
    }
    let t = (l - a.l) / h;
    let t2 = t * t;
    ((6.0 * t2 - 6.0 * t) * a.x + (-6.0 * t2 + 6.0 * t) * b.x) / h
        + (3.0 * t2 - 4.0 * t + 1.0) * a.s
        + (3.0 * t2 - 2.0 * t) * b.s
}

/// Cuts the profile at `l`: pieces that start beyond are dropped, the last one ends at `l`.
fn truncate(pieces: &mut Vec<Piece>, l: f64) {
    while pieces.len() > 1 && pieces.last().is_some_and(|p| p.nodes[0].l >= l) {
        pieces.pop();
    }
    if let Some(p) = pieces.last_mut() {
        let n = &p.nodes;
        let k = n.partition_point(|v| v.l <= l).clamp(1, n.len() - 1) - 1;
        let (a, b) = (n[k], n[k + 1]);
        let end = Node {
            l,
            x: hermite(&a, &b, l),
            s: hermite_slope(&a, &b, l),
        };
        p.nodes.truncate(k + 1);
        if (p.nodes[k].l - l).abs() < 1e-15 {
            p.nodes.pop();
        }
        p.nodes.push(end);
    }
}

/// 3-point Gauss-Legendre on [0, 1] (exact for degree 5).
const GL: [(f64, f64); 3] = [
    (0.112_701_665_379_258_3, 5.0 / 18.0),
    (0.5, 8.0 / 18.0),
    (0.887_298_334_620_741_7, 5.0 / 18.0),
];

/// Quadrature points (lambda, weight) for integral of g dlambda / sqrt(x) over [a, b]
/// where x may vanish at an end: substitution lambda = a + (b - a) s^2 (or from b),
/// which removes the 1/sqrt singularity of a motion from or to rest.
fn quad_points(a: f64, b: f64, zero_at_a: bool, zero_at_b: bool) -> [(f64, f64); 3] {
    let h = b - a;
    GL.map(|(s, w)| {
        if zero_at_a {
            (a + h * s * s, w * 2.0 * h * s)
        } else if zero_at_b {
            (b - h * s * s, w * 2.0 * h * s)
        } else {
            (a + h * s, w * h)
        }
    })
}

/// Solves the path-constrained time-optimal motion: passes at `grid`, doubling it until
/// T changes by at most `opts.tol` or `opts.max_refinements` doublings ran; the last pass
/// either way, with [`PhaseSolution::converged`] saying which. Callers that seed or
/// bound (search, optimal) may use an unconverged pass; `toparm path` refuses it.
pub fn solve<const N: usize>(
    chain: &Chain<N>,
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

fn solve_at<const N: usize>(
    chain: &Chain<N>,
    path: &dyn JointPath<N>,
    opts: &PhaseOptions,
    grid: usize,
    ctx: &str,
) -> Result<PhaseSolution> {
    let breaks = path.breaks();
    let mut nodes: Vec<f64> = (0..=grid).map(|k| k as f64 / grid as f64).collect();
    nodes.extend(breaks.iter().copied());
    nodes.sort_by(f64::total_cmp);
    nodes.dedup_by(|a, b| (*a - *b).abs() < 1e-13);
    // Zero-inertia points become nodes too: the limit curve has a narrow dip there that
    // a curve could otherwise cross between two nodes unnoticed.
    let Buffers {
        mut cr,
        mut scratch,
        mut br,
        mut bm,
    } = Buffers::<N>::take();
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
    if !zeros.is_empty() {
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
        let (mut merged, mut mc) = (Vec::with_capacity(nodes.len() + extra.len()), scratch);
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
        nodes = merged;
        scratch = std::mem::replace(&mut cr, mc);
        scratch.clear();
    }
    let umax = chain.umax;
    // The left-hand limits at the breaks (elsewhere the right-hand values serve).
    let mut left_at = vec![NO_LEFT; nodes.len()];
    let mut lefts: Vec<(Coeffs<N>, Bounds<N>)> = Vec::new();
    for (k, &l) in nodes.iter().enumerate() {
        if breaks.contains(&l) {
            left_at[k] = lefts.len();
            let c = coeffs(chain, &path.eval_left(l));
            lefts.push((c, Bounds::new(&c, &umax)));
        }
    }
    let cl = |k: usize| lefts.get(left_at[k]).map_or(&cr[k], |p| &p.0);
    // Each interval's smooth stretch, its first and last node: stretches end at the
    // path's knots (a node there, or the interval across one, which has none).
    let knots = path.knots();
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
    bm.extend((0..last).map(|k| {
        let c = (!across[k])
            .then(|| midpoint_coeffs(&nodes, &cr, cl(stretch[k].1), stretch[k], k))
            .flatten()
            .unwrap_or_else(|| coeffs(chain, &path.eval(0.5 * (nodes[k] + nodes[k + 1]))));
        Bounds::new(&c, &umax)
    }));
    br.extend(cr.iter().map(|c| Bounds::new(c, &umax)));
    // The limit curve on the nodes (one x_max per node and side), and where even rest is
    // infeasible.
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
        match c.x_max(&umax) {
            Some(x) => {
                limit.push((l, x.sqrt()));
                xm.push(if breaks.contains(&l) {
                    x.min(cl(k).x_max(&umax).unwrap_or(0.0))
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
        frictionless: chain.friction.iter().all(|&f| f == 0.0),
        xm,
        bisections: opts.bisections.max(1),
    };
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
    let (pieces, switches, method) = match sv.pass(x0, x1) {
        Ok((p, sw)) => (p, sw, Method::SwitchingPoints),
        Err(Error::Invalid { reason, .. }) if reason.contains("no switching point was found") => {
            let (p, sw) = sv.reachability(x0, x1)?;
            (p, sw, Method::Reachability)
        }
        Err(e) => return Err(e),
    };
    // T: per interval of each piece, Gauss-Legendre on the cubic Hermite of x, with
    // the square-root substitution at a rest end. Saturation at the nodes, weighted by
    // time.
    let mut samples: Vec<(f64, f64, f64)> = Vec::new();
    let mut time = 0.0;
    let mut sat_time = 0.0;
    let mut junctions = Vec::new();
    let mut cursor = 0usize;
    for (k, p) in pieces.iter().enumerate() {
        // The fallback's stages join without a switch: no cut in the schedule there.
        if k > 0 && !(p.given && pieces[k - 1].given) {
            junctions.push(time);
        }
        for w in p.nodes.windows(2) {
            let (a, b) = (w[0], w[1]);
            if b.l <= a.l {
                continue;
            }
            samples.push((a.l, a.x.max(0.0).sqrt(), time));
            // The grid node at n.l, if any: pieces run node to node, so look next to the
            // last one found before searching.
            let mut node_at = |l: f64| -> Option<usize> {
                for k in [cursor, cursor + 1] {
                    if sv.nodes.get(k) == Some(&l) {
                        cursor = k;
                        return Some(k);
                    }
                }
                let k = sv.nodes.binary_search_by(|v| v.total_cmp(&l)).ok()?;
                cursor = k;
                Some(k)
            };
            let ka = node_at(a.l);
            // The cubic Hermite of x, not clipped to the limit curve between the nodes:
            // clipping it at the quadrature points changed T by at most 4.4e-13 s at grid
            // 250 and 2.7e-14 s at 1000 on the shipped 2-, 3- and 6-link paths (whose T
            // changes by 1e-7 from grid 1000 to 16000), and by 5.4e-9 T at most on the
            // random paths of tests/phase.rs, for a fifth of a pass's time.
            let dt: f64 = quad_points(a.l, b.l, a.x <= TINY, b.x <= TINY && a.x > TINY)
                .iter()
                .map(|(l, wt)| wt / hermite(&a, &b, *l).max(0.0).sqrt())
                .sum();
            time += dt;
            let c = match ka {
                Some(k) => sv.cr[k],
                None => sv.co(a.l, false),
            };
            let mu = a.x.max(0.0).sqrt();
            let (lo, hi) = c.accel_bounds(&chain.umax, mu);
            let a = if p.given {
                0.5 * a.s
            } else if p.slide {
                0.5 * (lo + hi)
            } else if p.accel {
                hi
            } else {
                lo
            };
            let u = c.torque(a, mu);
            if (0..N).any(|i| u[i].abs() >= chain.umax[i] * (1.0 - 1e-6)) {
                sat_time += dt;
            }
        }
    }
    if let Some(n) = pieces.last().and_then(|p| p.nodes.last()) {
        samples.push((n.l, n.x.max(0.0).sqrt(), time));
    }
    if !time.is_finite() {
        return Err(path_error(
            ctx,
            "profile",
            time,
            "the motion does not reach the end (zero speed inside the path)".into(),
        ));
    }
    let t = [f64::NAN, f64::NAN, f64::NAN, time];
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
        profile: samples,
        junctions,
        bounds: t,
        pieces,
        method,
    };
    sol.saturated_fraction = sat_time / sol.t_final;
    Buffers {
        cr: sv.cr,
        scratch,
        br: sv.br,
        bm: sv.bm,
    }
    .give();
    Ok(sol)
}

/// The per-node coefficient vectors of a pass, kept for the next one on the same thread:
/// at grid 1000 on 6 joints they take about 1 MB, and fresh pages on every pass (glibc
/// returns the freed top of the heap) cost a fifth of its time in page faults.
#[derive(Default)]
struct Buffers<const N: usize> {
    cr: Vec<Coeffs<N>>,
    scratch: Vec<Coeffs<N>>,
    br: Vec<Bounds<N>>,
    bm: Vec<Bounds<N>>,
}

thread_local! {
    /// One [`Buffers`] per joint count (as `Any`, since a thread local is not generic).
    static BUFFERS: std::cell::RefCell<Vec<Box<dyn std::any::Any>>> =
        const { std::cell::RefCell::new(Vec::new()) };
}

impl<const N: usize> Buffers<N> {
    /// This thread's buffers for N joints (empty), or new ones.
    fn take() -> Self {
        let kept = BUFFERS.with(|b| {
            let mut b = b.borrow_mut();
            let i = b.iter().position(|x| x.as_ref().is::<Self>())?;
            b.swap_remove(i).downcast::<Self>().ok()
        });
        kept.map(|b| *b).unwrap_or_default()
    }
    /// Keeps the buffers' memory for the next [`Buffers::take`].
    fn give(mut self) {
        self.cr.clear();
        self.scratch.clear();
        self.br.clear();
        self.bm.clear();
        BUFFERS.with(|b| b.borrow_mut().push(Box::new(self)));
    }
}

/// Relative tolerance of the tangency function for following the limit curve.
const SLIDE_REL: f64 = 1e-2;

/// How a slide along the limit curve ends.
enum SlideEnd {
    /// The curve rises faster than the motion can follow: leave it, accelerating.
    Leave(f64, f64),
    /// The curve would force the motion above it: a switching point lies beyond.
    Blocked(f64),
    /// At the end of the path.
    End,
}

/// The coefficients at the midpoint of interval k (nodes k, k + 1) for its RK4 step,
/// interpolated by the cubic through the four nearest nodes of its smooth stretch (nodes
/// `lo..=hi`, bounded by the path's knots and ends; `cl_hi` is node hi's left-hand
/// limit): the interpolation error, O(h^4) where the path is smooth, is of the order of
/// RK4's own local error where a spline knot kinks the coefficients (O(h^2) or O(h^3)
/// there, as the step across it). `None` in a stretch of fewer than four nodes.
fn midpoint_coeffs<const N: usize>(
    nodes: &[f64],
    cr: &[Coeffs<N>],
    cl_hi: &Coeffs<N>,
    (lo, hi): (usize, usize),
    k: usize,
) -> Option<Coeffs<N>> {
    if hi - lo < 3 {
        return None;
    }
    let start = k.saturating_sub(1).clamp(lo, hi - 3);
    let x = 0.5 * (nodes[k] + nodes[k + 1]);
    let at: [usize; 4] = std::array::from_fn(|i| start + i);
    let w: [f64; 4] = std::array::from_fn(|i| {
        let xi = nodes[at[i]];
        at.iter()
            .filter(|&&j| j != at[i])
            .map(|&j| (x - nodes[j]) / (xi - nodes[j]))
            .product()
    });
    let mut c = Coeffs {
        m: [0.0; N],
        q: [0.0; N],
        r: [0.0; N],
        s: [0.0; N],
    };
    for (i, &wi) in w.iter().enumerate() {
        let v = if at[i] == hi { cl_hi } else { &cr[at[i]] };
        for j in 0..N {
            c.m[j] += wi * v.m[j];
            c.q[j] += wi * v.q[j];
            c.r[j] += wi * v.r[j];
            c.s[j] += wi * v.s[j];
        }
    }
    Some(c)
}

/// `left_at` of a node without its own left-hand limits.
const NO_LEFT: usize = usize::MAX;

/// Extra nodes on each side of a zero-inertia point (at h / 2, h / 4, ...).
const ZERO_INERTIA_NODES: usize = 12;

/// A tangent switching point may sit this far below the limit curve at most (fraction of
/// x_max), where the feasibility check fails right at the curve by round-off.
const TANGENT_DROP: f64 = 0.5;

/// Bisection steps for events and switching points: 2^-46 of a grid step.
pub const BISECTIONS: usize = 46;

/// x below this counts as rest (1/s^2).
const TINY: f64 = 1e-14;

/// The four lower bounds of the global search for the solved path, computed with one
/// quadrature so that t1 <= t2 <= t3 <= t4 holds exactly, not only in theory:
/// t1 = L / V_max (joint-space length over the largest joint-space speed on the limit
/// curve), t2 = integral of dlambda / mu_max, t3 = accelerate from rest, follow the limit
/// curve, decelerate to rest, t4 = the exact optimum (s).
pub fn lower_bounds<const N: usize>(
    chain: &Chain<N>,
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
                let xm = coeffs(chain, &d).x_max(&chain.umax).unwrap_or(0.0);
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
    fn at_time<const N: usize>(
        &self,
        chain: &Chain<N>,
        path: &dyn JointPath<N>,
        t: f64,
    ) -> (f64, f64, Option<bool>, Option<f64>) {
        // The profile clipped to the limit curve, as T counts it.
        let xc = |a: &Node, b: &Node, v: f64| {
            let x = hermite(a, b, v).max(0.0);
            x.min(coeffs(chain, &path.eval(v)).x_max(&chain.umax).unwrap_or(x))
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
        chain: &Chain<N>,
        path: &dyn JointPath<N>,
        t: f64,
    ) -> [f64; N] {
        let (l, mu, accel, given) = self.at_time(chain, path, t.clamp(0.0, self.t_final));
        let c = coeffs(chain, &path.eval(l));
        let (lo, hi) = c.accel_bounds(&chain.umax, mu);
        // On the limit curve (where the profile was clipped) the one acceleration left.
        let a = match (given, accel) {
            _ if lo >= hi => 0.5 * (lo + hi),
            (Some(a), _) => a.clamp(lo, hi),
            (None, Some(true)) => hi,
            (None, Some(false)) => lo,
            (None, None) => 0.5 * (lo + hi),
        };
        let u = c.torque(a, mu);
        std::array::from_fn(|i| u[i].clamp(-chain.umax[i], chain.umax[i]))
    }

    /// The torques as a piecewise-constant schedule with arcs of at most `dt` (s), each
    /// at its midpoint's torque.
    pub fn schedule<const N: usize>(
        &self,
        chain: &Chain<N>,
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
        Schedule::new(arcs, &chain.umax)
    }

    /// lambda at each profile sample with its mu and t (s).
    pub fn samples(&self) -> &[(f64, f64, f64)] {
        &self.profile
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::model::ArmSpec;
    use crate::base::path::Line;

    #[test]
    fn coefficients_reproduce_the_inverse_dynamics() {
        let chain = ArmSpec::geering().chain::<2>().unwrap();
        let p = crate::base::path::CubicSpline::new(
            vec![[0.0, 0.0], [0.5, -1.0], [0.76, -6.0]],
            "test",
        )
        .unwrap();
        for &l in &[0.1, 0.5, 0.9] {
            let d = p.eval(l);
            let c = coeffs(&chain, &d);
            let (mu, a) = (1.7, -0.3);
            let qd: [f64; 2] = std::array::from_fn(|i| d[1][i] * mu);
            let qdd: [f64; 2] = std::array::from_fn(|i| d[1][i] * a + d[2][i] * mu * mu);
            let u = chain.inverse(&d[0], &qd, &qdd);
            let v = c.torque(a, mu);
            for i in 0..2 {
                assert!(
                    (u[i] - v[i]).abs() < 1e-12 * (1.0 + u[i].abs()),
                    "{u:?} {v:?}"
                );
            }
        }
        let _ = Line::new([0.0, 0.0], [1.0, 1.0]).unwrap();
    }

    /// x_max against an independent scan: mu feasible where the bounds on mu' meet
    /// (accel_bounds' lo <= hi), the first infeasible mu found by stepping and halving.
    fn scanned_x_max<const N: usize>(c: &Coeffs<N>, umax: &[f64; N]) -> Option<f64> {
        let ok = |mu: f64| {
            let (lo, hi) = c.accel_bounds(umax, mu);
            lo <= hi + 1e-9 * (lo.abs() + hi.abs() + 1.0)
        };
        if !ok(0.0) {
            return None;
        }
        let (mut a, mut step) = (0.0, 1e-3);
        while ok(a + step) {
            a += step;
            step *= 1.05;
            if a > 1e6 {
                return Some(f64::INFINITY);
            }
        }
        let mut b = a + step;
        for _ in 0..80 {
            let m = 0.5 * (a + b);
            if ok(m) {
                a = m;
            } else {
                b = m;
            }
        }
        Some(a * a)
    }

    fn x_max_matches_a_scan<const N: usize>(seed: u64) -> usize {
        let mut state = seed;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        let umax = [1.0; N];
        let mut compared = 0;
        for _ in 0..2000 {
            let c = Coeffs::<N> {
                m: std::array::from_fn(|_| rnd()),
                q: std::array::from_fn(|_| rnd()),
                r: std::array::from_fn(|_| 0.3 * rnd()),
                s: std::array::from_fn(|_| 0.5 * rnd()),
            };
            let (x, y) = (c.x_max(&umax), scanned_x_max(&c, &umax));
            match (x, y) {
                (None, None) => {}
                (Some(x), Some(y)) if x.is_infinite() || y.is_infinite() => {
                    assert_eq!(x.is_infinite(), y.is_infinite(), "{c:?}: {x} vs {y}");
                }
                (Some(x), Some(y)) => {
                    // Measured: at most 2.2e-7 relative in mu over the 6000 draws (the
                    // scan's 1e-9 slack on the bounds); allowed 1e-6.
                    assert!(
                        (x.sqrt() - y.sqrt()).abs() <= 1e-6 * (1.0 + y.sqrt()),
                        "{c:?}: x_max {x} vs scan {y}"
                    );
                    compared += 1;
                }
                _ => panic!("{c:?}: x_max {x:?} vs scan {y:?}"),
            }
        }
        compared
    }

    #[test]
    fn the_velocity_limit_agrees_with_a_scan_of_the_bounds_on_random_coefficients() {
        assert!(x_max_matches_a_scan::<2>(1) > 500);
        assert!(x_max_matches_a_scan::<3>(2) > 500);
        assert!(x_max_matches_a_scan::<6>(3) > 200);
    }

    #[test]
    fn locate_finds_what_halving_finds_in_fewer_evaluations() {
        let count = std::cell::Cell::new(0);
        let f = |x: f64| {
            count.set(count.get() + 1);
            let v = (x - 0.3).powi(3) + 0.1 * (x - 0.3);
            (v > 0.0, v)
        };
        let z = locate(0.0, 1.0, BISECTIONS, f);
        let halved = bisect(0.0, 1.0, BISECTIONS, |x| f(x).0);
        assert!(f(z).0 && (z - halved).abs() < 1e-13, "{z} vs {halved}");
        count.set(0);
        locate(0.0, 1.0, BISECTIONS, f);
        assert!(count.get() < 20, "{} evaluations", count.get());
        // An infinite value halves: still a point where the verdict holds.
        let g = |x: f64| (x >= 0.7, if x >= 0.7 { f64::INFINITY } else { -1.0 });
        let z = locate(0.0, 1.0, BISECTIONS, g);
        assert!(z >= 0.7 && z - 0.7 < 1e-12, "{z}");
    }

    #[test]
    fn the_frictionless_velocity_limit_is_the_general_one_to_the_last_bit() {
        // Random coefficients of 6 joints, signed zeros for R: x_max's shortcut without
        // friction must return the general method's value exactly (the type-3 path's
        // switch search in tests/phase.rs turns on its last bits).
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut uniform = || rng.gen_range(-1.0..1.0);
        let umax = [30.0, 18.0, 10.0, 5.0, 2.5, 1.0];
        let mut finite = 0;
        for _ in 0..2000 {
            let c = Coeffs::<6> {
                m: std::array::from_fn(|_| uniform()),
                q: std::array::from_fn(|_| 3.0 * uniform()),
                r: std::array::from_fn(|_| if uniform() < 0.0 { -0.0 } else { 0.0 }),
                s: std::array::from_fn(|_| 0.5 * uniform()),
            };
            let (fast, general) = (c.x_max_frictionless(&umax), c.x_max_general(&umax));
            assert_eq!(
                fast.map(f64::to_bits),
                general.map(f64::to_bits),
                "{c:?}: {fast:?} vs {general:?}"
            );
            finite += usize::from(general.is_some_and(|x| x.is_finite() && x > 0.0));
        }
        assert!(finite > 100, "{finite} finite limits");
    }

    /// `converged` says whether the last doubling changed T by at most tol: the paper's
    /// line converges to 1e-6 s in one doubling (`toparm path` on
    /// scenarios/paths/line_0.76_-2pi.csv: |T(2000) - T(1000)| = 1.7e-7 s); one doubling
    /// cannot reach 1e-14 s.
    #[test]
    fn solve_reports_whether_it_converged() {
        let chain = ArmSpec::geering().chain::<2>().unwrap();
        let line = Line::new([0.0, 0.0], [0.76, -std::f64::consts::TAU]).unwrap();
        let ok = solve(&chain, &line, &PhaseOptions::default()).unwrap();
        assert!(
            ok.converged && ok.t_change <= ok.tol,
            "{:?}",
            ok.convergence
        );
        let opts = PhaseOptions {
            tol: 1e-14,
            max_refinements: 1,
            ..Default::default()
        };
        let short = solve(&chain, &line, &opts).unwrap();
        assert_eq!(short.convergence.len(), 2);
        assert!(
            !short.converged && short.t_change > 1e-14,
            "{}",
            short.t_change
        );
        let one = PhaseOptions {
            tol: f64::INFINITY,
            max_refinements: 0,
            ..Default::default()
        };
        assert!(
            solve(&chain, &line, &one).unwrap().converged,
            "one pass asked"
        );
    }
}
