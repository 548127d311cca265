//! Point to point: the plan between two rest states that no global search composes.
//! - [`best_extremal`]: the 2-link arm's certified bang-bang extremal, the fastest over
//!   the given structure or every candidate and every allowed winding (the paper's
//!   section 4);
//! - [`optimal_2`] and [`optimal_n`]: the direct transcription refined and pinned down
//!   ([`optimal::optimise`]), seeded by the straight joint-space line to each goal
//!   winding and by a given path, each timed by the phase plane; for an arm of any joint
//!   count with the n-D lattice's path as one more seed where a grid is asked for.

use crate::base::model::Chain;
use crate::base::path::{JointPath, Line};
use crate::base::units::fmt_angle;
use crate::error::{Error, Result};
use crate::plan::common::structure::{candidates, windings, Goal, Structure};
use crate::plan::common::{Setting, State};
use crate::plan::direct::optimal::{
    self, adjoint_free_exact, pmp_free_exact, Optimal, OptimalOptions, Seed,
};
use crate::plan::global::{self, Lattice};
use crate::plan::indirect::pmp::{self, Extremal, Options};
use crate::plan::search::lattice::{LatticeOptions, LatticePath};

/// A path to seed the direct transcription with, and the words that name it.
pub struct GivenSeed<'a, const N: usize> {
    pub label: &'a str,
    pub path: &'a dyn JointPath<N>,
}

/// The certified extremal from rest at the origin to rest at `goal` (phi_b, psi_b; rad):
/// `structure` in the goal's own winding, every candidate structure in the others (with
/// `same_pose`, psi_b +- 2 pi within the limits); the fastest. None certified:
/// [`Error::NotCertified`] listing each failure.
pub fn best_extremal(
    chain: &Chain<2>,
    goal: [f64; 2],
    structure: Option<&Structure>,
    same_pose: bool,
) -> Result<Extremal> {
    let [phi, psi] = goal;
    let opts = Options::default();
    let mut best: Option<Extremal> = None;
    let mut failures = Vec::new();
    for w in windings(goal, same_pose, chain.position_limits) {
        let w = w[1];
        let goal = Goal::new(phi, w)?;
        let list = match structure {
            Some(st) if w == psi => vec![st.clone()],
            _ => candidates(w),
        };
        let (ok, failed) = pmp::solve_these(chain, &goal, &list, &opts);
        failures.extend(
            failed
                .iter()
                .map(|(st, e)| format!("psi_b {}: {st}: {e}", fmt_angle(w))),
        );
        for e in ok {
            if best.as_ref().is_none_or(|b| e.t_final < b.t_final) {
                best = Some(e);
            }
        }
    }
    best.ok_or_else(|| {
        Error::NotCertified(format!(
            "no certified extremal to phi_b = {phi}, psi_b = {}:\n  {}",
            fmt_angle(psi),
            failures.join("\n  ")
        ))
    })
}

/// The 2-link direct plan from `setting`'s start to rest at `goal` (rad): seeded by the
/// straight line to each allowed winding (with `same_pose`, psi_b +- 2 pi) and by
/// `given`, the exact structure solved by the paper's shooting. `ctx` names the scenario
/// in errors.
pub fn optimal_2(
    setting: &Setting<2>,
    goal: [f64; 2],
    given: Option<GivenSeed<2>>,
    same_pose: bool,
    opts: &OptimalOptions,
    ctx: &str,
) -> Result<Optimal<2>> {
    let chain = setting.chain;
    let lines: Vec<(String, [f64; 2])> = windings(goal, same_pose, chain.position_limits)
        .into_iter()
        .map(|w| (format!("straight line to psi_b = {}", fmt_angle(w[1])), w))
        .collect();
    let seeds = timed_seeds(chain, ctx, setting.start.q, &lines, given, goal)?;
    optimal::optimise(setting, &seeds, opts, &pmp_free_exact(chain, setting.start))
        .map_err(|e| optimal_error(e, ctx))
}

/// The direct plan for an arm of `N` joints from `setting`'s start to rest at `goal`
/// (rad): seeded by the straight line and by `given`, and with `lattice` by the n-D
/// lattice's path ([`global::plan`] with the [`Lattice`] strategy); the exact structure
/// solved and certified through the adjoint. The lattice's path where it was searched.
pub fn optimal_n<const N: usize>(
    setting: &Setting<N>,
    goal: [f64; N],
    given: Option<GivenSeed<N>>,
    lattice: Option<LatticeOptions<N>>,
    opts: &OptimalOptions,
    ctx: &str,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<(Optimal<N>, Option<LatticePath>)> {
    let lines = [("straight line".to_string(), goal)];
    let seeds = timed_seeds(setting.chain, ctx, setting.start.q, &lines, given, goal)?;
    let free = adjoint_free_exact(setting.chain, setting.start);
    match lattice {
        None => Ok((
            optimal::optimise(setting, &seeds, opts, &free).map_err(|e| optimal_error(e, ctx))?,
            None,
        )),
        Some(options) => {
            let strategy = Lattice {
                options,
                seeds: &seeds,
                refine: opts,
                free_exact: &free,
                ctx,
            };
            let problem = setting.to(State::rest(goal));
            let p = global::plan(&problem, &strategy, progress)?;
            Ok((p.optimal, Some(p.lattice)))
        }
    }
}

/// The seeds, each timed by the phase plane: the straight joint-space line from `start`
/// to the end of each of `lines` (label, end, rad), and `given` to `goal`.
fn timed_seeds<const N: usize>(
    chain: &Chain<N>,
    ctx: &str,
    start: [f64; N],
    lines: &[(String, [f64; N])],
    given: Option<GivenSeed<N>>,
    goal: [f64; N],
) -> Result<Vec<Seed<N>>> {
    let mut seeds = vec![];
    for (label, end) in lines {
        let line = Line::new(start, *end)?;
        seeds.push(Seed::timed(chain, label.clone(), &line, *end).map_err(|e| e.in_context(ctx))?);
    }
    if let Some(g) = given {
        seeds
            .push(Seed::timed(chain, g.label.into(), g.path, goal).map_err(|e| e.in_context(ctx))?);
    }
    Ok(seeds)
}

/// The optimal planner's failure in the scenario's context, of its own kind: the safety
/// net stays a plain [`Error::TimeLimit`], any other failure reads as the planner's
/// ([`Error::Context`]).
fn optimal_error(e: Error, ctx: &str) -> Error {
    e.of_planner(&format!("{ctx}: optimal planner"))
}
