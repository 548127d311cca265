//! The minimum principle for any chain (costates from the adjoint): against the 2-link
//! shooting planner's extremal, on certified 3- and 6-link optima against a fine direct
//! solve, and failing on a schedule that is not an extremal.

mod common;
use common::model;
use std::f64::consts::TAU;
use toparm::base::model::ArmSpec;
use toparm::base::path::Line;
use toparm::plan::common::structure::{Goal, Structure};
use toparm::plan::common::State;
use toparm::plan::direct::optimal::{self, OptimalOptions, Seed};
use toparm::plan::direct::{self, DirectOptions, Mesh, Setting, Trajectory};
use toparm::plan::indirect::adjoint;
use toparm::plan::indirect::pmp;

/// The paper's type-3 extremal to (0.76, -2 pi), certified by shooting.
fn type3(chain: &toparm::base::model::Chain<2>) -> pmp::Extremal {
    pmp::solve_structure(
        chain,
        &Goal::new(0.76, -TAU).unwrap(),
        &Structure::parse("u1=+-+-,u2=-+").unwrap(),
        &pmp::Options::default(),
    )
    .unwrap()
}

/// The adjoint's certificate of `sched` from rest at the origin to rest at (0.76, -2 pi).
fn certify_to_type3_goal(
    chain: &toparm::base::model::Chain<2>,
    sched: &toparm::base::schedule::Schedule,
) -> adjoint::Extremal {
    adjoint::certify(
        chain,
        sched,
        &State::rest([0.0, 0.0]),
        &State::rest([0.76, -TAU]),
    )
    .unwrap()
}

#[test]
fn the_adjoint_certificate_finds_the_shooting_planners_costates_on_the_2_link_arm() {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let e = type3(&chain);
    let sched = e.schedule(&chain).unwrap();
    let a = certify_to_type3_goal(&chain, &sched);
    assert!(a.certificate.optimal, "{:?}", a.certificate);
    assert_eq!(a.structure.to_string(), "u1=+-+-,u2=-+");
    // pmp orders the state [phi, phi', psi, psi'], the adjoint [q1, q2, q1', q2'].
    let theirs = [e.p0[0], e.p0[2], e.p0[1], e.p0[3]];
    let scale = theirs.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let diff =
        a.p0.iter()
            .zip(&theirs)
            .fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    eprintln!("p0 {:?} vs {theirs:?}: {:.1e} relative", a.p0, diff / scale);
    // Measured 1.6e-12 (both fit H(0) = 0 and the switch conditions; pmp's switches sit at
    // the zeros of h to ~1e-14 s).
    assert!(diff / scale < 1e-9, "{:?} vs {theirs:?}", a.p0);
}

/// The free optimum of the arm in `model_file` from rest at 0 to rest at `goal`,
/// certified by the adjoint on the refinement's first mesh, and its T against a uniform
/// N = 400 direct solve seeded by it (relative gap).
fn certified_free<const N: usize>(model_file: &str, goal: [f64; N]) -> (adjoint::Extremal, f64) {
    let spec = model(model_file);
    let chain = spec.chain::<N>().unwrap();
    let radii = spec.radii();
    let start = State::rest([0.0; N]);
    let line = Line::new([0.0; N], goal).unwrap();
    let seeds = [Seed::timed(&chain, "straight line".into(), &line, goal).unwrap()];
    let setting = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: &[],
        margin: 0.0,
        start,
    };
    let free = optimal::adjoint_free_exact(&chain, start);
    let t0 = std::time::Instant::now();
    let o = optimal::optimise(&setting, &seeds, &OptimalOptions::default(), &free).unwrap();
    let solve_s = t0.elapsed().as_secs_f64();
    let e = o.free.unwrap_or_else(|| {
        panic!(
            "{goal:?}: {} not certified: {}",
            o.report.structure, o.report.exact_note
        )
    });
    // The refinement stops at the first round whose structure the exact solve certifies
    // (measured: the first, 40 intervals, on the 3- and 6-link goals); the N = 400 solve
    // below checks the extremal it gives independently.
    assert!(
        o.report.stopped_by_certificate && o.report.rounds.len() == 1,
        "{goal:?}: rounds {:?}",
        o.report.rounds
    );
    let seed = Trajectory::from_schedule(&chain, &o.schedule, start, 1e-3);
    let mesh = Mesh::uniform(400, e.t_final, 2e-3);
    let prob = setting.to(State::rest(goal));
    let f = direct::solve(&prob, &mesh, &seed, &DirectOptions::default()).unwrap();
    let gap = f.t_final / e.t_final - 1.0;
    eprintln!(
        "{goal:?}: solved in {solve_s:.2} s; N = 400: T = {:.9} s, {gap:+.2e}",
        f.t_final
    );
    (e, gap)
}

