//! Checks seen failing for their own reasons, on real plans: each test takes a plan that
//! passes a check and changes one thing the check exists to catch (a costate, an
//! independent answer, an expectation, the obstacles). The checks that scenario files
//! can make fail are shown failing by must-fail scenarios instead (scenarios/*.toml
//! with `expect.must_fail`; docs/suite.md lists which). The last tests run the
//! must-fail logic itself on temporary scenario files.

mod common;

use common::Scratch;
use std::path::Path;
use std::sync::Arc;
use toparm::check::expect::Expect;
use toparm::check::{self, Outcome, PlanCtx, Scene};
use toparm::error::Error;
use toparm::plan::indirect::{pmp, switching};
use toparm::plan::outcome::Plan;
use toparm::scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    Scenario::from_file(&root.join("scenarios").join(name)).expect("scenario")
}

/// `name`'s outcome on `plan`, with the scenario's scene but `expect` and `obstacles`.
fn measure(
    name: &str,
    s: &Scenario,
    plan: &Plan,
    expect: &Expect,
    obstacles: &[toparm::base::geometry::Obstacle],
) -> Option<Outcome> {
    let ctx = PlanCtx {
        scene: Scene {
            spec: s.spec(),
            chain: s.chain(),
            obstacles,
            margin: s.margin(),
            expect,
        },
        plan,
    };
    check::find(name)
        .and_then(|c| c.plan())
        .expect("a plan check")
        .measure(&ctx)
}

fn passes(k: Option<Outcome>) -> Outcome {
    let k = k.expect("the check runs");
    assert!(k.passed, "{}: {}", k.name, k.detail);
    k
}

fn fails(k: Option<Outcome>, reason: &str) -> Outcome {
    let k = k.expect("the check runs");
    assert!(!k.passed, "{} passed: {}", k.name, k.detail);
    assert!(k.detail.contains(reason), "{}: {}", k.name, k.detail);
    k
}

#[test]
fn certificate_fails_for_an_extremal_that_misses_the_goal() {
    let s = scenario("paper_type3.toml");
    let plan = toparm::pipeline::plan(&s).unwrap();
    passes(measure("certificate", &s, &plan, s.expect(), &[]));
    // The same extremal with its costate 1 % off, as tests/pmp.rs does: propagated, it
    // misses the goal, and its own certificate says so.
    let mut bad = plan.clone();
    let toparm::plan::outcome::Planned::BangBang { extremal } = &mut bad.planned else {
        panic!("a bang-bang plan")
    };
    extremal.p0[3] *= 1.01;
    extremal.certificate = pmp::certify(s.chain2().unwrap(), extremal);
    let missed = extremal.certificate.terminal_error;
    assert!(missed > 1e-4, "terminal error {missed}");
    fails(
        measure("certificate", &s, &bad, s.expect(), &[]),
        "NOT certified",
    );
}

#[test]
fn second_method_fails_when_the_independent_method_disagrees() {
    let s = scenario("paper_type3.toml");
    let plan = toparm::pipeline::plan(&s).unwrap();
    let k = passes(measure("second_method", &s, &plan, s.expect(), &[]));
    assert!(k.value < 1e-9, "{}", k.detail);
    // The switching-time method at a 20 ms step instead of its default: its own
    // discretisation error moves T by far more than the check's 1e-9 s.
    let e = plan.extremal().unwrap();
    let (goal, sw, t) = pmp::anchor(&e.structure).unwrap();
    let coarse = switching::solve(s.chain2().unwrap(), &goal, &e.structure, &sw, t, 2e-2)
        .unwrap()
        .t_final;
    let mut bad = plan.clone();
    bad.evidence.second_method = Some(Ok(coarse));
    let k = fails(
        measure("second_method", &s, &bad, s.expect(), &[]),
        "|T_shooting - T_switching-time|",
    );
    assert!(k.value > 1e-9, "{}", k.detail);
    // And when the method finds nothing, the check says why: its error's message.
    bad.evidence.second_method = Some(Err(Arc::new(Error::NoConvergence("stalled".into()))));
    fails(
        measure("second_method", &s, &bad, s.expect(), &[]),
        "switching-time method: solver did not converge: stalled",
    );
}

