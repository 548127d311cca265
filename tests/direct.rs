//! The direct transcription (multiple shooting + IPOPT) and the refinement against
//! independent answers: the certified bang-bang optimum, a uniform fine mesh, a dense
//! replay at the touch points.

use std::f64::consts::TAU;
use std::path::Path;
use toparm::base::model::ArmSpec;
use toparm::base::path::Line;
use toparm::plan::common::structure::{Goal, Structure};
use toparm::plan::common::State;
use toparm::plan::direct::{self, DirectOptions, Mesh, Setting, Trajectory};
use toparm::plan::indirect::pmp;
use toparm::plan::path::{self as phase, PhaseOptions};
use toparm::scenario::Scenario;

mod common;

use common::scenario;

#[test]
fn direct_refinement_from_a_straight_line_reaches_the_type3_extremal() {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let goal = [0.76, -TAU];
    let p = Setting {
        chain: &chain,
        radii: &[0.02, 0.02],
        obstacles: &[],
        margin: 0.0,
        start: State::rest([0.0, 0.0]),
    }
    .to(State::rest(goal));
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
    let st = toparm::plan::direct::structure::extract(
        &r.solution,
        0.0,
        &toparm::base::dynamics::Dynamics::position_limits(&chain),
    );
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
fn coarse_fine_gap(s: &Scenario, p: &toparm::plan::outcome::Plan) -> f64 {
    let r = p.refinement().expect("refined");
    let chain = s.spec().chain::<2>().unwrap();
    let radii = s.spec().radii();
    let prob = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: s.obstacles(),
        margin: r.planned_margin_m,
        start: State::rest([0.0, 0.0]),
    }
    .to(State::rest([r.goal[0], r.goal[1]]));
    let seed = Trajectory::from_schedule(&chain, &p.schedule, State::rest([0.0, 0.0]), 1e-3);
    let mesh = Mesh::uniform(400, p.t_final, 2e-3);
    let f = direct::solve(&prob, &mesh, &seed, &DirectOptions::default()).unwrap();
    f.t_final / p.t_final - 1.0
}

