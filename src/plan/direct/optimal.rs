//! The time-optimal motion among obstacles, with evidence: seeds -> direct solves on a
//! coarse mesh -> mesh refinement of the best -> the exact structure -> a dense check.
//!
//! Every seed (a motion from the global search, a certified bang-bang optimum, a
//! straight line...) is solved on a coarse mesh; the best few are refined until T
//! settles ([`direct::refine`]). The winner's structure is read off ([`structure::extract`]).
//! Where it is bang-bang, or held on joint limits, with touch points only, the switch,
//! touch, entry and exit times are solved exactly ([`exact::solve_touches`]), or, for a
//! bang-bang structure without contacts, by the caller's exact free solver (the minimum
//! principle for the 2-link arm). A schedule is accepted only after a
//! dense replay with the model shows it clear of every obstacle by the margin, within
//! the joint limits and at the goal; otherwise the direct solution's own torques are the
//! plan, and the report says why.

use crate::base::dynamics::Dynamics;
use crate::base::model::Chain;
use crate::base::ode::rk4_second_order;
use crate::base::schedule::{Arc, Schedule};
use crate::error::{Error, Result};
use crate::plan::common::arcs::{self, Arcs, Contact, SmoothArc};
use crate::plan::common::hold;
use crate::plan::common::replay::{self, DenseCheck};
use crate::plan::common::State;
use crate::plan::direct::exact;
use crate::plan::direct::structure;
use crate::plan::direct::{self, Mesh, RefineOptions, Refined, Trajectory};
use crate::plan::indirect::extremal::Extremal;
use serde::Serialize;
use std::cell::RefCell;

/// Settings of the refinement.
#[derive(Clone, Debug)]
pub struct OptimalOptions {
    pub refine: RefineOptions,
    /// Coarse solves within this fraction of the best coarse T are refined too.
    pub keep_within: f64,
    /// At most this many coarse solutions are refined.
    pub max_refined: usize,
    /// Extra clearance the plan keeps beyond the margin (m): room for the engines' own
    /// integration error. Rapier (first order) strays 2.0e-6 m from the plan's clearance
    /// at the touch points of the suite at its default step (MuJoCo 3.9e-9); 1e-4 leaves
    /// a factor 50, at a cost of about 3e-5 of T.
    pub buffer: f64,
    /// Pin the structure down exactly where it is bang-bang with touch points.
    pub exact: bool,
    /// Step of the dense check (s).
    pub dense_dt: f64,
    /// The coarse solves that rank the seeds: longest RK4 substep (s) and IPOPT
    /// iterations at most (a seed in another homotopy class than any optimum, e.g. through
    /// a wall, would otherwise spend the default 500). 100: of 130 coarse solves that
    /// converged on the suite's global scenarios and 43 seeded layouts the most took 81
    /// iterations (`named_two_discs`'s free optimum); the two that hit the old 150 ended
    /// with a primal infeasibility of 0.15, through an obstacle.
    /// Every budget is counted in iterations, so that the plan does not depend on the
    /// machine's speed or load; when every coarse solve fails, each seed is retried with
    /// the full iteration budget, which a lone seed gets at once.
    pub coarse_substep_s: f64,
    pub coarse_max_iterations: usize,
}

impl Default for OptimalOptions {
    fn default() -> Self {
        OptimalOptions {
            refine: RefineOptions::default(),
            keep_within: 5e-3,
            max_refined: 3,
            buffer: 1e-4,
            exact: true,
            dense_dt: 1e-4,
            coarse_substep_s: 5e-3,
            coarse_max_iterations: 100,
        }
    }
}

/// A motion to start from, and the goal it ends at.
#[derive(Clone, Debug)]
pub struct Seed<const N: usize> {
    pub label: String,
    pub goal: State<[f64; N]>,
    pub trajectory: Trajectory<N>,
    /// A lower bound on T of every motion to this seed's goal (s), 0 where none is
    /// known: a seed whose bound lies beyond the coarse solves worth refining is not
    /// solved.
    pub bound: f64,
    /// Where this seed's own coarse solve is expected to end at the lowest (s), 0 where
    /// nothing is known: a local optimum's T less the most a coarse solve gains on one
    /// ([`LOCAL_GAIN`]). Skips a seed as the bound does, in a winding that has no bound.
    pub floor: f64,
    /// The certified free optimum this seed is (its schedule; its T is the bound), where
    /// it is one. Clear of the obstacles by the planned clearance, it attains its bound:
    /// no seed whose bound or floor lies at or beyond it is solved.
    pub extremal: Option<Schedule>,
}

impl<const N: usize> Seed<N> {
    /// The lowest T its coarse solve is expected to reach (s): its bound or its floor.
    fn low(&self) -> f64 {
        self.bound.max(self.floor)
    }

    /// `path`, timed by the phase plane, ending at rest at `end` (rad).
    pub fn timed(
        chain: &impl Dynamics<N>,
        label: String,
        path: &dyn crate::base::path::JointPath<N>,
        end: [f64; N],
    ) -> Result<Self> {
        use crate::plan::path::{self as phase, PhaseOptions};
        let sol = phase::solve(chain, path, &PhaseOptions::default())
            .map_err(|e| e.within(format!("timing the seed {label}")))?;
        Ok(Seed {
            label: format!("{label}, T = {:.6} s", sol.t_final),
            goal: State::rest(end),
            trajectory: Trajectory::from_phase(chain, path, &sol),
            bound: 0.0,
            floor: 0.0,
            extremal: None,
        })
    }
}

/// What became of one seed.
#[derive(Clone, Debug, Serialize)]
pub struct SeedOutcome {
    pub label: String,
    /// The seed's own duration (s).
    pub seed_t: f64,
    /// T on the coarse mesh, and after refinement where it was refined (s).
    pub coarse_t: Option<f64>,
    pub refined_t: Option<f64>,
    /// IPOPT iterations of the coarse solve.
    pub coarse_iterations: Option<usize>,
    /// Why a solve failed.
    pub error: Option<String>,
}

/// Signs of the clearance multipliers of the final direct solve.
#[derive(Clone, Debug, Default, Serialize)]
pub struct MultiplierSigns {
    /// Largest multiplier (>= 0 is the right sign for clearance >= margin).
    pub max: f64,
    /// Most negative one (wrong sign where below -1e-8 of the largest).
    pub min: f64,
    pub wrong_sign: usize,
}

/// The refinement's report (`refinement` in the JSON outputs).
#[derive(Clone, Debug, Serialize)]
pub struct Refinement {
    /// Intervals of the final mesh.
    #[serde(rename = "N")]
    pub intervals: usize,
    /// IPOPT iterations over the refinement rounds of the winner.
    pub iterations: usize,
    /// The final direct solve's KKT residual and largest constraint violation.
    pub kkt_residual: f64,
    pub max_violation: f64,
    /// Arc signs per torque, e.g. `u1=-+-,u2=+-+` (`~`: a non-bang arc).
    pub structure: String,
    pub contacts: Vec<Contact>,
    /// Every non-bang arc of a torque: what holds it and whether the plan solves it.
    pub arcs: Vec<SmoothArc>,
    /// The exact structure solve succeeded and its schedule is the plan.
    pub exact: bool,
    /// What the exact stage did, or why it did not.
    pub exact_note: String,
    /// Seconds of the whole refinement (all seeds).
    pub solve_s: f64,
    /// T of the plan (s), and of the final direct solve (s).
    #[serde(rename = "T")]
    pub t_final: f64,
    #[serde(rename = "T_direct")]
    pub t_direct: f64,
    /// Mesh rounds of the winner: (intervals, T, iterations).
    pub rounds: Vec<(usize, f64, usize)>,
    /// |T - T_previous| / T of the last round, and whether it met the tolerance.
    pub mesh_change: f64,
    pub mesh_converged: bool,
    /// The refinement stopped before the tolerance because the exact solve already
    /// certified the structure of that round's solution (free bang-bang motions).
    pub stopped_by_certificate: bool,
    /// The refined solution's largest RK4 error of one interval (rad, rad/s, step
    /// doubling; the refinement aims at direct::INTEGRATION_TOL).
    pub integration_error: f64,
    pub seeds: Vec<SeedOutcome>,
    /// The clearance the plan was solved for: the margin plus the buffer (m).
    pub planned_margin_m: f64,
    pub clearance_multipliers: MultiplierSigns,
    /// The exact solve's own evidence, where it ran (KKT residual, violation).
    pub exact_kkt_residual: Option<f64>,
    pub exact_max_violation: Option<f64>,
    /// The plan's dense replay with the model.
    pub dense: DenseCheck,
    /// The goal the plan ends at (rad).
    pub goal: Vec<f64>,
    /// The torque-rate regularised solve, where the exact stage left non-bang arcs
    /// unsolved.
    pub regularised: Option<Regularisation>,
}