#[test]
fn tie_fails_with_the_typed_error_of_the_other_extremal() {
    // A tie structure with no built-in starting point: the other extremal's solve fails
    // with `NotCertified`, kept under the tie's description.
    let dir = Scratch::new("checks");
    let st = "u1=+-+-+-,u2=-+-+-+";
    let s = temp_scenario(
        &dir,
        "tie_unsolved",
        &format!("tie = {{ structure = \"{st}\", tol_s = 1e-6 }}"),
    );
    let plan = toparm::pipeline::plan(&s).unwrap();
    let Some(Err(e)) = &plan.evidence.tie else {
        panic!(
            "the tie's other extremal was found: {:?}",
            plan.evidence.tie
        )
    };
    assert!(matches!(**e, Error::Context { .. }), "{e:?}");
    assert!(matches!(e.root(), Error::NotCertified(_)), "{e:?}");
    assert_eq!(e.exit_code(), toparm::error::exit::NOT_CERTIFIED);
    let k = fails(measure("tie", &s, &plan, s.expect(), &[]), &e.to_string());
    assert!(
        k.detail.starts_with(&format!("{st} to psi_b ")),
        "{}",
        k.detail
    );
    // Found but not certified: a bare `NotCertified` of the description, printed as
    // "<description>: not certified".
    let mut bad = plan.clone();
    bad.evidence.tie = Some(Err(Arc::new(Error::NotCertified("other".into()))));
    let k = fails(measure("tie", &s, &bad, s.expect(), &[]), "");
    assert_eq!(k.detail, "other: not certified");
}

/// One global plan (global_one_winding: type 3 around the post, 0.07 % over the free
/// optimum, which crosses the post) for the two checks that compare with the free
/// optimum.
#[test]
fn vs_free_optimum_and_free_collides_fail_for_their_own_reasons() {
    let s = scenario("global_one_winding.toml");
    let plan = toparm::pipeline::plan(&s).unwrap();
    let obstacles = s.obstacles();
    let k = passes(measure("vs_free_optimum", &s, &plan, s.expect(), obstacles));
    let r = k.value;
    assert!(r > 0.0 && r < 0.02, "{}", k.detail);
    // Asked to be within half of what it is over the free optimum.
    let mut x = s.expect().clone();
    x.free_optimum_rel = Some(r / 2.0);
    fails(
        measure("vs_free_optimum", &s, &plan, &x, obstacles),
        "allowed [-1e-6",
    );
    // Faster than the certified optimum obstacles ignored is impossible; with no
    // `free_optimum_rel` at all the lower side is still checked.
    let mut x = s.expect().clone();
    x.free_optimum_rel = None;
    let free_t = plan.free().unwrap().t_final;
    let mut fast = plan.clone();
    fast.t_final = free_t * (1.0 - 1e-5);
    passes(measure("vs_free_optimum", &s, &plan, &x, obstacles));
    let k = fails(
        measure("vs_free_optimum", &s, &fast, &x, obstacles),
        "(T - T_free) / T_free = -1.000e-5",
    );
    assert!(k.value < -1e-6);

    // free_collides: true here (the free optimum crosses the post)...
    passes(measure("free_collides", &s, &plan, s.expect(), obstacles));
    // ...and false against only the pins, which the free optimum passes clear of.
    let pins = &obstacles[1..];
    let k = fails(
        measure("free_collides", &s, &plan, s.expect(), pins),
        "the free optimum",
    );
    assert!(k.value >= s.margin(), "{}", k.detail);
}

