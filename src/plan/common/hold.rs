//! Joint-limit boundary arcs: where the optimum rides a joint's position limit, that
//! joint's torque is not at a bound but fixed by the constraint. With q_i = limit and
//! q_i' = 0 held, q_i'' = 0, and the torque follows from the dynamics with the other
//! joints' torques given. The torque is smooth along the arc.

use crate::base::dual::Real;
use crate::base::dynamics::Dynamics;
use crate::base::ode::rk4_second_order;
use crate::base::schedule::{Arc, Schedule};
use crate::error::{Error, Result};
use crate::plan::common::State;

/// How far inside its limit a boundary arc holds a joint (rad): room for the engines'
/// own integration error, as the clearance buffer is.
pub const HOLD_BUFFER_RAD: f64 = 1e-4;

/// One joint's boundary arc on a position limit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hold {
    /// The joint (0-based).
    pub joint: usize,
    /// Which of the joint's arcs (index into its signs, where the sign is 0).
    pub arc: usize,
    /// The position the joint is held at (rad): its limit, less the plan's buffer.
    pub at_rad: f64,
}

/// The accelerations (rad/s^2) and torques (N m) with the joints of `held` on their
/// limits: their torques solve q_h'' = 0, the others are `u`'s. q'' is affine in the
/// torques, so the held torques solve a |held| x |held| system with the block of M^-1
/// (symmetric positive definite; no pivoting needed).
pub fn held_accel<T: Real, const N: usize>(
    chain: &impl Dynamics<N>,
    q: &[T; N],
    qd: &[T; N],
    u: &[T; N],
    held: &[usize],
) -> ([T; N], [T; N]) {
    let mut u = *u;
    for &h in held {
        u[h] = T::cst(0.0);
    }
    let a0 = chain.accel(q, qd, &u);
    if held.is_empty() {
        return (a0, u);
    }
    // Column c of the response: q'' per N m of held joint c's torque.
    let cols: Vec<[T; N]> = held
        .iter()
        .map(|&h| {
            let mut e = u;
            e[h] = T::cst(1.0);
            let a = chain.accel(q, qd, &e);
            std::array::from_fn(|i| a[i] - a0[i])
        })
        .collect();
    let k = held.len();
    let mut s: Vec<Vec<T>> = (0..k)
        .map(|r| (0..k).map(|c| cols[c][held[r]]).collect())
        .collect();
    let mut b: Vec<T> = held.iter().map(|&h| -a0[h]).collect();
    // Gaussian elimination, then back substitution.
    for p in 0..k {
        for r in p + 1..k {
            let f = s[r][p] / s[p][p];
            for c in p..k {
                let v = s[p][c];
                s[r][c] -= f * v;
            }
            let v = b[p];
            b[r] -= f * v;
        }
    }
    let mut x = vec![T::cst(0.0); k];
    for p in (0..k).rev() {
        let mut v = b[p];
        for c in p + 1..k {
            v -= s[p][c] * x[c];
        }
        x[p] = v / s[p][p];
    }
    let mut a = a0;
    for (c, col) in cols.iter().enumerate() {
        for i in 0..N {
            a[i] += col[i] * x[c];
        }
    }
    for (c, &h) in held.iter().enumerate() {
        u[h] = x[c];
    }
    (a, u)
}

/// A motion of bang-bang arcs and boundary arcs: per joint its signs (0 on a held arc)
/// and switch times, and T (s).
#[derive(Clone, Debug)]
pub struct HeldMotion<'a> {
    pub signs: &'a [Vec<i8>],
    pub switches: &'a [Vec<f64>],
    pub t_final: f64,
}

