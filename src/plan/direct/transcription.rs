//! Direct transcription of the minimum-time problem by multiple shooting, solved by IPOPT
//! ([`crate::nlp`]), for a planar chain of any number of joints.
//!
//! Variables: the final time T, the state x_k = (q_k, q'_k) at the K + 1 mesh nodes, and
//! one constant torque per interval, scaled to v_k = u_k / u_max in [-1, 1]. Interval k
//! lasts w_k T (fractions w_k of the [`Mesh`], summing to 1) and is integrated by m_k RK4
//! substeps. Constraints:
//! - continuity: RK4(x_k, u_k, w_k T) - x_{k+1} = 0;
//! - the start and the goal: x_0 and x_K fixed through their bounds;
//! - torque limits (bounds on v);
//! - joint position limits, [`JOINT_LIMIT_BUFFER_RAD`] inside: bounds on the nodes' q, and
//!   rows on q at the end of every substep inside an interval, so that the motion between
//!   nodes stays in as well;
//! - clearance: every link capsule keeps `margin` from every obstacle it can reach, at
//!   every node and at the end of every substep inside an interval.
//!
//! Derivatives are exact. The Jacobian propagates the RK4 map's sensitivities with the
//! model's Jacobians ([`Dynamics::accel_jacobians`], a `Chain`'s in closed form); the
//! clearance gradient with respect to q comes from forward-mode AD ([`Dual`]) of the
//! exact capsule distance ([`capsule_clearance_real`]). The Hessian of the Lagrangian is
//! exact too: each interval's RK4 map and its clearance samples evaluated on
//! second-order jets ([`Jet`]) of its 3N + 1 local variables.

use crate::base::dual::{Dual, Jet, Real};
use crate::base::dynamics::Dynamics;
use crate::base::geometry::{capsule_clearance_real, Obstacle};
use crate::base::ode::rk4_second_order;
use crate::base::path::JointPath;
use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use crate::nlp::{self, Bounds, Nlp, SolverOptions};
use crate::plan::common::hold::HOLD_BUFFER_RAD;
use crate::plan::common::State;
pub use crate::plan::common::{Problem, Setting};
use crate::plan::path::PhaseSolution;
use rayon::prelude::*;
use std::collections::HashMap;

/// How far inside each joint limit the nodes and the interior samples stay (rad): the
/// position a boundary arc is held at ([`HOLD_BUFFER_RAD`]), room for the engines' own
/// integration error.
pub const JOINT_LIMIT_BUFFER_RAD: f64 = HOLD_BUFFER_RAD;

/// The variables z read apart: T (s), the node states (rad, rad/s) and the scaled
/// torques (in [-1, 1]).
type Unpacked<const N: usize> = (f64, Vec<State<[f64; N]>>, Vec<[f64; N]>);

/// Interval durations as fractions of T (positive, summing to 1) and RK4 substeps per
/// interval.
#[derive(Clone, Debug, PartialEq)]
pub struct Mesh {
    pub fractions: Vec<f64>,
    pub substeps: Vec<usize>,
}

impl Mesh {
    /// `k` equal intervals, each with enough substeps that none is longer than `max_h` (s)
    /// for a motion of `t_guess` (s).
    pub fn uniform(k: usize, t_guess: f64, max_h: f64) -> Mesh {
        Mesh::from_fractions(vec![1.0 / k as f64; k], t_guess, max_h)
    }
    /// The mesh of `fractions`, normalised, with substeps for `t_guess` and `max_h` (s).
    pub fn from_fractions(fractions: Vec<f64>, t_guess: f64, max_h: f64) -> Mesh {
        let sum: f64 = fractions.iter().sum();
        let fractions: Vec<f64> = fractions.iter().map(|w| w / sum).collect();
        let substeps = fractions
            .iter()
            .map(|w| crate::base::ode::steps_for(w * t_guess, max_h))
            .collect();
        Mesh {
            fractions,
            substeps,
        }
    }
    pub fn intervals(&self) -> usize {
        self.fractions.len()
    }
    /// The interval boundaries for a motion of `t_final` (s), K + 1 values.
    pub fn times(&self, t_final: f64) -> Vec<f64> {
        self.nodes().iter().map(|f| f * t_final).collect()
    }
    /// The end of substep `j` (0 ..= m_k) of interval `k` as a fraction of T, from the
    /// interval's start `nodes[k]` ([`Mesh::nodes`]).
    fn substep_end(&self, nodes: &[f64], k: usize, j: usize) -> f64 {
        nodes[k] + self.fractions[k] * j as f64 / self.substeps[k] as f64
    }
    /// Start of each interval and the end, as fractions of T (K + 1 values).
    pub fn nodes(&self) -> Vec<f64> {
        let mut t = vec![0.0];
        for w in &self.fractions {
            t.push(t.last().expect("nonempty") + w);
        }
        *t.last_mut().expect("nonempty") = 1.0;
        t
    }
}

/// A motion to start a solve from: samples of state and torque in time.
#[derive(Clone, Debug)]
pub struct Trajectory<const N: usize> {
    /// Increasing times from 0 to T (s).
    pub times: Vec<f64>,
    pub states: Vec<State<[f64; N]>>,
    /// Torque in force from each sample to the next (N m).
    pub torques: Vec<[f64; N]>,
}

impl<const N: usize> Trajectory<N> {
    pub fn duration(&self) -> f64 {
        *self.times.last().expect("a trajectory has samples")
    }
    /// The path-constrained motion of a phase-plane solution `sol` on `path`, at every
    /// sample of its profile.
    pub fn from_phase(
        chain: &impl Dynamics<N>,
        path: &dyn JointPath<N>,
        sol: &PhaseSolution,
    ) -> Trajectory<N> {
        Self::from_phase_samples(chain, path, sol, usize::MAX)
    }

    /// [`Trajectory::from_phase`] at most `max_samples` of the profile's samples (every
    /// k-th, the last kept).
    pub fn from_phase_samples(
        chain: &impl Dynamics<N>,
        path: &dyn JointPath<N>,
        sol: &PhaseSolution,
        max_samples: usize,
    ) -> Trajectory<N> {
        use rayon::prelude::*;
        let all = sol.samples();
        let every = all.len().div_ceil(max_samples.max(2)).max(1);
        let mut pts: Vec<(f64, f64, f64)> = all.iter().step_by(every).copied().collect();
        if let (Some(last), Some(kept)) = (all.last(), pts.last()) {
            if kept != last {
                pts.push(*last);
            }
        }
        // Each torque inverts the phase plane's time integral (a bisection): in parallel.
        let torques = pts
            .par_windows(2)
            .map(|w| sol.torque_at(chain, path, 0.5 * (w[0].2 + w[1].2)))
            .collect();
        let states = pts
            .iter()
            .map(|&(l, mu, _)| {
                let [f, fd, _] = path.eval(l);
                State {
                    q: f,
                    qd: fd.map(|v| v * mu),
                }
            })
            .collect();
        Trajectory {
            times: pts.iter().map(|p| p.2).collect(),
            states,
            torques,
        }
    }

