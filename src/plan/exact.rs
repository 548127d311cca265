//! The structure of a converged direct solution, pinned down exactly.
//!
//! [`extract`] reads the bang-bang arcs of each torque and the contacts with the
//! obstacles off a [`DirectSolution`]: touch points, where a clearance constraint is
//! active at an isolated instant, and boundary arcs, where it stays active. Where the
//! torques are bang-bang and the contacts are touch points, [`solve_touches`] solves for
//! the switch and touch times exactly: minimise T over them subject to x(T) = goal and, at
//! each touch, clearance >= margin with zero rate (the instant is the clearance's local
//! minimum). Its derivatives are exact: the bang-bang motion is integrated on dual
//! numbers of all the unknowns, and the clearance rate comes from a tangent over them.

use crate::base::dual::{Dual, Real, Tangent};
use crate::base::geometry::{arm_clearance, capsule_clearance_real, Obstacle};
use crate::base::model::Chain;
use crate::base::ode::rk4_second_order;
use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use crate::nlp::{self, Bounds, Nlp, SolverOptions};
use crate::plan::direct::{DirectSolution, State, SATURATED};
use nalgebra::{DMatrix, DVector};
use serde::Serialize;

/// What kind of contact a link makes with an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactKind {
    /// The clearance reaches the margin at one instant.
    Touch,
    /// The clearance stays at the margin over an interval.
    BoundaryArc,
}

/// A contact of the motion with an obstacle.
#[derive(Clone, Debug, Serialize)]
pub struct Contact {
    /// Time of the touch, or the start of a boundary arc (s).
    pub time: f64,
    /// The end of a boundary arc (s); equal to `time` for a touch.
    pub until: f64,
    /// The link (1-based, as u1..un) and the obstacle (0-based, as in the scenario file).
    pub link: usize,
    pub obstacle: usize,
    pub kind: ContactKind,
    /// The clearance constraint's multiplier (>= 0 on a true contact), summed over the
    /// contact's samples (s/m: how much T would fall per metre of margin given up).
    pub multiplier: f64,
}

/// Arcs of one joint's torque: +1 / -1 at the upper / lower limit, 0 for a non-bang
/// (singular or boundary) arc, and the times between them (s).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JointArcs {
    pub signs: Vec<i8>,
    pub switches: Vec<f64>,
}

/// The structure of a direct solution.
#[derive(Clone, Debug)]
pub struct Structure {
    pub joints: Vec<JointArcs>,
    pub contacts: Vec<Contact>,
}

