//! Mesh refinement of a direct solution: intervals split where the torques are not
//! saturated or the integration error is large, substeps added where RK4 is coarse,
//! rounds until T settles.

use super::transcription::*;
use crate::base::dynamics::Dynamics;
use crate::error::{Error, Result};
use crate::nlp::SolverOptions;

/// The rounds of a mesh refinement and where it ended.
#[derive(Clone, Debug)]
pub struct Refined<const N: usize> {
    pub solution: DirectSolution<N>,
    /// (intervals, T (s), IPOPT iterations) per round.
    pub rounds: Vec<(usize, f64, usize)>,
    /// |T - T_previous| / T of the last round.
    pub change: f64,
    /// The change fell below the tolerance.
    pub converged: bool,
    /// The refinement stopped because its caller accepted the solution
    /// ([`refine_until`]).
    pub accepted: bool,
    /// IPOPT iterations over all rounds.
    pub iterations: usize,
    /// The final solution's largest RK4 error of one interval (rad, rad/s, step doubling).
    pub integration_error: f64,
}

/// Settings of a mesh refinement.
#[derive(Clone, Debug)]
pub struct RefineOptions {
    /// Intervals of the first mesh.
    pub intervals: usize,
    /// Stop when T changes by less than this fraction between rounds.
    pub rel_tol: f64,
    pub max_rounds: usize,
    /// Stop refining beyond this many intervals.
    pub max_intervals: usize,
    pub direct: DirectOptions,
}

impl Default for RefineOptions {
    fn default() -> Self {
        RefineOptions {
            intervals: 40,
            rel_tol: 1e-6,
            max_rounds: 10,
            max_intervals: 2000,
            direct: DirectOptions::default(),
        }
    }
}

/// Whether interval k of a solution has a torque off its bounds (a switch inside it, or a
/// non-bang arc).
fn unsaturated<const N: usize>(s: &DirectSolution<N>, k: usize) -> bool {
    s.scaled[k].iter().any(|v| v.abs() < 1.0 - SATURATED)
}

/// Interval k's torques: +1 or -1 at a bound (within [`SATURATED`]), 0 off them.
fn saturation<const N: usize>(s: &DirectSolution<N>, k: usize) -> [i8; N] {
    s.scaled[k].map(|v| {
        if v >= 1.0 - SATURATED {
            1
        } else if v <= SATURATED - 1.0 {
            -1
        } else {
            0
        }
    })
}

/// |v| within this of 1 counts as saturated: the interior point leaves 1 - |v| = mu / z,
/// up to 6e-4 beside a switch where the bound's multiplier z (the switching function)
/// is small, while an interval that holds a switch sits far inside (|v| <= 0.9 there on
/// global_around).
pub const SATURATED: f64 = 1e-3;

/// Parts an interval with a switch is cut into per round: the switch is then located 4x
/// closer (T's error falls about 10x per round on the type-3 motion).
const SPLIT: usize = 4;

/// Largest RK4 error of one interval the refinement leaves (rad, rad/s, by step
/// doubling): the light outer links of the 6-link chain reach 40 rad/s within 8 ms of
/// rest, and 1 to 3 substeps of 2 to 8 ms left 1.6e-3 there; the optimum exploited it
/// and its replay missed the goal by 0.11 rad. At 1e-7, a terminal correction of the
/// free torques lands the replay on the goal to 1e-9 (POLISH_TERMINAL).
pub const INTEGRATION_TOL: f64 = 1e-7;

/// Substeps that bring an interval's RK4 error `err` (from `m` substeps) to
/// [`INTEGRATION_TOL`], by RK4's fourth order with a margin of 1.2 in step length.
/// At most 16x the substeps per round (an error of 6.6e-3; a non-finite one gets that).
fn substeps_for_error(m: usize, err: f64) -> usize {
    if err <= INTEGRATION_TOL {
        m
    } else {
        let grow = 1.2 * (err / INTEGRATION_TOL).powf(0.25);
        ((m as f64) * grow.min(16.0)).ceil() as usize
    }
}