    /// The motion of torque schedule `sched` from `start`: RK4 with steps of at most `dt`
    /// (s), cut at every arc.
    pub fn from_schedule(
        chain: &impl Dynamics<N>,
        sched: &Schedule,
        start: State<[f64; N]>,
        dt: f64,
    ) -> Trajectory<N> {
        let mut out = Trajectory {
            times: vec![0.0],
            states: vec![start],
            torques: vec![],
        };
        let (mut q, mut qd) = (start.q, start.qd);
        for (arc, h, t) in sched.steps(dt) {
            let u: [f64; N] = std::array::from_fn(|j| sched.arcs()[arc].u[j]);
            (q, qd) = rk4_second_order(&q, &qd, h, |a, b| chain.accel(a, b, &u));
            out.times.push(t);
            out.states.push(State { q, qd });
            out.torques.push(u);
        }
        out
    }

    /// The state at `t` (s), linearly interpolated.
    pub fn state_at(&self, t: f64) -> State<[f64; N]> {
        let i = self
            .times
            .partition_point(|&s| s <= t)
            .clamp(1, self.times.len() - 1)
            - 1;
        let (t0, t1) = (self.times[i], self.times[i + 1]);
        let a = if t1 > t0 {
            ((t - t0) / (t1 - t0)).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (x, y) = (&self.states[i], &self.states[i + 1]);
        State {
            q: std::array::from_fn(|j| x.q[j] + a * (y.q[j] - x.q[j])),
            qd: std::array::from_fn(|j| x.qd[j] + a * (y.qd[j] - x.qd[j])),
        }
    }
    /// The mean torque over [t0, t1] (N m).
    pub fn mean_torque(&self, t0: f64, t1: f64) -> [f64; N] {
        let mut acc = [0.0; N];
        let mut total = 0.0;
        for i in 0..self.times.len() - 1 {
            let (a, b) = (self.times[i].max(t0), self.times[i + 1].min(t1));
            if b > a {
                for j in 0..N {
                    acc[j] += (b - a) * self.torques[i][j];
                }
                total += b - a;
            }
        }
        if total > 0.0 {
            acc.map(|v| v / total)
        } else {
            let i = self
                .times
                .partition_point(|&s| s <= t0)
                .clamp(1, self.times.len() - 1)
                - 1;
            self.torques[i.min(self.torques.len() - 1)]
        }
    }
}

/// One clearance sample: where it sits and what the solution says of it.
#[derive(Clone, Debug)]
pub struct ClearanceSample {
    /// Time (s).
    pub t: f64,
    /// Link index (0-based) and obstacle index.
    pub link: usize,
    pub obstacle: usize,
    /// Clearance at the solution (m).
    pub clearance: f64,
    /// Its multiplier, >= 0 (IPOPT's lambda, sign flipped): > 0 where the constraint
    /// holds the motion back.
    pub multiplier: f64,
}

/// A converged direct solution on one mesh.
#[derive(Clone, Debug)]
pub struct DirectSolution<const N: usize> {
    pub t_final: f64,
    pub mesh: Mesh,
    /// States at the mesh nodes (K + 1).
    pub nodes: Vec<State<[f64; N]>>,
    /// Torque per interval (N m).
    pub torques: Vec<[f64; N]>,
    /// Scaled torques v = u / u_max per interval.
    pub scaled: Vec<[f64; N]>,
    pub samples: Vec<ClearanceSample>,
    /// IPOPT's answer and the KKT evidence.
    pub nlp: nlp::Solution,
    /// Continuity multipliers of the last interval's end, for reports.
    pub solve_s: f64,
}

impl<const N: usize> DirectSolution<N> {
    /// Interval boundaries in time (s), K + 1 values.
    pub fn times(&self) -> Vec<f64> {
        self.mesh.times(self.t_final)
    }
    /// The motion at every substep (states from the nodes, integrated), for seeding a
    /// finer mesh.
    pub fn trajectory(&self, chain: &impl Dynamics<N>) -> Trajectory<N> {
        let times = self.times();
        let mut out = Trajectory {
            times: vec![0.0],
            states: vec![self.nodes[0]],
            torques: vec![],
        };
        for k in 0..self.mesh.intervals() {
            let m = self.mesh.substeps[k];
            let h = (times[k + 1] - times[k]) / m as f64;
            let (mut q, mut qd) = (self.nodes[k].q, self.nodes[k].qd);
            let u = self.torques[k];
            for j in 0..m {
                (q, qd) = rk4_second_order(&q, &qd, h, |a, b| chain.accel(a, b, &u));
                out.times.push(if j + 1 == m {
                    times[k + 1]
                } else {
                    times[k] + (j + 1) as f64 * h
                });
                out.states.push(State { q, qd });
                out.torques.push(u);
            }
        }
        out
    }

