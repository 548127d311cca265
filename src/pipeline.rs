//! The pipeline: plan a scenario (with the independent answers its checks compare with),
//! replay the plan in every engine, and judge each trial by the checks of [`crate::check`].
//! One [`Run`] per scenario computes the plan and each engine's replay once (on first
//! use), so the suite, `toparm global` and the test runner share it.

use crate::base::model::State;
use crate::base::units::fmt_angle;
use crate::check::engine::Convergence;
use crate::check::engine::Replayed;
use crate::check::plan::PlanMade;
use crate::check::{self, Ceiling, EngineCtx, Judges, Outcome, PlanCtx, PosVel, Scene};
use crate::error::{Error, Result};
use crate::plan::common::structure::Goal;
use crate::plan::common::{Setting as PlanSetting, State as PlanState};
use crate::plan::indirect::pmp::{self, Extremal, Options};
use crate::plan::outcome::{
    extremal_plan, path_plan, refined_plan, schedule_plan, Evidence, GlobalOutcome, Plan, Planned,
};
use crate::plan::point;
use crate::plan::search::lattice::LatticeOptions;
use crate::scenario::{GivenPath, Planner, Scenario};
use crate::sim::{self, EngineConfig, EngineKind, EngineMap, Replay};
use serde::Serialize;
use std::collections::BTreeSet;
use std::sync::{Arc, OnceLock};

pub use crate::check::plan::{KKT_LIMIT, VIOLATION_LIMIT};
pub use crate::plan::outcome::{PlanSample, PREDICTION_DT};

/// The trial names of a scenario: "plan", then its engines.
pub fn trials(s: &Scenario) -> Vec<String> {
    let mut v = vec!["plan".to_string()];
    v.extend(s.engines().iter().map(|e| e.kind().name().to_string()));
    v
}

/// Plans a scenario with its planner.
pub fn plan(s: &Scenario) -> Result<Plan> {
    plan_with(s, &|_| {})
}

/// Plans a scenario; `progress` hears the global search's stages as they start. The
/// independent answers the checks compare with are solved here too.
pub fn plan_with(s: &Scenario, progress: &(dyn Fn(&str) + Sync)) -> Result<Plan> {
    let t0 = std::time::Instant::now();
    let ctx = s.path().display().to_string();
    let dof = s.spec().dof();
    let bad_dof = || Error::invalid(&ctx, "model", dof, "an arm has 1 to 6 links");
    let mut p = match s.planner() {
        Planner::BangBang {
            structure,
            same_pose,
        } => extremal_plan(
            s.chain2()?,
            best_extremal(s, structure.as_ref(), *same_pose)?,
        )?,
        Planner::Schedule { file, schedule } => {
            let sched = schedule.clone();
            let label = format!(
                "schedule {}",
                file.file_name().unwrap_or_default().to_string_lossy()
            );
            let goal = s.goal().cloned();
            crate::with_dof!(dof, N => schedule_plan(s.typed_chain::<N>()?, sched, s.start(), goal, label), else return Err(bad_dof()))
        }
        Planner::Path {
            path,
            options,
            resolution_s,
        } => {
            crate::with_dof!(dof, N => {
                let chain = s.typed_chain::<N>()?;
                let path = path.get::<N>().ok_or_else(bad_dof)?;
                let sol = crate::plan::path::solve(chain, path, options)
                    .map_err(|e| e.in_context(&format!("{ctx}: phase-plane planner")))?;
                path_plan(chain, path, sol, *resolution_s, s.goal().cloned())?
            }, else return Err(bad_dof()))
        }
        Planner::Global {
            options,
            resolution_s,
        } => plan_global(s, options, *resolution_s, progress)?,
        Planner::Optimal {
            seed,
            same_pose,
            options,
            grid: None,
        } if dof == 2 => plan_optimal(s, seed.as_ref(), *same_pose, options)?,
        Planner::Optimal {
            seed,
            options,
            grid,
            ..
        } => crate::with_dof!(
            dof,
            N => plan_optimal_n::<N>(s, seed.as_ref(), grid.as_ref(), options, progress)?,
            else return Err(bad_dof())
        ),
    };
    p.evidence = evidence(s, &p);
    p.solve_s = t0.elapsed().as_secs_f64();
    Ok(p)
}

