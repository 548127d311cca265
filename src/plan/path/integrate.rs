//! The phase-plane integration: maximum acceleration and deceleration curves in
//! x = mu^2 (RK4 in lambda), the switching points on the velocity limit curve, and the
//! profile that these curves bound.

use super::limits::{coeffs, Bounds, Coeffs};
use super::path_error;
use super::solution::{SwitchKind, SwitchPoint};
use crate::base::dynamics::Dynamics;
use crate::base::path::JointPath;
use crate::error::Result;

/// One node of an integrated curve: lambda, x = mu^2, dx/dlambda.
#[derive(Clone, Copy, Debug)]
pub(super) struct Node {
    pub(super) l: f64,
    pub(super) x: f64,
    pub(super) s: f64,
}

/// A maximum-acceleration (`accel`) or maximum-deceleration piece, nodes ascending.
#[derive(Clone, Debug)]
pub(super) struct Piece {
    pub(super) nodes: Vec<Node>,
    pub(super) accel: bool,
    /// On the limit curve itself, where it is an admissible trajectory.
    pub(super) slide: bool,
    /// The acceleration is the profile's own slope (the reachability fallback's stages),
    /// not a bound.
    pub(super) given: bool,
}

impl Piece {
    pub(super) fn covers(&self, l: f64) -> bool {
        let (a, b) = (self.nodes[0].l, self.nodes[self.nodes.len() - 1].l);
        l >= a && l <= b
    }
    /// Cubic Hermite of x at `l` inside the piece.
    pub(super) fn x(&self, l: f64) -> f64 {
        let n = &self.nodes;
        let k = n.partition_point(|v| v.l <= l).clamp(1, n.len() - 1) - 1;
        hermite(&n[k], &n[k + 1], l)
    }
}

pub(super) fn hermite(a: &Node, b: &Node, l: f64) -> f64 {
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

pub(super) struct Solver<'a, M, const N: usize> {
    pub(super) chain: &'a M,
    pub(super) path: &'a dyn JointPath<N>,
    pub(super) umax: [f64; N],
    pub(super) nodes: Vec<f64>,
    pub(super) breaks: Vec<f64>,
    pub(super) ctx: String,
    /// Coefficients at the nodes (right-hand limits); x_max at the nodes (the smaller
    /// side at a break).
    pub(super) cr: Vec<Coeffs<N>>,
    /// Per node, the index of its left-hand limits in `lefts` ([`NO_LEFT`] but at breaks).
    pub(super) left_at: Vec<usize>,
    pub(super) lefts: Vec<(Coeffs<N>, Bounds<N>)>,
    /// The coefficients divided through by M (right at the nodes, midpoints), for the
    /// integration.
    pub(super) br: Vec<Bounds<N>>,
    pub(super) bm: Vec<Bounds<N>>,
    /// No joint has friction: the bounds on mu' depend on mu^2 alone.
    pub(super) frictionless: bool,
    pub(super) xm: Vec<f64>,
    pub(super) bisections: usize,
}

/// Outcome of one integrated curve.
pub(super) enum Stop {
    End,
    Limit(f64),
    Stall(f64),
    Meets(f64, f64),
}

