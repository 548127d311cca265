//! Boundary arcs: where the optimum rides a joint limit, the plan holds the joint there
//! with the torque the constraint fixes, with exact entry and exit times, instead of the
//! direct transcription's chatter.

use std::path::Path;
use toparm::check::plan::swings;
use toparm::plan::common::arcs::ArcKind;
use toparm::plan::common::hold::HOLD_BUFFER_RAD;
use toparm::scenario::Scenario;

mod common;

use common::scenario;

/// The largest step of arc `a`'s joint torque between consecutive pieces inside it where
/// every other torque stays, as a fraction of its `range` (N m).
fn worst_step(
    sched: &toparm::base::schedule::Schedule,
    a: &toparm::plan::common::arcs::SmoothArc,
    range: f64,
) -> f64 {
    let j = a.joint - 1;
    sched
        .arcs()
        .windows(2)
        .filter(|w| w[0].start >= a.start && w[1].end <= a.end)
        .filter(|w| (0..w[0].u.len()).all(|i| i == j || w[0].u[i] == w[1].u[i]))
        .map(|w| (w[1].u[j] - w[0].u[j]).abs() / range)
        .fold(0.0, f64::max)
}

#[test]
fn the_wrist_rides_its_limit_on_a_held_arc_with_smooth_torque() {
    let s = scenario("arm3_optimal_free");
    let p = toparm::pipeline::plan(&s).unwrap();
    let r = p.refinement().unwrap();
    assert!(r.exact, "{}", r.exact_note);
    assert_eq!(r.arcs.len(), 1, "{:?}", r.arcs);
    let a = &r.arcs[0];
    assert_eq!((a.kind, a.joint, a.solved), (ArcKind::JointLimit, 3, true));
    // Measured: the arc from 0.150505 to 0.175029 s (25 ms).
    assert!(a.end - a.start > 0.01, "{a:?}");
    // The held arc beats the direct solution of the first mesh, where the refinement
    // stops: measured 9.7e-5 relative (0.3150071 against 0.3150377).
    let gain = (r.t_direct - r.t_final) / r.t_direct;
    assert!(
        gain > 1e-5,
        "T {} against the direct {}",
        r.t_final,
        r.t_direct
    );

    // Independently, the reference engine's RK4 at 1e-5 s over the emitted schedule.
    let chain = s.spec().chain::<3>().unwrap();
    let mut e = toparm::sim::reference::Reference::new(chain);
    let rep = toparm::sim::replay(&mut e, &p.schedule, s.start(), 1e-5).unwrap();
    let hi = 2.6;
    let held = hi - HOLD_BUFFER_RAD;
    let mut worst_on_arc = 0.0f64;
    let mut highest = f64::NEG_INFINITY;
    for (t, x) in rep.times.iter().zip(&rep.states) {
        highest = highest.max(x.q[2]);
        if *t > a.start + 1e-4 && *t < a.end - 1e-4 {
            worst_on_arc = worst_on_arc.max((x.q[2] - held).abs());
        }
    }
    // On the arc the wrist stays at its held position: measured 1.6e-7 rad off it (the
    // pieces of constant torque, 0.25 ms, that sample the smooth one, and the landing on
    // the goal that moves them).
    assert!(
        worst_on_arc < 1e-6,
        "q3 strays {worst_on_arc:e} rad off the arc"
    );
    // Nowhere past the limit, not even past the held position by more than the pieces'
    // error.
    assert!(highest <= held + 1e-6, "q3 reaches {highest}");
    // The wrist's torque on the arc is smooth: the largest step between consecutive
    // pieces is 0.08 % of its range (measured; the direct solution's steps there reach
    // 100 %), but where u1 switches (u1 and u2 stay at their bounds: a step of u3 there
    // is the held torque's jump with them).
    let worst_step = worst_step(&p.schedule, a, 16.0);
    assert!(worst_step < 0.01, "u3 steps by {worst_step} of its range");
    // Total variation: u3 = +-~-+ switches 4 times; measured 3.05 swings.
    let tv = swings(&p.schedule);
    assert!(tv[2] <= 4.0 + 1.5, "{tv:?}");
    assert!(
        (tv[0] - 1.0).abs() < 1e-9 && (tv[1] - 2.0).abs() < 1e-9,
        "{tv:?}"
    );
}