/// The global search, its refinement, and the free optimum between the same states.
fn plan_global(
    s: &Scenario,
    options: &crate::plan::global::GlobalOptions,
    resolution_s: f64,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Plan> {
    let chain = s.chain2()?;
    let radii = s.spec().radii();
    let q = |st: &State| [st.q[0], st.q[1]];
    // A global planner has a goal: its parse refuses one without, and motions that do
    // not start or end at rest.
    let goal = s.goal().map_or([0.0, 0.0], q);
    let problem = plan_setting(s, chain, &radii, q(s.start())).to(PlanState::rest(goal));
    let mut g = crate::plan::global::plan(&problem, options, progress)
        .map_err(|e| e.in_context(&format!("{}: global planner", s.path().display())))?;
    let refinement;
    let mut extremal = None;
    let mut p = match g.refined.take() {
        Some(Ok(o)) => {
            let (mut p, r, e) = refined_plan(chain, s.start(), o)?;
            p.label = format!("global, {} cand., {}", g.candidates.len(), p.label);
            refinement = Some(Ok(r));
            extremal = e;
            p
        }
        other => {
            let mut p = path_plan(
                chain,
                &g.path,
                g.solution.clone(),
                resolution_s,
                Some(State::at_rest(&g.goal)),
            )?;
            p.label = format!(
                "global, {} cand., {}-point spline",
                g.candidates.len(),
                g.path.control.len()
            );
            refinement = other.and_then(|r| r.err()).map(Err);
            p
        }
    };
    // The free optimum between the same states: what the obstacles cost, and the
    // motion that would have hit them. It bounds the plan only where the plan's own goal
    // winding has one among them: the shooting certifies none near the map's 3/4
    // transition (phi_b 1.7601 - 1.7637), and a plan to such a winding may be faster
    // than the free optima of the others (a seeded layout to (1.762905, -2 pi): 0.9248 s
    // against 1.2727 s to psi_b = 0).
    let ends = p.goal.as_ref().map(|x| [x.q[0], x.q[1]]);
    let own = g
        .free_optima
        .iter()
        .any(|e| Some(e.rest_goal().q()) == ends);
    let free = g
        .free_optima
        .iter()
        .filter(|_| own)
        .min_by(|a, b| a.t_final.total_cmp(&b.t_final))
        .map(|e| extremal_plan(chain, e.clone()))
        .transpose()?;
    p.planned = Planned::Global(Box::new(GlobalOutcome {
        search: g,
        refinement,
        extremal,
        free,
    }));
    Ok(p)
}

/// The certified extremal of a bang-bang scenario ([`point::best_extremal`]).
fn best_extremal(
    s: &Scenario,
    structure: Option<&crate::plan::Structure>,
    same_pose: bool,
) -> Result<Extremal> {
    let g = s.goal().ok_or_else(|| {
        Error::invalid(
            s.path().display().to_string(),
            "goal",
            "(missing)",
            "needed",
        )
    })?;
    point::best_extremal(s.chain2()?, [g.q[0], g.q[1]], structure, same_pose).map_err(|e| match e {
        Error::NotCertified(m) => Error::NotCertified(format!("{}: {m}", s.path().display())),
        e => e,
    })
}

/// The 2-link direct planner ([`point::optimal_2`]).
fn plan_optimal(
    s: &Scenario,
    seed: Option<&GivenPath>,
    same_pose: bool,
    opts: &crate::plan::direct::optimal::OptimalOptions,
) -> Result<Plan> {
    let chain = s.chain2()?;
    let ctx = s.path().display().to_string();
    let q = |st: &State| [st.q[0], st.q[1]];
    let start = q(s.start());
    let goal = s.goal().map_or(start, q);
    let radii = s.spec().radii();
    let setting = plan_setting(s, chain, &radii, start);
    let given = given_seed::<2>(seed, &ctx)?;
    let o = point::optimal_2(&setting, goal, given, same_pose, opts, &ctx)?;
    let (mut p, refinement, extremal) = refined_plan(chain, s.start(), o)?;
    p.label = format!("optimal, {}", p.label);
    p.planned = Planned::Optimal {
        refinement: Box::new(refinement),
        extremal: extremal.map(Box::new),
        adjoint: None,
        lattice: None,
    };
    Ok(p)
}

/// The scenario's seed path for an arm of `N` joints.
fn given_seed<'a, const N: usize>(
    seed: Option<&'a GivenPath>,
    ctx: &str,
) -> Result<Option<point::GivenSeed<'a, N>>> {
    let Some(path) = seed else { return Ok(None) };
    let p = path.get::<N>().ok_or_else(|| {
        Error::invalid(
            ctx,
            "planner",
            path.dof(),
            format!("the seed path needs {N} joints"),
        )
    })?;
    Ok(Some(point::GivenSeed {
        label: path.describe(),
        path: p,
    }))
}