impl HeldMotion<'_> {
    /// The times where some torque changes form, 0 and T included, increasing.
    fn breaks(&self) -> Vec<f64> {
        let mut b: Vec<f64> = self.switches.iter().flatten().copied().collect();
        b.push(0.0);
        b.push(self.t_final);
        b.retain(|&t| (0.0..=self.t_final).contains(&t));
        b.sort_by(f64::total_cmp);
        b.dedup();
        b
    }
    /// On the stretch around `t` (s): the held joints, and every torque at its bound (0
    /// for the held ones, N m).
    fn stretch<const N: usize>(&self, t: f64, umax: &[f64; N]) -> (Vec<usize>, [f64; N]) {
        let signs: Vec<i8> = self
            .signs
            .iter()
            .zip(self.switches)
            .map(|(s, sw)| s[sw.iter().filter(|&&x| x <= t).count().min(s.len() - 1)])
            .collect();
        let held = (0..N).filter(|&j| signs[j] == 0).collect();
        (held, std::array::from_fn(|j| f64::from(signs[j]) * umax[j]))
    }
}

/// `n` RK4 steps of `span` / n (s) of the motion with `held` on their limits and the
/// other torques `bang`.
fn advance<const N: usize>(
    chain: &impl Dynamics<N>,
    (q, qd): (&mut [f64; N], &mut [f64; N]),
    span: f64,
    n: usize,
    bang: &[f64; N],
    held: &[usize],
) {
    for _ in 0..n {
        (*q, *qd) = rk4_second_order(q, qd, span / n as f64, |x, v| {
            held_accel(chain, x, v, bang, held).0
        });
    }
}

/// The schedule of a motion with holds: one arc per bang-bang stretch, and on a stretch
/// with a held joint, pieces of at most `piece` (s) whose torques are the held torques at
/// their midpoints, integrated from `start` in RK4 steps of at most `piece` / 4. Piecewise-
/// constant torques stand in for the smooth held ones with an error of order piece^2 in
/// the state; the caller lands the schedule on the goal. A held torque beyond its limit
/// is an error: the structure does not hold there.
pub fn held_schedule<const N: usize>(
    chain: &impl Dynamics<N>,
    start: State<[f64; N]>,
    motion: &HeldMotion,
    piece: f64,
) -> Result<Schedule> {
    let umax = chain.torque_limits();
    let (mut q, mut qd) = (start.q, start.qd);
    let mut arcs = vec![];
    let breaks = motion.breaks();
    for w in breaks.windows(2) {
        let (a, b) = (w[0], w[1]);
        if b <= a {
            continue;
        }
        let (held, bang) = motion.stretch(0.5 * (a + b), &umax);
        let pieces = if held.is_empty() {
            1
        } else {
            crate::base::ode::steps_for(b - a, piece)
        };
        let h = (b - a) / pieces as f64;
        for p in 0..pieces {
            let t0 = a + p as f64 * h;
            let t1 = if p + 1 == pieces {
                b
            } else {
                a + (p + 1) as f64 * h
            };
            let step = |q: &mut [f64; N], qd: &mut [f64; N], span: f64| {
                let n = crate::base::ode::steps_for(span, piece / 4.0);
                advance(chain, (q, qd), span, n, &bang, &held);
            };
            let u = if held.is_empty() {
                bang
            } else {
                let (mut qm, mut vm) = (q, qd);
                step(&mut qm, &mut vm, 0.5 * (t1 - t0));
                held_accel(chain, &qm, &vm, &bang, &held).1
            };
            if let Some(j) = held.iter().find(|&&j| u[j].abs() > umax[j]) {
                return Err(Error::NotCertified(format!(
                    "holding joint {} on its limit at t = {:.6} s takes u{} = {:.3} N m, \
                     beyond its limit {} N m",
                    j + 1,
                    0.5 * (t0 + t1),
                    j + 1,
                    u[*j],
                    umax[*j]
                )));
            }
            step(&mut q, &mut qd, t1 - t0);
            arcs.push(Arc {
                start: t0,
                end: t1,
                u: u.to_vec(),
            });
        }
    }
    Schedule::new(arcs, &umax)
}