/// The next mesh: every interval whose torque is off its bounds (a switch inside it, or
/// the end of a non-bang arc) is cut in [`SPLIT`] parts, the arc's interior is not;
/// every interval gets substeps no longer than `max_h` (s) (a coarse first mesh may have
/// had longer ones), and enough that its RK4 error `errors[k]` (step doubling) falls to
/// [`INTEGRATION_TOL`].
pub fn refine_mesh<const N: usize>(s: &DirectSolution<N>, errors: &[f64], max_h: f64) -> Mesh {
    let mut fractions = vec![];
    let mut substeps = vec![];
    let kk = s.mesh.intervals();
    let pattern: Vec<[i8; N]> = (0..kk).map(|k| saturation(s, k)).collect();
    for k in 0..kk {
        let (w, m) = (s.mesh.fractions[k], s.mesh.substeps[k]);
        let m = substeps_for_error(m, errors[k]);
        // Inside a non-bang arc (both neighbours off their bounds in the same joints and
        // at the same bounds elsewhere) no torque reaches a bound: the arc needs no 4x
        // split per round, only its ends. Splitting it made the u3 arc of
        // arm3_global_discs take 1578 of 1711 intervals. The price: a jump of the free
        // torque between two such intervals (a switch smeared over three, or a junction)
        // is not located closer. Also splitting where neighbours differ by more than
        // 0.25 / 0.5 / 1.0 of the scaled range gave 703 / 562 / 481 intervals and T
        // within 4e-8 relative of this rule's (0.35242364 s at 232 intervals), in 14 -
        // 16 s instead of 9 s.
        let interior =
            k > 0 && k + 1 < kk && pattern[k - 1] == pattern[k] && pattern[k + 1] == pattern[k];
        if unsaturated(s, k) && !interior {
            let part = crate::base::ode::steps_for(w * s.t_final / SPLIT as f64, max_h)
                .max(m.div_ceil(SPLIT));
            fractions.extend([w / SPLIT as f64; SPLIT]);
            substeps.extend([part; SPLIT]);
        } else {
            fractions.push(w);
            substeps.push(m.max(crate::base::ode::steps_for(w * s.t_final, max_h)));
        }
    }
    Mesh {
        fractions,
        substeps,
    }
}

/// The most T may rise from one refinement round to the next (relative): the
/// discretisation's own change is below 1e-6 on the suite's motions.
const CLIMB: f64 = 1e-4;

/// Direct solves on refined meshes from `seed` until T changes by less than
/// `opts.rel_tol` (relative) between rounds.
pub fn refine<const N: usize>(
    p: &Problem<N, impl Dynamics<N>>,
    seed: &Trajectory<N>,
    opts: &RefineOptions,
) -> Result<Refined<N>> {
    let mesh = Mesh::uniform(opts.intervals, seed.duration(), opts.direct.max_substep_s);
    refine_from(p, solve(p, &mesh, seed, &opts.direct)?, opts)
}

/// As [`refine`], from a solution on a first mesh.
pub fn refine_from<const N: usize>(
    p: &Problem<N, impl Dynamics<N>>,
    first: DirectSolution<N>,
    opts: &RefineOptions,
) -> Result<Refined<N>> {
    refine_until(p, first, opts, &|_| false)
}

/// As [`refine_from`], and also stops after any round (the first solution included)
/// whose solution `done` accepts: where an exact solve certifies the structure the mesh
/// has already found, finer meshes cannot change the plan.
pub fn refine_until<const N: usize>(
    p: &Problem<N, impl Dynamics<N>>,
    first: DirectSolution<N>,
    opts: &RefineOptions,
    done: &dyn Fn(&DirectSolution<N>) -> bool,
) -> Result<Refined<N>> {
    let h = opts.direct.max_substep_s;
    let mut mesh = first.mesh.clone();
    let mut sol = first;
    let mut rounds = vec![(mesh.intervals(), sol.t_final, sol.nlp.iterations)];
    let mut iterations = sol.nlp.iterations;
    let mut change = f64::INFINITY;
    let warm = DirectOptions {
        solver: SolverOptions {
            warm: true,
            // From a solution of the coarser mesh: close, so the barrier starts small (with
            // IPOPT's adaptive barrier, or a large start, the iterates left the homotopy
            // class of the seed on global_around: T 1.85 s instead of 1.0947 s).
            mu_init: 1e-8,
            ..opts.direct.solver.clone()
        },
        ..opts.direct.clone()
    };
    let mut errors = sol.integration_errors(p.chain);
    let settled = |change: f64, errors: &[f64]| {
        change <= opts.rel_tol && errors.iter().all(|e| *e <= INTEGRATION_TOL)
    };
    let mut accepted = done(&sol);
    while !accepted && rounds.len() < opts.max_rounds && !settled(change, &errors) {
        let next = refine_mesh(&sol, &errors, h);
        if next == mesh || next.intervals() > opts.max_intervals {
            break;
        }
        let guess = sol.trajectory(p.chain);
        // A finer mesh can represent the coarser solution, so T may only fall (up to the
        // substeps' own discretisation). A warm start that climbs out of the local optimum
        // is retried cold; if that climbs too, the refinement stops where it was.
        let fell = |s: &DirectSolution<N>| s.t_final <= sol.t_final * (1.0 + CLIMB);
        let s = match solve(p, &next, &guess, &warm) {
            Ok(s) if fell(&s) => s,
            Err(e @ Error::TimeLimit(_)) => return Err(e),
            _ => match solve(p, &next, &guess, &opts.direct) {
                Ok(s) if fell(&s) => s,
                Err(e @ Error::TimeLimit(_)) => return Err(e),
                Ok(_) | Err(_) => break,
            },
        };
        mesh = next;
        change = (s.t_final - sol.t_final).abs() / s.t_final;
        iterations += s.nlp.iterations;
        rounds.push((mesh.intervals(), s.t_final, s.nlp.iterations));
        sol = s;
        errors = sol.integration_errors(p.chain);
        accepted = done(&sol);
    }
    Ok(Refined {
        solution: sol,
        rounds,
        change,
        converged: change <= opts.rel_tol,
        accepted,
        iterations,
        integration_error: errors.iter().copied().fold(0.0, f64::max),
    })
}