/// The regularised solve of the arcs the exact stage did not solve: the direct problem
/// on the refined mesh with a torque-rate penalty inside those arcs, its weight cut
/// tenfold from [`RATE_WEIGHT_S`] until T comes within [`RATE_GAP`] of the direct
/// optimum.
#[derive(Clone, Debug, Serialize)]
pub struct Regularisation {
    /// Its torques are the plan.
    pub accepted: bool,
    /// What it found, or why it is not the plan.
    pub note: String,
    /// The penalty's weight of the last solve (s) and the solves of the continuation.
    pub weight_s: f64,
    pub solves: usize,
    /// T of the last solve (s), of the direct solve without the penalty on the same mesh
    /// (s: the refined mesh with its intervals inside the arcs and near a joint's bound
    /// split to ARC_PIECE_S), and (T - T_direct) / T_direct.
    #[serde(rename = "T")]
    pub t_final: Option<f64>,
    #[serde(rename = "T_direct")]
    pub t_direct: Option<f64>,
    pub gap_rel: Option<f64>,
    /// The largest step of a penalised torque between consecutive intervals, as a
    /// fraction of its range 2 u_max: in the direct solution and in the last solve.
    pub max_step_direct: f64,
    pub max_step: Option<f64>,
}

/// The refined plan.
#[derive(Clone, Debug)]
pub struct Optimal<const N: usize> {
    pub report: Refinement,
    pub schedule: Schedule,
    pub goal: State<[f64; N]>,
    /// The exact free solver's own result (e.g. a certified extremal), where it made the
    /// plan.
    pub free: Option<Extremal>,
}

/// Longest piece of a joint-limit arc's sampled torque (s): its state error, of order
/// piece^2, is what [`correct_terminal`] lands on the goal.
pub const HOLD_PIECE_S: f64 = 2.5e-4;

/// Longest RK4 substep of a direct solution that becomes the plan itself (s).
pub const POLISH_SUBSTEP_S: f64 = 2.5e-4;

/// How far from the goal a polished direct solution may end on the dense replay (rad,
/// rad/s): well inside every engine's final-state limit.
pub const POLISH_TERMINAL: f64 = 1e-9;

pub use crate::plan::direct::Setting;

/// The direct solution's torques, one arc per interval.
pub fn direct_schedule<const N: usize>(
    chain: &impl Dynamics<N>,
    s: &direct::DirectSolution<N>,
) -> Result<Schedule> {
    let times = s.times();
    let arcs = s
        .torques
        .iter()
        .enumerate()
        .map(|(k, u)| Arc {
            start: times[k],
            end: times[k + 1],
            u: u.to_vec(),
        })
        .collect();
    Schedule::new(arcs, &chain.torque_limits())
}

/// The exact free solver's answer: its schedule, T and own result.
pub type FreeExact = Result<(Schedule, f64, Extremal)>;

/// An exact free solver: the structure, the direct T (s) and the goal in; `None` where
/// it does not apply.
pub type FreeSolver<'a, const N: usize> =
    dyn Fn(&Arcs, f64, &State<[f64; N]>) -> Option<FreeExact> + 'a;

/// Solves from every seed, refines the best, pins the structure down. `free_exact`
/// solves a structure without contacts exactly (the minimum principle) where it can:
/// `None` where it does not apply.
pub fn optimise<const N: usize, M: Dynamics<N>>(
    s: &Setting<N, M>,
    seeds: &[Seed<N>],
    opts: &OptimalOptions,
    free_exact: &FreeSolver<N>,
) -> Result<Optimal<N>> {
    let t0 = std::time::Instant::now();
    let run = Run {
        s,
        seeds,
        opts,
        free_exact,
        planned: s.margin + opts.buffer,
    };
    let mut outcomes: Vec<SeedOutcome> = vec![];
    let coarse = run.coarse(&mut outcomes)?;
    let distinct = run.distinct(coarse, &outcomes)?;
    let early = Early::new(seeds.len());
    let (winner, refined) = run.refine(distinct, &mut outcomes, &early)?;
    let goal = seeds[winner].goal;
    let sol = &refined.solution;
    let structure = structure::extract(sol, run.planned, &s.chain.position_limits());
    let exact = run.exact(&structure, &refined, winner, &early)?;
    let signs = multiplier_signs(sol);
    let mut solved: Vec<SmoothArc> = structure
        .smooth
        .iter()
        .map(|a| solved_arc(a, &exact))
        .collect();
    let smoothed = match exact.plan {
        None if opts.exact && !solved.is_empty() => Some(run.regularise(&solved, sol, goal)),
        _ => None,
    };
    let regularised = smoothed.as_ref().map(|r| r.report.clone());
    let (plan, polished) = match (exact.plan, smoothed) {
        (Some(p), _) => (p, None),
        (None, Some(Smoothed { plan: Some(p), .. })) => {
            for a in &mut solved {
                a.solved_by = "regularised";
            }
            p
        }
        (None, _) => run.direct_plan(sol, goal, None)?,
    };
    // Where the plan is the regularised solve's, T_direct is the direct optimum it is
    // measured to.
    let t_direct = match &regularised {
        Some(Regularisation {
            accepted: true,
            t_direct: Some(t),
            ..
        }) => *t,
        _ => polished.as_ref().unwrap_or(sol).t_final,
    };
    let sol = polished.as_ref().unwrap_or(sol);
    let (schedule, t_final, dense_check, free) = plan;
    // An exact plan reports its own touch times.
    let mut contacts = structure.contacts.clone();
    if exact.ok && exact.touch_times.len() == contacts.len() {
        for (c, &t) in contacts.iter_mut().zip(&exact.touch_times) {
            (c.time, c.until) = (t, t);
        }
    }
    Ok(Optimal {
        report: Refinement {
            intervals: sol.mesh.intervals(),
            iterations: refined.iterations,
            kkt_residual: sol.nlp.kkt_residual,
            max_violation: sol.nlp.max_violation,
            structure: structure.describe(),
            contacts,
            arcs: solved,
            exact: exact.ok,
            exact_note: exact.note,
            solve_s: t0.elapsed().as_secs_f64(),
            t_final,
            t_direct,
            regularised,
            rounds: refined.rounds.clone(),
            mesh_change: refined.change,
            mesh_converged: refined.converged,
            stopped_by_certificate: refined.accepted
                && !(refined.converged && refined.integration_error <= direct::INTEGRATION_TOL),
            integration_error: refined.integration_error,
            seeds: outcomes,
            planned_margin_m: run.planned,
            clearance_multipliers: signs,
            exact_kkt_residual: exact.kkt,
            exact_max_violation: exact.violation,
            dense: dense_check,
            goal: goal.q.to_vec(),
        },
        schedule,
        goal,
        free,
    })
}

/// A plan in the making: its schedule, T (s), dense replay and the exact free solver's
/// own result where that made it.
type PlanParts = (Schedule, f64, DenseCheck, Option<Extremal>);

/// What the stages of [`optimise`] share: the problem, the seeds, the options and the
/// clearance the plan is solved for (the margin plus the buffer, m).
struct Run<'r, 's, const N: usize, M> {
    s: &'r Setting<'s, N, M>,
    seeds: &'r [Seed<N>],
    opts: &'r OptimalOptions,
    free_exact: &'r FreeSolver<'r, N>,
    planned: f64,
}

/// The exact stage's result.
struct ExactStage {
    plan: Option<PlanParts>,
    note: String,
    ok: bool,
    kkt: Option<f64>,
    violation: Option<f64>,
    touch_times: Vec<f64>,
    /// The exact switch times per joint (entries and exits of held arcs included).
    switches: Vec<Vec<f64>>,
}

impl ExactStage {
    fn empty() -> Self {
        ExactStage {
            plan: None,
            note: String::new(),
            ok: false,
            kkt: None,
            violation: None,
            touch_times: vec![],
            switches: vec![],
        }
    }
}

/// One seed's accepted early extremal, with the direct T it came from (s).
type Kept = Option<(f64, FreeExact)>;
/// One seed's accepted early plan with touch points, with the direct T it came from (s).
type Touched = Option<(f64, ExactStage)>;

/// The early certification of the refinement. A free motion whose bang-bang structure
/// the exact solve already certifies on a coarser mesh needs no finer one: the plan is
/// the extremal, not the mesh's torques (accepted by the same `consistent` and
/// PLAN_TERMINAL as the exact stage). Among obstacles the extremal must also keep the
/// clearance the mesh is solved for: then no constraint holds it, and it is the local
/// optimum a finer mesh converges to. A structure with touch points is solved exactly
/// once two rounds in a row read the same structure (the same switches and the same
/// touches), and accepted on the exact stage's own tests. A structure with a joint-limit
/// arc is solved on every round: finer meshes chatter more beside the limit, not less
/// (arm3_global_discs reads `u3=+-~-+-+` on 40 intervals and `u3=+-+-+-+~-+-+-+-+` on
/// 73). It is tried on every round whose
/// torques read as bang-bang, the first included, and not again for a structure whose
/// exact solve failed for this seed. Each seed's accepted plan is kept with the T of the
/// solution it came from, so that it is not solved twice, and ranks the seed. The state
/// sits in cells because the refinement asks through a shared `Fn`.
struct Early {
    certified: RefCell<Vec<Kept>>,
    /// Each seed's accepted exact plan with touch points, and the direct T it came from.
    touched: RefCell<Vec<Touched>>,
    /// The structures whose exact solve failed for the seed being refined.
    failed: RefCell<Vec<String>>,
    /// The structure (and its touches) of the seed's previous round.
    last: RefCell<Option<String>>,
}