    /// Each interval's RK4 error, estimated by step doubling: the largest difference
    /// (rad, rad/s) between its end state on its own substeps and on twice as many, from
    /// the same node and torque.
    pub fn integration_errors(&self, chain: &impl Dynamics<N>) -> Vec<f64> {
        let times = self.times();
        (0..self.mesh.intervals())
            .map(|k| {
                let m = self.mesh.substeps[k];
                let span = times[k + 1] - times[k];
                let u = self.torques[k];
                let end = |steps: usize| {
                    let h = span / steps as f64;
                    let (mut q, mut qd) = (self.nodes[k].q, self.nodes[k].qd);
                    for _ in 0..steps {
                        (q, qd) = rk4_second_order(&q, &qd, h, |a, b| chain.accel(a, b, &u));
                    }
                    (q, qd)
                };
                let (a, b) = (end(m), end(2 * m));
                // A NaN reads as infinite (f64::max would drop it).
                let d = |x: f64| if x.is_nan() { f64::INFINITY } else { x.abs() };
                (0..N)
                    .map(|i| d(a.0[i] - b.0[i]).max(d(a.1[i] - b.1[i])))
                    .fold(0.0, f64::max)
            })
            .collect()
    }
}

/// T may grow to this many times its guess within one solve.
const MAX_STRETCH: f64 = 3.0;

/// A torque-rate penalty added to the objective T: `weight_s` times the sum of
/// (v_{k+1,j} - v_{k,j})^2 over `steps`, in scaled torques (so the weight is in s).
/// Inside an arc whose torque is not at a bound it picks, among the near-optimal
/// torques, a smooth one: there T is flat along the directions a chatter takes.
#[derive(Clone, Debug, PartialEq)]
pub struct RatePenalty {
    pub weight_s: f64,
    /// (k, j): the step of joint j's torque from interval k to k + 1.
    pub steps: Vec<(usize, usize)>,
}

/// Settings of one direct solve.
#[derive(Clone, Debug)]
pub struct DirectOptions {
    /// Longest RK4 substep (s).
    pub max_substep_s: f64,
    pub solver: SolverOptions,
    /// A torque-rate penalty on the objective (none: T alone).
    pub rate: Option<RatePenalty>,
}

impl Default for DirectOptions {
    fn default() -> Self {
        DirectOptions {
            // RK4 cut at the mesh: the state error at T of the type-3 motion is 2.3e-10 at
            // 1 ms steps and grows as h^4 (1.9e-8 at 3 ms): far below what moves the
            // structure; the exact stage and the polish integrate finer. 3 ms instead of
            // 2 ms: one refinement of global_around's candidate in 0.49 s instead of 0.59 s.
            max_substep_s: 3e-3,
            solver: SolverOptions::default(),
            rate: None,
        }
    }
}

/// Link-obstacle pairs that can come within `margin` of each other: link l lies within
/// sum_{i <= l} L_i + r_l of the base, so an obstacle farther than that plus the margin
/// never constrains it.
pub fn reachable_pairs<const N: usize>(
    chain: &impl Dynamics<N>,
    radii: &[f64],
    obstacles: &[Obstacle],
    margin: f64,
) -> Vec<(usize, usize)> {
    let mut out = vec![];
    let mut reach = 0.0;
    for l in 0..N {
        reach += chain.link_lengths()[l];
        for (o, obs) in obstacles.iter().enumerate() {
            let d = match obs {
                Obstacle::Circle { center_m, radius_m } => {
                    (center_m[0].hypot(center_m[1]) - radius_m).max(0.0)
                }
                Obstacle::Polygon { vertices_m } => {
                    let n = vertices_m.len();
                    let inside = (0..n).all(|i| {
                        let (a, b) = (vertices_m[i], vertices_m[(i + 1) % n]);
                        (b[0] - a[0]) * (-a[1]) - (b[1] - a[1]) * (-a[0]) >= 0.0
                    });
                    if inside {
                        0.0
                    } else {
                        (0..n)
                            .map(|i| {
                                crate::base::geometry::point_segment_distance(
                                    [0.0, 0.0],
                                    vertices_m[i],
                                    vertices_m[(i + 1) % n],
                                )
                            })
                            .fold(f64::INFINITY, f64::min)
                    }
                }
            };
            if d <= reach + radii[l] + margin + 1e-9 {
                out.push((l, o));
            }
        }
    }
    out
}

/// Where a clearance row samples the motion.
#[derive(Clone, Copy, Debug)]
enum At {
    /// After substep `j` (1-based, < m_k) of interval `k`.
    Inside { k: usize, j: usize },
    /// At node `k` (0 < k < K).
    Node { k: usize },
}

/// The transcription as an IPOPT problem.
struct Transcription<'a, const N: usize, M> {
    p: Problem<'a, N, M>,
    mesh: Mesh,
    pairs: Vec<(usize, usize)>,
    /// One entry per sample point; each has one row per pair.
    samples: Vec<At>,
    /// Interior samples of interval k: indices into `samples`.
    inside: Vec<Vec<usize>>,
    /// The sample at node k (0 < k < K), if any.
    node_sample: Vec<Option<usize>>,
    /// The guarded joints (each with a finite position limit): each has one row per
    /// interior substep.
    limited: Vec<usize>,
    /// First limit row of interval k (K + 1 values, the last one past the end).
    limit_rows: Vec<usize>,
    jac: Vec<(usize, usize)>,
    hess: Vec<(usize, usize)>,
    /// Per interval: (local a, local b, index into `hess`) for a >= b.
    hess_map: Vec<Vec<(usize, usize, usize)>>,
    /// The torque-rate penalty, and per step the `hess` indices of its (a, a), (b, b) and
    /// (b, a) entries.
    rate: Option<RatePenalty>,
    rate_hess: Vec<[usize; 3]>,
    /// Cached closed-form evaluation at `cache_x`.
    cache_x: Vec<f64>,
    cache: Vec<IntervalEval>,
    /// The guess's duration (s): the substeps were sized for it.
    t_guess: f64,
}

/// One interval evaluated with its sensitivities to its local variables
/// (q_k, q'_k, v_k, T): value and row-major 2N x (3N + 1) Jacobian of the end state, and
/// each interior sample's clearances and positions with their gradients.
#[derive(Clone, Debug, Default)]
struct IntervalEval {
    end: Vec<f64>,
    end_jac: Vec<f64>,
    /// Per interior sample, per pair: (clearance, gradient over the locals).
    samples: Vec<Vec<(f64, Vec<f64>)>>,
    /// Per interior sample: q (N) and its row-major N x (3N + 1) Jacobian.
    positions: Vec<(Vec<f64>, Vec<f64>)>,
}

impl<'a, const N: usize, M: Dynamics<N>> Transcription<'a, N, M> {
    /// Local variables of an interval: q (N), q' (N), v (N), T.
    const L: usize = 3 * N + 1;

    fn new(
        p: Problem<'a, N, M>,
        mesh: Mesh,
        t_guess: f64,
        rate: Option<RatePenalty>,
        limited: Vec<usize>,
    ) -> Self {
        let pairs = reachable_pairs(p.chain, p.radii, p.obstacles, p.margin);
        let kk = mesh.intervals();
        let mut samples = vec![];
        let mut inside = vec![vec![]; kk];
        let mut node_sample = vec![None; kk + 1];
        if !pairs.is_empty() {
            for k in 0..kk {
                for j in 1..mesh.substeps[k] {
                    inside[k].push(samples.len());
                    samples.push(At::Inside { k, j });
                }
                if k + 1 < kk {
                    node_sample[k + 1] = Some(samples.len());
                    samples.push(At::Node { k: k + 1 });
                }
            }
        }
        let first = kk * 2 * N + samples.len() * pairs.len();
        let mut limit_rows = vec![first];
        for k in 0..kk {
            limit_rows.push(limit_rows[k] + (mesh.substeps[k] - 1) * limited.len());
        }
        let mut t = Transcription {
            p,
            mesh,
            pairs,
            samples,
            inside,
            node_sample,
            limited,
            limit_rows,
            jac: vec![],
            hess: vec![],
            hess_map: vec![],
            rate,
            rate_hess: vec![],
            cache_x: vec![],
            cache: vec![],
            t_guess,
        };
        t.jac = t.build_jacobian_structure();
        t.build_hessian_structure();
        t
    }

    fn n_vars(&self) -> usize {
        1 + (self.mesh.intervals() + 1) * 2 * N + self.mesh.intervals() * N
    }
    fn x_index(&self, k: usize) -> usize {
        1 + k * 2 * N
    }
    fn v_index(&self, k: usize) -> usize {
        1 + (self.mesh.intervals() + 1) * 2 * N + k * N
    }
    /// Global index of local variable `a` of interval `k`.
    fn global(&self, k: usize, a: usize) -> usize {
        if a < 2 * N {
            self.x_index(k) + a
        } else if a < 3 * N {
            self.v_index(k) + a - 2 * N
        } else {
            0
        }
    }
    fn clearance_row(&self, sample: usize, pair: usize) -> usize {
        self.mesh.intervals() * 2 * N + sample * self.pairs.len() + pair
    }
    /// The row of limited joint `i` (index into `limited`) after substep `j` (1-based, <
    /// m_k) of interval `k`.
    fn limit_row(&self, k: usize, j: usize, i: usize) -> usize {
        self.limit_rows[k] + (j - 1) * self.limited.len() + i
    }

    fn build_jacobian_structure(&self) -> Vec<(usize, usize)> {
        let mut s = vec![];
        for k in 0..self.mesh.intervals() {
            for r in 0..2 * N {
                let row = k * 2 * N + r;
                for a in 0..Self::L {
                    s.push((row, self.global(k, a)));
                }
                s.push((row, self.x_index(k + 1) + r));
            }
        }
        for (i, at) in self.samples.iter().enumerate() {
            for p in 0..self.pairs.len() {
                let row = self.clearance_row(i, p);
                match *at {
                    At::Inside { k, .. } => {
                        for a in 0..Self::L {
                            s.push((row, self.global(k, a)));
                        }
                    }
                    At::Node { k } => {
                        for a in 0..N {
                            s.push((row, self.x_index(k) + a));
                        }
                    }
                }
            }
        }
        for k in 0..self.mesh.intervals() {
            for j in 1..self.mesh.substeps[k] {
                for i in 0..self.limited.len() {
                    let row = self.limit_row(k, j, i);
                    for a in 0..Self::L {
                        s.push((row, self.global(k, a)));
                    }
                }
            }
        }
        s
    }

