//! The phase-plane solver: the bound ordering on random paths, the comparison with the
//! certified bang-bang optimum, convergence of T, the zero-inertia point, bad input.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{PI, TAU};
use toparm::base::model::{ArmSpec, Chain};
use toparm::base::path::{BSpline, CubicSpline, JointPath, Line, Sampled};
use toparm::plan::common::structure::{paper_structures, Goal};
use toparm::plan::indirect::pmp::{self, Options};
use toparm::plan::path::{self as phase, lower_bounds, PhaseOptions, SwitchKind};

fn arm() -> Chain<2> {
    ArmSpec::geering().chain::<2>().unwrap()
}

fn one_pass(grid: usize) -> PhaseOptions {
    PhaseOptions {
        grid,
        tol: f64::INFINITY,
        ..Default::default()
    }
}

/// The certified free optimum to (0.76, -2 pi): type 3.
fn type3(chain: &Chain<2>) -> pmp::Extremal {
    let goal = Goal::new(0.76, -TAU).unwrap();
    pmp::solve_structure(chain, &goal, &paper_structures()[2].1, &Options::default()).unwrap()
}

fn random_path(rng: &mut ChaCha8Rng, bspline: bool) -> Box<dyn JointPath<2>> {
    let n = rng.gen_range(1..=3);
    let mut pts = vec![[0.0, 0.0]];
    for _ in 0..n {
        pts.push([rng.gen_range(-0.5..1.5), rng.gen_range(-7.0..1.0)]);
    }
    pts.push([0.76, -TAU]);
    if bspline {
        while pts.len() < 4 {
            pts.insert(1, [rng.gen_range(-0.5..1.5), rng.gen_range(-7.0..1.0)]);
        }
        Box::new(BSpline::new(pts).unwrap())
    } else {
        Box::new(CubicSpline::new(pts, "random").unwrap())
    }
}

/// Random paths per test run (seeded): splines and B-splines through 1-3 random
/// interior points from (0, 0) to (0.76, -2 pi).
const N_RANDOM: usize = 100;

#[test]
fn bounds_are_ordered_and_never_below_the_free_optimum_on_random_paths() {
    let chain = arm();
    let free = type3(&chain).t_final;
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut solved = 0;
    let mut failed = Vec::new();
    let mut fallback = Vec::new();
    let (mut worst, mut worst_fallback) = (0.0f64, 0.0f64);
    for k in 0..N_RANDOM {
        let p = random_path(&mut rng, k % 2 == 1);
        let s = match phase::solve(&chain, p.as_ref(), &one_pass(500)) {
            Ok(s) => s,
            Err(e) => {
                failed.push(format!("path {k} ({}): {e}", p.describe()));
                continue;
            }
        };
        solved += 1;
        if s.method == phase::Method::Reachability {
            // First order: against the same path at 16x the grid, measured 1.6e-4 (path 45)
            // and 2.0e-3 (path 97) relative, halving per doubling on path 97; allowed 3e-3.
            let fine = phase::solve(&chain, p.as_ref(), &one_pass(8000)).unwrap();
            let rel = (s.t_final - fine.t_final).abs() / fine.t_final;
            assert!(
                rel <= 3e-3,
                "path {k}: fallback T {} vs {}",
                s.t_final,
                fine.t_final
            );
            fallback.push((k, rel));
        }
        let [t1, t2, t3, t4] = lower_bounds(&chain, p.as_ref(), &s);
        assert!(
            t1 <= t2 && t2 <= t3 && t3 <= t4,
            "path {k}: {t1} {t2} {t3} {t4}"
        );
        // t4 is T with the same quadrature, its profile clipped to t3's (and so to the
        // limit curve) at every quadrature point; T takes the profile's cubic Hermite as it
        // is, so T <= t4, and t4 - T is how far the interpolant pokes above the limit
        // curve between the nodes (measured below).
        let poke = (t4 - s.t_final) / s.t_final;
        if s.method == phase::Method::Reachability {
            worst_fallback = worst_fallback.max(poke);
        } else {
            worst = worst.max(poke);
        }
        assert!(
            s.t_final <= t4 * (1.0 + 1e-14),
            "path {k}: t4 {t4} below T {}",
            s.t_final
        );
        // A path-constrained motion is never faster than the free optimum between the
        // same states (type 3, certified, 0.9756 s).
        assert!(
            s.t_final >= free,
            "path {k}: T {} below the free optimum {free}",
            s.t_final
        );
        // The fallback's stages that ride the edge of the reachable set are not at a
        // torque bound: measured 0.9895 saturated (path 97, grid 500); allowed 0.98.
        let saturated = if s.method == phase::Method::Reachability {
            0.98
        } else {
            0.99
        };
        assert!(
            s.saturated_fraction > saturated,
            "path {k}: saturated {}",
            s.saturated_fraction
        );
    }
    println!(
        "max (t4 - T) / T = {worst:.2e} (switching points), {worst_fallback:.2e} (fallback); \
         reachability fallback on {fallback:?}"
    );
    // Measured at grid 500: 5.4e-9 (switching points) and 3.9e-8 (the first-order fallback,
    // whose own error is 1.6e-4 - 2.0e-3); allowed 2e-8 and 1e-7. (Clipped near the limit
    // curve, as T was before, the two agreed to 2.2e-15; clipping cost a fifth of a pass.)
    assert!(worst <= 2e-8, "max (t4 - T) / T = {worst:.2e}");
    assert!(
        worst_fallback <= 1e-7,
        "max (t4 - T) / T = {worst_fallback:.2e}"
    );
    // Paths 45 and 97 (B-splines with 5 control points) used to end in "the final
    // deceleration meets the velocity limit curve and no switching point was found";
    // the reachability fallback now times them. Every path must solve.
    assert!(failed.is_empty(), "{failed:#?}");
    assert_eq!(solved, N_RANDOM);
    assert!(fallback.len() <= 5, "{fallback:?}");
}

