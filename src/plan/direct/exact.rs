//! The exact solve of a bang-bang structure with touch points and joint-limit boundary
//! arcs: minimise T over the switch, touch, entry and exit times subject to x(T) = goal;
//! at each touch, clearance >= margin with zero rate (the instant is the clearance's local
//! minimum); at the entry of each boundary arc, the joint at its held position with zero
//! rate (on the arc its torque keeps q'' = 0, [`hold::held_accel`]). Its derivatives are
//! exact: the motion is integrated on dual numbers of all the unknowns, and the clearance
//! rate comes from a tangent over them.

use crate::base::dual::{Dual, Real, Tangent};
use crate::base::dynamics::Dynamics;
use crate::base::geometry::{capsule_clearance_real, Obstacle};
use crate::base::ode::rk4_second_order;
use crate::error::{Error, Result};
use crate::nlp::{self, Bounds, Nlp, SolverOptions};
use crate::plan::common::arcs::{bang_bang_schedule, with_switches, Contact, JointArcs};
use crate::plan::common::hold::{self, Hold};
use crate::plan::common::replay::dense_check;
use crate::plan::common::State;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// An exact bang-bang solution with touch points.
#[derive(Clone, Debug, Serialize)]
pub struct TouchSolution {
    #[serde(rename = "T")]
    pub t_final: f64,
    /// Switch times per joint (s).
    pub switches: Vec<Vec<f64>>,
    /// Touch times (s), in the order of the touches given.
    pub touch_times: Vec<f64>,
    /// Clearance at each touch (m) and its multiplier (>= 0: the touch holds T back).
    pub touch_clearance: Vec<f64>,
    pub touch_multipliers: Vec<f64>,
    /// The multipliers of each boundary arc's entry conditions (position, rate).
    pub hold_multipliers: Vec<[f64; 2]>,
    /// The small NLP's evidence.
    pub nlp: nlp::Solution,
}

/// Longest RK4 step of the exact solve (s): cut at every switch and touch, the type-3
/// motion's state at T is then within ~1.4e-11 of the exact one (2.3e-10 at 1 ms,
/// falling 16x per halving).
pub const EXACT_DT: f64 = 5e-4;

/// How far the exact solution's end may move when replayed at half its step (rad,
/// rad/s): a tenth of the certificate's terminal tolerance.
pub const EXACT_TERMINAL: f64 = 1e-10;

/// The same for a motion with boundary arcs (rad, rad/s): its schedule samples the held
/// torques, misses the goal by ~3e-6 for that, and is landed on it afterwards
/// (`correct_terminal`), so the step need only make T exact. From 5e-4 s to 1.25e-4 s T
/// moves by 1.5e-9 s on arm3_optimal_free (miss 2.4e-8 at 5e-4 s) and 3.1e-11 s on
/// arm3_global_discs (miss 2.0e-7); from there to 3.1e-5 s, by 1.5e-13 s.
pub const HELD_TERMINAL: f64 = 1e-8;

/// A touch time stays within this fraction of T of the direct solution's.
const TOUCH_WINDOW: f64 = 0.05;

/// The switch-and-touch-time problem.
struct TouchProblem<'a, M, const N: usize> {
    chain: &'a M,
    radii: &'a [f64],
    obstacles: &'a [Obstacle],
    margin: f64,
    start: State<[f64; N]>,
    goal: State<[f64; N]>,
    /// Each joint's arc signs (0 on a boundary arc).
    signs: Vec<Vec<i8>>,
    counts: [usize; N],
    /// The boundary arcs, each entered at the switch before its arc.
    holds: Vec<Hold>,
    /// Each held joint's position is bounded by its held one at the instants k T /
    /// `samples` (0 < k < samples): without it the solve lets the arc shrink to nothing
    /// and the joint run past its limit (arm3_global_discs: 0.146 rad past, T 0.4 % low).
    samples: usize,
    /// (link 0-based, obstacle) of each touch.
    touches: Vec<(usize, usize)>,
    /// The interval each touch time must stay in (s).
    windows: Vec<[f64; 2]>,
    /// Longest RK4 step (s).
    dt: f64,
    cache_x: Vec<f64>,
    cache_g: Vec<f64>,
    cache_jac: Vec<f64>,
}