/// A scenario file in a scratch folder, its model the shipped one.
fn temp_scenario(dir: &Scratch, name: &str, expect: &str) -> Scenario {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = format!(
        "name = \"{name}\"\ndescription = \"must_fail logic\"\nmodel = \"{root}/models/geering_arm.toml\"\n\
         goal = {{ q_rad = [0.76, \"-2pi\"] }}\nplanner = {{ kind = \"bang_bang\", structure = \"u1=+-+-,u2=-+\" }}\n\
         \n[expect]\n{expect}\n"
    );
    let p = dir.join(&format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    Scenario::from_file(&p).unwrap()
}

/// The plan trial of a scenario with `expect` (see [`temp_scenario`]).
fn plan_trial(name: &str, expect: &str) -> toparm::pipeline::Trial {
    let dir = Scratch::new("checks");
    let s = temp_scenario(&dir, name, expect);
    toparm::pipeline::Run::new(&s).trial("plan")
}

/// `t` failed, with a problem that says `why`.
fn assert_fails_because(t: &toparm::pipeline::Trial, why: &str) {
    assert!(!t.passed);
    assert!(
        t.problems.iter().any(|p| p.contains(why)),
        "{:?}",
        t.problems
    );
}

#[test]
fn must_fail_fails_the_trial_when_the_check_passes() {
    let t = plan_trial(
        "passes_anyway",
        "type = \"3\"\nmust_fail = [{ check = \"type\" }]",
    );
    assert_fails_because(&t, "check `type` was expected to fail but passed");
}

#[test]
fn must_fail_fails_the_trial_when_the_reason_is_another() {
    let t = plan_trial(
        "other_reason",
        "type = \"4\"\nmust_fail = [{ check = \"type\", reason = \"expected type 2\" }]",
    );
    assert_fails_because(
        &t,
        "check `type` failed, but not for the expected reason `expected type 2`",
    );
    // The right reason passes the trial: the check failed as it was expected to.
    let t = plan_trial(
        "right_reason",
        "type = \"4\"\nmust_fail = [{ check = \"type\", reason = \"expected type 4\" }]",
    );
    assert!(t.passed, "{:?}", t.problems);
}

#[test]
fn must_fail_fails_the_trial_when_the_check_does_not_run() {
    // No `expect.tie`, so the tie check has nothing to judge.
    let t = plan_trial("never_runs", "must_fail = [{ check = \"tie\" }]");
    assert_fails_because(&t, "check `tie` was expected to fail but did not run");
}

#[test]
fn default_limits_pass_agreement_and_fail_a_wrong_model_or_schedule() {
    use toparm::check::expect::EngineTolerances;
    use toparm::check::{richardson_estimate, EngineCtx, PosVel};
    use toparm::sim::{EngineKind, EngineMap, Replay};

    let s = scenario("paper_type3.toml");
    let run = toparm::pipeline::Run::new(&s);
    let plan = run.plan().unwrap();
    let reference = run.replay(EngineKind::Reference).unwrap().unwrap();
    let estimates = EngineMap::from_fn(|k| run.estimate(k).and_then(|e| e.ok()));
    let cfg = *s.engine(EngineKind::Rapier).unwrap();
    let none = EngineTolerances::default();
    // `name`'s outcome on a Rapier replay with its own step-error estimate.
    let judge = |name: &str, replay: &Replay, own: PosVel| {
        let mut est = estimates;
        est[EngineKind::Rapier] = Some(own);
        let ctx = EngineCtx {
            scene: Scene {
                spec: s.spec(),
                chain: s.chain(),
                obstacles: s.obstacles(),
                margin: s.margin(),
                expect: s.expect(),
            },
            plan,
            engine: &cfg,
            tolerances: &none,
            replay,
            replays: EngineMap::from_fn(|k| (k == EngineKind::Reference).then_some(reference)),
            estimates: est,
            ceiling: s.ceiling(EngineKind::Rapier),
        };
        check::find(name)
            .and_then(|c| c.engine())
            .unwrap()
            .measure(&ctx)
            .unwrap()
    };
    // Rapier's replay at dt and 2 dt of `sched` on `spec`, and its estimate.
    let rapier = |spec: &toparm::base::model::ArmSpec, sched: &toparm::base::schedule::Schedule| {
        let at = |dt: f64| {
            let mut e = cfg.build(spec, s.mjcf(), &[]).unwrap();
            toparm::sim::replay(e.as_mut(), sched, s.start(), dt).unwrap()
        };
        let (fine, coarse) = (at(cfg.dt), at(2.0 * cfg.dt));
        let est = richardson_estimate(cfg.order(), &fine.final_state, &coarse.final_state);
        (fine, est)
    };

    // Agreement: Rapier's own replay (3.2e-4 off, estimate 3.2e-4).
    let own = run.replay(EngineKind::Rapier).unwrap().unwrap();
    let est = estimates[EngineKind::Rapier].unwrap();
    for name in ["final_vs_plan", "final_vs_goal", "final_vs_reference"] {
        let k = judge(name, own, est);
        assert!(k.passed, "{}", k.detail);
        assert!(
            k.detail
                .contains("from a second replay at 2 dt or half steps"),
            "{}",
            k.detail
        );
    }

    // A wrong model: link 2 is 2 % heavier in Rapier's arm than in everybody else's.
    let mut heavy = s.spec().clone();
    heavy.links[1].mass_kg *= 1.02;
    heavy.validate("heavier link 2").unwrap();
    let (r, est) = rapier(&heavy, &plan.schedule);
    assert!(
        est.max() < 1e-3,
        "a wrong model converges as well: estimate {est}"
    );
    let k = judge("final_vs_reference", &r, est);
    println!("heavier link 2: {}", k.detail);
    assert!(!k.passed, "{}", k.detail);

    // A wrong schedule: the first switch 1 ms late.
    let mut arcs = plan.schedule.arcs().to_vec();
    arcs[0].end += 1e-3;
    arcs[1].start += 1e-3;
    let late = toparm::base::schedule::Schedule::new(arcs, &s.spec().torque_limits()).unwrap();
    let (r, est) = rapier(s.spec(), &late);
    assert!(est.max() < 1e-3, "estimate {est}");
    for name in ["final_vs_plan", "final_vs_goal", "final_vs_reference"] {
        let k = judge(name, &r, est);
        println!("switch 1 ms late: {}", k.detail);
        assert!(!k.passed, "{name}: {}", k.detail);
    }
}

/// `arm6_optimal_line`'s plan (an IPOPT solve), made once for the tests that replay it.
fn arm6_plan() -> &'static (Scenario, Plan) {
    use std::sync::OnceLock;
    static PLAN: OnceLock<(Scenario, Plan)> = OnceLock::new();
    PLAN.get_or_init(|| {
        let s = scenario("arm6_optimal_line.toml").with_engines(&[
            toparm::sim::EngineKind::Reference,
            toparm::sim::EngineKind::Rapier,
        ]);
        let p = toparm::pipeline::plan(&s).expect("arm6_optimal_line plans");
        (s, p)
    })
}

