//! A dense replay of a schedule with the model: the evidence that a schedule is clear,
//! within the joint limits and at the goal.

use crate::base::dynamics::Dynamics;
use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::ode::rk4_second_order;
use crate::base::schedule::Schedule;
use crate::plan::common::State;
use serde::Serialize;

/// A dense replay of a schedule with the model: RK4 with steps of at most `dt` (s) cut at
/// every arc, the exact capsule clearance at every step.
#[derive(Clone, Debug, Serialize)]
pub struct DenseCheck {
    /// max |x(T) - goal| (rad, rad/s).
    pub terminal_error: f64,
    /// Smallest clearance over the steps (m); infinite without obstacles.
    pub min_clearance: f64,
    /// Largest excursion beyond a joint limit (rad, 0 if none).
    pub joint_limit_excursion: f64,
    pub steps: usize,
}

pub fn dense_check<const N: usize>(
    chain: &impl Dynamics<N>,
    radii: &[f64],
    obstacles: &[Obstacle],
    sched: &Schedule,
    start: State<[f64; N]>,
    goal: State<[f64; N]>,
    dt: f64,
) -> DenseCheck {
    let (mut q, mut qd) = (start.q, start.qd);
    let clear = |q: &[f64; N]| {
        arm_clearance(&chain.joint_positions(q), radii, obstacles).unwrap_or(f64::INFINITY)
    };
    let excursion = |q: &[f64; N]| {
        (0..N).fold(0.0f64, |m, j| {
            let [lo, hi] = chain.position_limits()[j];
            m.max(lo - q[j]).max(q[j] - hi)
        })
    };
    let mut min_c = clear(&q);
    let mut exc = excursion(&q);
    let mut steps = 0;
    for (arc, h, _) in sched.steps(dt) {
        let u: [f64; N] = std::array::from_fn(|j| sched.arcs()[arc].u[j]);
        (q, qd) = rk4_second_order(&q, &qd, h, |a, b| chain.accel(a, b, &u));
        min_c = min_c.min(clear(&q));
        exc = exc.max(excursion(&q));
        steps += 1;
    }
    // `max_abs` reads a NaN or infinite component as infinitely far from the goal.
    let miss: Vec<f64> = (0..N)
        .flat_map(|j| [q[j] - goal.q[j], qd[j] - goal.qd[j]])
        .collect();
    let terminal_error = crate::base::ode::max_abs(&miss);
    DenseCheck {
        terminal_error,
        min_clearance: min_c,
        joint_limit_excursion: exc.max(0.0),
        steps,
    }
}

/// A dense check (`check(step)`, e.g. [`dense_check`]) at `dt` (s), the step halved (at most four times) while the replay
/// ends farther than `target` from the goal and the last halving cut that distance by at
/// least 4x (RK4's error falls 16x per halving; a smaller fall is the schedule's own
/// miss, which shorter steps cannot mend). Returns the check and its step. The 6-link
/// chain's exact bang-bang plan misses by 1.4e-7 at 1e-4 s and by 2.5e-11 - 5.4e-11 at
/// 1.25e-5 s.
pub fn converged_dense_check(
    dt: f64,
    target: f64,
    check: impl Fn(f64) -> DenseCheck,
) -> (DenseCheck, f64) {
    let mut dt = dt;
    let mut d = check(dt);
    for _ in 0..4 {
        if d.terminal_error <= target {
            break;
        }
        let finer = check(dt / 2.0);
        let fell = finer.terminal_error * 4.0 <= d.terminal_error;
        (d, dt) = (finer, dt / 2.0);
        if !fell {
            break;
        }
    }
    (d, dt)
}