impl<M: Dynamics<N>, const N: usize> TouchProblem<'_, M, N> {
    fn n_switches(&self) -> usize {
        self.counts.iter().sum()
    }
    fn t_index(&self) -> usize {
        self.n_switches()
    }
    /// Order rows: per joint, count + 1 (first >= 0 is a bound; then differences, and
    /// T - last); per touch: T - tau.
    fn n_order(&self) -> usize {
        self.counts
            .iter()
            .map(|&c| c.max(1) - 1 + usize::from(c > 0))
            .sum::<usize>()
            + self.touches.len()
    }

    /// Integrates on duals of all unknowns: x(T) - goal, then per touch the clearance and
    /// its rate, then per boundary arc the held joint's offset from its position and its
    /// rate at the entry.
    fn evaluate<const K: usize>(&self, z: &[f64]) -> Vec<Dual<K>> {
        assert!(z.len() <= K);
        let var = |i: usize| Dual::<K>::var(z[i], i);
        let mut events: Vec<(Dual<K>, Event)> = vec![];
        let mut i = 0;
        for j in 0..N {
            for _ in 0..self.counts[j] {
                events.push((var(i), Event::Switch(j)));
                i += 1;
            }
        }
        let t_final = var(self.t_index());
        for c in 0..self.touches.len() {
            events.push((var(self.t_index() + 1 + c), Event::Touch(c)));
        }
        for k in 1..self.samples {
            events.push((
                t_final * (k as f64 / self.samples as f64),
                Event::Sample(k - 1),
            ));
        }
        // Stable: a sample at a switch's instant comes after it.
        events.sort_by(|a, b| a.0.v.total_cmp(&b.0.v));
        let limited = self.limited();
        let mut sample_out: Vec<Dual<K>> =
            vec![Dual::cst(0.0); limited.len() * self.samples.saturating_sub(1)];
        let mut arc = [0usize; N];
        let mut sign: [i8; N] = std::array::from_fn(|j| self.signs[j][0]);
        let mut hold_out: Vec<(Dual<K>, Dual<K>)> =
            vec![(Dual::cst(0.0), Dual::cst(0.0)); self.holds.len()];
        let mut q: [Dual<K>; N] = self.start.q.map(Dual::cst);
        let mut qd: [Dual<K>; N] = self.start.qd.map(Dual::cst);
        let mut t = Dual::<K>::cst(0.0);
        let mut touch_out: Vec<(Dual<K>, Dual<K>)> =
            vec![(Dual::cst(0.0), Dual::cst(0.0)); self.touches.len()];
        let advance = |q: &mut [Dual<K>; N],
                       qd: &mut [Dual<K>; N],
                       from: Dual<K>,
                       to: Dual<K>,
                       sign: &[i8; N]| {
            let span = to - from;
            if span.v <= 0.0 {
                return;
            }
            let n = crate::base::ode::steps_for(span.v, self.dt);
            let h = span * (1.0 / n as f64);
            let u: [Dual<K>; N] = std::array::from_fn(|j| {
                Dual::cst(f64::from(sign[j]) * self.chain.torque_limits()[j])
            });
            let held: Vec<usize> = (0..N).filter(|&j| sign[j] == 0).collect();
            for _ in 0..n {
                (*q, *qd) = if held.is_empty() {
                    rk4_second_order(q, qd, h, |a, b| self.chain.accel(a, b, &u))
                } else {
                    rk4_second_order(q, qd, h, |a, b| {
                        hold::held_accel(self.chain, a, b, &u, &held).0
                    })
                };
            }
        };
        for (te, kind) in events {
            // Events past T (an infeasible iterate) act at T.
            let te = if te.v > t_final.v { t_final } else { te };
            advance(&mut q, &mut qd, t, te, &sign);
            if te.v > t.v {
                t = te;
            }
            match kind {
                Event::Switch(j) => {
                    arc[j] = (arc[j] + 1).min(self.signs[j].len() - 1);
                    sign[j] = self.signs[j][arc[j]];
                    for (c, h) in self.holds.iter().enumerate() {
                        if (h.joint, h.arc) == (j, arc[j]) {
                            hold_out[c] = (q[j] - Dual::cst(h.at_rad), qd[j]);
                        }
                    }
                }
                Event::Sample(k) => {
                    for (r, &(j, _)) in limited.iter().enumerate() {
                        sample_out[r * (self.samples - 1) + k] = q[j];
                    }
                }
                Event::Touch(c) => {
                    let (l, o) = self.touches[c];
                    let qt: [Tangent<Dual<K>>; N] =
                        std::array::from_fn(|j| Tangent::new(q[j], qd[j]));
                    let joints = self.chain.joint_positions_real(&qt);
                    let cl = capsule_clearance_real(
                        joints[l],
                        joints[l + 1],
                        self.radii[l],
                        &self.obstacles[o],
                    );
                    touch_out[c] = (cl.v, cl.d);
                }
            }
        }
        advance(&mut q, &mut qd, t, t_final, &sign);
        let mut out = vec![];
        for j in 0..N {
            out.push(q[j] - Dual::cst(self.goal.q[j]));
        }
        for j in 0..N {
            out.push(qd[j] - Dual::cst(self.goal.qd[j]));
        }
        for (c, r) in touch_out.into_iter().chain(hold_out) {
            out.push(c);
            out.push(r);
        }
        out.extend(sample_out);
        out
    }

    /// The held joints with the position each is held at (rad), one entry per joint and
    /// side: the sampled limit rows.
    fn limited(&self) -> Vec<(usize, f64)> {
        let mut v: Vec<(usize, f64)> = self.holds.iter().map(|h| (h.joint, h.at_rad)).collect();
        v.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        v.dedup();
        v
    }

    /// Rows of the sampled joint limits.
    fn n_samples(&self) -> usize {
        self.limited().len() * self.samples.saturating_sub(1)
    }

    /// max |x(T) - goal| of `z` integrated in steps of at most `dt` (s).
    fn miss_at(&mut self, z: &[f64], dt: f64) -> f64 {
        let kept = self.dt;
        self.dt = dt;
        self.cache_x.clear();
        self.refresh(z);
        let miss = crate::base::ode::max_abs(&self.cache_g[..2 * N]);
        self.dt = kept;
        self.cache_x.clear();
        miss
    }

    fn refresh(&mut self, z: &[f64]) {
        if self.cache_x == z {
            return;
        }
        let v = match z.len() {
            0..=8 => flatten(&self.evaluate::<8>(z), z.len()),
            9..=16 => flatten(&self.evaluate::<16>(z), z.len()),
            17..=32 => flatten(&self.evaluate::<32>(z), z.len()),
            _ => flatten(&self.evaluate::<64>(z), z.len()),
        };
        self.cache_g = v.0;
        self.cache_jac = v.1;
        self.cache_x = z.to_vec();
    }

    /// Whether `z`'s switch times keep each joint's order and lie in [0, T].
    fn ordered(&self, z: &[f64]) -> bool {
        let t = z[self.t_index()];
        let mut i = 0;
        for &c in &self.counts {
            let s = &z[i..i + c];
            if s.windows(2).any(|w| w[1] < w[0]) || s.iter().any(|&v| v < 0.0 || v > t) {
                return false;
            }
            i += c;
        }
        t > 0.0
    }

    /// Damped minimum-norm Newton steps on x(T) = goal over the switch times and T (no
    /// touches), from `z`: the exact solve's start. Switch times read off a coarse mesh
    /// (the 6-link chain's 40 intervals of 7.7 ms) miss the goal by ~30 rad/s through the
    /// light wrist, and IPOPT's quasi-Newton iterations wandered off from there (200
    /// iterations, primal infeasibility 0.5); Newton on the exact Jacobian lands in a few
    /// steps, and IPOPT then minimises T from a feasible start. Returns the best point
    /// reached (`z` itself if no step reduces the miss).
    fn newton(&mut self, mut z: Vec<f64>) -> Vec<f64> {
        let n = z.len();
        // The end state's rows, then each boundary arc's entry rows.
        let held = 2 * N + 2 * self.touches.len();
        let rows: Vec<usize> = (0..2 * N)
            .chain(held..held + 2 * self.holds.len())
            .collect();
        let m = rows.len();
        // Infinite where the end state is not finite (`max_abs`).
        let miss = |p: &mut Self, z: &[f64]| -> f64 {
            p.refresh(z);
            let v: Vec<f64> = rows.iter().map(|&r| p.cache_g[r]).collect();
            crate::base::ode::max_abs(&v)
        };
        let mut r = miss(self, &z);
        for _ in 0..NEWTON_ITERATIONS {
            if r <= NEWTON_TOL || !r.is_finite() {
                break;
            }
            let f = DVector::from_iterator(m, rows.iter().map(|&r| self.cache_g[r]));
            let jac = DMatrix::from_fn(m, n, |i, c| self.cache_jac[rows[i] * n + c]);
            if jac.iter().any(|v| !v.is_finite()) {
                break;
            }
            let Ok(dz) = jac.svd(true, true).solve(&(-f), 1e-12) else {
                break;
            };
            let mut s = 1.0;
            let next = loop {
                let zt: Vec<f64> = z.iter().zip(dz.iter()).map(|(a, d)| a + s * d).collect();
                if self.ordered(&zt) {
                    let rt = miss(self, &zt);
                    if rt < r {
                        break Some((zt, rt));
                    }
                }
                if s < 1e-3 {
                    break None;
                }
                s *= 0.5;
            };
            match next {
                Some((zt, rt)) => (z, r) = (zt, rt),
                None => break,
            }
        }
        z
    }
}