impl Early {
    fn new(seeds: usize) -> Self {
        Early {
            certified: RefCell::new((0..seeds).map(|_| None).collect()),
            touched: RefCell::new((0..seeds).map(|_| None).collect()),
            failed: RefCell::new(vec![]),
            last: RefCell::new(None),
        }
    }

    /// Forgets the previous seed's failures and rounds.
    fn next_seed(&self) {
        self.failed.borrow_mut().clear();
        self.last.replace(None);
    }

    /// Whether seed `i`'s solution `sol` is certified by its structure's exact solution.
    fn certifies<const N: usize, M: Dynamics<N>>(
        &self,
        run: &Run<N, M>,
        i: usize,
        sol: &direct::DirectSolution<N>,
    ) -> bool {
        if !run.opts.exact {
            return false;
        }
        let st = structure::extract(sol, run.planned, &run.s.chain.position_limits());
        let name = format!(
            "{} {:?}",
            st.describe(),
            st.contacts
                .iter()
                .map(|c| (c.kind, c.link, c.obstacle))
                .collect::<Vec<_>>()
        );
        let repeated = self.last.replace(Some(name.clone())).as_ref() == Some(&name);
        if !st.bang_bang_or_held() || !st.touches_only() || self.failed.borrow().contains(&name) {
            return false;
        }
        if !st.contacts.is_empty() || !st.holds.is_empty() {
            return (repeated || !st.holds.is_empty())
                && self.touch_certifies(run, i, sol, &st, name);
        }
        let goal = run.seeds[i].goal;
        let Some(Ok((sched, t, e))) = (run.free_exact)(&st, sol.t_final, &goal) else {
            self.failed.borrow_mut().push(name);
            return false;
        };
        let d = run.dense_exact(&sched, goal);
        let ok = consistent(t, sol.t_final, true)
            && run.passes(&d, PLAN_TERMINAL).is_ok()
            && (run.s.obstacles.is_empty() || d.min_clearance >= run.planned);
        if ok {
            self.certified.borrow_mut()[i] = Some((sol.t_final, Ok((sched, t, e))));
        } else {
            self.failed.borrow_mut().push(name);
        }
        ok
    }

    /// Whether the exact switch, touch, entry and exit times of `st` certify seed `i`'s
    /// solution.
    fn touch_certifies<const N: usize, M: Dynamics<N>>(
        &self,
        run: &Run<N, M>,
        i: usize,
        sol: &direct::DirectSolution<N>,
        st: &Arcs,
        name: String,
    ) -> bool {
        let goal = run.seeds[i].goal;
        let mut stage = ExactStage::empty();
        if let Ok(found) = run.touches(st, sol.t_final, goal, &mut stage) {
            if run.judge(&mut stage, found, sol.t_final, true, goal) {
                self.touched.borrow_mut()[i] = Some((sol.t_final, stage));
                return true;
            }
        }
        self.failed.borrow_mut().push(name);
        false
    }

    /// A seed stopped early ranks by its exact plan's T, the others by their refined T.
    fn rank<const N: usize>(&self, i: usize, r: &Refined<N>) -> f64 {
        if let (Some((_, stage)), true) = (&self.touched.borrow()[i], r.accepted) {
            if let Some((_, t, _, _)) = &stage.plan {
                return *t;
            }
        }
        match &self.certified.borrow()[i] {
            Some((_, Ok((_, t, _)))) if r.accepted => *t,
            _ => r.solution.t_final,
        }
    }
}