/// A plan's T, torque schedule and predicted motion, every number to the bit (Debug prints
/// each f64 so that it reads back to the same bits).
fn fingerprint(p: &toparm::plan::outcome::Plan) -> String {
    let motion: Vec<_> = p.samples.iter().map(|x| (x.t, &x.state, &x.u)).collect();
    format!(
        "T = {:?}\nschedule = {:?}\nmotion = {motion:?}",
        p.t_final,
        p.schedule.arcs()
    )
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
    let plans: Vec<(Scenario, toparm::plan::outcome::Plan)> = std::thread::scope(|t| {
        let hs: Vec<_> = names
            .iter()
            .map(|n| {
                t.spawn(move || {
                    let s = scenario(n);
                    let p = toparm::pipeline::plan(&s).unwrap();
                    (s, p)
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    // The same plans one after another: the solves at once must not change a bit of any
    // plan (T, the torque schedule, the predicted motion). Each plan is a function of its
    // scenario alone.
    for (s, p) in &plans {
        let alone = toparm::pipeline::plan(s).unwrap();
        assert_eq!(
            fingerprint(&alone),
            fingerprint(p),
            "{}: planned alone vs six at once",
            s.name()
        );
    }
    for (s, p) in &plans {
        let r = p
            .refinement()
            .unwrap_or_else(|| panic!("{}: not refined: {:?}", s.name(), p.refinement_error()));
        assert!(r.exact, "{}: {}", s.name(), r.exact_note);
        let gap = coarse_fine_gap(s, p);
        eprintln!(
            "{}: refined T = {:.9} s, N = 400: {gap:+.2e}, {} contact(s), KKT {:.1e}",
            s.name(),
            p.t_final,
            r.contacts.len(),
            r.kkt_residual
        );
        // Measured +2.0e-6 (no contacts) to +9.2e-6 (global_around's touch): the bound is
        // the one asked of the refinement, met with 8 % to spare on the touching layouts.
        assert!(
            (0.0..1e-5).contains(&gap),
            "{}: N = 400 vs refined {gap:+e}",
            s.name()
        );
        // Measured <= 5.3e-11 and 5.5e-13.
        assert!(r.kkt_residual < toparm::pipeline::KKT_LIMIT, "{}", s.name());
        assert!(
            r.max_violation < toparm::pipeline::VIOLATION_LIMIT,
            "{}",
            s.name()
        );
        assert_eq!(r.clearance_multipliers.wrong_sign, 0, "{}", s.name());
    }
}

#[test]
fn a_touch_point_is_a_local_minimum_of_the_clearance_at_the_planned_margin() {
    let s = scenario("global_around");
    let p = toparm::pipeline::plan(&s).unwrap();
    let r = p.refinement().unwrap();
    assert!(r.exact, "{}", r.exact_note);
    assert_eq!(r.structure, "u1=-+-,u2=+-+");
    assert_eq!(r.contacts.len(), 1);
    let c = &r.contacts[0];
    assert_eq!(
        (c.link, c.obstacle, c.kind),
        (2, 0, toparm::plan::common::arcs::ContactKind::Touch)
    );
    assert!(
        c.multiplier > 0.1,
        "the touch holds T back: {}",
        c.multiplier
    );
    // Independently: the reference RK4 at 1e-5 s over the emitted bang-bang schedule.
    let chain = s.spec().chain::<2>().unwrap();
    let radii = s.spec().radii();
    let mut e = toparm::sim::reference::Reference::with_obstacles(chain, &radii, s.obstacles());
    let rep = toparm::sim::replay(&mut e, &p.schedule, s.start(), 1e-5).unwrap();
    let (k, m) = rep
        .clearances
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map(|(k, m)| (k, *m))
        .unwrap();
    let t_min = rep.times[k + 1];
    // The minimum sits at the planned margin (0.0101 m): measured +5e-10 from it at the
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

/// A seeded random layout in the annulus that only link 2 reaches (beyond link 1's
/// capsule and the margin): 1 to 3 discs or small convex polygons, start and goal clear.
fn random_layout(
    rng: &mut rand_chacha::ChaCha8Rng,
) -> (Vec<toparm::base::geometry::Obstacle>, [f64; 2]) {
    use rand::Rng;
    use toparm::base::geometry::{arm_clearance, Obstacle};
    let spec = ArmSpec::geering();
    let chain = spec.chain::<2>().unwrap();
    let radii = spec.radii();
    loop {
        let goal = [rng.gen_range(0.3..2.6), 0.0];
        let n = rng.gen_range(1..=3);
        let obs: Vec<Obstacle> = (0..n)
            .map(|_| {
                let size = rng.gen_range(0.02..0.05);
                let rho = rng.gen_range(0.43 + size + 0.005..0.65 - 0.3 * size);
                let a = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
                let c = [rho * a.cos(), rho * a.sin()];
                if rng.gen_bool(0.5) {
                    Obstacle::Circle {
                        center_m: c,
                        radius_m: size,
                    }
                } else {
                    let k = rng.gen_range(3..=5);
                    let phase = rng.gen_range(0.0..std::f64::consts::TAU);
                    Obstacle::Polygon {
                        vertices_m: (0..k)
                            .map(|i| {
                                let t = phase + std::f64::consts::TAU * i as f64 / k as f64;
                                [c[0] + size * t.cos(), c[1] + size * t.sin()]
                            })
                            .collect(),
                    }
                }
            })
            .collect();
        let clearance =
            |q: [f64; 2]| arm_clearance(&chain.joint_positions(&q), &radii, &obs).unwrap();
        if clearance([0.0, 0.0]) < 0.03 || clearance(goal) < 0.03 {
            continue;
        }
        // Only layouts that matter: the free optimum (any winding) hits an obstacle.
        let free = toparm::plan::common::structure::windings(goal, true, chain.position_limits)
            .into_iter()
            .filter_map(|w| {
                let g = Goal::new(w[0], w[1]).ok()?;
                pmp::solve_all(&chain, &g, &pmp::Options::default())
                    .0
                    .into_iter()
                    .next()
            })
            .min_by(|a, b| a.t_final.total_cmp(&b.t_final));
        let Some(free) = free else { continue };
        let hits = free
            .samples(&chain)
            .iter()
            .any(|x| clearance([x.x[0], x.x[2]]) < 0.01);
        if hits {
            return (obs, goal);
        }
    }
}

#[test]
#[ignore = "measurement (minutes): the planner against a multi-start direct solve on 24 random layouts"]
fn random_layouts_against_multi_start() {
    use rand::{Rng, SeedableRng};
    use toparm::plan::direct::optimal::{self, OptimalOptions, Seed};
    use toparm::plan::global::{self, GlobalOptions};
    let spec = ArmSpec::geering();
    let chain = spec.chain::<2>().unwrap();
    let radii = spec.radii();
    let margin = 0.01;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2026);
    let mut worst: f64 = f64::NEG_INFINITY;
    let mut rows = vec![];
    for layout in 0..24 {
        let (obs, goal) = random_layout(&mut rng);
        let setting = Setting {
            chain: &chain,
            radii: &radii,
            obstacles: &obs,
            margin,
            start: State::rest([0.0, 0.0]),
        };
        let opts = GlobalOptions {
            same_pose: true,
            ..Default::default()
        };
        let t0 = std::time::Instant::now();
        let plan = global::plan(&setting.to(State::rest(goal)), &opts, &|_| {});
        let wall = t0.elapsed().as_secs_f64();
        let planned = match &plan {
            Ok(g) => match &g.refined {
                Some(Ok(o)) => Ok((
                    o.report.t_final,
                    o.report.exact,
                    o.report.contacts.len(),
                    g.solution.t_final,
                )),
                Some(Err(e)) => Err(format!("refinement: {e}")),
                None => Err("not refined".into()),
            },
            Err(e) => Err(e.to_string()),
        };
        // Naive seeds: the straight line to each winding and 6 random B-splines, each
        // timed by the phase plane.
        let mut seeds = vec![];
        for w in toparm::plan::common::structure::windings(goal, true, chain.position_limits) {
            if !(chain.position_limits[1][0]..=chain.position_limits[1][1]).contains(&w[1]) {
                continue;
            }
            let mut paths: Vec<Box<dyn toparm::base::path::JointPath<2>>> =
                vec![Box::new(Line::new([0.0, 0.0], w).unwrap())];
            for _ in 0..6 {
                let mut c = vec![[0.0, 0.0]];
                for k in 1..4 {
                    let f = k as f64 / 4.0;
                    c.push([
                        f * w[0] + rng.gen_range(-1.0..1.0),
                        f * w[1] + rng.gen_range(-2.0..2.0),
                    ]);
                }
                c.push(w);
                paths.push(Box::new(toparm::base::path::BSpline::new(c).unwrap()));
            }
            for (k, path) in paths.iter().enumerate() {
                if let Ok(sol) = phase::solve(&chain, path.as_ref(), &PhaseOptions::default()) {
                    seeds.push(Seed {
                        label: format!("naive {k} to psi_b {}", w[1]),
                        goal: State::rest(w),
                        trajectory: Trajectory::from_phase(&chain, path.as_ref(), &sol),
                        bound: 0.0,
                        floor: 0.0,
                        extremal: None,
                    });
                }
            }
        }
        let setting = Setting {
            chain: &chain,
            radii: &radii,
            obstacles: &obs,
            margin,
            start: State::rest([0.0, 0.0]),
        };
        let ms = optimal::optimise(
            &setting,
            &seeds,
            &OptimalOptions {
                max_refined: 5,
                keep_within: 0.05,
                ..Default::default()
            },
            &optimal::pmp_free_exact(&chain, setting.start),
        )
        .map(|o| o.report.t_final);
        let gap = match (&planned, &ms) {
            (Ok((t, ..)), Ok(m)) => Some(t / m - 1.0),
            _ => None,
        };
        let search_gap = match (&planned, &ms) {
            (Ok((.., ts)), Ok(m)) => format!("{:+.2} %", 100.0 * (ts / m - 1.0)),
            _ => "-".into(),
        };
        if let Some(g) = gap {
            worst = worst.max(g);
        }
        let row = format!(
            "layout {layout:2}: {} obstacles, goal {goal:.3?}: plan (T, exact, contacts, T_search) {:?} in {wall:.2} s, multi-start ({} seeds) {:?}, plan vs multi-start {}, B-spline search vs multi-start {search_gap}",
            obs.len(),
            planned,
            seeds.len(),
            ms.as_ref().map_err(|e| e.to_string()),
            gap.map_or("-".into(), |g| format!("{:+.3} %", 100.0 * g))
        );
        println!("{row}");
        rows.push((gap, row));
    }
    println!("worst plan vs multi-start: {:+.4} %", 100.0 * worst);
    // The plan must be at least as fast as the best naive multi-start on every layout
    // (1e-6: the exact solves agree to round-off where they find the same optimum).
    assert!(
        rows.iter().all(|(g, _)| g.is_none_or(|g| g <= 1e-6)),
        "worst {worst:e}"
    );
}

#[test]
fn the_terminal_correction_lands_a_refined_direct_solution_on_the_goal() {
    use toparm::plan::direct::optimal;
    let spec =
        ArmSpec::from_file(Path::new(env!("CARGO_MANIFEST_DIR")).join("models/planar3.toml"))
            .unwrap();
    let chain = spec.chain::<3>().unwrap();
    let radii = spec.radii();
    let goal = [1.0, -0.8, 0.6];
    let start = State::rest([0.0; 3]);
    let p = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: &[],
        margin: 0.0,
        start,
    }
    .to(State::rest(goal));
    let line = Line::new([0.0; 3], goal).unwrap();
    let ps = phase::solve(&chain, &line, &PhaseOptions::default()).unwrap();
    let seed = Trajectory::from_phase(&chain, &line, &ps);
    // The refined solution, as the planner corrects it (on a coarse uniform mesh most
    // torques sit at their limits and the few free ones cannot absorb the miss: the
    // correction then declines and the planner polishes with IPOPT instead).
    let r = direct::refine(&p, &seed, &direct::RefineOptions::default()).unwrap();
    // The refinement bounds each interval's RK4 error by step doubling; against the same
    // interval integrated with 64x the substeps the estimate must hold (RK4: the error of
    // m substeps is 16/15 of the doubling difference; 1.2x margin for the asymptotics).
    let sol = &r.solution;
    let estimates = sol.integration_errors(&chain);
    let times = sol.times();
    let mut worst: f64 = 0.0;
    for (k, est) in estimates.iter().enumerate() {
        let end = |steps: usize| {
            let h = (times[k + 1] - times[k]) / steps as f64;
            let (mut q, mut qd) = (sol.nodes[k].q, sol.nodes[k].qd);
            for _ in 0..steps {
                (q, qd) = toparm::base::ode::rk4_second_order(&q, &qd, h, |a, b| {
                    chain.accel(a, b, &sol.torques[k])
                });
            }
            (q, qd)
        };
        let m = sol.mesh.substeps[k];
        let ((q, qd), (qf, qdf)) = (end(m), end(64 * m));
        let err = (0..3)
            .map(|i| (q[i] - qf[i]).abs().max((qd[i] - qdf[i]).abs()))
            .fold(0.0, f64::max);
        assert!(
            err <= 1.2 * 16.0 / 15.0 * est + 1e-13,
            "interval {k}: {err:e} vs {est:e}"
        );
        worst = worst.max(err);
    }
    eprintln!(
        "largest interval RK4 error {worst:.1e}, estimated {:.1e}",
        r.integration_error
    );
    assert!(r.integration_error <= direct::INTEGRATION_TOL);
    let sched = optimal::direct_schedule(&chain, &r.solution).unwrap();
    let dense = |s: &toparm::base::schedule::Schedule| {
        toparm::plan::common::replay::dense_check(
            &chain,
            &radii,
            &[],
            s,
            start,
            State::rest(goal),
            1e-4,
        )
        .terminal_error
    };
    let before = dense(&sched);
    let fixed = optimal::correct_terminal(&chain, &sched, start, State::rest(goal), 1e-4)
        .expect("the correction converges");
    let after = dense(&fixed);
    eprintln!("terminal error {before:.1e} -> {after:.1e}");
    // The refined solution misses on the fine replay (its RK4 substeps are up to 3 ms);
    // measured 5.8e-6 -> 7.6e-11 (5.7e-5 before the refinement bounded each interval's
    // RK4 error). The correction must land within a tenth of the
    // polish's 1e-9, keeping T and the limits.
    assert!(before > optimal::POLISH_TERMINAL, "{before:e}");
    assert!(after <= optimal::POLISH_TERMINAL / 10.0, "{after:e}");
    // T moves only where the torques cannot reach the goal (the normal of the reachable
    // set at the optimum): measured 0.315029766 -> 0.315029768 s (6.3e-9 relative), far
    // inside the mesh refinement's own 1e-6.
    let dt = (fixed.duration() - sched.duration()).abs() / sched.duration();
    eprintln!("T {} -> {} ({dt:.1e})", sched.duration(), fixed.duration());
    assert!(dt <= 1e-7, "{dt:e}");
    for a in fixed.arcs() {
        for (u, l) in a.u.iter().zip(&chain.umax) {
            assert!(u.abs() <= *l);
        }
    }
    // A schedule with every torque at its limit has nothing to move.
    let bang = toparm::base::schedule::Schedule::bang_bang(
        0.2,
        &[vec![0.1], vec![0.1], vec![0.1]],
        &[1.0, -1.0, 1.0],
        &chain.umax,
    )
    .unwrap();
    assert!(optimal::correct_terminal(&chain, &bang, start, State::rest(goal), 1e-4).is_none());
}

#[test]
fn a_free_optimum_clear_of_the_obstacles_is_the_plan_and_ends_the_seeds() {
    // global_one_winding: the free optimum to (0.76, -2 pi) passes the post. Every
    // motion to that goal takes at least its T and the other winding is walled off, so
    // the candidate's B-spline seed (1.066 s, solved in 12 IPOPT iterations before) need
    // not be solved, and the plan is the extremal itself.
    let s = scenario("global_one_winding");
    let p = toparm::pipeline::plan(&s).unwrap();
    let r = p.refinement().unwrap();
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let goal = Goal::new(0.76, -TAU).unwrap();
    let free = pmp::solve_all(&chain, &goal, &pmp::Options::default()).0;
    let t_free = free[0].t_final;
    assert!(
        ((p.t_final - t_free) / t_free).abs() < 1e-12,
        "plan {} against the free optimum {t_free}",
        p.t_final
    );
    assert!(r.exact, "{}", r.exact_note);
    let solved: Vec<&str> = r
        .seeds
        .iter()
        .filter(|o| o.coarse_iterations.is_some())
        .map(|o| o.label.as_str())
        .collect();
    assert_eq!(solved.len(), 1, "{solved:?}");
    assert!(solved[0].starts_with("free optimum"), "{solved:?}");
    for o in r.seeds.iter().filter(|o| o.coarse_iterations.is_none()) {
        let why = o.error.as_deref().unwrap_or("");
        assert!(why.contains("attained"), "{}: {why}", o.label);
    }
}
