//! The direct transcription (multiple shooting + IPOPT) and the refinement against
//! independent answers: the certified bang-bang optimum, a uniform fine mesh, a dense
//! replay at the touch points.

use std::f64::consts::TAU;
use std::path::Path;
use toparm::model::ArmSpec;
use toparm::path::Line;
use toparm::plan::direct::{self, DirectOptions, Mesh, Problem, State, Trajectory};
use toparm::plan::phase::{self, PhaseOptions};
use toparm::plan::pmp;
use toparm::plan::structure::{Goal, Structure};
use toparm::scenario::Scenario;

fn scenario(name: &str) -> Scenario {
    Scenario::from_file(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("scenarios/{name}.toml")),
    )
    .unwrap()
}

#[test]
fn direct_refinement_from_a_straight_line_reaches_the_type3_extremal() {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let goal = [0.76, -TAU];
    let p = Problem {
        chain: &chain,
        radii: &[0.02, 0.02],
        obstacles: &[],
        margin: 0.0,
        start: State::rest([0.0, 0.0]),
        goal: State::rest(goal),
    };
    let line = Line::new([0.0, 0.0], goal).unwrap();
    let ps = phase::solve(&chain, &line, &PhaseOptions::default()).unwrap();
    let seed = Trajectory::from_phase(&chain, &line, &ps);
    let r = direct::refine(&p, &seed, &direct::RefineOptions::default()).unwrap();
    let e = pmp::solve_structure(
        &chain,
        &Goal::new(goal[0], goal[1]).unwrap(),
        &Structure::parse("u1=+-+-,u2=-+").unwrap(),
        &pmp::Options::default(),
    )
    .unwrap();
    assert!(e.certificate.optimal);
    let rel = (r.solution.t_final - e.t_final) / e.t_final;
    // Measured +4.1e-8 after 5 rounds (62 intervals); the mesh's own error only falls.
    assert!(
        r.converged && rel.abs() < 1e-6 && rel > -1e-9,
        "rel {rel:e}, rounds {:?}",
        r.rounds
    );
    // Measured 5.3e-11 and 1.7e-12.
    assert!(
        r.solution.nlp.kkt_residual < 1e-9,
        "{:e}",
        r.solution.nlp.kkt_residual
    );
    assert!(r.solution.nlp.max_violation < 1e-10);
    let st = toparm::plan::exact::extract(&r.solution, 0.0);
    assert_eq!(st.describe(), "u1=+-+-,u2=-+");
    // The switch times read off the mesh against the extremal's: within the last round's
    // interval (measured 1.1e-5 s).
    for (a, b) in st.joints.iter().zip(&e.switches) {
        for (x, y) in a.switches.iter().zip(b) {
            assert!((x - y).abs() < 1e-4, "{x} vs {y}");
        }
    }
}

/// The refined T against a uniform N = 400 direct solve of the same problem (the planned
/// margin, the same goal), seeded by the plan: the refined plan is exact where the
/// structure was pinned down, so the uniform mesh, which cannot place switches between
/// its nodes, may only be slower, by its own discretisation error.
fn coarse_fine_gap(s: &Scenario, p: &toparm::harness::Plan) -> f64 {
    let r = p.refinement.as_ref().expect("refined");
    let chain = s.spec.chain::<2>().unwrap();
    let radii = s.spec.radii();
    let prob = Problem {
        chain: &chain,
        radii: &radii,
        obstacles: s.obstacles(),
        margin: r.planned_margin_m,
        start: State::rest([0.0, 0.0]),
        goal: State::rest([r.goal[0], r.goal[1]]),
    };
    let seed = Trajectory::from_schedule(&chain, &p.schedule, State::rest([0.0, 0.0]), 1e-3);
    let mesh = Mesh::uniform(400, p.t_final, 2e-3);
    let f = direct::solve(&prob, &mesh, &seed, &DirectOptions::default()).unwrap();
    f.t_final / p.t_final - 1.0
}

#[test]
fn every_obstacle_layout_refines_to_what_a_fine_uniform_mesh_confirms() {
    let names = [
        "global_around",
        "global_narrow",
        "global_gap",
        "global_winding",
        "global_one_winding",
        "optimal_around",
    ];
    // All at once, each on its own thread: the refinements' IPOPT solves overlap in
    // time, which without the solver lock aborts the process (sequential MUMPS).
    let plans: Vec<(Scenario, toparm::harness::Plan)> = std::thread::scope(|t| {
        let hs: Vec<_> = names
            .iter()
            .map(|n| {
                t.spawn(move || {
                    let s = scenario(n);
                    let p = toparm::harness::plan(&s).unwrap();
                    (s, p)
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (s, p) in &plans {
        let r = p
            .refinement
            .as_ref()
            .unwrap_or_else(|| panic!("{}: not refined: {:?}", s.name(), p.refinement_error));
        assert!(r.exact, "{}: {}", s.name(), r.exact_note);
        let gap = coarse_fine_gap(s, p);
        // Measured +2.0e-6 (no contacts) to +7.8e-6 (global_around's touch).
        assert!(
            (0.0..1e-5).contains(&gap),
            "{}: N = 400 vs refined {gap:+e}",
            s.name()
        );
        // Measured <= 5.3e-11 and 5.5e-13.
        assert!(r.kkt_residual < toparm::harness::KKT_LIMIT, "{}", s.name());
        assert!(
            r.max_violation < toparm::harness::VIOLATION_LIMIT,
            "{}",
            s.name()
        );
        assert_eq!(r.clearance_multipliers.wrong_sign, 0, "{}", s.name());
    }
}

#[test]
fn a_touch_point_is_a_local_minimum_of_the_clearance_at_the_planned_margin() {
    let s = scenario("global_around");
    let p = toparm::harness::plan(&s).unwrap();
    let r = p.refinement.as_ref().unwrap();
    assert!(r.exact, "{}", r.exact_note);
    assert_eq!(r.structure, "u1=-+-,u2=+-+");
    assert_eq!(r.contacts.len(), 1);
    let c = &r.contacts[0];
    assert_eq!(
        (c.link, c.obstacle, c.kind),
        (2, 0, toparm::plan::exact::ContactKind::Touch)
    );
    assert!(
        c.multiplier > 0.1,
        "the touch holds T back: {}",
        c.multiplier
    );
    // Independently: the reference RK4 at 1e-5 s over the emitted bang-bang schedule.
    let chain = s.spec.chain::<2>().unwrap();
    let radii = s.spec.radii();
    let mut e = toparm::sim::reference::Reference::with_obstacles(chain, &radii, s.obstacles());
    let rep = toparm::sim::replay(&mut e, &p.schedule, &s.start, 1e-5).unwrap();
    let (k, m) = rep
        .clearances
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, m)| (k, *m))
        .unwrap();
    let t_min = rep.times[k + 1];
    // The minimum sits at the planned margin (0.011 m): measured 0.0110000005 at the
    // 1e-5 s samples (the touch falls between two of them), at the exact touch time.
    assert!((m - r.planned_margin_m).abs() < 1e-8, "min clearance {m}");
    assert!(
        (t_min - c.time).abs() < 2e-5,
        "minimum at {t_min} s, touch at {} s",
        c.time
    );
    // And the goal is reached: measured 1.9e-11.
    assert!(r.dense.terminal_error < 1e-9);
}