/// What the planners plan in: the scenario's arm (capsules of `radii`, m), its
/// obstacles and margin, from rest at `start`.
fn plan_setting<'a, const N: usize>(
    s: &'a Scenario,
    chain: &'a crate::base::model::Chain<N>,
    radii: &'a [f64],
    start: [f64; N],
) -> PlanSetting<'a, N> {
    PlanSetting {
        chain,
        radii,
        obstacles: s.obstacles(),
        margin: s.margin(),
        start: PlanState::rest(start),
    }
}

/// The direct transcription for an arm of `N` joints (not the 2-link arm, whose
/// windings and shooting [`plan_optimal`] adds): seeded from the straight joint-space
/// line and from the scenario's path, each timed by the phase plane, and with `grid` by
/// the global planner's n-D lattice. Where the refined solution is bang-bang without
/// contacts, its switch times are solved exactly and the minimum principle certifies
/// them (costates from the adjoint).
fn plan_optimal_n<const N: usize>(
    s: &Scenario,
    seed: Option<&GivenPath>,
    grid: Option<&crate::scenario::GridSpec>,
    opts: &crate::plan::direct::optimal::OptimalOptions,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<Plan> {
    use crate::base::model::to_array;
    let chain = s.typed_chain::<N>()?;
    let ctx = s.path().display().to_string();
    let start: [f64; N] = to_array(&s.start().q);
    let goal: [f64; N] = s.goal().map_or(start, |g| to_array(&g.q));
    let radii = s.spec().radii();
    let setting = plan_setting(s, chain, &radii, start);
    let lattice = grid.map(|g| {
        let b = g.search_box(s.chain().position_limits());
        LatticeOptions {
            bounds: std::array::from_fn(|i| b[i]),
            spacing: std::array::from_fn(|i| g.spacing[i]),
            turn_limit_deg: g.turn_limit_deg,
        }
    });
    let given = given_seed::<N>(seed, &ctx)?;
    let (o, lattice) = point::optimal_n(&setting, goal, given, lattice, opts, &ctx, progress)?;
    let lattice = lattice.map(Box::new);
    let r = o.report;
    let mut label = match &o.free {
        Some(e) => format!("optimal, certified bang-bang {}", e.structure),
        None => {
            let held = r.arcs.iter().filter(|a| a.solved).count();
            let smoothed = r.regularised.as_ref().filter(|g| g.accepted);
            format!(
                "optimal, {} {}, {} contact(s){}",
                if r.exact {
                    "exact"
                } else if smoothed.is_some() {
                    "regularised"
                } else {
                    "direct"
                },
                r.structure,
                r.contacts.len(),
                if held > 0 {
                    format!(", {held} arc(s) held on a joint limit")
                } else if smoothed.is_some() {
                    // T_direct is the direct optimum on the regularised solve's mesh.
                    format!(
                        ", {} arc(s) smoothed (T {:+.1e} relative to the direct optimum)",
                        r.arcs.len(),
                        (r.t_final - r.t_direct) / r.t_direct
                    )
                } else {
                    String::new()
                }
            )
        }
    };
    if lattice.is_some() {
        label = format!("global, {N}-D grid, {label}");
    }
    let mut p = schedule_plan(
        chain,
        o.schedule,
        s.start(),
        Some(State::at_rest(&o.goal.q)),
        label,
    );
    // A certified plan's switching functions, on the prediction's own steps.
    if let Some(fit) = o.free.as_ref().and_then(|e| e.fit()) {
        if fit.switching.len() == p.samples.len() {
            for (x, (_, h)) in p.samples.iter_mut().zip(&fit.switching) {
                x.h = Some(h.clone());
            }
        }
    }
    p.planned = Planned::Optimal {
        refinement: Box::new(r),
        extremal: None,
        adjoint: o.free.map(Box::new),
        lattice,
    };
    Ok(p)
}

/// The independent answers: the switching-time method from the paper's printed
/// schedule, where the plan's goal is the paper's; the tie's other extremal.
fn evidence(s: &Scenario, p: &Plan) -> Evidence {
    let mut ev = Evidence::default();
    // Both answers are the 2-link minimum principle's.
    let Some(chain) = s.chain().typed::<2>() else {
        return ev;
    };
    if let Some(e) = p.extremal() {
        if let Some((g, sw, t)) = pmp::anchor(&e.structure).filter(|(g, ..)| *g == e.rest_goal()) {
            // The paper's printed switch times seed the switching-time method where they
            // belong to this arm's optimum (T within 1 %). On another arm (friction, a
            // tilted plane) they can lead it to another local minimum (1.2709 s on the
            // friction arm against the extremal's 1.0036 s), so the extremal's own switch
            // times seed it: the check is then that the extremal is a minimum of T over
            // its switch times.
            let (sw, t) = if (t - e.t_final).abs() <= 0.01 * e.t_final {
                (sw, t)
            } else {
                ([e.switches[0].clone(), e.switches[1].clone()], e.t_final)
            };
            ev.second_method = Some(
                crate::plan::indirect::switching::solve(
                    chain,
                    &g,
                    &e.structure,
                    &sw,
                    t,
                    crate::plan::indirect::switching::DEFAULT_DT,
                )
                .map(|b| b.t_final)
                .map_err(Arc::new),
            );
        }
    }
    if let (Some(tie), Some(st), Some(g)) = (&s.expect().tie, s.tie_structure(), s.goal()) {
        let psi = tie.psi_b_rad.map_or(g.q[1], |a| a.0);
        let what = format!("{st} to psi_b {}", fmt_angle(psi));
        let other = Goal::new(g.q[0], psi)
            .and_then(|goal| pmp::solve_structure(chain, &goal, st, &Options::default()));
        ev.tie = Some(match other {
            Ok(o) if o.certificate.optimal => Ok((o.t_final, what)),
            Ok(_) => Err(Arc::new(Error::NotCertified(what))),
            Err(e) => Err(Arc::new(e.within(what))),
        });
    }
    ev
}

/// One engine's replay of a plan at the scenario's step.
pub fn replay(s: &Scenario, p: &Plan, engine: EngineKind) -> Result<Replay> {
    replay_with(s, p, &engine_config(s, engine)?)
}

/// The scenario's configuration of an engine.
fn engine_config(s: &Scenario, engine: EngineKind) -> Result<EngineConfig> {
    s.engine(engine).copied().ok_or_else(|| {
        Error::invalid(
            s.name(),
            "engine",
            engine,
            "is not enabled in this scenario",
        )
    })
}

/// One engine's replay of a plan with `cfg` (its step and substeps).
fn replay_with(s: &Scenario, p: &Plan, cfg: &EngineConfig) -> Result<Replay> {
    let mut e = cfg.build(s.spec(), s.mjcf(), s.obstacles())?;
    sim::replay(e.as_mut(), &p.schedule, s.start(), cfg.dt)
}

/// The schedule's typical arc (s): its median, so that a few arcs cut short at switches
/// do not count.
fn typical_arc(p: &Plan) -> f64 {
    let mut arcs: Vec<f64> = p.schedule.arcs().iter().map(|a| a.end - a.start).collect();
    arcs.sort_by(f64::total_cmp);
    arcs[arcs.len() / 2]
}

/// The estimated final-state error of `replay`, made at `cfg`, from a second replay
/// (rad, rad/s): at 2 dt, which costs half of the first (one at dt / 2 would cost 2x; the
/// engines' default steps are well inside their asymptotic range: on the suite the
/// estimate is within 0.95 - 1.38 of the measured error). Where the schedule's typical
/// arc is shorter than 2 dt, the steps are cut there at both dt and 2 dt, so the two
/// replays would take the same short steps and agree whatever their error: the second
/// replay then takes steps of at most half the typical arc
/// ([`check::richardson_estimate_halved`]).
fn second_replay_estimate(
    s: &Scenario,
    p: &Plan,
    cfg: &EngineConfig,
    replay: &Replay,
) -> Result<PosVel> {
    let typical = typical_arc(p);
    let fine = &replay.final_state;
    if typical >= 2.0 * cfg.dt {
        let coarse = replay_with(
            s,
            p,
            &EngineConfig {
                dt: 2.0 * cfg.dt,
                ..*cfg
            },
        )
        .map_err(|e| e.within("replay at 2 dt"))?;
        return Ok(check::richardson_estimate(
            cfg.order(),
            fine,
            &coarse.final_state,
        ));
    }
    let dt = 0.5 * typical.min(cfg.dt);
    let halved = replay_with(s, p, &EngineConfig { dt, ..*cfg })
        .map_err(|e| e.within(format!("replay at {dt:.1e} s")))?;
    Ok(check::richardson_estimate_halved(
        cfg.order(),
        fine,
        &halved.final_state,
    ))
}

/// How many times the pipeline may halve an engine's step ([`refined_replay`]): 64x the
/// scenario's step, enough for Rapier's worst default estimate on the suite (1.9e-1 rad/s
/// on `arm6_optimal_line`, first order) to fall below the refinement target
/// (docs/testing.md, "Final-state ceilings").
pub const MAX_REFINEMENTS: usize = 6;

/// One engine's replay at the step it needs: the scenario's step first; while the
/// estimated final-state error exceeds [`check::REFINE_BELOW`] x `ceiling` in positions
/// or rates, at once at the step the estimate says suffices for an integrator of its
/// order (2^-k of the step, [`EngineConfig::refined`]), at most `max_refinements`
/// halvings in all. Each refined replay's estimate is Richardson's between it and the
/// one before, at a step ratio r = 2^k: |x_h - x_(r h)| / (r^p - 1) (an upper estimate
/// where the ratio is larger, as when dt is first cut to the typical arc). The last
/// replay is the one the checks judge; the [`Convergence`] says how it was reached and
/// why refining stopped.
pub fn refined_replay(
    s: &Scenario,
    p: &Plan,
    engine: EngineKind,
    ceiling: Ceiling,
    max_refinements: usize,
) -> Result<(Replay, Convergence)> {
    let mut cfg = engine_config(s, engine)?;
    let mut replay = replay_with(s, p, &cfg)?;
    let mut c = Convergence {
        config: cfg,
        refinements: 0,
        estimate: None,
        levels: Vec::new(),
        why: None,
    };
    match second_replay_estimate(s, p, &cfg, &replay) {
        Ok(e) => c.estimate = Some(e),
        Err(e) => c.why = Some(Arc::new(e.within("no step-error estimate"))),
    }
    c.levels.push((cfg, c.estimate));
    let target = ceiling.times(check::REFINE_BELOW);
    let typical = typical_arc(p);
    let order = cfg.order();
    while let Some(est) = c.estimate.filter(|e| !e.within(target)) {
        if c.refinements == max_refinements {
            c.why = Some(Arc::new(Error::Unconverged(format!(
                "step error {est} still above {} x the ceiling after {max_refinements} \
                 halvings of the step (the bound)",
                check::REFINE_BELOW
            ))));
            break;
        }
        // The halvings that bring the estimate under the target at order p.
        let over = (est.position / target.position).max(est.velocity / target.velocity);
        let want = (over.log2() / f64::from(order)).ceil().max(1.0) as usize;
        let k = want.min(max_refinements - c.refinements) as u32;
        let next = cfg.refined(typical, k);
        let finer = match replay_with(s, p, &next) {
            Ok(r) => r,
            Err(e) => {
                c.why = Some(Arc::new(
                    e.within(format!("the refined replay at {} failed", next.describe())),
                ));
                break;
            }
        };
        let r = 2f64.powi(k as i32);
        let e = PosVel::between(&finer.final_state, &replay.final_state)
            .times(1.0 / (r.powi(order) - 1.0));
        (cfg, replay) = (next, finer);
        c.config = cfg;
        c.refinements += k as usize;
        c.estimate = Some(e);
        c.levels.push((cfg, Some(e)));
    }
    Ok((replay, c))
}

/// The scenario as the checks see it.
fn scene(s: &Scenario) -> Scene<'_> {
    Scene {
        spec: s.spec(),
        chain: s.chain(),
        obstacles: s.obstacles(),
        margin: s.margin(),
        expect: s.expect(),
    }
}

