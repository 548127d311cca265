//! Checks seen failing for their own reasons, on real plans: each test takes a plan that
//! passes a check and changes one thing the check exists to catch (a costate, an
//! independent answer, an expectation, the obstacles). The checks that scenario files
//! can make fail are shown failing by must-fail scenarios instead (scenarios/*.toml
//! with `expect.must_fail`; docs/suite.md lists which). The last tests run the
//! must-fail logic itself on temporary scenario files.

mod common;

use common::Scratch;
use std::path::Path;
use toparm::check::expect::Expect;
use toparm::check::{self, Outcome, PlanCtx, Setting};
use toparm::plan::outcome::Plan;
use toparm::plan::{pmp, switching};
use toparm::scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    Scenario::from_file(&root.join("scenarios").join(name)).expect("scenario")
}

/// `name`'s outcome on `plan`, with the scenario's setting but `expect` and `obstacles`.
fn measure(
    name: &str,
    s: &Scenario,
    plan: &Plan,
    expect: &Expect,
    obstacles: &[toparm::base::geometry::Obstacle],
) -> Option<Outcome> {
    let ctx = PlanCtx {
        setting: Setting {
            spec: s.spec(),
            chain: s.chain(),
            obstacles,
            margin: s.margin(),
            expect,
        },
        plan,
    };
    check::find(name).expect("a check").measure_plan(&ctx)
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
    // And when the method finds nothing, the check says why.
    bad.evidence.second_method = Some(Err("did not converge".into()));
    fails(
        measure("second_method", &s, &bad, s.expect(), &[]),
        "switching-time method: did not converge",
    );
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
    use toparm::check::{richardson_estimate, EngineCtx};
    use toparm::sim::{EngineKind, Replay};

    let s = scenario("paper_type3.toml");
    let run = toparm::pipeline::Run::new(&s);
    let plan = run.plan().unwrap();
    let reference = run.replay(EngineKind::Reference).unwrap().unwrap();
    let estimates = EngineKind::ALL.map(|k| run.estimate(k).and_then(|e| e.ok()));
    let cfg = *s.engine(EngineKind::Rapier).unwrap();
    let none = EngineTolerances::default();
    // `name`'s outcome on a Rapier replay with its own step-error estimate.
    let judge = |name: &str, replay: &Replay, own: f64| {
        let mut est = estimates;
        est[EngineKind::Rapier.index()] = Some(own);
        let ctx = EngineCtx {
            setting: Setting {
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
            reference: Some(reference),
            mujoco: None,
            estimates: est,
        };
        check::find(name).unwrap().measure_engine(&ctx).unwrap()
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
    let est = estimates[EngineKind::Rapier.index()].unwrap();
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
        est < 1e-3,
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
    assert!(est < 1e-3, "estimate {est}");
    for name in ["final_vs_plan", "final_vs_goal", "final_vs_reference"] {
        let k = judge(name, &r, est);
        println!("switch 1 ms late: {}", k.detail);
        assert!(!k.passed, "{name}: {}", k.detail);
    }
}
