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
//!
//! [`limits`]: the torque coefficients and the velocity limit curve; [`integrate`]: the
//! acceleration and deceleration curves and the switching points; [`quadrature`]: T
//! along the profile; [`solution`]: the entry point [`solve`] and its result.

pub mod integrate;
pub mod limits;
pub mod quadrature;
pub mod solution;

use crate::error::Error;
pub use integrate::BISECTIONS;
pub use limits::{coeffs, Coeffs};
pub use solution::{lower_bounds, solve, Method, PhaseSolution, SwitchKind, SwitchPoint};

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

/// Why a path cannot be traversed, or a solver failure, as a typed error.
fn path_error(ctx: &str, field: &str, value: impl std::fmt::Display, why: String) -> Error {
    Error::invalid(ctx, field, value, why)
}

#[cfg(test)]
mod tests {
    use super::integrate::{bisect, locate};
    use super::*;
    use crate::base::model::ArmSpec;
    use crate::base::path::JointPath;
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