#[test]
fn certified_3_link_optima_agree_with_a_fine_direct_solve() {
    for goal in [[0.4, -1.0, 0.8], [-0.6, 0.8, 1.2], [0.0, 0.0, 1.5]] {
        let (e, gap) = certified_free("planar3.toml", goal);
        let c = &e.certificate;
        eprintln!(
            "{goal:?}: {} T = {:.9} s, N = 400 {gap:+.2e}; max |H| {:.1e}, switch residual \
             {:.1e}, terminal {:.1e}, {} redundant switch(es)",
            e.structure,
            e.t_final,
            c.hamiltonian_max_abs,
            c.switch_residual_max,
            c.terminal_error,
            e.fit().unwrap().redundant_switches
        );
        // Measured (fitted costates, no shooting needed) max |H| <= 1.1e-11, switch
        // residual <= 8.0e-13, terminal <= 9.4e-11.
        assert!(c.optimal, "{goal:?}: {c:?}");
        // The uniform mesh cannot place switches between its nodes: it may only be
        // slower, by its discretisation error (measured +4.0e-7 to +3.4e-6, as on the
        // 2-link layouts of tests/direct.rs).
        assert!(
            (0.0..1e-5).contains(&gap),
            "{goal:?}: N = 400 vs exact {gap:+e}"
        );
    }
}

#[test]
fn a_bang_bang_schedule_with_a_moved_switch_is_not_certified() {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let e = type3(&chain);
    let mut sw = e.switches.clone();
    sw[1][0] += 1e-3;
    let sched =
        toparm::base::schedule::Schedule::bang_bang(e.t_final, &sw, &[1.0, -1.0], &chain.umax)
            .unwrap();
    let a = certify_to_type3_goal(&chain, &sched);
    eprintln!("{:?}", a.certificate);
    assert!(!a.certificate.optimal);
    // Four switches over-determine p(0): the fit cannot zero h at all of them (measured
    // relative residual 4.5e-4), and the goal is missed by 1.8e-2.
    assert!(
        a.certificate.switch_residual_max > pmp::SWITCH_TOL,
        "{:?}",
        a.certificate
    );
    assert!(a.certificate.terminal_error > 1e-4, "{:?}", a.certificate);
}

/// The 6-link chain's free optimum from rest at 0 to rest at (0.4, -0.3, 0.25, -0.2, 0.15,
/// -0.1): its light wrist makes the costate fit ill-conditioned (the switch rows span
/// singular values down to ~1e-7) and the RK4 replay at 1e-4 s misses the goal by 1.4e-7.
/// The structure read off the first mesh is certified there, and a uniform N = 400
/// direct solve seeded by the extremal is slower by its discretisation error only.
#[test]
fn the_6_link_optimum_is_certified_on_the_first_mesh() {
    let (e, gap) = certified_free("planar6.toml", [0.4, -0.3, 0.25, -0.2, 0.15, -0.1]);
    let c = &e.certificate;
    eprintln!(
        "{} T = {:.9} s at dt {:.2e}; max |H| {:.1e}, switch residual {:.1e}, terminal {:.1e}",
        e.structure,
        e.t_final,
        e.fit().unwrap().certify_dt_s,
        c.hamiltonian_max_abs,
        c.switch_residual_max,
        c.terminal_error,
    );
    // Measured max |H| 7.5e-12 - 1.8e-11, switch residual 5.5e-11 - 1.5e-10, terminal
    // 2.3e-11 - 5.4e-11 (at 1.25e-5 s); the Gram-matrix fit left 1.5e-4 at the switches.
    assert!(c.optimal, "{c:?}");
    assert_eq!(
        e.structure.to_string(),
        "u1=+-,u2=-+-,u3=+-+,u4=-+-,u5=+-+,u6=-+-"
    );
    // Measured +1.04e-5 (the intervals of 0.77 ms cannot place the 11 switches; the
    // refined mesh of 160 intervals the planner used before the early stop: +4.9e-8).
    assert!((0.0..2e-5).contains(&gap), "N = 400 vs exact {gap:+e}");
}