impl Structure {
    /// Every arc at a limit.
    pub fn bang_bang(&self) -> bool {
        self.joints.iter().all(|j| j.signs.iter().all(|s| *s != 0))
    }
    /// Every contact a touch point.
    pub fn touches_only(&self) -> bool {
        self.contacts.iter().all(|c| c.kind == ContactKind::Touch)
    }
    /// `u1=+-+-,u2=-+` (`~` marks a non-bang arc).
    pub fn describe(&self) -> String {
        self.joints
            .iter()
            .enumerate()
            .map(|(j, a)| {
                let s: String = a
                    .signs
                    .iter()
                    .map(|s| match s {
                        1 => '+',
                        -1 => '-',
                        _ => '~',
                    })
                    .collect();
                format!("u{}={s}", j + 1)
            })
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// A stretch of intervals with the same class: (class, start, end, integral of the
/// scaled torque (s), intervals).
type Run = (i8, f64, f64, f64, usize);

/// Arcs shorter than this fraction of T, or of at most [`SWITCH_INTERVALS`] intervals,
/// between two arcs at a limit (or between the start or the end and one), hold a
/// switch; longer ones are non-bang arcs. After refinement a switch sits in one interval
/// of at most T / 40 / 4^r (r rounds), and non-bang arcs last longer (global_around:
/// none).
const SWITCH_SPAN: f64 = 0.01;

/// On a coarse mesh a switch smears over one or two intervals longer than
/// [`SWITCH_SPAN`] T (the 6-link chain's first mesh of 40 intervals: every switch but
/// u1's). A non-bang arc that short is read as a switch too; the exact solve and the
/// certificate then fail on it, and the refined mesh, which cuts such an arc's ends in
/// four, reads it as an arc.
const SWITCH_INTERVALS: usize = 2;

/// The arcs of joint `j` from the scaled torques of each interval.
fn joint_arcs<const N: usize>(s: &DirectSolution<N>, j: usize) -> JointArcs {
    let times = s.times();
    let t_final = s.t_final;
    let mut runs: Vec<Run> = vec![];
    for (k, v) in s.scaled.iter().enumerate() {
        let v = v[j];
        let class = if v >= 1.0 - SATURATED {
            1
        } else if v <= -1.0 + SATURATED {
            -1
        } else {
            0
        };
        let (a, b) = (times[k], times[k + 1]);
        match runs.last_mut() {
            Some(r) if r.0 == class => {
                r.2 = b;
                r.3 += v * (b - a);
                r.4 += 1;
            }
            _ => runs.push((class, a, b, v * (b - a), 1)),
        }
    }
    let mut out = JointArcs::default();
    let push = |out: &mut JointArcs, sign: i8, at: f64| {
        if out.signs.last() == Some(&sign) {
            return;
        }
        if !out.signs.is_empty() {
            out.switches.push(at);
        }
        out.signs.push(sign);
    };
    for (i, &(class, a, b, integral, count)) in runs.iter().enumerate() {
        if class != 0 {
            push(&mut out, class, a);
            continue;
        }
        let before = i.checked_sub(1).map(|p| runs[p].0);
        let after = runs.get(i + 1).map(|r| r.0);
        if b - a > SWITCH_SPAN * t_final && count > SWITCH_INTERVALS {
            push(&mut out, 0, a);
            continue;
        }
        // A short stretch off the limits: where the torque's integral puts the switch.
        match (before, after) {
            (Some(x), Some(y)) if x != y => {
                let (x, y) = (x as f64, y as f64);
                let tau = (integral - y * b + x * a) / (x - y);
                out.switches.push(tau.clamp(a, b));
                out.signs.push(y as i8);
            }
            (Some(x), Some(_)) => {
                // The same limit on both sides: a blip of the other sign, centred.
                let x = x as f64;
                let d = (x * (b - a) - integral) / (2.0 * x);
                if d > 1e-9 * t_final {
                    let c = 0.5 * (a + b);
                    out.switches.push(c - 0.5 * d);
                    out.signs.push(-x as i8);
                    out.switches.push(c + 0.5 * d);
                    out.signs.push(x as i8);
                }
            }
            (None, Some(y)) => {
                // At the start: a first arc of the other sign, of length d.
                let y = y as f64;
                let d = (y * (b - a) - integral) / (2.0 * y);
                if d > 1e-9 * t_final {
                    out.signs.push(-y as i8);
                }
                // The switch into y at a + d (none where the first arc is y's).
                push(&mut out, y as i8, a + d);
            }
            (Some(x), None) => {
                let x = x as f64;
                let d = (x * (b - a) - integral) / (2.0 * x);
                if d > 1e-9 * t_final {
                    out.switches.push(b - d);
                    out.signs.push(-x as i8);
                }
            }
            (None, None) => push(&mut out, 0, a),
        }
    }
    out
}

/// Boundary-arc threshold: an active stretch of a clearance constraint longer than this
/// fraction of T is a boundary arc, shorter a touch point.
const TOUCH_SPAN: f64 = 0.01;

/// The contacts: for each link-obstacle pair, the maximal runs of samples (in time) whose
/// multiplier exceeds 1e-6 of the largest and whose clearance is within 1e-6 m of the
/// margin.
fn contacts<const N: usize>(s: &DirectSolution<N>, margin: f64) -> Vec<Contact> {
    let biggest = s.samples.iter().fold(0.0f64, |m, c| m.max(c.multiplier));
    let mut pairs: Vec<(usize, usize)> = s.samples.iter().map(|c| (c.link, c.obstacle)).collect();
    pairs.sort();
    pairs.dedup();
    let mut out = vec![];
    for (link, obstacle) in pairs {
        let mut mine: Vec<&crate::plan::direct::ClearanceSample> = s
            .samples
            .iter()
            .filter(|c| c.link == link && c.obstacle == obstacle)
            .collect();
        mine.sort_by(|a, b| a.t.total_cmp(&b.t));
        let active = |c: &crate::plan::direct::ClearanceSample| {
            biggest > 0.0 && c.multiplier > 1e-6 * biggest && c.clearance <= margin + 1e-6
        };
        let mut k = 0;
        while k < mine.len() {
            if !active(mine[k]) {
                k += 1;
                continue;
            }
            let start = k;
            while k < mine.len() && active(mine[k]) {
                k += 1;
            }
            let run = &mine[start..k];
            let (t0, t1) = (run[0].t, run[run.len() - 1].t);
            let total: f64 = run.iter().map(|c| c.multiplier).sum();
            let kind = if t1 - t0 > TOUCH_SPAN * s.t_final {
                ContactKind::BoundaryArc
            } else {
                ContactKind::Touch
            };
            let time = if kind == ContactKind::Touch {
                run.iter().map(|c| c.multiplier * c.t).sum::<f64>() / total
            } else {
                t0
            };
            out.push(Contact {
                time,
                until: if kind == ContactKind::Touch { time } else { t1 },
                link: link + 1,
                obstacle,
                kind,
                multiplier: total,
            });
        }
    }
    out.sort_by(|a, b| a.time.total_cmp(&b.time));
    out
}

/// The arcs and contacts of a direct solution (`margin`: the clearance it was solved
/// for, m).
pub fn extract<const N: usize>(s: &DirectSolution<N>, margin: f64) -> Structure {
    Structure {
        joints: (0..N).map(|j| joint_arcs(s, j)).collect(),
        contacts: contacts(s, margin),
    }
}

/// `joints`' arc signs with new switch times (s), one list per joint.
pub fn with_switches(joints: &[JointArcs], switches: &[Vec<f64>]) -> Vec<JointArcs> {
    joints
        .iter()
        .zip(switches)
        .map(|(j, sw)| JointArcs {
            signs: j.signs.clone(),
            switches: sw.clone(),
        })
        .collect()
}

/// The bang-bang schedule of `joints` (all arcs at a limit) ending at `t_final` (s).
pub fn bang_bang_schedule<const N: usize>(
    chain: &Chain<N>,
    joints: &[JointArcs],
    t_final: f64,
) -> Result<Schedule> {
    let first: Vec<f64> = joints.iter().map(|j| j.signs[0] as f64).collect();
    let switches: Vec<Vec<f64>> = joints.iter().map(|j| j.switches.clone()).collect();
    Schedule::bang_bang(t_final, &switches, &first, &chain.umax)
}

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
    chain: &Chain<N>,
    radii: &[f64],
    obstacles: &[Obstacle],
    sched: &Schedule,
    start: State<N>,
    goal: State<N>,
    dt: f64,
) -> DenseCheck {
    let (mut q, mut qd) = (start.q, start.qd);
    let clear = |q: &[f64; N]| {
        arm_clearance(&chain.joint_positions(q), radii, obstacles).unwrap_or(f64::INFINITY)
    };
    let excursion = |q: &[f64; N]| {
        (0..N).fold(0.0f64, |m, j| {
            let [lo, hi] = chain.position_limits[j];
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

/// [`dense_check`] at `dt` (s), the step halved (at most four times) while the replay
/// ends farther than `target` from the goal and the last halving cut that distance by at
/// least 4x (RK4's error falls 16x per halving; a smaller fall is the schedule's own
/// miss, which shorter steps cannot mend). Returns the check and its step. The 6-link
/// chain's exact bang-bang plan misses by 1.4e-7 at 1e-4 s and by 2.5e-11 - 5.4e-11 at
/// 1.25e-5 s.
#[allow(clippy::too_many_arguments)]
pub fn converged_dense_check<const N: usize>(
    chain: &Chain<N>,
    radii: &[f64],
    obstacles: &[Obstacle],
    sched: &Schedule,
    start: State<N>,
    goal: State<N>,
    dt: f64,
    target: f64,
) -> (DenseCheck, f64) {
    let mut dt = dt;
    let mut d = dense_check(chain, radii, obstacles, sched, start, goal, dt);
    for _ in 0..4 {
        if d.terminal_error <= target {
            break;
        }
        let finer = dense_check(chain, radii, obstacles, sched, start, goal, dt / 2.0);
        let fell = finer.terminal_error * 4.0 <= d.terminal_error;
        (d, dt) = (finer, dt / 2.0);
        if !fell {
            break;
        }
    }
    (d, dt)
}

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

/// A touch time stays within this fraction of T of the direct solution's.
const TOUCH_WINDOW: f64 = 0.05;

/// The switch-and-touch-time problem.
struct TouchProblem<'a, const N: usize> {
    chain: &'a Chain<N>,
    radii: &'a [f64],
    obstacles: &'a [Obstacle],
    margin: f64,
    start: State<N>,
    goal: State<N>,
    first: [f64; N],
    counts: [usize; N],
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

impl<const N: usize> TouchProblem<'_, N> {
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
    /// its rate.
    fn evaluate<const K: usize>(&self, z: &[f64]) -> Vec<Dual<K>> {
        assert!(z.len() <= K);
        let var = |i: usize| Dual::<K>::var(z[i], i);
        // Events: (time, Some(joint) for a switch / None + touch index).
        let mut events: Vec<(Dual<K>, Option<usize>, usize)> = vec![];
        let mut i = 0;
        for j in 0..N {
            for _ in 0..self.counts[j] {
                events.push((var(i), Some(j), 0));
                i += 1;
            }
        }
        let t_final = var(self.t_index());
        for c in 0..self.touches.len() {
            events.push((var(self.t_index() + 1 + c), None, c));
        }
        events.sort_by(|a, b| a.0.v.total_cmp(&b.0.v));
        let mut sign = self.first;
        let mut q: [Dual<K>; N] = self.start.q.map(Dual::cst);
        let mut qd: [Dual<K>; N] = self.start.qd.map(Dual::cst);
        let mut t = Dual::<K>::cst(0.0);
        let mut touch_out: Vec<(Dual<K>, Dual<K>)> =
            vec![(Dual::cst(0.0), Dual::cst(0.0)); self.touches.len()];
        let advance = |q: &mut [Dual<K>; N],
                       qd: &mut [Dual<K>; N],
                       from: Dual<K>,
                       to: Dual<K>,
                       sign: &[f64; N]| {
            let span = to - from;
            if span.v <= 0.0 {
                return;
            }
            let n = crate::base::ode::steps_for(span.v, self.dt);
            let h = span * (1.0 / n as f64);
            let u: [Dual<K>; N] = std::array::from_fn(|j| Dual::cst(sign[j] * self.chain.umax[j]));
            for _ in 0..n {
                (*q, *qd) = rk4_second_order(q, qd, h, |a, b| self.chain.accel(a, b, &u));
            }
        };
        for (te, kind, c) in events {
            // Events past T (an infeasible iterate) act at T.
            let te = if te.v > t_final.v { t_final } else { te };
            advance(&mut q, &mut qd, t, te, &sign);
            if te.v > t.v {
                t = te;
            }
            match kind {
                Some(j) => sign[j] = -sign[j],
                None => {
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
        for (c, r) in touch_out {
            out.push(c);
            out.push(r);
        }
        out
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
        let m = 2 * N;
        let n = z.len();
        // Infinite where the end state is not finite (`max_abs`).
        let miss = |p: &mut Self, z: &[f64]| -> f64 {
            p.refresh(z);
            crate::base::ode::max_abs(&p.cache_g[..m])
        };
        let mut r = miss(self, &z);
        for _ in 0..NEWTON_ITERATIONS {
            if r <= NEWTON_TOL || !r.is_finite() {
                break;
            }
            if self.cache_jac[..m * n].iter().any(|v| !v.is_finite()) {
                break;
            }
            let f = DVector::from_column_slice(&self.cache_g[..m]);
            let jac = DMatrix::from_row_slice(m, n, &self.cache_jac[..m * n]);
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

impl<const N: usize> Nlp for TouchProblem<'_, N> {
    fn n(&self) -> usize {
        self.n_switches() + 1 + self.touches.len()
    }
    fn m(&self) -> usize {
        self.n_order() + 2 * N + 2 * self.touches.len()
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

/// Solves for the switch times of `joints` (bang-bang, starting from the signs given)
/// and the times of `touches` ((link 1-based, obstacle, time guess)), from the guesses in
/// `joints`, `touches` and `t_guess`.
#[allow(clippy::too_many_arguments)]
pub fn solve_touches<const N: usize>(
    chain: &Chain<N>,
    radii: &[f64],
    obstacles: &[Obstacle],
    margin: f64,
    start: State<N>,
    goal: State<N>,
    joints: &[JointArcs],
    touches: &[Contact],
    t_guess: f64,
) -> Result<TouchSolution> {
    if joints.len() != N || joints.iter().any(|j| j.signs.contains(&0)) {
        return Err(Error::NotCertified(
            "the exact solve needs bang-bang arcs for every joint".into(),
        ));
    }
    let mut p = TouchProblem {
        chain,
        radii,
        obstacles,
        margin,
        start,
        goal,
        first: std::array::from_fn(|j| joints[j].signs[0] as f64),
        counts: std::array::from_fn(|j| joints[j].switches.len()),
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
    if touches.is_empty() {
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
        let arcs = with_switches(joints, &switches_of(&sol.x));
        let sched = bang_bang_schedule(chain, &arcs, sol.x[p.t_index()])?;
        let half = dense_check(chain, radii, obstacles, &sched, start, goal, p.dt / 2.0);
        if half.terminal_error <= EXACT_TERMINAL {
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
        nlp: sol,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::direct::{ClearanceSample, Mesh};

    /// A direct solution on `k` equal intervals of T = 1 s with the given scaled torques
    /// of one joint and clearance samples (t, clearance, multiplier) of link 2.
    fn solution(v: &[f64], samples: &[(f64, f64, f64)]) -> DirectSolution<1> {
        let k = v.len();
        DirectSolution {
            t_final: 1.0,
            mesh: Mesh {
                fractions: vec![1.0 / k as f64; k],
                substeps: vec![1; k],
            },
            nodes: vec![State::rest([0.0]); k + 1],
            torques: v.iter().map(|x| [*x]).collect(),
            scaled: v.iter().map(|x| [*x]).collect(),
            samples: samples
                .iter()
                .map(|&(t, clearance, multiplier)| ClearanceSample {
                    t,
                    link: 1,
                    obstacle: 0,
                    clearance,
                    multiplier,
                })
                .collect(),
            nlp: nlp::Solution::default(),
            solve_s: 0.0,
        }
    }

    #[test]
    fn a_switch_inside_an_interval_sits_where_the_torque_integral_puts_it() {
        // 200 intervals of 5 ms; interval 80 holds v = 0.2: a + to - switch 60 % into it.
        let mut v = vec![1.0; 80];
        v.push(0.2);
        v.extend(vec![-1.0; 119]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![1, -1]);
        assert!(
            (a.switches[0] - (0.4 + 0.6 * 0.005)).abs() < 1e-15,
            "{:?}",
            a.switches
        );
        // A long stretch off the limits (10 % of T) is a non-bang arc.
        let mut v = vec![1.0; 80];
        v.extend(vec![0.3; 20]);
        v.extend(vec![-1.0; 100]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![1, 0, -1]);
        assert!((a.switches[0] - 0.4).abs() < 1e-12 && (a.switches[1] - 0.5).abs() < 1e-12);
    }

    #[test]
    fn a_switch_smeared_over_two_coarse_intervals_is_one_switch() {
        // 40 intervals of 25 ms (each longer than SWITCH_SPAN T): two intervals off the
        // limits between + and - hold one switch where the integral puts it.
        let mut v = vec![1.0; 10];
        v.extend([0.5, -0.7]);
        v.extend(vec![-1.0; 28]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![1, -1]);
        // The integral over [0.25, 0.30] is 0.025 * (0.5 - 0.7) = -0.005: + for 0.0225 s.
        assert!((a.switches[0] - 0.2725).abs() < 1e-12, "{:?}", a.switches);
        // Three such intervals are a non-bang arc.
        let mut v = vec![1.0; 10];
        v.extend([0.5, 0.0, -0.7]);
        v.extend(vec![-1.0; 27]);
        assert_eq!(joint_arcs(&solution(&v, &[]), 0).signs, vec![1, 0, -1]);
    }

    #[test]
    fn a_replay_that_is_not_finite_is_infinitely_far_from_the_goal() {
        let chain = crate::base::model::ArmSpec::geering().chain::<2>().unwrap();
        let sched = Schedule::bang_bang(0.1, &[vec![], vec![]], &[1.0, -1.0], &chain.umax).unwrap();
        let start = State::rest([0.0, 0.0]);
        let near = dense_check(&chain, &[], &[], &sched, start, start, 1e-3);
        assert!(near.terminal_error.is_finite() && near.terminal_error > 0.0);
        // A NaN anywhere in the end state (here through the goal) fails every limit.
        let goal = State::rest([f64::NAN, 0.0]);
        let d = dense_check(&chain, &[], &[], &sched, start, goal, 1e-3);
        assert_eq!(d.terminal_error, f64::INFINITY);
    }

    #[test]
    fn a_first_interval_off_its_limit_starts_with_the_other_sign_and_one_switch() {
        // The first interval at 0.5 before +: - for a quarter of it, then + (one switch;
        // it was counted twice).
        let mut v = vec![0.5];
        v.extend(vec![1.0; 99]);
        let a = joint_arcs(&solution(&v, &[]), 0);
        assert_eq!(a.signs, vec![-1, 1]);
        assert_eq!(a.switches.len(), 1, "{:?}", a.switches);
        assert!((a.switches[0] - 0.0025).abs() < 1e-15, "{:?}", a.switches);
    }

    #[test]
    fn an_isolated_active_stretch_is_a_touch_and_a_long_one_a_boundary_arc() {
        let v = vec![1.0; 100];
        let margin = 0.01;
        let mut smp: Vec<(f64, f64, f64)> =
            (0..100).map(|i| (i as f64 / 100.0, 0.05, 0.0)).collect();
        // Two adjacent samples at the margin with multipliers: a touch between them,
        // at the multiplier-weighted time.
        smp[40] = (0.40, margin, 0.3);
        smp[41] = (0.41, margin, 0.1);
        let c = contacts(&solution(&v, &smp), margin);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].kind, ContactKind::Touch);
        assert!((c[0].time - 0.4025).abs() < 1e-12, "{}", c[0].time);
        assert_eq!((c[0].link, c[0].obstacle), (2, 0));
        // Active from 0.60 to 0.70: a boundary arc of 10 % of T.
        for s in &mut smp[60..=70] {
            (s.1, s.2) = (margin, 0.05);
        }
        let c = contacts(&solution(&v, &smp), margin);
        assert_eq!(c.len(), 2);
        assert_eq!(c[1].kind, ContactKind::BoundaryArc);
        assert_eq!((c[1].time, c[1].until), (0.6, 0.7));
        // A sample at the margin whose multiplier is zero holds nothing: no contact.
        let mut quiet = smp.clone();
        for s in &mut quiet {
            s.2 = 0.0;
        }
        quiet[0].2 = 1e-3;
        quiet[0].1 = 0.05;
        assert!(contacts(&solution(&v, &quiet), margin).is_empty());
    }
}