/// The verdict of one trial: pass when exactly the expected checks failed.
#[derive(Clone, Debug, Serialize)]
pub struct Trial {
    pub scenario: String,
    pub trial: String,
    pub checks: Vec<Outcome>,
    pub passed: bool,
    /// Why it failed: each unexpected failure and each expected failure that passed.
    pub problems: Vec<String>,
}

/// The checks that must fail in `trial`.
pub fn expected_failures(s: &Scenario, trial: &str) -> BTreeSet<String> {
    s.must_fail()
        .iter()
        .filter(|m| match &m.trials {
            Some(t) => t.iter().any(|x| x == trial),
            None if m.check == "plan" => true,
            None => {
                let plan_check = check::find(&m.check).is_some_and(|c| c.judges() == Judges::Plan);
                (trial == "plan") == plan_check
            }
        })
        .map(|m| m.check.clone())
        .collect()
}

/// The reasons the scenario gives for `check` failing in `trial`.
fn reasons(s: &Scenario, trial: &str, check: &str) -> Vec<String> {
    s.must_fail()
        .iter()
        .filter(|m| {
            m.check == check
                && m.trials
                    .as_ref()
                    .is_none_or(|t| t.iter().any(|x| x == trial))
        })
        .filter_map(|m| m.reason.clone())
        .collect()
}