/// What an exact-solve event is: a joint's switch, a touch, or a sample of the held
/// joints' positions.
#[derive(Clone, Copy, Debug)]
enum Event {
    Switch(usize),
    Touch(usize),
    Sample(usize),
}

/// Limit samples of the exact solve with boundary arcs (T / 200: 1.8 ms on
/// arm3_global_discs).
const HOLD_SAMPLES: usize = 200;

/// How far past its held position a sample of a held joint may go (rad): a little, so
/// that the samples on the arc, where it sits there exactly, are not active.
const SAMPLE_SLACK_RAD: f64 = 1e-6;

/// The Newton start of the exact solve stops at this miss (rad, rad/s) or after
/// [`NEWTON_ITERATIONS`] steps; IPOPT takes it from there.
const NEWTON_TOL: f64 = 1e-10;
const NEWTON_ITERATIONS: usize = 30;

/// Values and the row-major Jacobian (n columns) of dual numbers.
fn flatten<const K: usize>(v: &[Dual<K>], n: usize) -> (Vec<f64>, Vec<f64>) {
    (
        v.iter().map(|d| d.v).collect(),
        v.iter().flat_map(|d| d.d[..n].to_vec()).collect(),
    )
}

impl<M: Dynamics<N>, const N: usize> Nlp for TouchProblem<'_, M, N> {
    fn n(&self) -> usize {
        self.n_switches() + 1 + self.touches.len()
    }
    fn m(&self) -> usize {
        self.n_order() + 2 * N + 2 * self.touches.len() + 2 * self.holds.len() + self.n_samples()
    }
    fn bounds(&self) -> Bounds {
        let n = self.n();
        let mut x_lower = vec![0.0; n];
        let mut x_upper = vec![1e3; n];
        let t = self.t_index();
        x_lower[t] = 1e-3;
        // Each touch stays near where the direct solution put it: at rest (t = 0, T) the
        // rate vanishes too, and a touch time that slid there would hold nothing back.
        for (c, w) in self.windows.iter().enumerate() {
            (x_lower[t + 1 + c], x_upper[t + 1 + c]) = (w[0], w[1]);
        }
        let mut g_lower = vec![0.0; self.n_order()];
        let mut g_upper = vec![2e19; self.n_order()];
        g_lower.extend(vec![0.0; 2 * N]);
        g_upper.extend(vec![0.0; 2 * N]);
        for _ in &self.touches {
            g_lower.extend([self.margin, 0.0]);
            g_upper.extend([2e19, 0.0]);
        }
        g_lower.extend(vec![0.0; 2 * self.holds.len()]);
        g_upper.extend(vec![0.0; 2 * self.holds.len()]);
        let limits = self.chain.position_limits();
        for (j, at) in self.limited() {
            // On the arc the joint sits at `at` to rounding: the rows there stay inactive.
            let upper = (limits[j][1] - at).abs() < (at - limits[j][0]).abs();
            let (lo, hi) = if upper {
                (-2e19, at + SAMPLE_SLACK_RAD)
            } else {
                (at - SAMPLE_SLACK_RAD, 2e19)
            };
            g_lower.extend(vec![lo; self.samples - 1]);
            g_upper.extend(vec![hi; self.samples - 1]);
        }
        Bounds {
            x_lower,
            x_upper,
            g_lower,
            g_upper,
        }
    }
    fn objective(&mut self, z: &[f64]) -> f64 {
        z[self.t_index()]
    }
    fn gradient(&mut self, _z: &[f64], g: &mut [f64]) {
        g.fill(0.0);
        g[self.t_index()] = 1.0;
    }
    fn constraints(&mut self, z: &[f64], g: &mut [f64]) {
        let mut r = 0;
        let mut i = 0;
        let t = z[self.t_index()];
        for j in 0..N {
            for k in 1..self.counts[j] {
                g[r] = z[i + k] - z[i + k - 1];
                r += 1;
            }
            if self.counts[j] > 0 {
                g[r] = t - z[i + self.counts[j] - 1];
                r += 1;
            }
            i += self.counts[j];
        }
        for c in 0..self.touches.len() {
            g[r] = t - z[self.t_index() + 1 + c];
            r += 1;
        }
        self.refresh(z);
        g[r..].copy_from_slice(&self.cache_g);
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        let n = self.n();
        (0..self.m())
            .flat_map(|r| (0..n).map(move |c| (r, c)))
            .collect()
    }
    fn jacobian_values(&mut self, z: &[f64], v: &mut [f64]) {
        let n = self.n();
        v.fill(0.0);
        let mut r = 0;
        let mut i = 0;
        let ti = self.t_index();
        for j in 0..N {
            for k in 1..self.counts[j] {
                v[r * n + i + k] = 1.0;
                v[r * n + i + k - 1] = -1.0;
                r += 1;
            }
            if self.counts[j] > 0 {
                v[r * n + ti] = 1.0;
                v[r * n + i + self.counts[j] - 1] = -1.0;
                r += 1;
            }
            i += self.counts[j];
        }
        for c in 0..self.touches.len() {
            v[r * n + ti] = 1.0;
            v[r * n + ti + 1 + c] = -1.0;
            r += 1;
        }
        self.refresh(z);
        v[r * n..].copy_from_slice(&self.cache_jac);
    }
}