impl<'a, M: Dynamics<N>, const N: usize> Solver<'a, M, N> {
    /// The coefficients at node k, left-hand limit.
    pub(super) fn cl(&self, k: usize) -> &Coeffs<N> {
        self.lefts
            .get(self.left_at[k])
            .map_or(&self.cr[k], |p| &p.0)
    }
    pub(super) fn bl(&self, k: usize) -> &Bounds<N> {
        self.lefts
            .get(self.left_at[k])
            .map_or(&self.br[k], |p| &p.1)
    }
    pub(super) fn co(&self, l: f64, left: bool) -> Coeffs<N> {
        let d = if left {
            self.path.eval_left(l)
        } else {
            self.path.eval(l)
        };
        coeffs(self.chain, &d)
    }
    pub(super) fn xmax(&self, l: f64) -> f64 {
        let a = self.co(l, false).x_max(&self.umax).unwrap_or(0.0);
        if self.breaks.contains(&l) {
            a.min(self.co(l, true).x_max(&self.umax).unwrap_or(0.0))
        } else {
            a
        }
    }
    /// dx/dlambda = 2 mu' at (l, x); `left`: the left-hand limit of the path at a break.
    pub(super) fn slope(&self, l: f64, x: f64, accel: bool, left: bool) -> f64 {
        let (lo, hi) = self.co(l, left).accel_bounds(&self.umax, x.max(0.0).sqrt());
        2.0 * if accel { hi } else { lo }
    }
    pub(super) fn slope_c(&self, c: &Bounds<N>, x: f64, accel: bool) -> f64 {
        let (lo, hi) = if self.frictionless {
            c.accel_frictionless(x.max(0.0))
        } else {
            c.accel(x.max(0.0).sqrt())
        };
        2.0 * if accel { hi } else { lo }
    }
    /// One RK4 step over the whole interval k (nodes k..k+1), forward or backward, with
    /// the cached coefficients.
    pub(super) fn rk4_interval(&self, k: usize, forward: bool, x: f64, accel: bool) -> (f64, f64) {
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
    pub(super) fn rk4(&self, l: f64, x: f64, h: f64, accel: bool) -> (f64, f64) {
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
    pub(super) fn integrate(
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
    pub(super) fn reachability(
        &self,
        x_start: f64,
        x_end: f64,
    ) -> Result<(Vec<Piece>, Vec<SwitchPoint>)> {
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
    pub(super) fn can_switch_at(&self, l: f64, x: f64, d: f64) -> bool {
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
    pub(super) fn tangency(&self, l: f64) -> f64 {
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
    pub(super) fn tangency_at_node(&self, k: usize) -> f64 {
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
    pub(super) fn slide_tol(&self, a: f64) -> f64 {
        SLIDE_REL * (a.abs() + 1e-3)
    }

    /// Follows the limit curve from `lc` while its tangency function stays within the
    /// tolerance: the nodes on the curve and how the slide ends.
    pub(super) fn slide(&self, lc: f64) -> Option<(Vec<Node>, SlideEnd)> {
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
    pub(super) fn next_switch(&self, after: f64) -> Option<(f64, f64, SwitchKind)> {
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
    pub(super) fn pass(&self, x_start: f64, x_end: f64) -> Result<(Vec<Piece>, Vec<SwitchPoint>)> {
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

    pub(super) fn finish(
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
pub(super) fn join_deceleration(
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
pub(super) fn bisect(mut a: f64, mut b: f64, steps: usize, pred: impl Fn(f64) -> bool) -> f64 {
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
pub(super) fn locate(
    mut a: f64,
    mut b: f64,
    steps: usize,
    eval: impl Fn(f64) -> (bool, f64),
) -> f64 {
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

pub(super) fn profile_x(pieces: &[Piece], l: f64) -> Option<f64> {
    pieces.iter().rev().find(|p| p.covers(l)).map(|p| p.x(l))
}

/// Slope dx/dlambda of the cubic Hermite on [a, b] at `l`.
pub(super) fn hermite_slope(a: &Node, b: &Node, l: f64) -> f64 {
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
pub(super) fn truncate(pieces: &mut Vec<Piece>, l: f64) {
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

/// Relative tolerance of the tangency function for following the limit curve.
pub(super) const SLIDE_REL: f64 = 1e-2;

/// How a slide along the limit curve ends.
pub(super) enum SlideEnd {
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
pub(super) fn midpoint_coeffs<const N: usize>(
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
pub(super) const NO_LEFT: usize = usize::MAX;

/// Extra nodes on each side of a zero-inertia point (at h / 2, h / 4, ...).
pub(super) const ZERO_INERTIA_NODES: usize = 12;

/// A tangent switching point may sit this far below the limit curve at most (fraction of
/// x_max), where the feasibility check fails right at the curve by round-off.
pub(super) const TANGENT_DROP: f64 = 0.5;

/// Bisection steps for events and switching points: 2^-46 of a grid step.
pub const BISECTIONS: usize = 46;

/// x below this counts as rest (1/s^2).
pub(super) const TINY: f64 = 1e-14;