impl<const N: usize, M: Dynamics<N>> Run<'_, '_, N, M> {
    /// The problem to `goal`, solved for the planned clearance.
    fn problem(&self, goal: State<[f64; N]>) -> direct::Problem<'_, N, M> {
        Setting {
            margin: self.planned,
            ..*self.s
        }
        .to(goal)
    }

    /// Every seed solved on a coarse mesh, fastest first. The capped budget comes first;
    /// if every capped solve failed, each seed gets the full iteration budget.
    fn coarse(
        &self,
        outcomes: &mut Vec<SeedOutcome>,
    ) -> Result<Vec<(usize, direct::DirectSolution<N>)>> {
        let opts = self.opts;
        let mut coarse: Vec<(usize, direct::DirectSolution<N>)> = vec![];
        let mut coarse_opts = opts.refine.direct.clone();
        coarse_opts.max_substep_s = opts.coarse_substep_s;
        coarse_opts.solver.max_iterations = coarse_opts
            .solver
            .max_iterations
            .min(opts.coarse_max_iterations);
        // A lone seed has no rival to lose its budget to: it gets the retry's budget at once.
        if self.seeds.len() == 1 {
            coarse_opts.solver.max_iterations = opts.refine.direct.solver.max_iterations;
        }
        // Each seed stays in its own homotopy class: a monotone barrier from 1e-3 keeps
        // the start close to its bounds. IPOPT's adaptive barrier from its default start
        // moves a seed that passes an obstacle on one side round to the other
        // (docs/refinement.md).
        coarse_opts.solver.warm = true;
        coarse_opts.solver.mu_init = 1e-3;
        // Lowest bound or floor first (the attaining free optimum first among equals), so
        // that the seeds no coarse solve worth refining can reach are known as early as
        // possible.
        let attains = self.attaining();
        let mut order: Vec<usize> = (0..self.seeds.len()).collect();
        order.sort_by(|a, b| {
            let (sa, sb) = (&self.seeds[*a], &self.seeds[*b]);
            sa.low()
                .total_cmp(&sb.low())
                .then((Some(*b) == attains).cmp(&(Some(*a) == attains)))
                .then(a.cmp(b))
        });
        let mut attained = f64::INFINITY;
        let mut slots: Vec<Option<SeedOutcome>> = vec![None; self.seeds.len()];
        for i in order {
            let seed = &self.seeds[i];
            let mut out = SeedOutcome {
                label: seed.label.clone(),
                seed_t: seed.trajectory.duration(),
                coarse_t: None,
                refined_t: None,
                coarse_iterations: None,
                error: None,
            };
            let best = coarse
                .iter()
                .map(|c| c.1.t_final)
                .fold(f64::INFINITY, f64::min);
            if let Some(why) = self.not_worth(seed, best, attained) {
                out.error = Some(why);
                slots[i] = Some(out);
                continue;
            }
            let p = self.problem(seed.goal);
            let mesh = self.coarse_mesh(seed);
            match direct::solve(&p, &mesh, &seed.trajectory, &coarse_opts) {
                Ok(sol) => {
                    out.coarse_t = Some(sol.t_final);
                    out.coarse_iterations = Some(sol.nlp.iterations);
                    coarse.push((i, sol));
                    if Some(i) == attains {
                        attained = seed.bound;
                    }
                }
                Err(e @ Error::TimeLimit(_)) => return Err(e),
                Err(e) => out.error = Some(e.to_string()),
            }
            slots[i] = Some(out);
        }
        outcomes.extend(slots.into_iter().flatten());
        if coarse.is_empty() {
            let mut full = opts.refine.direct.clone();
            full.max_substep_s = opts.coarse_substep_s;
            for (i, seed) in self.seeds.iter().enumerate() {
                let mesh = self.coarse_mesh(seed);
                let solved =
                    direct::solve(&self.problem(seed.goal), &mesh, &seed.trajectory, &full)
                        .or_else(|e| match e {
                            Error::TimeLimit(_) => Err(e),
                            _ => self.margin_homotopy(seed, &mesh, &full).map_err(|_| e),
                        });
                match solved {
                    Ok(sol) => {
                        outcomes[i].coarse_t = Some(sol.t_final);
                        outcomes[i].coarse_iterations = Some(sol.nlp.iterations);
                        outcomes[i].error = None;
                        coarse.push((i, sol));
                    }
                    Err(e @ Error::TimeLimit(_)) => return Err(e),
                    Err(e) => outcomes[i].error = Some(e.to_string()),
                }
            }
        }
        // By T, equal T in the seeds' order.
        coarse.sort_by(|a, b| a.1.t_final.total_cmp(&b.1.t_final).then(a.0.cmp(&b.0)));
        Ok(coarse)
    }

    /// Why `seed` is not solved, if it is not: its bound or floor lies at or beyond the T
    /// that a clear free optimum attained (s), or beyond the coarse solves worth refining
    /// from the best coarse T so far (s).
    fn not_worth(&self, seed: &Seed<N>, best: f64, attained: f64) -> Option<String> {
        let within = 1.0 + self.opts.keep_within;
        let pct = 100.0 * self.opts.keep_within;
        if seed.low() >= attained {
            let which = if seed.floor > seed.bound {
                "floor"
            } else {
                "bound"
            };
            Some(format!(
                "not solved: its {which} {:.6} s is attained by a free optimum clear of the \
                 obstacles, T = {attained:.6} s",
                seed.low()
            ))
        } else if seed.bound * (1.0 - BOUND_BIAS) > best * within {
            Some(format!(
                "not solved: its goal's bound {:.6} s lies beyond {pct:.2} % of the best \
                 coarse T {best:.6} s",
                seed.bound
            ))
        } else if seed.floor > best * within {
            Some(format!(
                "not solved: its own T less {:.0} % ({:.6} s) lies beyond {pct:.2} % of the \
                 best coarse T {best:.6} s",
                100.0 * LOCAL_GAIN,
                seed.floor
            ))
        } else {
            None
        }
    }

    /// The seed that is the fastest free optimum (lowest bound) whose dense replay lands
    /// on its goal and keeps the planned clearance: every motion to its goal winding
    /// takes at least its T, and it is feasible, so once its own coarse solve succeeds,
    /// no seed whose bound or floor lies at or beyond its T can do better.
    fn attaining(&self) -> Option<usize> {
        let (i, seed) = self
            .seeds
            .iter()
            .enumerate()
            .filter(|(_, s)| s.extremal.is_some())
            .min_by(|a, b| a.1.bound.total_cmp(&b.1.bound).then(a.0.cmp(&b.0)))?;
        let d = self.dense_exact(seed.extremal.as_ref()?, seed.goal);
        let clear = self.passes(&d, PLAN_TERMINAL).is_ok() && d.min_clearance >= self.planned;
        clear.then_some(i)
    }

    /// A seed that runs through an obstacle, solved with the margin raised in
    /// [`HOMOTOPY_STEPS`] equal steps from below the seed's own least clearance to the
    /// planned one, each solve started from the last. From such a seed IPOPT can end in
    /// a local minimum of the infeasibility (a link stuck across a disc), whichever way
    /// its iterates happen to go; at a margin the seed meets, the solve starts feasible
    /// in the clearance and each step asks only a little more of it.
    fn margin_homotopy(
        &self,
        seed: &Seed<N>,
        mesh: &Mesh,
        opts: &direct::DirectOptions,
    ) -> Result<direct::DirectSolution<N>> {
        let least = seed
            .trajectory
            .states
            .iter()
            .map(|x| self.s.clearance(x.q))
            .fold(f64::INFINITY, f64::min);
        if least >= self.planned {
            return Err(Error::NoConvergence(
                "the seed is clear: no margin homotopy".into(),
            ));
        }
        let from = least - HOMOTOPY_BELOW_M;
        let mut guess = seed.trajectory.clone();
        let mut sol = None;
        for i in 0..=HOMOTOPY_STEPS {
            let margin = from + (self.planned - from) * i as f64 / HOMOTOPY_STEPS as f64;
            let p = Setting { margin, ..*self.s }.to(seed.goal);
            let d = direct::solve(&p, mesh, &guess, opts)?;
            guess = d.trajectory(self.s.chain);
            sol = Some(d);
        }
        Ok(sol.expect("HOMOTOPY_STEPS + 1 solves"))
    }

    /// The coarse mesh of a seed: uniform over its duration.
    fn coarse_mesh(&self, seed: &Seed<N>) -> Mesh {
        Mesh::uniform(
            self.opts.refine.intervals,
            seed.trajectory.duration(),
            self.opts.coarse_substep_s,
        )
    }

    /// The coarse solutions worth refining: one per coarse optimum (the same goal and T
    /// to 1e-9 are one), within `keep_within` of the fastest.
    fn distinct(
        &self,
        coarse: Vec<(usize, direct::DirectSolution<N>)>,
        outcomes: &[SeedOutcome],
    ) -> Result<Vec<(usize, direct::DirectSolution<N>)>> {
        let Some(best_coarse) = coarse.first().map(|c| c.1.t_final) else {
            return Err(Error::NoConvergence(format!(
                "the direct solve failed from every seed: {}",
                outcomes
                    .iter()
                    .map(|o| format!("{}: {}", o.label, o.error.as_deref().unwrap_or("?")))
                    .collect::<Vec<_>>()
                    .join("; ")
            )));
        };
        let seeds = self.seeds;
        let mut distinct: Vec<(usize, direct::DirectSolution<N>)> = vec![];
        for (i, sol) in coarse {
            let twin = distinct
                .iter()
                .any(|(j, d)| seeds[*j].goal == seeds[i].goal && twins(d, &sol));
            if !twin && sol.t_final <= best_coarse * (1.0 + self.opts.keep_within) {
                distinct.push((i, sol));
            }
        }
        Ok(distinct)
    }

    /// The best `max_refined` coarse solutions refined; the winner and its refinement.
    fn refine(
        &self,
        distinct: Vec<(usize, direct::DirectSolution<N>)>,
        outcomes: &mut [SeedOutcome],
        early: &Early,
    ) -> Result<(usize, Refined<N>)> {
        let mut best: Option<(usize, Refined<N>, f64)> = None;
        for (i, sol) in distinct.into_iter().take(self.opts.max_refined) {
            let p = self.problem(self.seeds[i].goal);
            early.next_seed();
            match direct::refine_until(&p, sol, &self.opts.refine, &|x| early.certifies(self, i, x))
            {
                Ok(r) => {
                    outcomes[i].refined_t = Some(r.solution.t_final);
                    let t = early.rank(i, &r);
                    if best.as_ref().is_none_or(|b| t < b.2) {
                        best = Some((i, r, t));
                    }
                }
                Err(e @ Error::TimeLimit(_)) => return Err(e),
                Err(e) => outcomes[i].error = Some(format!("refinement: {e}")),
            }
        }
        let Some((winner, refined, _)) = best else {
            return Err(Error::NoConvergence(format!(
                "the mesh refinement failed from every coarse solution: {}",
                outcomes
                    .iter()
                    .filter_map(|o| o.error.as_ref().map(|e| format!("{}: {e}", o.label)))
                    .collect::<Vec<_>>()
                    .join("; ")
            )));
        };
        Ok((winner, refined))
    }

    /// A dense replay at `dense_dt`, its step halved while it misses the goal by more
    /// than `target` and keeps converging.
    fn dense_at(&self, sched: &Schedule, goal: State<[f64; N]>, target: f64) -> DenseCheck {
        let s = self.s;
        replay::converged_dense_check(self.opts.dense_dt, target, |dt| {
            replay::dense_check(s.chain, s.radii, s.obstacles, sched, s.start, goal, dt)
        })
        .0
    }

    fn dense_to(&self, sched: &Schedule, goal: State<[f64; N]>) -> DenseCheck {
        self.dense_at(sched, goal, f64::INFINITY)
    }

    /// An exact plan's check: to PLAN_TERMINAL / 10, so that it judges the plan, not the
    /// step (the 6-link chain's exact plan misses by 1.4e-7 at 1e-4 s).
    fn dense_exact(&self, sched: &Schedule, goal: State<[f64; N]>) -> DenseCheck {
        self.dense_at(sched, goal, PLAN_TERMINAL / 10.0)
    }

    /// What a schedule must show on the dense replay: the margin (the buffer is room for
    /// the engines), the joint limits, and the goal to `terminal` (rad, rad/s).
    fn passes(&self, d: &DenseCheck, terminal: f64) -> std::result::Result<(), String> {
        let margin = self.s.margin;
        if d.min_clearance < margin {
            return Err(format!(
                "comes within {:.6} m of an obstacle on the dense replay (margin {} m)",
                d.min_clearance, margin
            ));
        }
        if d.joint_limit_excursion > 0.0 {
            return Err(format!(
                "passes a joint limit by {:.2e} rad on the dense replay",
                d.joint_limit_excursion
            ));
        }
        if d.terminal_error > terminal {
            return Err(format!(
                "ends {:.2e} from the goal on the dense replay (allowed {terminal:.0e})",
                d.terminal_error
            ));
        }
        Ok(())
    }

    /// The exact stage: where the winner's structure is bang-bang with touch points only,
    /// its extremal (without contacts) or its exactly solved switch and touch times, kept
    /// if consistent with the direct T and clear on the dense replay.
    fn exact(
        &self,
        structure: &Arcs,
        refined: &Refined<N>,
        winner: usize,
        early: &Early,
    ) -> Result<ExactStage> {
        let mut stage = ExactStage::empty();
        if !self.opts.exact {
            stage.note = "not asked for (exact = false)".into();
            return Ok(stage);
        }
        if !structure.bang_bang_or_held() {
            stage.note = format!(
                "the torques have a non-bang arc that is not held on a joint limit ({}): the \
                 direct solution's torques are the plan",
                structure.describe()
            );
            return Ok(stage);
        }
        if !structure.touches_only() {
            stage.note =
                "a contact is a boundary arc: the direct solution's torques are the plan".into();
            return Ok(stage);
        }
        let sol = &refined.solution;
        let goal = self.seeds[winner].goal;
        if let Some((t, early_stage)) = early.touched.borrow_mut()[winner].take() {
            if refined.accepted
                && t == sol.t_final
                && !(structure.contacts.is_empty() && structure.holds.is_empty())
            {
                return Ok(early_stage);
            }
        }
        let free = if structure.contacts.is_empty() && structure.holds.is_empty() {
            match early.certified.borrow_mut()[winner].take() {
                Some((t, found)) if refined.accepted && t == sol.t_final => Some(found),
                _ => (self.free_exact)(structure, sol.t_final, &goal),
            }
        } else {
            None
        };
        let attempt = match free {
            Some(Ok((sched, t, e))) => Ok((
                sched,
                t,
                Some(e),
                "the minimum principle's extremal of this structure".into(),
            )),
            Some(Err(e)) => Err(e),
            None => self.touches(structure, sol.t_final, goal, &mut stage),
        };
        match attempt {
            Ok(found) => {
                self.judge(&mut stage, found, sol.t_final, refined.accepted, goal);
            }
            Err(e @ Error::TimeLimit(_)) => return Err(e),
            Err(e) => stage.note = format!("the exact solve failed: {e}"),
        }
        Ok(stage)
    }

    /// Takes an exact solution into `stage` as the plan where its T is consistent with
    /// the direct T (`early`: from a round that stopped the refinement) and its dense
    /// replay passes; otherwise `stage.note` says why not. Whether it was taken.
    fn judge(
        &self,
        stage: &mut ExactStage,
        (sched, t, e, note): (Schedule, f64, Option<Extremal>, String),
        t_direct: f64,
        early: bool,
        goal: State<[f64; N]>,
    ) -> bool {
        if !consistent(t, t_direct, early) {
            stage.note = format!(
                "the exact solve ended at T = {t:.9} s, off the direct T = {t_direct:.9} s by \
                 more than 1e-4 (up to {EARLY_GAP:.0e} below after an early stop): a \
                 different structure"
            );
            return false;
        }
        let d = self.dense_exact(&sched, goal);
        match self.passes(&d, PLAN_TERMINAL) {
            Ok(()) => {
                stage.ok = true;
                stage.note = note;
                stage.plan = Some((sched, t, d, e));
                true
            }
            Err(why) => {
                stage.note = format!("the exact solution {why}");
                false
            }
        }
    }

    /// The switch and touch times of a structure with touch points or joint-limit arcs
    /// solved exactly; the solve's evidence and touch times go into `stage`. Refused where
    /// a touch's multiplier is not positive (it holds nothing back). A held arc's smooth
    /// torque is sampled in pieces of [`HOLD_PIECE_S`] and landed on the goal by
    /// [`correct_terminal`].
    fn touches(
        &self,
        structure: &Arcs,
        t_direct: f64,
        goal: State<[f64; N]>,
        stage: &mut ExactStage,
    ) -> Result<(Schedule, f64, Option<Extremal>, String)> {
        let s = self.s;
        let t = exact::solve_touches(
            s.chain,
            s.radii,
            s.obstacles,
            self.planned,
            s.start,
            goal,
            &structure.joints,
            &structure.contacts,
            &structure.holds,
            t_direct,
        )?;
        stage.kkt = Some(t.nlp.kkt_residual);
        stage.violation = Some(t.nlp.max_violation);
        let arcs = arcs::with_switches(&structure.joints, &t.switches);
        if let Some((c, m)) = t
            .touch_multipliers
            .iter()
            .enumerate()
            .find(|(_, m)| **m <= 0.0)
        {
            return Err(Error::NotCertified(format!(
                "touch {c} has multiplier {m:.2e}: it holds nothing back"
            )));
        }
        stage.touch_times = t.touch_times.clone();
        stage.switches = t.switches.clone();
        let mut note = format!(
            "switch and touch times solved exactly ({} touch{}, multipliers {:?})",
            t.touch_times.len(),
            if t.touch_times.len() == 1 { "" } else { "es" },
            t.touch_multipliers
        );
        if structure.holds.is_empty() {
            let sched = arcs::bang_bang_schedule(s.chain, &arcs, t.t_final)?;
            return Ok((sched, t.t_final, None, note));
        }
        let signs: Vec<Vec<i8>> = arcs.iter().map(|a| a.signs.clone()).collect();
        let motion = hold::HeldMotion {
            signs: &signs,
            switches: &t.switches,
            t_final: t.t_final,
        };
        let sampled = hold::held_schedule(s.chain, s.start, &motion, HOLD_PIECE_S)?;
        let sched = correct_terminal(s.chain, &sampled, s.start, goal, self.opts.dense_dt)
            .ok_or_else(|| {
                Error::NotCertified(
                    "the sampled torques of the joint-limit arcs could not be landed on the goal"
                        .into(),
                )
            })?;
        note = format!(
            "{note}; {} joint-limit arc(s) held exactly, entry multipliers {:?}",
            structure.holds.len(),
            t.hold_multipliers
        );
        Ok((sched, t.t_final, None, note))
    }

    /// Without an exact plan, the direct solution's own torques are the plan, landed on
    /// the goal as closely as the engines are judged: first the cheap way
    /// ([`correct_terminal`]), else solved once more on the final mesh with substeps of
    /// POLISH_SUBSTEP_S (3 ms substeps: 1.9e-8 on type 3; 0.25 ms: 1.1e-12 on
    /// global_around_direct). The polished solution comes back where it was solved.
    fn direct_plan(
        &self,
        sol: &direct::DirectSolution<N>,
        goal: State<[f64; N]>,
        rate: Option<&direct::RatePenalty>,
    ) -> Result<(PlanParts, Option<direct::DirectSolution<N>>)> {
        if let Some(p) = self.corrected(sol, goal)? {
            return Ok((p, None));
        }
        let (d, sched, check) = self.polish(sol, goal, rate)?;
        // Measured: 1e-12 on global_around's direct solution.
        self.passes(&check, POLISH_TERMINAL).map_err(|why| {
            Error::NoPath(format!(
                "the refined direct solution (T = {:.6} s) {why}",
                d.t_final
            ))
        })?;
        let t = d.t_final;
        Ok(((sched, t, check, None), Some(d)))
    }

    /// The refined solution's own torques, the free ones moved by the least amount that
    /// lands the dense replay on the goal. It must keep the clearance the refined solution
    /// has on the same dense replay: moving torques off the optimum near a contact would
    /// spend the buffer the engines need. That clearance is the planned one up to what the
    /// samples at the substeps miss between them.
    fn corrected(
        &self,
        sol: &direct::DirectSolution<N>,
        goal: State<[f64; N]>,
    ) -> Result<Option<PlanParts>> {
        let s = self.s;
        let base = direct_schedule(s.chain, sol)?;
        let Some(sched) = correct_terminal(s.chain, &base, s.start, goal, self.opts.dense_dt)
        else {
            return Ok(None);
        };
        let check = self.dense_to(&sched, goal);
        let kept = self.dense_to(&base, goal).min_clearance.min(self.planned) - 1e-9;
        if self.passes(&check, POLISH_TERMINAL).is_ok() && check.min_clearance >= kept {
            let t = sched.duration();
            return Ok(Some((sched, t, check, None)));
        }
        Ok(None)
    }

    /// The direct solution solved once more on its final mesh with fine substeps. A fast
    /// motion (the light outer links of a 3- or 6-link arm) needs shorter substeps for
    /// RK4 to land as closely: where only the goal is missed, the substep shrinks by
    /// RK4's order to what the miss asks for (at least halved), down to a twentieth of
    /// POLISH_SUBSTEP_S.
    fn polish(
        &self,
        sol: &direct::DirectSolution<N>,
        goal: State<[f64; N]>,
        rate: Option<&direct::RatePenalty>,
    ) -> Result<(direct::DirectSolution<N>, Schedule, DenseCheck)> {
        let s = self.s;
        let mut fine = self.opts.refine.direct.clone();
        fine.rate = rate.cloned();
        fine.solver.warm = true;
        fine.solver.mu_init = 1e-8;
        let mut substep = POLISH_SUBSTEP_S;
        loop {
            fine.max_substep_s = substep;
            let mesh = Mesh::from_fractions(sol.mesh.fractions.clone(), sol.t_final, substep);
            let d = direct::solve(&self.problem(goal), &mesh, &sol.trajectory(s.chain), &fine)
                .map_err(|e| {
                    Error::NoConvergence(format!(
                        "polishing the direct solution on {} intervals: {e}",
                        mesh.intervals()
                    ))
                })?;
            let sched = direct_schedule(s.chain, &d)?;
            let check = self.dense_to(&sched, goal);
            let only_the_goal = check.terminal_error > POLISH_TERMINAL
                && self.passes(&check, f64::INFINITY).is_ok();
            if !only_the_goal || substep < POLISH_SUBSTEP_S / 20.0 {
                return Ok((d, sched, check));
            }
            // A smoothed plan first tries the cheap landing: its solve carries a row per
            // substep and guarded joint, and a twentieth of POLISH_SUBSTEP_S took 28 s on
            // a random 3-link goal.
            if rate.is_some() {
                if let Some(p) = self.corrected(&d, goal)? {
                    return Ok((d, p.0, p.2));
                }
            }
            substep *= (0.5 * (POLISH_TERMINAL / check.terminal_error).powf(0.25)).min(0.5);
        }
    }

    /// The fallback for the non-bang `arcs` that the exact stage did not solve: `sol`'s
    /// problem on its mesh split inside the arcs and near the joint limits
    /// ([`split_arcs`]), solved first as it is (the reference T) and then with a
    /// torque-rate penalty on the steps inside the arcs and where a joint runs along its
    /// bound, from weight [`RATE_WEIGHT_S`] down tenfold per solve (each started from the
    /// last) until T is within [`RATE_GAP`] of the reference, at most [`RATE_SOLVES`]
    /// solves. The first such solve's torques are the plan, landed on the goal as a direct
    /// solution's are ([`Run::direct_plan`], its polish with the same penalty).
    fn regularise(
        &self,
        arcs: &[SmoothArc],
        sol: &direct::DirectSolution<N>,
        goal: State<[f64; N]>,
    ) -> Smoothed<N> {
        let mesh = split_arcs(
            self.s.chain,
            sol,
            arcs,
            self.opts.refine.direct.max_substep_s,
        );
        let mut report = Regularisation {
            accepted: false,
            note: String::new(),
            weight_s: RATE_WEIGHT_S,
            solves: 0,
            t_final: None,
            t_direct: None,
            gap_rel: None,
            max_step_direct: max_step(&sol.scaled, &penalised_steps(arcs, &sol.times())),
            max_step: None,
        };
        let mut steps = penalised_steps(arcs, &mesh.times(sol.t_final));
        if steps.is_empty() {
            report.note = "no arc spans two intervals: nothing to smooth".into();
            return Smoothed { report, plan: None };
        }
        let mut opts = self.opts.refine.direct.clone();
        opts.solver.warm = true;
        opts.solver.mu_init = RATE_MU_INIT;
        let problem = self.problem(goal);
        // The optimum the gap is measured to: the direct solve on the same mesh.
        let reference = match direct::solve(&problem, &mesh, &sol.trajectory(self.s.chain), &opts) {
            Ok(d) => d,
            Err(e) => {
                report.note = format!("the direct solve on the split mesh failed: {e}");
                return Smoothed { report, plan: None };
            }
        };
        report.t_direct = Some(reference.t_final);
        // A joint's steps where it runs along its bound, its torque off its bounds on one
        // side of the step, are weighed too: the classified arc is where the direct torque
        // is off its bounds, and beside it the joint can still sit on the limit with its
        // torque free to chatter. A switch between the bounds there is left alone (its
        // penalty would cost T, and so a smaller weight everywhere).
        let near = near_limit(self.s.chain, &reference);
        let free = |k: usize, j: usize| reference.scaled[k][j].abs() < 1.0 - direct::SATURATED;
        for k in 0..near.len().saturating_sub(1) {
            for j in 0..N {
                if near[k][j] && near[k + 1][j] && (free(k, j) || free(k + 1, j)) {
                    steps.push((k, j));
                }
            }
        }
        steps.sort_unstable();
        steps.dedup();
        let mut guess = reference.trajectory(self.s.chain);
        let mut weight = RATE_WEIGHT_S;
        for _ in 0..RATE_SOLVES {
            let rate = direct::RatePenalty {
                weight_s: weight,
                steps: steps.clone(),
            };
            opts.rate = Some(rate.clone());
            report.weight_s = weight;
            report.solves += 1;
            let d = match direct::solve(&problem, &mesh, &guess, &opts) {
                Ok(d) => d,
                Err(e) => {
                    report.note = format!("the solve at weight {weight:.0e} s failed: {e}");
                    return Smoothed { report, plan: None };
                }
            };
            let gap = (d.t_final - reference.t_final) / reference.t_final;
            report.t_final = Some(d.t_final);
            report.gap_rel = Some(gap);
            report.max_step = Some(max_step(&d.scaled, &steps));
            if gap <= RATE_GAP {
                return match self.direct_plan(&d, goal, Some(&rate)) {
                    Ok((plan, polished)) => {
                        report.accepted = true;
                        report.note = format!(
                            "T {gap:+.1e} relative to the direct optimum on the same mesh, at \
                             weight {weight:.0e} s"
                        );
                        Smoothed {
                            report,
                            plan: Some((plan, Some(polished.unwrap_or(d)))),
                        }
                    }
                    Err(e) => {
                        report.note = format!("its torques could not be landed: {e}");
                        Smoothed { report, plan: None }
                    }
                };
            }
            guess = d.trajectory(self.s.chain);
            weight *= 0.1;
        }
        report.note = format!(
            "T still {:.1e} above the direct optimum at weight {:.0e} s after {} solves",
            report.gap_rel.unwrap_or(f64::NAN),
            weight * 10.0,
            RATE_SOLVES
        );
        Smoothed { report, plan: None }
    }
}