    fn build_hessian_structure(&mut self) {
        let mut index: HashMap<(usize, usize), usize> = HashMap::new();
        let mut hess = vec![];
        // The index into `hess` of the lower-triangle entry of (a, b), added if new.
        let mut entry = |a: usize, b: usize| {
            let key = (a.max(b), a.min(b));
            *index.entry(key).or_insert_with(|| {
                hess.push(key);
                hess.len() - 1
            })
        };
        let mut maps = vec![];
        for k in 0..self.mesh.intervals() {
            let mut map = vec![];
            for a in 0..Self::L {
                for b in 0..=a {
                    map.push((a, b, entry(self.global(k, a), self.global(k, b))));
                }
            }
            maps.push(map);
        }
        let steps = self.rate.as_ref().map_or(&[][..], |r| &r.steps[..]);
        self.rate_hess = steps
            .iter()
            .map(|&(k, j)| {
                let (a, b) = (self.v_index(k) + j, self.v_index(k + 1) + j);
                [entry(a, a), entry(b, b), entry(b, a)]
            })
            .collect();
        self.hess = hess;
        self.hess_map = maps;
    }

    /// Splits z into T, the node states and the scaled torques.
    fn unpack(&self, z: &[f64]) -> Unpacked<N> {
        let kk = self.mesh.intervals();
        let nodes = (0..=kk)
            .map(|k| {
                let i = self.x_index(k);
                State {
                    q: std::array::from_fn(|j| z[i + j]),
                    qd: std::array::from_fn(|j| z[i + N + j]),
                }
            })
            .collect();
        let v = (0..kk)
            .map(|k| std::array::from_fn(|j| z[self.v_index(k) + j]))
            .collect();
        (z[0], nodes, v)
    }

    /// The clearance of every pair at `q`, in any Real.
    fn clearances<T: Real>(&self, q: &[T; N]) -> Vec<T> {
        let joints = self.p.chain.joint_positions_real(q);
        self.pairs
            .iter()
            .map(|&(l, o)| {
                capsule_clearance_real(
                    joints[l],
                    joints[l + 1],
                    self.p.radii[l],
                    &self.p.obstacles[o],
                )
            })
            .collect()
    }

    /// The joints with a finite limit and no rows whose motion at `z` passes the bound
    /// ([`JOINT_LIMIT_BUFFER_RAD`] inside the limit) at an interior substep end.
    fn unguarded_passes(&self, z: &[f64]) -> Vec<usize> {
        let lim = self.p.chain.position_limits();
        let open: Vec<usize> = (0..N)
            .filter(|i| !self.limited.contains(i))
            .filter(|&i| lim[i][0].is_finite() || lim[i][1].is_finite())
            .collect();
        if open.is_empty() {
            return vec![];
        }
        let (t, nodes, v) = self.unpack(z);
        let mut passed = [false; N];
        for k in 0..self.mesh.intervals() {
            let u: [f64; N] = std::array::from_fn(|i| v[k][i] * self.p.chain.torque_limits()[i]);
            self.interval(k, nodes[k].q, nodes[k].qd, u, t, |_, q| {
                for &i in &open {
                    let [lo, hi] = lim[i];
                    passed[i] |=
                        q[i] < lo + JOINT_LIMIT_BUFFER_RAD || q[i] > hi - JOINT_LIMIT_BUFFER_RAD;
                }
            });
        }
        open.into_iter().filter(|&i| passed[i]).collect()
    }

    /// Interval k in any Real: the end state, and `sample` called after each interior
    /// substep with its index j (1-based) and q.
    fn interval<T: Real>(
        &self,
        k: usize,
        q0: [T; N],
        v0: [T; N],
        u: [T; N],
        t_final: T,
        mut sample: impl FnMut(usize, &[T; N]),
    ) -> ([T; N], [T; N]) {
        let m = self.mesh.substeps[k];
        let h = t_final * (self.mesh.fractions[k] / m as f64);
        let (mut q, mut qd) = (q0, v0);
        for j in 1..=m {
            (q, qd) = rk4_second_order(&q, &qd, h, |a, b| self.p.chain.accel(a, b, &u));
            if j < m {
                sample(j, &q);
            }
        }
        (q, qd)
    }

    /// Interval k by the closed-form sensitivities.
    fn eval_interval(
        &self,
        k: usize,
        t_final: f64,
        x: &State<[f64; N]>,
        v: &[f64; N],
    ) -> IntervalEval {
        let l = Self::L;
        let chain = self.p.chain;
        let m = self.mesh.substeps[k];
        let h = t_final * (self.mesh.fractions[k] / m as f64);
        let dh = self.mesh.fractions[k] / m as f64; // dh/dT
        let u: [f64; N] = std::array::from_fn(|i| v[i] * chain.torque_limits()[i]);
        // State and its sensitivity rows (2N x L), q first.
        let mut y: Vec<f64> = x.q.iter().chain(&x.qd).copied().collect();
        let mut s = vec![0.0; 2 * N * l];
        for i in 0..2 * N {
            s[i * l + i] = 1.0;
        }
        let mut samples = vec![];
        let mut positions = vec![];
        // f(y) and its sensitivity from the state's sensitivity sy.
        let stage = |y: &[f64], sy: &[f64]| -> (Vec<f64>, Vec<f64>) {
            let q: [f64; N] = std::array::from_fn(|i| y[i]);
            let qd: [f64; N] = std::array::from_fn(|i| y[N + i]);
            let (a, aq, av, au) = chain.accel_jacobians(&q, &qd, &u, true);
            let mut f = vec![0.0; 2 * N];
            let mut df = vec![0.0; 2 * N * l];
            for i in 0..N {
                f[i] = qd[i];
                f[N + i] = a[i];
                df[i * l..(i + 1) * l].copy_from_slice(&sy[(N + i) * l..(N + i + 1) * l]);
                for c in 0..l {
                    let mut acc = 0.0;
                    for j in 0..N {
                        acc += aq[i][j] * sy[j * l + c] + av[i][j] * sy[(N + j) * l + c];
                    }
                    df[(N + i) * l + c] = acc;
                }
                for j in 0..N {
                    df[(N + i) * l + 2 * N + j] += au[i][j] * chain.torque_limits()[j];
                }
            }
            (f, df)
        };
        // y + c f and its sensitivity (c = c0 h, with dc/dT = c0 dh).
        let step =
            |y: &[f64], sy: &[f64], f: &[f64], df: &[f64], c0: f64| -> (Vec<f64>, Vec<f64>) {
                let c = c0 * h;
                let yn: Vec<f64> = (0..2 * N).map(|i| y[i] + c * f[i]).collect();
                let mut sn: Vec<f64> = (0..2 * N * l).map(|i| sy[i] + c * df[i]).collect();
                for i in 0..2 * N {
                    sn[i * l + 3 * N] += c0 * dh * f[i];
                }
                (yn, sn)
            };
        for j in 1..=m {
            let (f1, d1) = stage(&y, &s);
            let (y2, s2) = step(&y, &s, &f1, &d1, 0.5);
            let (f2, d2) = stage(&y2, &s2);
            let (y3, s3) = step(&y, &s, &f2, &d2, 0.5);
            let (f3, d3) = stage(&y3, &s3);
            let (y4, s4) = step(&y, &s, &f3, &d3, 1.0);
            let (f4, d4) = stage(&y4, &s4);
            let comb = |a: &[f64], b: &[f64], c: &[f64], d: &[f64], i: usize| {
                a[i] + b[i] * 2.0 + c[i] * 2.0 + d[i]
            };
            let sixth = h * (1.0 / 6.0);
            let fsum: Vec<f64> = (0..2 * N).map(|i| comb(&f1, &f2, &f3, &f4, i)).collect();
            for i in 0..2 * N {
                y[i] += sixth * fsum[i];
            }
            for i in 0..2 * N * l {
                s[i] += sixth * comb(&d1, &d2, &d3, &d4, i);
            }
            for i in 0..2 * N {
                s[i * l + 3 * N] += dh * (1.0 / 6.0) * fsum[i];
            }
            if j < m && !self.limited.is_empty() {
                positions.push((y[..N].to_vec(), s[..N * l].to_vec()));
            }
            if j < m && !self.pairs.is_empty() {
                let q: [Dual<N>; N] = std::array::from_fn(|i| Dual::var(y[i], i));
                let cs = self.clearances(&q);
                samples.push(
                    cs.iter()
                        .map(|c| {
                            let g = (0..l)
                                .map(|col| (0..N).map(|i| c.d[i] * s[i * l + col]).sum())
                                .collect();
                            (c.v, g)
                        })
                        .collect(),
                );
            }
        }
        IntervalEval {
            end: y,
            end_jac: s,
            samples,
            positions,
        }
    }