fn verdict(s: &Scenario, trial: &str, checks: Vec<Outcome>) -> Trial {
    let want = expected_failures(s, trial);
    let mut problems = Vec::new();
    for k in &checks {
        match (k.passed, want.contains(k.name)) {
            (false, false) => problems.push(format!("check `{}` failed: {}", k.name, k.detail)),
            (true, true) => problems.push(format!(
                "check `{}` was expected to fail but passed: {}",
                k.name, k.detail
            )),
            (false, true) => {
                for r in reasons(s, trial, k.name) {
                    if !k.detail.contains(&r) {
                        problems.push(format!(
                            "check `{}` failed, but not for the expected reason `{r}`: {}",
                            k.name, k.detail
                        ));
                    }
                }
            }
            _ => {}
        }
    }
    // A comparison with an engine that does not run cannot fail.
    let partner_off = |w: &str| match w {
        "final_vs_mujoco" => s.engine(EngineKind::Mujoco).is_none(),
        "final_vs_reference" => s.engine(EngineKind::Reference).is_none(),
        _ => false,
    };
    for w in &want {
        if !checks.iter().any(|k| k.name == w) && !partner_off(w) {
            problems.push(format!("check `{w}` was expected to fail but did not run"));
        }
    }
    Trial {
        scenario: s.name().to_string(),
        trial: trial.to_string(),
        passed: problems.is_empty(),
        checks,
        problems,
    }
}