/// The check `name` of a trial.
fn outcome<'a>(t: &'a toparm::pipeline::Trial, name: &str) -> &'a Outcome {
    t.checks
        .iter()
        .find(|k| k.name == name)
        .unwrap_or_else(|| panic!("no check {name} in {t:?}"))
}

#[test]
fn the_ceiling_fails_a_replay_whose_wrist_still_turns() {
    use toparm::sim::EngineKind;
    // Rapier at its default step (dt 1e-4 s, 10 substeps) with refinement disabled: the
    // replay ends with the wrist still turning (measured -0.186 rad/s, joint 5 0.103
    // rad/s) though the positions are within 5.2e-4 rad, and its own convergence says
    // so (estimate 1.9e-1 rad/s). Without a ceiling the default limit, 3 x that
    // estimate, passed it (the suite's table showed 1.9e-1 and `pass`).
    let (s, p) = arm6_plan();
    let run = toparm::pipeline::Run::with_plan(s, Ok(p.clone())).max_refinements(0);
    let t = run.trial("rapier");
    println!("{:#?}", t.problems);
    assert!(!t.passed);
    let k = outcome(&t, "final_vs_plan");
    let (q, v) = (k.position.unwrap(), k.velocity.unwrap());
    assert!(q.passed && q.value < 1e-3, "{}", k.detail);
    assert!(
        !v.passed && v.value > 0.1 && v.limit == 1e-2,
        "{}",
        k.detail
    );
    assert!(k.detail.contains("at most the ceiling"), "{}", k.detail);
    // The replay check says why: its step error exceeds the ceiling.
    let r = outcome(&t, "replay");
    assert!(
        !r.passed && r.detail.contains("exceeds the ceiling"),
        "{}",
        r.detail
    );
    // The goal is the same rest state: it fails there too.
    assert!(!outcome(&t, "final_vs_goal").passed);
    let c = run.convergence(EngineKind::Rapier).unwrap().unwrap();
    assert_eq!((c.refinements, c.config.substeps()), (0, Some(10)));
}