    fn refresh(&mut self, z: &[f64]) {
        if self.cache_x == z {
            return;
        }
        let (t, nodes, v) = self.unpack(z);
        let kk = self.mesh.intervals();
        let cache: Vec<IntervalEval> = (0..kk)
            .into_par_iter()
            .map(|k| self.eval_interval(k, t, &nodes[k], &v[k]))
            .collect();
        self.cache = cache;
        self.cache_x = z.to_vec();
    }

    /// The exact Hessian contribution of interval k with jets of its K = 3N + 1 locals.
    fn interval_hessian<const K: usize, const H: usize>(
        &self,
        k: usize,
        z: &[f64],
        lambda: &[f64],
    ) -> Vec<f64> {
        assert_eq!(K, Self::L, "jets need K = 3N + 1");
        assert_eq!(H, K * (K + 1) / 2, "and H = K (K + 1) / 2");
        let xi = self.x_index(k);
        let vi = self.v_index(k);
        let q0: [Jet<K, H>; N] = std::array::from_fn(|i| Jet::var(z[xi + i], i));
        let v0: [Jet<K, H>; N] = std::array::from_fn(|i| Jet::var(z[xi + N + i], N + i));
        let u: [Jet<K, H>; N] = std::array::from_fn(|i| {
            Jet::var(z[vi + i], 2 * N + i) * self.p.chain.torque_limits()[i]
        });
        let t = Jet::var(z[0], 3 * N);
        let mut acc = [0.0; H];
        let add = |acc: &mut [f64; H], j: &Jet<K, H>, w: f64| {
            if w != 0.0 {
                for (a, h) in acc.iter_mut().zip(&j.h) {
                    *a += w * h;
                }
            }
        };
        let (qe, ve) = self.interval(k, q0, v0, u, t, |j, q| {
            for (i, &joint) in self.limited.iter().enumerate() {
                add(&mut acc, &q[joint], lambda[self.limit_row(k, j, i)]);
            }
            let Some(&i) = self.inside[k].get(j - 1) else {
                return;
            };
            for (p, c) in self.clearances(q).iter().enumerate() {
                add(&mut acc, c, lambda[self.clearance_row(i, p)]);
            }
        });
        for i in 0..N {
            add(&mut acc, &qe[i], lambda[k * 2 * N + i]);
            add(&mut acc, &ve[i], lambda[k * 2 * N + N + i]);
        }
        // The clearance at this interval's start node belongs to its q_k block.
        if let Some(i) = self.node_sample[k] {
            let q: [Jet<K, H>; N] = std::array::from_fn(|j| Jet::var(z[xi + j], j));
            for (p, c) in self.clearances(&q).iter().enumerate() {
                add(&mut acc, c, lambda[self.clearance_row(i, p)]);
            }
        }
        self.hess_map[k]
            .iter()
            .map(|&(a, b, _)| acc[a * (a + 1) / 2 + b])
            .collect()
    }
}

/// Dispatches the const-generic jet width K = 3N + 1 (and its packed Hessian's
/// K (K + 1) / 2) for N = 1..=6.
macro_rules! with_jets {
    ($self:ident, $k:expr, $z:expr, $l:expr) => {
        match N {
            1 => $self.interval_hessian::<4, 10>($k, $z, $l),
            2 => $self.interval_hessian::<7, 28>($k, $z, $l),
            3 => $self.interval_hessian::<10, 55>($k, $z, $l),
            4 => $self.interval_hessian::<13, 91>($k, $z, $l),
            5 => $self.interval_hessian::<16, 136>($k, $z, $l),
            6 => $self.interval_hessian::<19, 190>($k, $z, $l),
            _ => unreachable!("chains have 1 to 6 links"),
        }
    };
}