#[test]
fn on_the_type3_path_the_phase_plane_reproduces_the_bang_bang_optimum() {
    // The path the certified type-3 optimum traces, by arc length (knots every 2 ms or
    // 1 ms and at each switch). Along it both torques saturate all the time: the profile
    // slides along the velocity limit curve on lambda 0.15 - 0.36 and 0.64 - 0.85.
    // Measured relative T - T_bb at grid 4000: 1.3e-8 (2 ms knots), -6.8e-9 (1 ms); the
    // paper-level requirement is 1e-4, allowed here 1e-7 (the measurement with 7x margin).
    // The sampled path is exact only to its interpolation error, so T may come out below
    // T_bb by as much: measured -6.8e-9, allowed -1e-7.
    let chain = arm();
    let e = type3(&chain);
    let sched = e.schedule(&chain).unwrap();
    for dt in [2e-3, 1e-3] {
        let p = Sampled::from_schedule(&chain, &sched, [0.0, 0.0], dt).unwrap();
        let s = phase::solve(&chain, &p, &one_pass(4000)).unwrap();
        let rel = (s.t_final - e.t_final) / e.t_final;
        assert!(rel.abs() < 1e-7, "knots every {dt} s: relative gap {rel:e}");
        assert!(
            rel > -1e-7,
            "knots every {dt} s: below the free optimum by {rel:e}"
        );
        assert!(s.switch_points.iter().any(|x| x.kind == SwitchKind::Slide));
    }
    // Knots every 0.5 ms at grid 16000 gave T 61 % high: u1's and u2's switches at T/2
    // lie 1e-12 s apart, and the knot interval between them had unbounded curvature, a
    // dip of the limit curve to 0 that only the finest grid hit. Such steps now join the
    // knot before them. Measured +3.0e-5 relative (the reachability fallback solves this
    // grid); allowed 1e-4, as above.
    let p = Sampled::from_schedule(&chain, &sched, [0.0, 0.0], 5e-4).unwrap();
    let s = phase::solve(&chain, &p, &one_pass(16000)).unwrap();
    let rel = (s.t_final - e.t_final) / e.t_final;
    assert!(rel.abs() < 1e-4, "knots every 0.5 ms, grid 16000: {rel:e}");
}