#[test]
fn the_direct_limits_hold_between_the_nodes_without_the_old_node_buffer() {
    // exact = false: the direct solution's own torques, polished, are the plan.
    let s = scenario("arm3_limit_chatters");
    let p = toparm::pipeline::plan(&s).unwrap();
    let r = p.refinement().unwrap();
    // Limits at every substep end, 1e-4 rad inside: the dense replay never passes one.
    assert_eq!(r.dense.joint_limit_excursion, 0.0, "{:?}", r.dense);
    // With the nodes 2e-3 rad inside and no rows between them the same solve gave
    // 0.3150297683 s; now 0.3150071321 s, 1.0e-7 relative above the held arc's
    // 0.3150071004 s. The bar: at least 1e-5 relative below the old T.
    let old = 0.3150297683;
    assert!(r.t_direct < old * (1.0 - 1e-5), "T_direct {}", r.t_direct);
}

#[test]
fn an_unresolved_arc_is_smoothed_within_1e_6_of_the_direct_optimum() {
    let s = scenario("arm3_singular_smoothed");
    let p = toparm::pipeline::plan(&s).unwrap();
    let r = p.refinement().unwrap();
    assert!(!r.exact, "{}", r.exact_note);
    let g = r.regularised.as_ref().expect("the regularised stage ran");
    assert!(g.accepted, "{}", g.note);
    assert_eq!(r.arcs.len(), 1, "{:?}", r.arcs);
    let a = &r.arcs[0];
    assert_eq!(
        (a.kind, a.joint, a.solved_by),
        (ArcKind::Unresolved, 2, "regularised")
    );
    // The plan's T against the direct optimum on the same mesh: measured -9.0e-8 (the
    // landing on the goal moves T too), the regularised solve's own +7.9e-8.
    let t_direct = g.t_direct.unwrap();
    let gap = (p.t_final - t_direct) / t_direct;
    assert!(gap.abs() < 1e-6, "plan T {} against {t_direct}", p.t_final);
    assert_eq!(r.t_direct, t_direct);
    // Smooth: the largest step of u2 between consecutive pieces inside the arc, where
    // no other torque switches, as a fraction of its range. Measured 0.062; the direct
    // solution's reach 0.52.
    let worst = worst_step(&p.schedule, a, 40.0);
    assert!(worst < 0.1, "u2 steps by {worst} of its range");
    assert!(g.max_step_direct > 0.3, "{g:?}");
}

/// Ignored: minutes of CPU and python3 with casadi and numpy. Run with
/// `cargo test --release --test boundary -- --ignored --nocapture`.
#[test]
#[ignore = "measurement (minutes, needs python3 with casadi): the held arc against an independent direct solve whose limits hold at every RK4 substep"]
fn the_held_arc_is_what_an_independent_fine_direct_solve_converges_to() {
    use std::process::Command;
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let file = root.join("scenarios/arm3_optimal_free.toml");
    let s = Scenario::from_file(&file).unwrap();
    let p = toparm::pipeline::plan(&s).unwrap();
    let mut t_cas = vec![];
    for n in [200, 400] {
        let o = Command::new("python3")
            .arg(root.join("scripts/casadi_limits.py"))
            .arg(&file)
            .args(["--n", &n.to_string(), "--coarse-n", "80"])
            .output()
            .expect("run python3 scripts/casadi_limits.py");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = String::from_utf8_lossy(&o.stdout);
        let v: serde_json::Value = serde_json::from_str(&text[text.find('{').unwrap()..]).unwrap();
        let t = v["T"].as_f64().unwrap();
        eprintln!("N = {n}: T = {t} (toparm {})", p.t_final);
        t_cas.push(t);
    }
    // Piecewise-constant torques on N uniform intervals lie above the continuous
    // optimum and fall towards it: measured 4.6e-6 (N = 200) and 2.1e-6 (N = 400) above
    // the held arc's T, 9.9e-7 at N = 800, and the three extrapolate to 2e-8 above it.
    let gap: Vec<f64> = t_cas.iter().map(|t| (t - p.t_final) / p.t_final).collect();
    assert!(gap[1] > 0.0 && gap[1] < gap[0], "{gap:?}");
    assert!(gap[1] < 3e-6, "{gap:?}");
}