impl<const N: usize, M: Dynamics<N>> Nlp for Transcription<'_, N, M> {
    fn n(&self) -> usize {
        self.n_vars()
    }
    fn m(&self) -> usize {
        *self.limit_rows.last().expect("K + 1 entries")
    }
    fn bounds(&self) -> Bounds {
        let n = self.n_vars();
        let kk = self.mesh.intervals();
        let mut xl = vec![-2e19; n];
        let mut xu = vec![2e19; n];
        // T: positive, and at most MAX_STRETCH times the guess the substeps were sized for
        // (beyond it they would grow past their bound, and the clearance samples apart).
        xl[0] = 1e-3;
        xu[0] = MAX_STRETCH * self.t_guess;
        let lim = self.p.chain.position_limits();
        for k in 0..=kk {
            let i = self.x_index(k);
            for j in 0..N {
                if lim[j][0].is_finite() {
                    xl[i + j] = lim[j][0] + JOINT_LIMIT_BUFFER_RAD;
                }
                if lim[j][1].is_finite() {
                    xu[i + j] = lim[j][1] - JOINT_LIMIT_BUFFER_RAD;
                }
            }
            let fixed = if k == 0 {
                Some(self.p.start)
            } else if k == kk {
                Some(self.p.goal)
            } else {
                None
            };
            if let Some(s) = fixed {
                for j in 0..N {
                    (xl[i + j], xu[i + j]) = (s.q[j], s.q[j]);
                    (xl[i + N + j], xu[i + N + j]) = (s.qd[j], s.qd[j]);
                }
            }
        }
        for k in 0..kk {
            for j in 0..N {
                xl[self.v_index(k) + j] = -1.0;
                xu[self.v_index(k) + j] = 1.0;
            }
        }
        let m = self.m();
        let mut gl = vec![0.0; m];
        let mut gu = vec![0.0; m];
        for r in kk * 2 * N..self.limit_rows[0] {
            gl[r] = self.p.margin;
            gu[r] = 2e19;
        }
        for k in 0..kk {
            for j in 1..self.mesh.substeps[k] {
                for (i, &joint) in self.limited.iter().enumerate() {
                    let r = self.limit_row(k, j, i);
                    let [lo, hi] = lim[joint];
                    gl[r] = if lo.is_finite() {
                        lo + JOINT_LIMIT_BUFFER_RAD
                    } else {
                        -2e19
                    };
                    gu[r] = if hi.is_finite() {
                        hi - JOINT_LIMIT_BUFFER_RAD
                    } else {
                        2e19
                    };
                }
            }
        }
        Bounds {
            x_lower: xl,
            x_upper: xu,
            g_lower: gl,
            g_upper: gu,
        }
    }
    fn objective(&mut self, z: &[f64]) -> f64 {
        let Some(r) = &self.rate else {
            return z[0];
        };
        let sum: f64 = r
            .steps
            .iter()
            .map(|&(k, j)| (z[self.v_index(k + 1) + j] - z[self.v_index(k) + j]).powi(2))
            .sum();
        z[0] + r.weight_s * sum
    }
    fn gradient(&mut self, z: &[f64], g: &mut [f64]) {
        g.fill(0.0);
        g[0] = 1.0;
        if let Some(r) = &self.rate {
            for &(k, j) in &r.steps {
                let (a, b) = (self.v_index(k) + j, self.v_index(k + 1) + j);
                let d = 2.0 * r.weight_s * (z[b] - z[a]);
                g[b] += d;
                g[a] -= d;
            }
        }
    }
    fn constraints(&mut self, z: &[f64], g: &mut [f64]) {
        self.refresh(z);
        let (_, nodes, _) = self.unpack(z);
        for (k, e) in self.cache.iter().enumerate() {
            let next = &nodes[k + 1];
            for i in 0..N {
                g[k * 2 * N + i] = e.end[i] - next.q[i];
                g[k * 2 * N + N + i] = e.end[N + i] - next.qd[i];
            }
        }
        for (i, at) in self.samples.iter().enumerate() {
            let cs: Vec<f64> = match *at {
                At::Inside { k, j } => self.cache[k].samples[j - 1].iter().map(|c| c.0).collect(),
                At::Node { k } => self.clearances(&nodes[k].q),
            };
            for (p, c) in cs.into_iter().enumerate() {
                g[self.clearance_row(i, p)] = c;
            }
        }
        for (k, e) in self.cache.iter().enumerate() {
            for (j, (q, _)) in e.positions.iter().enumerate() {
                for (i, &joint) in self.limited.iter().enumerate() {
                    g[self.limit_row(k, j + 1, i)] = q[joint];
                }
            }
        }
    }
    fn jacobian_structure(&self) -> Vec<(usize, usize)> {
        self.jac.clone()
    }
    fn jacobian_values(&mut self, z: &[f64], vals: &mut [f64]) {
        self.refresh(z);
        let l = Self::L;
        let mut n = 0;
        for e in &self.cache {
            for r in 0..2 * N {
                vals[n..n + l].copy_from_slice(&e.end_jac[r * l..(r + 1) * l]);
                vals[n + l] = -1.0;
                n += l + 1;
            }
        }
        let (_, nodes, _) = self.unpack(z);
        for at in &self.samples {
            match *at {
                At::Inside { k, j } => {
                    for (_, grad) in &self.cache[k].samples[j - 1] {
                        vals[n..n + l].copy_from_slice(grad);
                        n += l;
                    }
                }
                At::Node { k } => {
                    let q: [Dual<N>; N] = std::array::from_fn(|i| Dual::var(nodes[k].q[i], i));
                    for c in self.clearances(&q) {
                        vals[n..n + N].copy_from_slice(&c.d);
                        n += N;
                    }
                }
            }
        }
        for e in &self.cache {
            for (_, rows) in &e.positions {
                for &joint in &self.limited {
                    vals[n..n + l].copy_from_slice(&rows[joint * l..(joint + 1) * l]);
                    n += l;
                }
            }
        }
    }
    fn hessian_structure(&self) -> Option<Vec<(usize, usize)>> {
        Some(self.hess.clone())
    }
    fn hessian_values(&mut self, z: &[f64], sigma: f64, lambda: &[f64], vals: &mut [f64]) {
        // T is linear in z: the objective contributes only its rate penalty.
        let blocks: Vec<Vec<f64>> = (0..self.mesh.intervals())
            .into_par_iter()
            .map(|k| with_jets!(self, k, z, lambda))
            .collect();
        vals.fill(0.0);
        for (k, b) in blocks.iter().enumerate() {
            for (e, &(_, _, idx)) in self.hess_map[k].iter().enumerate() {
                vals[idx] += b[e];
            }
        }
        if let Some(r) = &self.rate {
            let w = 2.0 * sigma * r.weight_s;
            for &[aa, bb, ba] in &self.rate_hess {
                vals[aa] += w;
                vals[bb] += w;
                vals[ba] -= w;
            }
        }
    }
}

/// How close to a limit a joint's guess must come for the joint to be guarded by rows
/// from the start (rad), if its range is a full turn or more.
const LIMIT_GUARD_RAD: f64 = 0.5;

/// The joints guarded by limit rows from the first solve: those whose range is under a
/// full turn (a limit by design, which the optimum often rides: the 3-link wrist reaches
/// its 2.6 rad limit from seeds 2.1 rad away) and those that `guess`, sampled at the
/// mesh's substep ends, brings within [`LIMIT_GUARD_RAD`] of a limit. The others (the
/// paper's arm, limits 0.7 to 4 rad beyond its motions) are guarded only where their
/// solution passes the bound between the nodes, and then solved again: the rows cost
/// the paper's arm 12 % of a global plan's work, most of it in the linear solver.
fn guarded_joints<const N: usize>(
    p: &Problem<N, impl Dynamics<N>>,
    mesh: &Mesh,
    guess: &Trajectory<N>,
) -> Vec<usize> {
    let lim = p.chain.position_limits();
    let t_guess = guess.duration();
    let nodes = mesh.nodes();
    let mut near: [bool; N] =
        std::array::from_fn(|i| lim[i][1] - lim[i][0] < std::f64::consts::TAU);
    for k in 0..mesh.intervals() {
        for j in 0..=mesh.substeps[k] {
            let q = guess.state_at(mesh.substep_end(&nodes, k, j) * t_guess).q;
            for i in 0..N {
                let [lo, hi] = lim[i];
                near[i] |= q[i] - lo < LIMIT_GUARD_RAD || hi - q[i] < LIMIT_GUARD_RAD;
            }
        }
    }
    (0..N).filter(|&i| near[i]).collect()
}