#[test]
fn t_converges_as_the_grid_tightens() {
    // The straight line to (0.76, -2 pi). Measured |T(2n) - T(n)| from n = 1000: 1.7e-7,
    // 3.7e-8, 2.7e-8, 2.0e-8, 1.5e-8, 1.0e-8 (T creeps up: the switching points' speeds
    // are bisected at a grid-sized step); T(1000) is 2.7e-7 s below T(64000) =
    // 1.5070144476 s.
    let chain = arm();
    let line = Line::new([0.0, 0.0], [0.76, -TAU]).unwrap();
    let o = PhaseOptions {
        grid: 1000,
        tol: 1e-12,
        max_refinements: 6,
        ..Default::default()
    };
    let s = phase::solve(&chain, &line, &o).unwrap();
    let t: Vec<f64> = s.convergence.iter().map(|c| c.1).collect();
    assert_eq!(t.len(), 7);
    let d: Vec<f64> = t.windows(2).map(|w| (w[1] - w[0]).abs()).collect();
    assert!(d[0] < 5e-7, "{d:?}");
    assert!(d[1..].iter().all(|x| *x < 1e-7), "{d:?}");
    assert!(d[5] < d[1], "{d:?}");
    assert!((t[0] - t[6]).abs() < 1e-6, "{t:?}");
    // The default tolerance (1e-6 s) stops at grid 2000.
    let s = phase::solve(&chain, &line, &PhaseOptions::default()).unwrap();
    assert_eq!(s.grid, 2000);
    assert!(s.t_change <= 1e-6);
}

#[test]
fn the_line_has_a_zero_inertia_point_and_the_profile_passes_it() {
    let chain = arm();
    let line = Line::new([0.0, 0.0], [0.76, -TAU]).unwrap();
    let s = phase::solve(&chain, &line, &one_pass(2000)).unwrap();
    let z = s
        .switch_points
        .iter()
        .find(|x| x.kind == SwitchKind::Singular)
        .expect("a zero-inertia switching point");
    // There some joint's M_i = (M f')_i changes sign.
    let m = |l: f64| phase::coeffs(&chain, &line.eval(l)).m;
    let (a, b) = (m(z.lambda - 1e-6), m(z.lambda + 1e-6));
    assert!((0..2).any(|i| a[i] * b[i] < 0.0), "{a:?} {b:?}");
    // The profile is below the limit curve there.
    let xm = phase::coeffs(&chain, &line.eval(z.lambda))
        .x_max(&chain.umax)
        .unwrap();
    assert!(z.mu * z.mu <= xm * (1.0 + 1e-9));
}

#[test]
fn the_torques_stay_within_the_limits_and_saturate() {
    let chain = arm();
    let line = Line::new([0.0, 0.0], [PI, -TAU]).unwrap();
    let s = phase::solve(&chain, &line, &one_pass(1000)).unwrap();
    let sched = s.schedule(&chain, &line, 1e-3).unwrap();
    let mut saturated = 0;
    for a in sched.arcs() {
        assert!(a.u[0].abs() <= 25.0 && a.u[1].abs() <= 9.0, "{:?}", a.u);
        saturated += (a.u[0].abs() > 25.0 - 1e-6 || a.u[1].abs() > 9.0 - 1e-6) as usize;
    }
    assert!(saturated as f64 >= 0.99 * sched.arcs().len() as f64);
    assert!((sched.duration() - s.t_final).abs() < 1e-12);
}

