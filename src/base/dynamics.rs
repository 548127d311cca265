//! The robot behind a trait: what the planners, the reference engine and the checks ask
//! of an arm model with `N` joints.
//!
//! The equation of motion is `M(q) q'' + b(q, q') = u`, with the bias forces
//! `b = C(q, q') q' + F(q') + G(q)`: Coriolis and centrifugal terms (quadratic in q'),
//! joint friction and the torques that hold the arm against gravity. Angles are in rad,
//! rates in rad/s, accelerations in rad/s^2, torques in N m, M in kg m^2, lengths in m.
//! [`Chain`](crate::base::model::Chain), the planar closed form, is the first
//! implementation and overrides every default with its own fast form; a model needs only
//! the required methods to run every planner that takes `impl Dynamics<N>`.

use crate::base::dual::{Dual, Real};

/// Partial derivatives a default Jacobian seeds by forward-mode AD: q, q' and u of up to
/// six joints ([`MAX_LINKS`](crate::base::model::MAX_LINKS)).
const AD_SEEDS: usize = 18;

/// An arm model with `N` joints: its limits, its dynamics and its collision geometry.
pub trait Dynamics<const N: usize>: Sync {
    /// |u| limit per joint (N m).
    fn torque_limits(&self) -> [f64; N];

    /// Joint position limits [min, max] per joint (rad); infinite where there are none.
    fn position_limits(&self) -> [[f64; 2]; N];

    /// The joint-space mass matrix M(q) (kg m^2), symmetric positive definite.
    fn mass_matrix(&self, q: &[f64; N]) -> [[f64; N]; N];

    /// Forward dynamics: q'' = M^-1 (u - b(q, q')) (rad/s^2) for torques `u` (N m), in any
    /// [`Real`], so that dual numbers give exact derivatives.
    fn accel<T: Real>(&self, q: &[T; N], qd: &[T; N], u: &[T; N]) -> [T; N];

    /// Joint friction torques F(q') (N m), the part of the bias that opposes motion.
    /// The path coefficients ([`Dynamics::path_coeffs`]) assume it linear in q'.
    fn friction(&self, qd: &[f64; N]) -> [f64; N];

    /// Whether friction is zero at every rate (planners may then skip it).
    fn frictionless(&self) -> bool {
        false
    }

    /// Inverse dynamics: u = M(q) q'' + b(q, q') (N m).
    fn inverse(&self, q: &[f64; N], qd: &[f64; N], qdd: &[f64; N]) -> [f64; N] {
        let m = self.mass_matrix(q);
        let b = self.bias(q, qd);
        std::array::from_fn(|i| (0..N).map(|j| m[i][j] * qdd[j]).sum::<f64>() + b[i])
    }

    /// The bias forces b(q, q') = C(q, q') q' + F(q') + G(q) (N m): the torques that
    /// hold q'' = 0.
    fn bias(&self, q: &[f64; N], qd: &[f64; N]) -> [f64; N] {
        let a = self.accel(q, qd, &[0.0; N]);
        let m = self.mass_matrix(q);
        // M q''(u = 0) + b = 0.
        std::array::from_fn(|i| -(0..N).map(|j| m[i][j] * a[j]).sum::<f64>())
    }

    /// The gravity torques G(q) (N m): the torques that hold the arm at rest at `q`.
    fn gravity(&self, q: &[f64; N]) -> [f64; N] {
        let zero = [0.0; N];
        let b = self.bias(q, &zero);
        let f = self.friction(&zero);
        std::array::from_fn(|i| b[i] - f[i])
    }

    /// The along-path coefficients of u = M mu' + Q mu^2 + R mu + S at the path point
    /// q = f, with q' = f' mu and q'' = f' mu' + f'' mu^2 (the paper's eq. 3.6):
    /// [M, Q, R, S] per joint (M and Q in N m s^2, R in N m s, S in N m; lambda has no
    /// unit, mu is in 1/s). By default M = M(f) f', R = F(f'), S = G(f) and
    /// Q = u(f, f', f'') - R - S, which holds where friction is linear in q'.
    fn path_coeffs(&self, f: &[f64; N], fd: &[f64; N], fdd: &[f64; N]) -> [[f64; N]; 4] {
        let m = self.mass_matrix(f);
        let r = self.friction(fd);
        let s = self.gravity(f);
        let u = self.inverse(f, fd, fdd);
        [
            std::array::from_fn(|i| (0..N).map(|j| m[i][j] * fd[j]).sum()),
            std::array::from_fn(|i| u[i] - r[i] - s[i]),
            r,
            s,
        ]
    }