/// The plan's own problem on a mesh whose nodes sit at every one of the plan's switch
/// times and piece ends (the arcs of its schedule, each cut to at most `piece` s), solved
/// by the direct transcription from the plan's motion: T (s). Piecewise-constant on the
/// plan's own arcs, it can only lie above a smooth arc's optimum, by the pieces' bias.
fn aligned_direct_t(s: &Scenario, p: &toparm::plan::outcome::Plan, piece: f64) -> f64 {
    use toparm::plan::common::State;
    use toparm::plan::direct::{self, DirectOptions, Mesh, Setting, Trajectory};
    let chain = s.spec().chain::<3>().unwrap();
    let radii = s.spec().radii();
    let t = p.t_final;
    let mut fractions = vec![];
    for a in p.schedule.arcs() {
        let n = ((a.end - a.start) / piece).ceil().max(1.0);
        for _ in 0..n as usize {
            fractions.push((a.end - a.start) / n / t);
        }
    }
    let mesh = Mesh::from_fractions(fractions, t, 2.5e-4);
    let goal: [f64; 3] = std::array::from_fn(|i| s.goal().unwrap().q[i]);
    let problem = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: s.obstacles(),
        margin: s.margin(),
        start: State::rest([0.0; 3]),
    }
    .to(State::rest(goal));
    let guess = Trajectory::from_schedule(&chain, &p.schedule, State::rest([0.0; 3]), 1e-4);
    let mut opts = DirectOptions::default();
    opts.solver.warm = true;
    opts.solver.mu_init = 1e-6;
    direct::solve(&problem, &mesh, &guess, &opts)
        .unwrap()
        .t_final
}

/// Ignored: about a minute of CPU. Run with
/// `cargo test --release --test boundary -- --ignored random_goals --nocapture`.
#[test]
#[ignore = "measurement (a minute): 20 random 3-link goals, the plans that ride a joint limit against a direct solve on their own switch times; fails today on the 2 regularised ones (docs/refinement.md, What is left out)"]
fn random_goals_riding_a_limit_are_smooth_and_match_an_aligned_direct_solve() {
    use rand::{Rng, SeedableRng};
    let scratch = common::Scratch::new("random-limit-goals");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/planar3.toml");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let mut riding = 0;
    let mut worst: f64 = 0.0;
    let mut failed = vec![];
    for k in 0..20 {
        let goal: Vec<f64> = [1.6, 1.5, 1.5]
            .iter()
            .map(|r: &f64| (rng.gen_range(-r..*r) * 1e3).round() / 1e3)
            .collect();
        let file = scratch.join(&format!("goal{k}.toml"));
        std::fs::write(
            &file,
            format!(
                "name = \"goal{k}\"\nmodel = \"{}\"\ngoal = {{ q_rad = {goal:?} }}\n\
                 planner = {{ kind = \"optimal\" }}\n",
                model.display()
            ),
        )
        .unwrap();
        let s = Scenario::from_file(&file).unwrap();
        let run = toparm::pipeline::Run::new(&s);
        let Ok(p) = run.plan() else {
            eprintln!("goal {k} {goal:?}: no plan");
            continue;
        };
        let r = p.refinement().unwrap();
        if !r.arcs.iter().any(|a| a.kind == ArcKind::JointLimit) {
            eprintln!("goal {k} {goal:?}: {} (no joint-limit arc)", p.label);
            continue;
        }
        riding += 1;
        let trial = run.trial("plan");
        let chatter = trial.checks.iter().find(|c| c.name == "chatter").unwrap();
        let fine = aligned_direct_t(&s, p, 1e-3);
        let gap = (fine - p.t_final) / p.t_final;
        worst = worst.max(gap.abs());
        eprintln!(
            "goal {k} {goal:?}: {} T {:.10} aligned direct {fine:.10} ({gap:+.1e}), chatter {}",
            p.label, p.t_final, chatter.passed
        );
        if !chatter.passed {
            failed.push(format!("goal {k}: chatter: {}", chatter.detail));
        }
        if gap.abs() >= 1e-6 {
            failed.push(format!(
                "goal {k}: T {gap:+.1e} from the aligned direct solve"
            ));
        }
    }
    eprintln!("{riding} of 20 ride a joint limit; worst |gap| {worst:.1e}");
    assert!(riding >= 3, "only {riding} goals ride a limit");
    assert!(failed.is_empty(), "{}", failed.join("\n"));
}
