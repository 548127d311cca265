//! The path's torque coefficients (eq. 3.6) and the acceleration bounds they give: the
//! velocity limit curve x_max(lambda) and the feasible range of mu' at each point.

use crate::base::dynamics::Dynamics;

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
pub fn coeffs<const N: usize>(chain: &impl Dynamics<N>, d: &[[f64; N]; 3]) -> Coeffs<N> {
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
    pub(super) fn conditions(&self, umax: &[f64; N], g: &mut [[f64; 3]; MAX_CONDITIONS]) -> usize {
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
    pub(super) fn x_max_general(&self, umax: &[f64; N]) -> Option<f64> {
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
pub(super) struct Bounds<const N: usize> {
    pub(super) u: [f64; N],
    pub(super) q: [f64; N],
    pub(super) r: [f64; N],
    pub(super) s: [f64; N],
}

impl<const N: usize> Bounds<N> {
    pub(super) fn new(c: &Coeffs<N>, umax: &[f64; N]) -> Self {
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
    pub(super) fn accel(&self, mu: f64) -> (f64, f64) {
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
    pub(super) fn accel_frictionless(&self, x: f64) -> (f64, f64) {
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
    pub(super) fn x_max_frictionless(&self, umax: &[f64; N]) -> Option<f64> {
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
pub(super) const MAX_CONDITIONS: usize = 30;

/// Real roots of a mu^2 + b mu + c (stable formulas): the roots and how many.
pub(super) fn quadratic_roots(a: f64, b: f64, c: f64) -> ([f64; 2], usize) {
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