#[test]
fn refinement_brings_arm6_rapier_below_the_ceiling_and_reports_the_step() {
    use toparm::sim::EngineKind;
    let (s, p) = arm6_plan();
    let run = toparm::pipeline::Run::with_plan(s, Ok(p.clone()));
    let t = run.trial("rapier");
    assert!(t.passed, "{:#?}", t.problems);
    let c = run.convergence(EngineKind::Rapier).unwrap().unwrap();
    println!("{}", c.describe());
    // Each halving doubles the substeps; Richardson's estimate between successive
    // replays falls 2^k x over k halvings (first order) to within the target.
    assert!(c.refinements >= 1, "{}", c.describe());
    assert_eq!(c.config.substeps(), Some(10 << c.refinements));
    assert_eq!(c.config.dt, s.engine(EngineKind::Rapier).unwrap().dt);
    let est = c.estimate.unwrap();
    let ceiling = s.ceiling(EngineKind::Rapier);
    assert!(
        est.within(ceiling.times(toparm::check::REFINE_BELOW)),
        "{}",
        c.describe()
    );
    for w in c.levels.windows(2) {
        let (a, b) = (w[0].1.unwrap().velocity, w[1].1.unwrap().velocity);
        let ratio = (w[1].0.substeps().unwrap() / w[0].0.substeps().unwrap()) as f64;
        assert!(
            b < a / ratio * 1.5 && b > a / ratio / 1.5,
            "estimates {a:.2e} -> {b:.2e} at {ratio}x the substeps: not first order"
        );
    }
    // The judged replay is the refined one, within the ceiling of the plan and the
    // reference, in positions and rates.
    for name in ["final_vs_plan", "final_vs_goal", "final_vs_reference"] {
        let k = outcome(&t, name);
        assert!(k.passed, "{}", k.detail);
        assert!(k.velocity.unwrap().value < 1e-2, "{}", k.detail);
        assert!(k.position.unwrap().value < 1e-3, "{}", k.detail);
    }
    // The trial's detail names the step it needed.
    let r = outcome(&t, "replay");
    let needed = format!(
        "{} substeps (step halved {} times",
        10 << c.refinements,
        c.refinements
    );
    assert!(r.detail.contains(&needed), "{}", r.detail);
    // ... and the suite's engine entry.
    let e = toparm::output::suite::engine_json(&run, EngineKind::Rapier).unwrap();
    assert_eq!(e["refinements"], c.refinements);
    assert_eq!(e["substeps"], 10 << c.refinements);
    assert!(e["error_vs_plan_velocity"].as_f64().unwrap() < 1e-2, "{e}");
}