#[test]
fn infeasible_starts_and_degenerate_paths_are_clear_errors() {
    let chain = arm();
    let line = Line::new([0.0, 0.0], [0.76, -TAU]).unwrap();
    // A path whose limit curve is finite at its start (Coriolis terms need psi != 0).
    let short = Line::new([0.0, 1.0], [0.76, 0.5]).unwrap();
    let mu0 = phase::coeffs(&chain, &short.eval(0.0))
        .x_max(&chain.umax)
        .unwrap()
        .sqrt();
    assert!(mu0.is_finite(), "{mu0}");
    let fast = PhaseOptions {
        mu_start: 1.01 * mu0,
        ..one_pass(500)
    };
    let e = phase::solve(&chain, &short, &fast).unwrap_err().to_string();
    assert!(
        e.contains("mu_start") && e.contains("starts above the velocity limit curve"),
        "{e}"
    );
    assert!(Line::new([0.1, 0.2], [0.1, 0.2])
        .unwrap_err()
        .to_string()
        .contains("zero length"));
    let e = CubicSpline::new(vec![[0.0, 0.0], [0.5, 0.5], [0.5, 0.5]], "w.csv")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("waypoint 2") && e.contains("repeats waypoint 1"),
        "{e}"
    );
    let e = CubicSpline::new(vec![[0.0, 0.0], [f64::NAN, 0.5]], "w.csv")
        .unwrap_err()
        .to_string();
    assert!(e.contains("waypoint 1") && e.contains("NaN"), "{e}");
    // A spline that swings out of the joint limits (|phi| <= 4 rad).
    let wide = CubicSpline::new(vec![[0.0, 0.0], [3.9, 0.0], [-3.9, 0.0]], "wide.csv").unwrap();
    let e = toparm::base::path::check_limits(&wide, &chain.position_limits, "wide.csv")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("wide.csv") && e.contains("leaves the joint limits"),
        "{e}"
    );
    // Limits that admit no motion: gravity beyond what the motors can hold.
    let mut spec = ArmSpec::geering();
    spec.gravity_mps2 = [0.0, -9.81];
    let heavy = spec.chain::<2>().unwrap();
    let e = phase::solve(&heavy, &line, &one_pass(200))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no speed is feasible") && e.contains("holding the pose"),
        "{e}"
    );
}

/// The reachability fallback on a path where no switching point can be placed (the
/// global search's 11-point optimum to (0.76, -2 pi); docs/results.md, known gaps): T agrees with
/// the switching-point solution that grid 150 still finds, and the fallback's torques,
/// replayed open loop in the reference integrator, land on the goal at rest.
#[test]
fn the_reachability_fallback_times_a_path_without_switching_points_and_replays() {
    use toparm::sim::{self, reference::Reference, State};
    let chain = arm();
    let path = BSpline::new(vec![
        [0.0, 0.0],
        [0.10775078631112613, -0.3538243815238348],
        [0.2930512177469299, -0.9548890506329719],
        [0.4574287758247866, -1.5639960869749174],
        [0.5328692755352753, -2.0768763058354276],
        [0.5215874694055758, -2.545018592141524],
        [0.42676215960719294, -3.022630696901076],
        [0.25442119818113806, -3.6228127188884764],
        [0.22058168805353018, -4.460737118685423],
        [0.4950658384294808, -5.416465080796584],
        [0.76, -TAU],
    ])
    .unwrap();
    let coarse = phase::solve(&chain, &path, &one_pass(150)).unwrap();
    assert_eq!(coarse.method, phase::Method::SwitchingPoints);
    let s = phase::solve(&chain, &path, &PhaseOptions::default()).unwrap();
    assert_eq!(s.method, phase::Method::Reachability);
    // Measured 0.9914573 (grid 64000) against 0.9913917: 6.6e-5 relative; allowed 2e-4.
    let rel = (s.t_final - coarse.t_final).abs() / coarse.t_final;
    assert!(rel < 2e-4, "{} vs {}", s.t_final, coarse.t_final);
    // Never below the free optimum (type 3, 0.9756 s).
    assert!(s.t_final >= type3(&chain).t_final);
    let sched = s.schedule(&chain, &path, 1e-3).unwrap();
    let r = sim::replay(
        &mut Reference::new(chain.clone()),
        &sched,
        &State::at_rest(&[0.0, 0.0]),
        1e-4,
    )
    .unwrap();
    let goal = State::at_rest(&[0.76, -TAU]);
    // Measured max |x(T) - goal| = 6.0e-4 (1 ms arcs, each the mean torque of 16
    // points); allowed 1e-3, as for the global plans.
    let e = r.final_state.max_abs_diff(&goal);
    println!("fallback replay error {e:.2e}, T {}", s.t_final);
    assert!(e < 1e-3, "replay lands {e} from the goal");
}