/// The regularised stage's result: its report, and the plan where it made one.
struct Smoothed<const N: usize> {
    report: Regularisation,
    /// The plan, and the solution its torques come from.
    plan: Option<(PlanParts, Option<direct::DirectSolution<N>>)>,
}

/// `sol`'s mesh with every interval whose midpoint lies inside one of `arcs`, or whose
/// motion comes within [`NEAR_LIMIT_RAD`] of a joint's bound, split into equal pieces of
/// at most [`ARC_PIECE_S`] (substeps of at most `max_h`, s). The refinement puts its
/// intervals at the switches: a smooth torque sampled on the long intervals between them
/// steps by its slope times their length, and a joint that touches its limit between two
/// substep ends 3 ms apart passes it (by 2.7e-4 rad on a random 3-link goal, where the
/// bound is 1e-4 inside).
fn split_arcs<const N: usize>(
    chain: &impl Dynamics<N>,
    sol: &direct::DirectSolution<N>,
    arcs: &[SmoothArc],
    max_h: f64,
) -> Mesh {
    let t_final = sol.t_final;
    let times = sol.times();
    let near = near_limit(chain, sol);
    let mut fractions = vec![];
    for (k, &w) in sol.mesh.fractions.iter().enumerate() {
        let mid = 0.5 * (times[k] + times[k + 1]);
        let inside = arcs.iter().any(|a| a.spans(mid));
        let pieces = if inside || near[k].iter().any(|&b| b) {
            ((w * t_final / ARC_PIECE_S).ceil() as usize).max(1)
        } else {
            1
        };
        fractions.extend(std::iter::repeat_n(w / pieces as f64, pieces));
    }
    Mesh::from_fractions(fractions, t_final, max_h)
}