/// Solves for the switch times of `joints` (bang-bang, starting from the signs given,
/// with a boundary arc of `holds` wherever a sign is 0) and the times of `touches`
/// ((link 1-based, obstacle, time guess)), from the guesses in `joints`, `touches` and
/// `t_guess`.
#[allow(clippy::too_many_arguments)]
pub fn solve_touches<const N: usize>(
    chain: &impl Dynamics<N>,
    radii: &[f64],
    obstacles: &[Obstacle],
    margin: f64,
    start: State<[f64; N]>,
    goal: State<[f64; N]>,
    joints: &[JointArcs],
    touches: &[Contact],
    holds: &[Hold],
    t_guess: f64,
) -> Result<TouchSolution> {
    let unheld = |j: usize, a: usize| !holds.iter().any(|h| (h.joint, h.arc) == (j, a));
    let first_held = holds.iter().any(|h| h.arc == 0);
    if joints.len() != N
        || first_held
        || joints.iter().enumerate().any(|(j, arcs)| {
            arcs.signs
                .iter()
                .enumerate()
                .any(|(a, &s)| s == 0 && unheld(j, a))
        })
    {
        return Err(Error::NotCertified(
            "the exact solve needs every arc bang-bang or a boundary arc entered at a switch"
                .into(),
        ));
    }
    let mut p = TouchProblem {
        chain,
        radii,
        obstacles,
        margin,
        start,
        goal,
        signs: joints.iter().map(|j| j.signs.clone()).collect(),
        counts: std::array::from_fn(|j| joints[j].switches.len()),
        holds: holds.to_vec(),
        samples: if holds.is_empty() { 0 } else { HOLD_SAMPLES },
        touches: touches.iter().map(|c| (c.link - 1, c.obstacle)).collect(),
        windows: touches
            .iter()
            .map(|c| {
                let w = TOUCH_WINDOW * t_guess;
                [(c.time - w).max(0.0), (c.time + w).min(t_guess)]
            })
            .collect(),
        dt: EXACT_DT,
        cache_x: vec![],
        cache_g: vec![],
        cache_jac: vec![],
    };
    let mut z: Vec<f64> = joints.iter().flat_map(|j| j.switches.clone()).collect();
    z.push(t_guess);
    z.extend(touches.iter().map(|c| c.time));
    if z.len() > 64 {
        return Err(Error::NotCertified(format!(
            "{} switch and touch times: more than the exact solve takes (63)",
            z.len() - 1
        )));
    }
    let opts = SolverOptions {
        tol: 1e-8,
        constraint_tol: 1e-10,
        max_iterations: 200,
        warm: true,
        mu_init: 1e-6,
        ..Default::default()
    };
    let counts = p.counts;
    let switches_of = |x: &[f64]| -> Vec<Vec<f64>> {
        let mut i = 0;
        counts
            .iter()
            .map(|&c| {
                let s = x[i..i + c].to_vec();
                i += c;
                s
            })
            .collect()
    };
    if touches.is_empty() || !holds.is_empty() {
        z = p.newton(z);
    }
    let mut sol = nlp::solve(&mut p, &z, &opts)?;
    // A fast motion (the light wrist of a 3-link arm) needs shorter steps than EXACT_DT
    // for its state at T to be as exact: while the end moves by more than EXACT_TERMINAL
    // on a replay at half the step, the step falls 4x (RK4: the error 256x) and the solve
    // restarts from its answer: warm, with a small barrier (from IPOPT's default 0.1 the
    // re-solve for the 3-link goal (0, 0, 1.5), u2's first switch 5.9 ms after the start,
    // wandered off: primal infeasibility 2.4 after 200 iterations).
    let warm = SolverOptions {
        warm: true,
        mu_init: 1e-8,
        ..opts.clone()
    };
    for _ in 0..3 {
        let half = if holds.is_empty() {
            let arcs = with_switches(joints, &switches_of(&sol.x));
            let sched = bang_bang_schedule(chain, &arcs, sol.x[p.t_index()])?;
            dense_check(chain, radii, obstacles, &sched, start, goal, p.dt / 2.0).terminal_error
        } else {
            p.miss_at(&sol.x, p.dt / 2.0)
        };
        let enough = if holds.is_empty() {
            EXACT_TERMINAL
        } else {
            HELD_TERMINAL
        };
        if half <= enough {
            break;
        }
        p.dt /= 4.0;
        p.cache_x.clear();
        let x = sol.x.clone();
        sol = nlp::solve(&mut p, &x, &warm)?;
    }
    let switches = switches_of(&sol.x);
    let ti = p.t_index();
    let rows = p.n_order() + 2 * N;
    Ok(TouchSolution {
        t_final: sol.x[ti],
        switches,
        touch_times: sol.x[ti + 1..].to_vec(),
        touch_clearance: (0..touches.len()).map(|c| sol.g[rows + 2 * c]).collect(),
        touch_multipliers: (0..touches.len())
            .map(|c| -sol.mult_g[rows + 2 * c])
            .collect(),
        hold_multipliers: (0..holds.len())
            .map(|c| {
                let r = rows + 2 * touches.len() + 2 * c;
                [sol.mult_g[r], sol.mult_g[r + 1]]
            })
            .collect(),
        nlp: sol,
    })
}