/// Solves the problem on `mesh` from `guess`.
pub fn solve<const N: usize>(
    p: &Problem<N, impl Dynamics<N>>,
    mesh: &Mesh,
    guess: &Trajectory<N>,
    opts: &DirectOptions,
) -> Result<DirectSolution<N>> {
    if !(1..=6).contains(&N) {
        return Err(Error::invalid(
            "direct planner",
            "links",
            N,
            "chains have 1 to 6 links",
        ));
    }
    let t0 = std::time::Instant::now();
    let t_guess = guess.duration();
    let guarded = guarded_joints(p, mesh, guess);
    let mut tr = Transcription::new(*p, mesh.clone(), t_guess, opts.rate.clone(), guarded);
    let kk = mesh.intervals();
    let mut z = vec![0.0; tr.n_vars()];
    z[0] = t_guess;
    let nodes = mesh.nodes();
    for k in 0..=kk {
        let s = if k == 0 {
            p.start
        } else if k == kk {
            p.goal
        } else {
            guess.state_at(nodes[k] * t_guess)
        };
        let i = tr.x_index(k);
        z[i..i + N].copy_from_slice(&s.q);
        z[i + N..i + 2 * N].copy_from_slice(&s.qd);
    }
    for k in 0..kk {
        let u = guess.mean_torque(nodes[k] * t_guess, nodes[k + 1] * t_guess);
        for j in 0..N {
            z[tr.v_index(k) + j] = (u[j] / p.chain.torque_limits()[j]).clamp(-1.0, 1.0);
        }
    }
    let mut sol = nlp::solve(&mut tr, &z, &opts.solver)?;
    // A joint left unguarded whose motion passed its bound between the nodes gets its
    // rows, and the problem is solved again from the solution.
    loop {
        let passed = tr.unguarded_passes(&sol.x);
        if passed.is_empty() {
            break;
        }
        let mut limited = tr.limited.clone();
        limited.extend(passed);
        limited.sort_unstable();
        tr = Transcription::new(*p, mesh.clone(), t_guess, opts.rate.clone(), limited);
        let mut again = opts.solver.clone();
        again.warm = true;
        again.mu_init = again.mu_init.min(1e-6);
        sol = nlp::solve(&mut tr, &sol.x, &again)?;
    }
    let (t, nodes, scaled) = tr.unpack(&sol.x);
    let mut samples = vec![];
    let times = mesh.nodes();
    for (i, at) in tr.samples.iter().enumerate() {
        let f = match *at {
            At::Inside { k, j } => mesh.substep_end(&times, k, j),
            At::Node { k } => times[k],
        };
        for (pi, &(link, obstacle)) in tr.pairs.iter().enumerate() {
            let row = tr.clearance_row(i, pi);
            samples.push(ClearanceSample {
                t: f * t,
                link,
                obstacle,
                clearance: sol.g[row],
                multiplier: -sol.mult_g[row],
            });
        }
    }
    let torques = scaled
        .iter()
        .map(|v| std::array::from_fn(|j| v[j] * p.chain.torque_limits()[j]))
        .collect();
    Ok(DirectSolution {
        t_final: t,
        mesh: mesh.clone(),
        nodes,
        torques,
        scaled,
        samples,
        nlp: sol,
        solve_s: t0.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::base::model::{ArmSpec, Chain};

    fn problem<'a>(chain: &'a Chain<2>, radii: &'a [f64], obs: &'a [Obstacle]) -> Problem<'a, 2> {
        Setting {
            chain,
            radii,
            obstacles: obs,
            margin: 0.01,
            start: State::rest([0.0, 0.0]),
        }
        .to(State::rest([0.76, -std::f64::consts::TAU]))
    }

    #[test]
    fn closed_form_jacobian_and_jet_hessian_agree_with_ad_and_differences() {
        let chain = ArmSpec::geering().chain::<2>().unwrap();
        let radii = [0.02, 0.02];
        let obs = [Obstacle::Circle {
            center_m: [0.5, 0.3],
            radius_m: 0.05,
        }];
        let p = problem(&chain, &radii, &obs);
        let mesh = Mesh::uniform(3, 1.0, 0.05);
        let tr = Transcription::new(p, mesh, 1.0, None, vec![0, 1]);
        let x = State {
            q: [0.3, -1.2],
            qd: [1.1, -4.0],
        };
        let v = [0.7, -0.4];
        let t = 0.9;
        let e = tr.eval_interval(1, t, &x, &v);
        // Against the jets' first derivatives (AD of the same RK4 map).
        let mut z = vec![0.0; tr.n_vars()];
        z[0] = t;
        let xi = tr.x_index(1);
        z[xi..xi + 2].copy_from_slice(&x.q);
        z[xi + 2..xi + 4].copy_from_slice(&x.qd);
        let vi = tr.v_index(1);
        z[vi..vi + 2].copy_from_slice(&v);
        let q0: [Jet<7, 28>; 2] = std::array::from_fn(|i| Jet::var(x.q[i], i));
        let v0: [Jet<7, 28>; 2] = std::array::from_fn(|i| Jet::var(x.qd[i], 2 + i));
        let u: [Jet<7, 28>; 2] =
            std::array::from_fn(|i| Jet::var(v[i], 4 + i) * chain.torque_limits()[i]);
        let mut jet_samples = vec![];
        let mut jet_positions = vec![];
        let (qe, ve) = tr.interval(1, q0, v0, u, Jet::var(t, 6), |_, q| {
            jet_samples.push(tr.clearances(q));
            jet_positions.push(*q);
        });
        let ends: Vec<Jet<7, 28>> = qe.iter().chain(&ve).copied().collect();
        for (r, j) in ends.iter().enumerate() {
            assert!((e.end[r] - j.v).abs() < 1e-14);
            for c in 0..7 {
                let d = (e.end_jac[r * 7 + c] - j.g[c]).abs();
                assert!(d < 1e-11 * (1.0 + j.g[c].abs()), "row {r} col {c}: {d:e}");
            }
        }
        assert_eq!(e.samples.len(), jet_samples.len());
        for (a, b) in e.samples.iter().zip(&jet_samples) {
            for (pa, pb) in a.iter().zip(b) {
                assert!((pa.0 - pb.v).abs() < 1e-15);
                for c in 0..7 {
                    assert!(
                        (pa.1[c] - pb.g[c]).abs() < 1e-11,
                        "{} vs {}",
                        pa.1[c],
                        pb.g[c]
                    );
                }
            }
        }
        // The limit rows: both joints are limited, one row each per interior substep.
        assert_eq!(tr.limited, vec![0, 1]);
        assert_eq!(e.positions.len(), jet_positions.len());
        for ((q, rows), jq) in e.positions.iter().zip(&jet_positions) {
            for i in 0..2 {
                assert!((q[i] - jq[i].v).abs() < 1e-15);
                for c in 0..7 {
                    let d = (rows[i * 7 + c] - jq[i].g[c]).abs();
                    assert!(d < 1e-11 * (1.0 + jq[i].g[c].abs()), "q{i} col {c}: {d:e}");
                }
            }
        }
        // The jets' Hessian against central differences of the closed-form Jacobian.
        let lambda: Vec<f64> = (0..tr.m())
            .map(|i| ((i * 7919) % 13) as f64 / 13.0 - 0.4)
            .collect();
        let hb = tr.interval_hessian::<7, 28>(1, &z, &lambda);
        let grad_l = |z: &[f64]| -> Vec<f64> {
            let (tt, nodes, vv) = tr.unpack(z);
            let e = tr.eval_interval(1, tt, &nodes[1], &vv[1]);
            let mut g = vec![0.0; 7];
            for r in 0..4 {
                for c in 0..7 {
                    g[c] += lambda[4 + r] * e.end_jac[r * 7 + c];
                }
            }
            for (jj, smp) in e.samples.iter().enumerate() {
                let i = tr.inside[1][jj];
                for (pp, (_, gr)) in smp.iter().enumerate() {
                    for c in 0..7 {
                        g[c] += lambda[tr.clearance_row(i, pp)] * gr[c];
                    }
                }
            }
            for (jj, (_, rows)) in e.positions.iter().enumerate() {
                for i in 0..2 {
                    for c in 0..7 {
                        g[c] += lambda[tr.limit_row(1, jj + 1, i)] * rows[i * 7 + c];
                    }
                }
            }
            // The node sample at interval 1's start (node 1) on q_1.
            if let Some(i) = tr.node_sample[1] {
                let q: [Dual<2>; 2] = std::array::from_fn(|j| Dual::var(nodes[1].q[j], j));
                for (pp, c) in tr.clearances(&q).iter().enumerate() {
                    for j in 0..2 {
                        g[j] += lambda[tr.clearance_row(i, pp)] * c.d[j];
                    }
                }
            }
            g
        };
        let step = 1e-6;
        for (e_idx, &(a, b, _)) in tr.hess_map[1].iter().enumerate() {
            let gb = tr.global(1, b);
            let (mut zp, mut zm) = (z.clone(), z.clone());
            zp[gb] += step;
            zm[gb] -= step;
            let fd = (grad_l(&zp)[a] - grad_l(&zm)[a]) / (2.0 * step);
            // Central differences of exact gradients: ~1e-12 relative truncation, 1e-10
            // round-off at this step.
            assert!(
                (hb[e_idx] - fd).abs() < 1e-6 * (1.0 + fd.abs()),
                "H[{a}][{b}] = {} vs {fd}",
                hb[e_idx]
            );
        }
    }

    /// The paper's arm to (2.5, -1), phi unlimited and psi limited to `psi` (rad), solved
    /// on 30 intervals from the straight line (psi from 0 to -1); psi's least value along
    /// the motion at every substep end, T (s), and the guarded joints.
    fn least_psi(psi: Option<[f64; 2]>) -> (f64, f64, Vec<usize>) {
        let mut spec = ArmSpec::geering();
        spec.links[0].position_limits_rad = None;
        spec.links[1].position_limits_rad = psi;
        let chain = spec.chain::<2>().unwrap();
        let radii = [0.02, 0.02];
        let p = Setting {
            chain: &chain,
            radii: &radii,
            obstacles: &[],
            margin: 0.01,
            start: State::rest([0.0, 0.0]),
        }
        .to(State::rest([2.5, -1.0]));
        let t0 = 1.6;
        let line = Trajectory {
            times: vec![0.0, t0],
            states: vec![p.start, p.goal],
            torques: vec![[0.0, 0.0]],
        };
        let mesh = Mesh::uniform(30, t0, 5e-3);
        let sol = solve(&p, &mesh, &line, &DirectOptions::default()).unwrap();
        let least = sol
            .trajectory(&chain)
            .states
            .iter()
            .map(|s| s.q[1])
            .fold(f64::INFINITY, f64::min);
        (least, sol.t_final, guarded_joints(&p, &mesh, &line))
    }

    #[test]
    fn a_joint_left_unguarded_that_passes_its_bound_is_guarded_and_solved_again() {
        // Unlimited, psi dips to -2.735 rad on the way (measured).
        let (free_least, free_t, _) = least_psi(None);
        assert!(free_least < -2.5, "{free_least}");
        // psi in [-2.3, 4.1]: a range over a full turn, 1.3 rad from the guess, so no rows
        // at first. The first solve rides the bound at its nodes and passes it between
        // them (to -2.30416, measured with the second solve left out); the rows bring the
        // motion inside (to -2.2999, the bound).
        let lo = -2.3;
        let (least, t, guarded) = least_psi(Some([lo, lo + 6.4]));
        assert!(guarded.is_empty(), "{guarded:?}");
        assert!(least >= lo + JOINT_LIMIT_BUFFER_RAD - 1e-9, "{least}");
        assert!(t >= free_t - 1e-9, "{t} < {free_t}");
    }

    #[test]
    fn rate_penalty_gradient_and_hessian_agree_with_differences() {
        let chain = ArmSpec::geering().chain::<2>().unwrap();
        let radii = [0.02, 0.02];
        let p = problem(&chain, &radii, &[]);
        let rate = RatePenalty {
            weight_s: 0.3,
            steps: vec![(0, 0), (1, 0), (1, 1)],
        };
        let mut tr =
            Transcription::new(p, Mesh::uniform(3, 1.0, 0.05), 1.0, Some(rate), vec![0, 1]);
        let z: Vec<f64> = (0..tr.n_vars())
            .map(|i| ((i * 7919) % 17) as f64 / 17.0 - 0.5)
            .collect();
        // The objective from its definition: T plus the weighted squared steps.
        let v = |z: &[f64], k: usize, j: usize| z[tr.v_index(k) + j];
        let want = z[0]
            + 0.3
                * ((v(&z, 1, 0) - v(&z, 0, 0)).powi(2)
                    + (v(&z, 2, 0) - v(&z, 1, 0)).powi(2)
                    + (v(&z, 2, 1) - v(&z, 1, 1)).powi(2));
        assert!((tr.objective(&z) - want).abs() < 1e-15);
        let mut g = vec![0.0; z.len()];
        tr.gradient(&z, &mut g);
        let step = 1e-6;
        for i in 0..z.len() {
            let (mut zp, mut zm) = (z.clone(), z.clone());
            zp[i] += step;
            zm[i] -= step;
            let fd = (tr.objective(&zp) - tr.objective(&zm)) / (2.0 * step);
            // A quadratic: central differences are exact up to round-off (1e-10 here).
            assert!((g[i] - fd).abs() < 1e-8, "dJ/dz[{i}] = {} vs {fd}", g[i]);
        }
        // With zero multipliers only the penalty enters the Hessian: 2 w sigma [1 -1; -1 1].
        let sigma = 0.7;
        let mut h = vec![0.0; tr.hess.len()];
        tr.hessian_values(&z, sigma, &vec![0.0; tr.m()], &mut h);
        let mut dense = HashMap::new();
        for (e, &(a, b)) in tr.hess.iter().enumerate() {
            *dense.entry((a, b)).or_insert(0.0) += h[e];
        }
        for (a, b) in tr.hess.clone() {
            let (mut zp, mut zm) = (z.clone(), z.clone());
            zp[b] += step;
            zm[b] -= step;
            let (mut gp, mut gm) = (vec![0.0; z.len()], vec![0.0; z.len()]);
            tr.gradient(&zp, &mut gp);
            tr.gradient(&zm, &mut gm);
            let fd = sigma * (gp[a] - gm[a]) / (2.0 * step);
            assert!((dense[&(a, b)] - fd).abs() < 1e-8, "H[{a}][{b}] vs {fd}");
        }
        assert_eq!(tr.rate_hess.len(), 3);
    }
}