    /// The inverse mass matrix M^-1(q) (1 / (kg m^2)).
    fn mass_matrix_inverse(&self, q: &[f64; N]) -> [[f64; N]; N] {
        inverse_spd(self.mass_matrix(q))
    }

    /// q'' and its Jacobians with respect to q, q' and (with `with_u`; zeros without) u.
    /// By default forward-mode AD of [`Dynamics::accel`].
    fn accel_jacobians(
        &self,
        q: &[f64; N],
        qd: &[f64; N],
        u: &[f64; N],
        with_u: bool,
    ) -> AccelJacobians<N> {
        assert!(3 * N <= AD_SEEDS, "AD Jacobians of at most 6 joints");
        let qv: [Dual<AD_SEEDS>; N] = std::array::from_fn(|i| Dual::var(q[i], i));
        let qdv: [Dual<AD_SEEDS>; N] = std::array::from_fn(|i| Dual::var(qd[i], N + i));
        let uv: [Dual<AD_SEEDS>; N] = std::array::from_fn(|i| {
            if with_u {
                Dual::var(u[i], 2 * N + i)
            } else {
                Dual::cst(u[i])
            }
        });
        let a = self.accel(&qv, &qdv, &uv);
        let part = |o: usize| std::array::from_fn(|i| std::array::from_fn(|j| a[i].d[o + j]));
        (
            std::array::from_fn(|i| a[i].v),
            part(0),
            part(N),
            part(2 * N),
        )
    }

    /// Joint positions in the plane (m): the base, each joint after it and the tip, last.
    /// Link `i`'s capsule runs from point `i` to point `i + 1`.
    fn joint_positions(&self, q: &[f64; N]) -> Vec<[f64; 2]> {
        self.joint_positions_real(q)
    }

    /// [`Dynamics::joint_positions`] in any [`Real`] (for derivatives of the geometry).
    fn joint_positions_real<T: Real>(&self, q: &[T; N]) -> Vec<[T; 2]>;

    /// Joint axis to the next joint axis (or the tip) per link (m): the length of each
    /// link's capsule.
    fn link_lengths(&self) -> [f64; N];

    /// The radius of each link's capsule in collision checks (m).
    fn link_radii(&self) -> [f64; N];
}

/// The inverse of a symmetric positive definite matrix, column by column.
pub(crate) fn inverse_spd<const N: usize>(a: [[f64; N]; N]) -> [[f64; N]; N] {
    let mut inv = [[0.0; N]; N];
    for j in 0..N {
        let e: [f64; N] = std::array::from_fn(|i| if i == j { 1.0 } else { 0.0 });
        let col = solve_spd(a, e);
        for i in 0..N {
            inv[i][j] = col[i];
        }
    }
    inv
}

/// q'' (rad/s^2) and its Jacobians d q''/dq, d q''/dq', d q''/du, rows by joint.
pub type AccelJacobians<const N: usize> = ([f64; N], [[f64; N]; N], [[f64; N]; N], [[f64; N]; N]);

/// Solves `a x = b` for a symmetric positive definite `a` (Gaussian elimination, no pivoting).
#[inline]
pub fn solve_spd<T: Real, const N: usize>(mut a: [[T; N]; N], mut b: [T; N]) -> [T; N] {
    for k in 0..N {
        let piv = a[k][k];
        for i in k + 1..N {
            let f = a[i][k] / piv;
            for j in k..N {
                let akj = a[k][j];
                a[i][j] -= f * akj;
            }
            let bk = b[k];
            b[i] -= f * bk;
        }
    }
    let mut x = [T::cst(0.0); N];
    for k in (0..N).rev() {
        let mut s = b[k];
        for j in k + 1..N {
            s -= a[k][j] * x[j];
        }
        x[k] = s / a[k][k];
    }
    x
}