/// Per interval of `sol` and per joint: whether its motion, at a node or a substep end,
/// comes within [`NEAR_LIMIT_RAD`] of the joint's bound (the limit less the buffer).
fn near_limit<const N: usize>(
    chain: &impl Dynamics<N>,
    sol: &direct::DirectSolution<N>,
) -> Vec<[bool; N]> {
    let times = sol.times();
    let lim = chain.position_limits();
    let d = direct::JOINT_LIMIT_BUFFER_RAD + NEAR_LIMIT_RAD;
    let mut near = vec![[false; N]; sol.mesh.intervals()];
    let motion = sol.trajectory(chain);
    for (t, x) in motion.times.iter().zip(&motion.states) {
        // The sample ends its interval or lies inside it; a node ends one and starts the
        // next.
        let k = times.partition_point(|s| s < t).clamp(1, near.len()) - 1;
        for j in 0..N {
            if x.q[j] < lim[j][0] + d || x.q[j] > lim[j][1] - d {
                near[k][j] = true;
                if times[k + 1] == *t && k + 1 < near.len() {
                    near[k + 1][j] = true;
                }
            }
        }
    }
    near
}

/// The steps (k, j) the rate penalty weighs: joint j's from interval k to k + 1 where both
/// intervals (boundaries `times`, s) lie inside one of `arcs` (their midpoints in its
/// span).
fn penalised_steps(arcs: &[SmoothArc], times: &[f64]) -> Vec<(usize, usize)> {
    let mid = |k: usize| 0.5 * (times[k] + times[k + 1]);
    let mut steps = vec![];
    for a in arcs {
        let inside = |k: usize| a.spans(mid(k));
        for k in 0..(times.len() - 1).saturating_sub(1) {
            if inside(k) && inside(k + 1) {
                steps.push((k, a.joint - 1));
            }
        }
    }
    steps.sort_unstable();
    steps.dedup();
    steps
}

/// The largest |v_{k+1,j} - v_{k,j}| / 2 over `steps` (a fraction of the torque's range).
fn max_step<const N: usize>(scaled: &[[f64; N]], steps: &[(usize, usize)]) -> f64 {
    steps
        .iter()
        .map(|&(k, j)| 0.5 * (scaled[k + 1][j] - scaled[k][j]).abs())
        .fold(0.0, f64::max)
}

/// A non-bang arc as the plan has it: a held one that the exact stage solved, with the
/// exact entry and exit times.
fn solved_arc(a: &SmoothArc, exact: &ExactStage) -> SmoothArc {
    let mut a = a.clone();
    if exact.ok && a.kind == arcs::ArcKind::JointLimit {
        a.solved = true;
        a.solved_by = "exact";
        if let Some(sw) = exact.switches.get(a.joint - 1) {
            a.start = sw[a.index - 1];
            a.end = sw.get(a.index).copied().unwrap_or(a.end);
        }
    }
    a
}

/// The signs of the clearance multipliers of a direct solution.
fn multiplier_signs<const N: usize>(sol: &direct::DirectSolution<N>) -> MultiplierSigns {
    let mut signs = MultiplierSigns::default();
    for c in &sol.samples {
        signs.max = signs.max.max(c.multiplier);
        signs.min = signs.min.min(c.multiplier);
    }
    signs.wrong_sign = sol
        .samples
        .iter()
        .filter(|c| c.multiplier < -1e-8 * signs.max.max(1.0))
        .count();
    signs
}