/// The state at T of a motion with holds, integrated from `start` in RK4 steps of at
/// most `dt` (s) cut at every switch.
pub fn held_end<const N: usize>(
    chain: &impl Dynamics<N>,
    start: State<[f64; N]>,
    motion: &HeldMotion,
    dt: f64,
) -> State<[f64; N]> {
    let umax = chain.torque_limits();
    let (mut q, mut qd) = (start.q, start.qd);
    for w in motion.breaks().windows(2) {
        let (held, bang) = motion.stretch(0.5 * (w[0] + w[1]), &umax);
        let n = crate::base::ode::steps_for(w[1] - w[0], dt);
        advance(chain, (&mut q, &mut qd), w[1] - w[0], n, &bang, &held);
    }
    State { q, qd }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::model::planar3;

    #[test]
    fn a_held_joint_does_not_accelerate_and_the_dynamics_hold() {
        let chain = planar3();
        let q = [0.3, -1.1, 2.5];
        let qd = [2.0, -1.0, 0.0];
        let u = [40.0, -20.0, 0.0];
        for held in [vec![2], vec![1, 2], vec![0, 1, 2]] {
            let (a, uh) = held_accel(&chain, &q, &qd, &u, &held);
            for &h in &held {
                assert!(a[h].abs() < 1e-12, "{held:?}: q''{} = {}", h + 1, a[h]);
            }
            // The torques reproduce the accelerations through the model (M q'' + h = u).
            let back = chain.accel(&q, &qd, &uh);
            for i in 0..3 {
                assert!((back[i] - a[i]).abs() < 1e-9, "{held:?}: {back:?} vs {a:?}");
            }
            for j in (0..3).filter(|j| !held.contains(j)) {
                assert_eq!(uh[j], u[j]);
            }
        }
    }

    #[test]
    fn sampled_held_torques_miss_the_held_motion_by_the_square_of_the_piece() {
        let chain = planar3();
        // The elbow accelerates, decelerates to zero rate, is held there while the other
        // joints keep accelerating, then released with -: the entry found by bisection
        // on the rate.
        let start = State::rest([0.0, 0.0, 0.0]);
        let signs = vec![vec![1], vec![1, -1, 0, -1], vec![-1]];
        let rate_at = |t1: f64| {
            let sw = [vec![], vec![t1, 2.0 * t1, 1.0], vec![]];
            let motion = HeldMotion {
                signs: &signs,
                switches: &sw,
                t_final: 2.0 * t1,
            };
            held_end(&chain, start, &motion, 1e-5)
        };
        let (mut lo, mut hi) = (0.005, 0.1);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if rate_at(mid).qd[1] > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let t1 = 0.5 * (lo + hi);
        let entry = 2.0 * t1;
        let sw = [vec![], vec![t1, entry, entry + 0.02], vec![]];
        let motion = HeldMotion {
            signs: &signs,
            switches: &sw,
            t_final: entry + 0.03,
        };
        let exact = held_end(&chain, start, &motion, 1e-5);
        let miss = |piece: f64| {
            let sched = held_schedule(&chain, start, &motion, piece).unwrap();
            let (mut q, mut qd) = (start.q, start.qd);
            for (arc, h, _) in sched.steps(1e-5) {
                let u: [f64; 3] = std::array::from_fn(|j| sched.arcs()[arc].u[j]);
                (q, qd) = rk4_second_order(&q, &qd, h, |a, b| chain.accel(a, b, &u));
            }
            (0..3)
                .map(|j| (q[j] - exact.q[j]).abs().max((qd[j] - exact.qd[j]).abs()))
                .fold(0.0, f64::max)
        };
        let (coarse, fine) = (miss(1e-3), miss(5e-4));
        // Midpoint sampling: the miss falls 4x per halving of the piece (measured
        // 4.0001x; 1.4e-4 at 1 ms, 3.6e-5 at 0.5 ms).
        assert!(
            fine > 0.0 && (coarse / fine - 4.0).abs() < 0.2,
            "{coarse:e} {fine:e}"
        );
    }
}
