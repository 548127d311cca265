//! The rigid-arm motion: joint 2 held at psi = 0 by u2 = (M21/M11) u1 while u1 is
//! bang-bang about T/2. Feasible (not bang-bang in u2: a singular arc) where the model
//! has no gravity and no friction; the limit that type 1 tends to as phi_b -> 0.

use crate::base::model::Chain;
use crate::base::schedule::{Arc, Schedule};
use crate::error::Result;

/// The largest joint-1 acceleration with psi held at 0 (rad/s^2), or None where the
/// motion is not rest-to-rest feasible this way (gravity or friction in the model).
pub fn max_accel(chain: &Chain<2>) -> Option<f64> {
    if chain.gravity != [0.0, 0.0] || chain.friction != [0.0, 0.0] {
        return None;
    }
    let m = chain.mass_matrix(&[0.0, 0.0]);
    // u1 = M11 a, u2 = M21 a: both within their limits.
    Some((chain.umax[0] / m[0][0]).min(chain.umax[1] / m[1][0].abs()))
}

/// Time of the rigid rest-to-rest motion to phi_b with psi_b = 0 (s).
pub fn time(chain: &Chain<2>, phi_b: f64) -> Option<f64> {
    max_accel(chain).map(|a| 2.0 * (phi_b.abs() / a).sqrt())
}

/// The rigid motion's torque schedule (N m).
pub fn schedule(chain: &Chain<2>, phi_b: f64) -> Option<Result<Schedule>> {
    let a = max_accel(chain)? * phi_b.signum();
    let t = time(chain, phi_b)?;
    let m = chain.mass_matrix(&[0.0, 0.0]);
    let u = |s: f64| vec![s * m[0][0] * a, s * m[1][0] * a];
    Some(Schedule::new(
        vec![
            Arc {
                start: 0.0,
                end: t / 2.0,
                u: u(1.0),
            },
            Arc {
                start: t / 2.0,
                end: t,
                u: u(-1.0),
            },
        ],
        &chain.umax,
    ))
}