/// The certified extremal of the 2-link arm from rest at the origin to rest at `goal`, no
/// obstacles, through the direct transcription from the straight line and the exact
/// structure solve: where `toparm solve`'s shooting, continued from the paper's
/// frictionless anchors, finds none (friction, gravity). `radii`: capsule radii (m).
pub fn free_extremal(
    chain: &Chain<2>,
    radii: &[f64],
    goal: &crate::plan::common::structure::Goal,
) -> Result<crate::plan::indirect::extremal::Extremal> {
    let end = [goal.phi_b, goal.psi_b];
    let line = crate::base::path::Line::new([0.0, 0.0], end)?;
    let seeds = [Seed::timed(chain, "straight line".into(), &line, end)?];
    let setting = Setting {
        chain,
        radii,
        obstacles: &[],
        margin: 0.0,
        start: State::rest([0.0, 0.0]),
    };
    let free = pmp_free_exact(chain, setting.start);
    let o = optimise(&setting, &seeds, &OptimalOptions::default(), &free)?;
    o.free.filter(|e| e.certificate.optimal).ok_or_else(|| {
        Error::NotCertified(format!(
            "the direct solution ({}) is not a certified bang-bang extremal",
            o.report.structure
        ))
    })
}

/// The exact free solver of the 2-link arm: the minimum principle's extremal of the
/// structure (shooting from costates fitted to the direct solution's switch times), for
/// motions from rest at the origin to rest. Its certificate must hold.
pub fn pmp_free_exact(
    chain: &Chain<2>,
    start: State<[f64; 2]>,
) -> impl Fn(&Arcs, f64, &State<[f64; 2]>) -> Option<FreeExact> + '_ {
    move |st: &Arcs, t_final: f64, goal: &State<[f64; 2]>| {
        use crate::plan::indirect::pmp;
        if start != State::rest([0.0, 0.0]) || goal.qd != [0.0, 0.0] {
            return None;
        }
        let run = || -> FreeExact {
            let s = st.structure();
            let g = crate::plan::common::structure::Goal::new(goal.q[0], goal.q[1])?;
            let sw = [st.joints[0].switches.clone(), st.joints[1].switches.clone()];
            let p0 = pmp::fit_costates(chain, &s, &sw, t_final, 1e-3)?;
            let e = pmp::shoot(chain, &g, &s, p0, t_final, &pmp::Options::default())?;
            if !e.certificate.optimal {
                return Err(Error::NotCertified(format!(
                    "{s}: the extremal's certificate fails: {:?}",
                    e.certificate
                )));
            }
            Ok((e.schedule(chain)?, e.t_final, e))
        };
        Some(run())
    }
}

/// The exact free solver of any chain: the structure's switch times solved exactly
/// ([`exact::solve_touches`] without contacts), the costates fitted from the adjoint and
/// the minimum principle checked along the motion, the switches moved onto the zeros of
/// the switching functions by shooting where that check fails
/// ([`crate::plan::indirect::adjoint::extremal`]). Its certificate must hold.
pub fn adjoint_free_exact<const N: usize>(
    chain: &impl Dynamics<N>,
    start: State<[f64; N]>,
) -> impl Fn(&Arcs, f64, &State<[f64; N]>) -> Option<FreeExact> + '_ {
    move |st: &Arcs, t_final: f64, goal: &State<[f64; N]>| {
        let run = || -> FreeExact {
            let t = exact::solve_touches(
                chain,
                &[],
                &[],
                0.0,
                start,
                *goal,
                &st.joints,
                &[],
                &[],
                t_final,
            )?;
            let arcs = arcs::with_switches(&st.joints, &t.switches);
            let sched = arcs::bang_bang_schedule(chain, &arcs, t.t_final)?;
            let (sched, e) = crate::plan::indirect::adjoint::extremal(chain, &sched, &start, goal)?;
            if !e.certificate.optimal {
                return Err(Error::NotCertified(format!(
                    "{}: the extremal's certificate fails: {:?}",
                    e.structure, e.certificate
                )));
            }
            Ok((sched, e.t_final, e))
        };
        Some(run())
    }
}

/// Whether two coarse solutions to one goal are one optimum: T within [`TWIN_T`]
/// relative and every node's joint angles within [`TWIN_Q`] (rad) on meshes of the same
/// fractions.
fn twins<const N: usize>(a: &direct::DirectSolution<N>, b: &direct::DirectSolution<N>) -> bool {
    let close_q = a.mesh.fractions == b.mesh.fractions
        && a.nodes
            .iter()
            .zip(&b.nodes)
            .all(|(x, y)| x.q.iter().zip(&y.q).all(|(p, q)| (p - q).abs() <= TWIN_Q));
    close_q && (a.t_final - b.t_final).abs() <= TWIN_T * b.t_final
}

/// How far below a seed's bound its coarse T may lie: the coarse mesh's torques are
/// slower than the continuous optimum, and its RK4 substeps err by under 1e-8 of T
/// (`integration_error` on the suite); the coarse T of the suite's global seeds lies
/// 7e-5 to 1.3e-2 above their goals' free optima.
const BOUND_BIAS: f64 = 1e-3;

/// The most a coarse solve is taken to gain on a seed that is a local optimum (a
/// candidate's optimised B-spline timed by the phase plane; relative): on the suite's
/// 13 global scenarios and 23 seeded layouts the coarse T lay at most 7.8 % below such a
/// seed's T (1.082 to 0.998 s, `random_03` of `scripts/independent_layouts.py`), 2.5
/// times within this. A seed that no local optimisation shaped (a straight line: 24 %
/// on `arm3_global_discs`) has no floor.
pub const LOCAL_GAIN: f64 = 0.2;

/// The regularised stage ([`Run::regularise`]): the first weight of its torque-rate
/// penalty (s), the gap to the direct optimum it must reach (relative; the issue's
/// bound for a smooth arc that is not solved exactly), at most this many solves (weights
/// down to 1e-9 s), and the barrier each starts from (warm, from a near solution).
const RATE_WEIGHT_S: f64 = 1e-3;
const RATE_GAP: f64 = 1e-6;
const RATE_SOLVES: usize = 7;
const RATE_MU_INIT: f64 = 1e-6;

/// The longest interval of the regularised solve inside an arc (s): on the singular
/// candidates of the random 3-link goals the smoothed torque moves up to 1.7 N m per ms,
/// 4 % of its range.
const ARC_PIECE_S: f64 = 1e-3;

/// An interval of the regularised solve whose motion comes this close to a joint's bound
/// (rad) is split as an arc's is: between samples 1 ms apart a touch at 440 rad/s^2 (about
/// what passed the bound by 2.7e-4 rad between 2.6 ms substeps) passes its sample by
/// q'' h^2 / 8 = 5.5e-5 rad, inside the 1e-4 rad buffer.
const NEAR_LIMIT_RAD: f64 = 1e-3;

/// Steps of the margin homotopy ([`Run::margin_homotopy`]), and how far below the seed's
/// least clearance it starts (m).
const HOMOTOPY_STEPS: usize = 4;
const HOMOTOPY_BELOW_M: f64 = 0.01;

/// See [`twins`].
const TWIN_T: f64 = 1e-6;
const TWIN_Q: f64 = 1e-3;

/// The exact solution may differ from the direct one (T, s) by the mesh's own error
/// only: 1e-4 either way on a refined mesh. A solution that stopped the refinement
/// early (`early`) comes from a coarse mesh, whose piecewise-constant torques are slower
/// than the bang-bang extremal by up to [`EARLY_GAP`].
fn consistent(t_exact: f64, t_direct: f64, early: bool) -> bool {
    let below = if early { EARLY_GAP } else { 1e-4 };
    t_exact <= t_direct * (1.0 + 1e-4) && t_exact >= t_direct * (1.0 - below)
}

/// How much faster than a coarse mesh's direct T an early-certified extremal may be.
/// Measured on the first mesh of 40 intervals: the 3-link goals of tests/adjoint.rs
/// 8.4e-5 / 1.3e-4 / 2.6e-4, the friction and tilted 2-link arms 5.3e-4 / 4.5e-4, the
/// 6-link chain 6.1e-4 (8x room).
const EARLY_GAP: f64 = 5e-3;

/// How close an exact plan's dense replay must end at the goal (rad, rad/s): exact switch
/// times land within ~1e-13 (2- and 3-link arms at 1e-4 s) to 5e-11 (the 6-link chain at
/// 1.25e-5 s). Not [`exact::EXACT_TERMINAL`], the exact solve's own step criterion.
const PLAN_TERMINAL: f64 = 1e-8;

/// The scale of T's relative change against the scaled torques in the least-norm step
/// of [`correct_terminal`]: small, so that T moves only where the torques cannot reach.
const T_WEIGHT: f64 = 1e-3;