/// A value computed once on first use, or the error of its kind that stopped it.
type Shared<T> = OnceLock<Result<T>>;

/// A scenario's plan and replays, each computed once on first use (thread-safe). The
/// plan and each replay keep their own typed error, so a caller can tell its kind.
pub struct Run<'a> {
    pub scenario: &'a Scenario,
    plan: Shared<Plan>,
    /// Each engine's replay at the step it needed, and how it converged.
    replays: EngineMap<Shared<(Replay, Convergence)>>,
    /// How many times an engine's step may be halved ([`MAX_REFINEMENTS`]).
    max_refinements: usize,
}

impl<'a> Run<'a> {
    pub fn new(scenario: &'a Scenario) -> Self {
        Run {
            scenario,
            plan: OnceLock::new(),
            replays: Default::default(),
            max_refinements: MAX_REFINEMENTS,
        }
    }
    /// A run whose plan is already made (e.g. with a progress bar).
    pub fn with_plan(scenario: &'a Scenario, plan: Result<Plan>) -> Self {
        let run = Run::new(scenario);
        let _ = run.plan.set(plan);
        run
    }
    /// The same run with at most `n` refinements of each engine's step (0: every engine
    /// at the scenario's step, as configured).
    pub fn max_refinements(mut self, n: usize) -> Self {
        self.max_refinements = n;
        self
    }
    /// The plan (computing it if needed), taking the run apart.
    pub fn into_plan(self) -> Result<Plan> {
        match self.plan.into_inner() {
            Some(made) => made,
            None => plan(self.scenario),
        }
    }
    /// The plan, or why there is none.
    pub fn plan(&self) -> std::result::Result<&Plan, &Error> {
        self.plan.get_or_init(|| plan(self.scenario)).as_ref()
    }
    /// The engine's replay and its convergence ([`refined_replay`]), if the scenario has
    /// that engine; without a plan, the plan's error.
    fn converged(
        &self,
        engine: EngineKind,
    ) -> Option<std::result::Result<&(Replay, Convergence), &Error>> {
        self.scenario.engine(engine)?;
        let p = match self.plan() {
            Ok(p) => p,
            Err(e) => return Some(Err(e)),
        };
        Some(
            self.replays[engine]
                .get_or_init(|| {
                    let ceiling = self.scenario.ceiling(engine);
                    refined_replay(self.scenario, p, engine, ceiling, self.max_refinements)
                })
                .as_ref(),
        )
    }
    /// The engine's replay at the step it needed, if the scenario has that engine.
    pub fn replay(&self, engine: EngineKind) -> Option<std::result::Result<&Replay, &Error>> {
        Some(self.converged(engine)?.map(|r| &r.0))
    }
    /// How the engine's replay converged: the step it needed, its estimate.
    pub fn convergence(
        &self,
        engine: EngineKind,
    ) -> Option<std::result::Result<&Convergence, &Error>> {
        Some(self.converged(engine)?.map(|r| &r.1))
    }
    /// The engine's estimated final-state error (rad, rad/s) at the step it needed, from
    /// its own convergence ([`refined_replay`]), or why there is none: the replay's
    /// error, or the [`Convergence`]'s reason.
    pub fn estimate(&self, engine: EngineKind) -> Option<std::result::Result<PosVel, String>> {
        Some(match self.convergence(engine)? {
            Err(e) => Err(e.to_string()),
            Ok(c) => c.estimate.ok_or_else(|| {
                c.why
                    .as_ref()
                    .map_or("no estimate".into(), |w| w.to_string())
            }),
        })
    }
    /// Runs and judges one trial ("plan" or an engine's name).
    pub fn trial(&self, trial: &str) -> Trial {
        let s = self.scenario;
        let checks = match self.plan() {
            Err(e) => vec![PlanMade::outcome(Err(&e.to_string()))],
            Ok(p) if trial == "plan" => {
                let mut c = vec![PlanMade::outcome(Ok(p))];
                c.extend(check::plan_outcomes(&PlanCtx {
                    scene: scene(s),
                    plan: p,
                }));
                c
            }
            Ok(p) => match EngineKind::parse(trial).and_then(|k| s.engine(k)) {
                None => vec![Outcome::flag(
                    "replay",
                    false,
                    format!("engine {trial} is not enabled"),
                )],
                Some(cfg) => match self.converged(cfg.kind()) {
                    None => vec![Replayed::outcome(Err(""))],
                    Some(Err(e)) => vec![Replayed::outcome(Err(&e.to_string()))],
                    Some(Ok((r, conv))) => {
                        let other = |e: EngineKind| self.replay(e).and_then(|x| x.ok());
                        let ceiling = s.ceiling(cfg.kind());
                        let mut c = vec![Replayed::converged(r, conv, ceiling)];
                        c.extend(check::engine_outcomes(&EngineCtx {
                            scene: scene(s),
                            plan: p,
                            // The step the replay needed, for the fixed defaults.
                            engine: &conv.config,
                            tolerances: s.tolerances(cfg.kind()),
                            replay: r,
                            replays: EngineMap::from_fn(other),
                            estimates: EngineMap::from_fn(|k| {
                                self.estimate(k).and_then(|e| e.ok())
                            }),
                            ceiling,
                        }));
                        c
                    }
                },
            },
        };
        verdict(s, trial, checks)
    }
}