/// A scenario file with `extra` appended (the paper's type 3, bang-bang).
fn type3_with(dir: &Scratch, name: &str, extra: &str) -> Scenario {
    let root = env!("CARGO_MANIFEST_DIR");
    let text = format!(
        "name = \"{name}\"\nmodel = \"{root}/models/geering_arm.toml\"\n\
         goal = {{ q_rad = [0.76, \"-2pi\"] }}\nplanner = {{ kind = \"bang_bang\" }}\n{extra}\n"
    );
    let p = dir.join(&format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    Scenario::from_file(&p).unwrap()
}

#[test]
fn ceilings_are_scenario_fields_and_a_tight_one_refines_the_step() {
    use toparm::check::DEFAULT_CEILING;
    use toparm::sim::EngineKind;
    let dir = Scratch::new("ceilings");
    let plain = type3_with(&dir, "plain", "");
    for k in EngineKind::ALL {
        assert_eq!(plain.ceiling(k), DEFAULT_CEILING);
    }
    // The scenario's ceiling for every engine, one engine's own over it.
    let s = type3_with(
        &dir,
        "ceilings",
        "[tolerances]\nposition_ceiling_rad = 2e-3\nvelocity_ceiling_rad_s = 3e-2\n\
         rapier = { velocity_ceiling_rad_s = 1e-4 }",
    );
    let c = s.ceiling(EngineKind::Mujoco);
    assert_eq!((c.position, c.velocity), (2e-3, 3e-2));
    let c = s.ceiling(EngineKind::Rapier);
    assert_eq!((c.position, c.velocity), (2e-3, 1e-4));
    // Rapier's default step leaves 2.4e-4 rad/s on type 3: a ceiling of 1e-4 rad/s makes
    // the pipeline refine until the estimate is within 7e-5, and the final-state limits
    // stay under 1e-4 rad/s.
    let s = s.with_engines(&[EngineKind::Reference, EngineKind::Rapier]);
    let run = toparm::pipeline::Run::new(&s);
    let t = run.trial("rapier");
    assert!(t.passed, "{:#?}", t.problems);
    let conv = run.convergence(EngineKind::Rapier).unwrap().unwrap();
    println!("{}", conv.describe());
    assert!(conv.refinements >= 2, "{}", conv.describe());
    assert!(
        conv.estimate.unwrap().velocity <= 7e-5,
        "{}",
        conv.describe()
    );
    for name in ["final_vs_plan", "final_vs_reference"] {
        let k = outcome(&t, name);
        assert!(k.velocity.unwrap().limit <= 1e-4, "{}", k.detail);
        assert!(k.velocity.unwrap().value <= 1e-4, "{}", k.detail);
    }
    // At the default ceiling the same replay needs no refinement.
    let run = toparm::pipeline::Run::new(&plain);
    assert_eq!(
        run.convergence(EngineKind::Rapier)
            .unwrap()
            .unwrap()
            .refinements,
        0
    );
}

#[test]
fn the_reference_is_judged_against_an_independent_prediction() {
    use toparm::sim::EngineKind;
    // A schedule plan: the samples are the reference's own RK4 at 1e-4 s, the final
    // state the plan is judged against is Butcher's RK6, halved to agreement.
    let s = scenario("csv_planned_type3.toml").with_engines(&[EngineKind::Reference]);
    let run = toparm::pipeline::Run::new(&s);
    let p = run.plan().unwrap();
    let rk4_end = &p.samples.last().unwrap().state;
    let independent = p
        .independent_final
        .as_ref()
        .expect("a schedule plan's own end");
    let r = run.replay(EngineKind::Reference).unwrap().unwrap();
    // The reference replay is bit for bit the prediction's RK4 (the same steps)...
    assert_eq!(&r.final_state, rk4_end);
    // ...but not the state it is judged against: its RK4 error, 1e-13 - 1e-10, shows.
    let t = run.trial("reference");
    assert!(t.passed, "{:#?}", t.problems);
    let k = outcome(&t, "final_vs_plan");
    println!("{}", k.detail);
    let err = toparm::check::PosVel::between(&r.final_state, independent);
    assert!(err.max() > 0.0 && err.max() < 1e-9, "{err}");
    assert!(
        k.value == err.position || k.value == err.velocity,
        "{}",
        k.detail
    );
    // The RK4 converged at 1e-6 s agrees with the independent end to its own accuracy.
    let mut fine = toparm::sim::reference::Reference::new(s.chain().clone());
    let f = toparm::sim::replay(&mut fine, &p.schedule, s.start(), 1e-6).unwrap();
    let apart = toparm::check::PosVel::between(&f.final_state, independent);
    assert!(apart.max() < 1e-11, "RK4 at 1e-6 s vs RK6: {apart}");
}