/// Moves the torques of `sched` that are off their limits, and where they cannot reach
/// the goal T and the nodes where a torque changes, by the least scaled amount that makes
/// the model's RK4 replay in steps of at most `dt` (s) end at `goal`: Gauss-Newton on the
/// 2N final-state components, their gradients from one backward pass of the adjoint
/// along the replay, steps halved until the miss falls. The direct solution's substeps
/// are coarser than the replay's, so it misses the goal there by ~1e-6 to 1e-4 on fast
/// motions; this lands it within `POLISH_TERMINAL` / 10 without another IPOPT solve on a
/// fine grid. `None` where fewer than 2N torques are free or the miss does not fall.
pub fn correct_terminal<const N: usize>(
    chain: &impl Dynamics<N>,
    sched: &Schedule,
    start: State<[f64; N]>,
    goal: State<[f64; N]>,
    dt: f64,
) -> Option<Schedule> {
    let m = 2 * N;
    // The RK4 replay: (arc, step) per step, the states, the final-state error.
    type Replay<const N: usize> = (Vec<(usize, f64)>, Vec<([f64; N], [f64; N])>, Vec<f64>);
    let replay = |arcs: &[Arc]| -> Option<(Schedule, Replay<N>, f64)> {
        let sc = Schedule::new(arcs.to_vec(), &chain.torque_limits()).ok()?;
        let steps: Vec<(usize, f64)> = sc.steps(dt).map(|(k, h, _)| (k, h)).collect();
        let mut xs = vec![(start.q, start.qd)];
        for &(k, h) in &steps {
            let u: [f64; N] = std::array::from_fn(|j| arcs[k].u[j]);
            let (q, qd) = xs[xs.len() - 1];
            xs.push(rk4_second_order(&q, &qd, h, |a, b| chain.accel(a, b, &u)));
        }
        let (q, qd) = xs[xs.len() - 1];
        let e: Vec<f64> = (0..N)
            .map(|j| q[j] - goal.q[j])
            .chain((0..N).map(|j| qd[j] - goal.qd[j]))
            .collect();
        // A NaN or infinite miss reads as infinite (`max_abs`).
        let miss = crate::base::ode::max_abs(&e);
        Some((sc, (steps, xs, e), miss))
    };
    let mut arcs: Vec<Arc> = sched.arcs().to_vec();
    let (mut sc, mut run, mut miss) = replay(&arcs)?;
    for _ in 0..8 {
        if miss <= POLISH_TERMINAL / 10.0 {
            return Some(sc);
        }
        if !miss.is_finite() {
            return None;
        }
        let (steps, xs, e) = &run;
        let Gradients {
            grad,
            grad_s,
            grad_node,
        } = gradients(chain, &arcs, steps, xs);
        // Free torques (off their limits), scaled: v = u / u_max.
        let free: Vec<(usize, usize)> = (0..arcs.len())
            .flat_map(|k| (0..N).map(move |j| (k, j)))
            .filter(|&(k, j)| {
                arcs[k].u[j].abs() < chain.torque_limits()[j] * (1.0 - direct::SATURATED)
            })
            .collect();
        if free.len() < m {
            return None;
        }
        // Each torque's step is weighted by its room to the nearer limit, so that those
        // close to a limit barely move (the least-norm step would push them over).
        let room: Vec<f64> = free
            .iter()
            .map(|&(k, j)| 1.0 - arcs[k].u[j].abs() / chain.torque_limits()[j])
            .collect();
        // Then T's relative change: at the time-optimal T the goal sits on the boundary
        // of the set the torques reach in T, so the free torques alone leave its normal
        // nearly uncontrolled (singular values 1e-10 and 4e-12 of 4.2 on the 6-link
        // chain). Then the nodes where a torque changes, each in units of the shorter arc
        // beside it: where a joint's torque is bang-bang throughout, only its switch
        // times move what it alone drives (the 6-link chain's base torque and the final
        // angular momentum). Measured on the 6-link chain: with T and no nodes the miss
        // stuck at 2.0e-9, with the nodes and no T it did not fall below 9.8e-5, with
        // both it fell to 7.4e-11 in four steps.
        let nodes: Vec<(usize, f64)> = (1..arcs.len())
            .filter(|&k| arcs[k - 1].u != arcs[k].u)
            .map(|k| {
                let len = |a: &Arc| a.end - a.start;
                (k, len(&arcs[k - 1]).min(len(&arcs[k])))
            })
            .collect();
        let (nf, nn) = (free.len(), nodes.len());
        let jac = nalgebra::DMatrix::from_fn(m, nf + 1 + nn, |i, c| {
            if c < nf {
                let (k, j) = free[c];
                grad[k][i][j] * chain.torque_limits()[j] * room[c]
            } else if c == nf {
                grad_s[i] * T_WEIGHT
            } else {
                let (k, w) = nodes[c - nf - 1];
                grad_node[k][i] * w
            }
        });
        let svd = jac.svd(true, true);
        let top = svd.singular_values.max();
        let dw = -svd
            .solve(&nalgebra::DVector::from_vec(e.clone()), 1e-9 * top)
            .ok()?;
        // The Gauss-Newton step, halved until the miss falls (the 6-link chain's first
        // full step from 9.9e-5 raised it to 5.1e-3: the limits clamp some torques and
        // the gradient is first order in the step).
        let mut next = None;
        for halving in 0..6 {
            let alpha = 0.5f64.powi(halving);
            // T changes by at most a factor of 2 per step.
            let stretch = (1.0 + alpha * dw[free.len()] * T_WEIGHT).clamp(0.5, 2.0);
            let mut trial: Vec<Arc> = arcs
                .iter()
                .map(|a| Arc {
                    start: a.start * stretch,
                    end: a.end * stretch,
                    u: a.u.clone(),
                })
                .collect();
            for (c, &(k, j)) in free.iter().enumerate() {
                let lim = chain.torque_limits()[j];
                let step = alpha * dw[c] * room[c] * lim;
                trial[k].u[j] = (trial[k].u[j] + step).clamp(-lim, lim);
            }
            // A node moves by less than half the shorter arc beside it, so that no arc
            // between two moved nodes vanishes.
            for (c, &(k, w)) in nodes.iter().enumerate() {
                let shift = (alpha * dw[nf + 1 + c]).clamp(-0.45, 0.45) * w * stretch;
                trial[k - 1].end += shift;
                trial[k].start += shift;
            }
            // A trial the schedule refuses (an arc of no length) is a step too far.
            let Some(r) = replay(&trial) else {
                continue;
            };
            if r.2 < 0.5 * miss {
                next = Some((trial, r));
                break;
            }
        }
        let (trial, r) = next?;
        arcs = trial;
        (sc, run, miss) = r;
    }
    None
}

/// d x_i(T) / d (what [`correct_terminal`] moves), per final-state component i.
struct Gradients<const N: usize> {
    /// [arc][i][joint]: d x_i(T) / d u (N m).
    grad: Vec<Vec<[f64; N]>>,
    /// d x_i(T) / d s where every arc's times scale by 1 + s.
    grad_s: Vec<f64>,
    /// [arc k][i]: d x_i(T) / d t_k, the node between arcs k - 1 and k.
    grad_node: Vec<Vec<f64>>,
}

/// The gradients of the final state along the RK4 replay (`steps`: (arc, step) per step;
/// `xs`: the states), from one backward pass of the adjoint.
fn gradients<const N: usize>(
    chain: &impl Dynamics<N>,
    arcs: &[Arc],
    steps: &[(usize, f64)],
    xs: &[([f64; N], [f64; N])],
) -> Gradients<N> {
    let m = 2 * N;
    // The adjoint backwards, one costate column per final-state component i:
    // lam_i(t) = d x_i(T) / d x(t) (lam' = -(df/dx)^T lam, explicit Euler), and
    // grad[k][i] = d x_i(T) / d u_k = the integral over arc k of M^-1 lam_i,q' (the
    // switching functions of lam_i).
    use crate::plan::indirect::adjoint::{mass_inverse_times, rhs};
    let mut y = vec![0.0; m + m * m];
    for i in 0..m {
        y[m + i * m + i] = 1.0;
    }
    let mut grad = vec![vec![[0.0; N]; m]; arcs.len()];
    // d x_i(T) / d s where every arc's times scale by 1 + s: the integral of lam_i . f.
    let mut grad_s = vec![0.0; m];
    // d x_i(T) / d t_k, the node between arcs k - 1 and k.
    let mut grad_node = vec![vec![0.0; m]; arcs.len()];
    for (s, &(k, h)) in steps.iter().enumerate().rev() {
        let (q, qd) = xs[s];
        y[..N].copy_from_slice(&q);
        y[N..m].copy_from_slice(&qd);
        let u: [f64; N] = std::array::from_fn(|j| arcs[k].u[j]);
        let qdd = chain.accel(&q, &qd, &u);
        for (i, g) in grad_s.iter_mut().enumerate() {
            let lam = &y[m + i * m..m + (i + 1) * m];
            *g += h
                * (0..N)
                    .map(|j| lam[j] * qd[j] + lam[N + j] * qdd[j])
                    .sum::<f64>();
        }
        let mi = chain.mass_matrix_inverse(&q);
        for (i, g) in grad[k].iter_mut().enumerate() {
            let dx = mass_inverse_times(&mi, &y[m + i * m + N..m + (i + 1) * m]);
            for j in 0..N {
                g[j] += h * dx[j];
            }
        }
        let rate = rhs(chain, &y, &u);
        for c in m..y.len() {
            y[c] -= h * rate[c];
        }
        // At arc k's first step, y holds lam(t_k): moving the node t_k later by dt
        // moves x_i(T) by lam_i,q' . M^-1 (u_{k-1} - u_k) dt.
        if k > 0 && (s == 0 || steps[s - 1].0 != k) {
            for (i, g) in grad_node[k].iter_mut().enumerate() {
                let hq = mass_inverse_times(&mi, &y[m + i * m + N..m + (i + 1) * m]);
                *g = (0..N)
                    .map(|j| hq[j] * (arcs[k - 1].u[j] - arcs[k].u[j]))
                    .sum();
            }
        }
    }
    Gradients {
        grad,
        grad_s,
        grad_node,
    }
}
