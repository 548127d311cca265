//! The bang-bang planner against the paper, an independent method, its own
//! certificates, the mirror symmetry and the dynamics identities.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use toparm::base::model::{ArmSpec, Chain};
use toparm::plan::common::structure::{paper_structures, Goal};
use toparm::plan::indirect::{pmp, switching};
use toparm::sim::{self, reference::Reference, State};

fn chain() -> Chain<2> {
    ArmSpec::geering().chain::<2>().unwrap()
}

/// Paper eqs. 4.8 / 4.10 with J5 = 4.96, J6 = 1.35, J7 = 0.815, written out by hand.
fn paper_accel(x: &[f64; 4], u: &[f64; 2]) -> [f64; 2] {
    let (j5, j6, j7) = (4.96, 1.35, 0.815);
    let (s, c) = x[2].sin_cos();
    let d = j7 * j5 - j6 * j6 * c * c;
    let a = u[0] - u[1] + j6 * (x[1] + x[3]).powi(2) * s;
    let b = u[1] - j6 * x[1] * x[1] * s;
    [
        (j7 * a - j6 * c * b) / d,
        ((j5 + j6 * c) * b - (j7 + j6 * c) * a) / d,
    ]
}

#[test]
fn general_chain_equals_the_papers_closed_form() {
    let ch = chain();
    // K holds J5 + ..., J6, J7 of the paper (absolute-angle inertia constants).
    assert!(
        (ch.k[0][0] - 4.96).abs() < 1e-12
            && (ch.k[0][1] - 1.35).abs() < 1e-12
            && (ch.k[1][1] - 0.815).abs() < 1e-12
    );
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut worst = 0.0f64;
    for _ in 0..1000 {
        let x: [f64; 4] = std::array::from_fn(|_| rng.gen_range(-7.0..7.0));
        let u = [rng.gen_range(-25.0..25.0), rng.gen_range(-9.0..9.0)];
        let a = ch.accel(&[x[0], x[2]], &[x[1], x[3]], &u);
        let p = paper_accel(&x, &u);
        worst = worst.max((a[0] - p[0]).abs().max((a[1] - p[1]).abs()));
    }
    println!("max |a - a_paper| = {worst:e}");
    // Measured: 1.6e-13 (accelerations up to ~1e3 rad/s^2 at these rates).
    assert!(worst < 1e-12, "max |a - a_paper| = {worst:e}");
}

#[test]
fn mass_matrix_is_spd_and_inverse_dynamics_inverts_forward() {
    let ch = chain();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..200 {
        let q = [rng.gen_range(-7.0..7.0), rng.gen_range(-7.0..7.0)];
        let qd = [rng.gen_range(-10.0..10.0), rng.gen_range(-10.0..10.0)];
        let u = [rng.gen_range(-25.0..25.0), rng.gen_range(-9.0..9.0)];
        let m = ch.mass_matrix(&q);
        assert_eq!(m[0][1], m[1][0]);
        let det = m[0][0] * m[1][1] - m[0][1] * m[1][0];
        assert!(
            m[0][0] > 0.0 && det > 0.0,
            "M not positive definite at {q:?}"
        );
        // Paper: M = [[J5 + J7 + 2 J6 cos psi, J7 + J6 cos psi], [., J7]].
        let c = q[1].cos();
        assert!(
            (m[0][0] - (4.96 + 0.815 + 2.7 * c)).abs() < 1e-12
                && (m[0][1] - (0.815 + 1.35 * c)).abs() < 1e-12
        );
        let a = ch.accel(&q, &qd, &u);
        let back = ch.inverse(&q, &qd, &a);
        println!(
            "inverse err {:e}",
            (back[0] - u[0]).abs().max((back[1] - u[1]).abs())
        );
        // Measured 7.1e-14 N m.
        assert!(
            (back[0] - u[0]).abs() < 1e-11 && (back[1] - u[1]).abs() < 1e-11,
            "{back:?} vs {u:?}"
        );
    }
}

#[test]
fn energy_is_conserved_without_torque() {
    let ch = chain();
    let mut x = [0.3, 2.0, -1.0, -3.0];
    let e0 = ch.energy(&[x[0], x[2]], &[x[1], x[3]]);
    for _ in 0..2000 {
        x = toparm::base::ode::rk4(&x, 5e-4, |x| toparm::base::model::xdot(&ch, x, &[0.0, 0.0]));
    }
    let e1 = ch.energy(&[x[0], x[2]], &[x[1], x[3]]);
    println!("relative energy drift {:e}", (e1 - e0) / e0);
    // Measured relative drift 3.1e-14 over 1 s (RK4 at 5e-4 s).
    assert!(((e1 - e0) / e0).abs() < 1e-10, "E {e0} -> {e1}");
}

#[test]
fn closed_form_state_jacobian_equals_forward_mode_ad() {
    // Also with gravity and friction, which the paper's arm lacks.
    let text = include_str!("../models/geering_arm.toml")
        .replace("gravity_mps2 = [0.0, 0.0]", "gravity_mps2 = [1.5, -9.81]")
        .replace("viscous_friction_Nms = 0.0", "viscous_friction_Nms = 0.3");
    let spec = ArmSpec::from_toml(&text, Path::new("g.toml")).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for ch in [chain(), spec.chain::<2>().unwrap()] {
        let mut worst = 0.0f64;
        for _ in 0..500 {
            let q = [rng.gen_range(-7.0..7.0), rng.gen_range(-7.0..7.0)];
            let qd = [rng.gen_range(-10.0..10.0), rng.gen_range(-10.0..10.0)];
            let u = [rng.gen_range(-25.0..25.0), rng.gen_range(-9.0..9.0)];
            let (a, dq, dqd) = ch.accel_jacobian(&q, &qd, &u);
            let (b, eq, eqd) = ch.accel_jacobian_ad::<4>(&q, &qd, &u);
            for i in 0..2 {
                worst = worst.max((a[i] - b[i]).abs());
                for j in 0..2 {
                    worst = worst
                        .max((dq[i][j] - eq[i][j]).abs())
                        .max((dqd[i][j] - eqd[i][j]).abs());
                }
            }
        }
        println!("closed form vs AD: {worst:e}");
        // Measured: 1.7e-13 (entries up to ~1e3).
        assert!(worst < 1e-10, "{worst:e}");
    }
}

#[test]
fn ad_state_jacobian_matches_central_differences() {
    let ch = chain();
    let (q, qd, u) = ([0.4, -1.3], [1.5, -2.5], [25.0, -9.0]);
    let (_, dq, dqd) = ch.accel_jacobian_ad::<4>(&q, &qd, &u);
    for j in 0..2 {
        let h = 1e-6;
        let (mut qp, mut qm, mut vp, mut vm) = (q, q, qd, qd);
        qp[j] += h;
        qm[j] -= h;
        vp[j] += h;
        vm[j] -= h;
        let (ap, am) = (ch.accel(&qp, &qd, &u), ch.accel(&qm, &qd, &u));
        let (bp, bm) = (ch.accel(&q, &vp, &u), ch.accel(&q, &vm, &u));
        for i in 0..2 {
            // Central differences are good to ~1e-8 here.
            assert!((dq[i][j] - (ap[i] - am[i]) / (2.0 * h)).abs() < 1e-6);
            assert!((dqd[i][j] - (bp[i] - bm[i]) / (2.0 * h)).abs() < 1e-6);
        }
    }
}

#[test]
fn model_file_errors_name_the_field_and_value() {
    let good = include_str!("../models/geering_arm.toml");
    let p = Path::new("bad.toml");
    let cases = [
        ("length_m = 0.4 ", "length_m = -0.4 ", "links[0].length_m"),
        ("mass_kg = 15.0", "mass_kg = nan", "links[1].mass_kg"),
        (
            "torque_limit_Nm = 9.0",
            "torque_limit_Nm = 0.0",
            "links[1].torque_limit_Nm",
        ),
        (
            "inertia_about_joint_kgm2 = 1.6",
            "inertia_about_joint_kgm2 = 0.1",
            "links[0].inertia_about_joint_kgm2",
        ),
        (
            "inertia_kgm2 = 0.01",
            "inertia_kgm2 = -0.01",
            "links[1].tip_load.inertia_kgm2",
        ),
    ];
    for (from, to, field) in cases {
        assert!(good.contains(from), "{from}");
        let bad = good.replacen(from, to, 1);
        let e = ArmSpec::from_toml(&bad, p).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains(field), "{e}");
    }
    let e = ArmSpec::from_toml(
        &good.replace("mass_kg = 6.0", "mass_kg = 6.0\ncolour = 1"),
        p,
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("colour"), "unknown fields are rejected: {e}");
}

struct Solved {
    kind: u8,
    mirror: bool,
    e: pmp::Extremal,
    paper: toparm::plan::indirect::paper::PaperExample,
}

fn solve_examples() -> Vec<Solved> {
    let ch = chain();
    let opts = pmp::Options::default();
    let mut out = Vec::new();
    for ex in toparm::plan::indirect::paper::examples() {
        let base = paper_structures()[(ex.kind - 1) as usize].1.clone();
        for (mirror, s) in [(false, base.clone()), (true, base.mirror())] {
            if mirror && s == base {
                continue;
            }
            let e = pmp::solve_structure(
                &ch,
                &Goal {
                    phi_b: ex.phi_b,
                    psi_b: ex.psi_b,
                },
                &s,
                &opts,
            )
            .unwrap();
            out.push(Solved {
                kind: ex.kind,
                mirror,
                e,
                paper: ex.clone(),
            });
        }
    }
    out
}

#[test]
fn paper_examples_reproduce_within_printed_precision_and_are_certified() {
    for s in solve_examples() {
        let e = &s.e;
        let c = &e.certificate;
        println!(
            "type {}{}: T = {:.10}, switches {:?}, cert {:?}",
            s.kind,
            if s.mirror { "'" } else { "" },
            e.t_final,
            e.switches,
            c
        );
        assert!(c.optimal, "type {}: certificate fails: {c:?}", s.kind);
        assert!(c.terminal_error < 1e-9);
        // Paper prints T to 1e-3 (1.085, 0.9755, 1.252); ours: 1.0852014, 1.0844591, 0.9756444, 1.2519650.
        assert!(
            (e.t_final - s.paper.t_final).abs() < 1e-3,
            "type {}: T {} vs paper {}",
            s.kind,
            e.t_final,
            s.paper.t_final
        );
        if !s.mirror {
            for (ours, paper) in e
                .switches
                .iter()
                .zip([&s.paper.switches_u1, &s.paper.switches_u2])
            {
                assert_eq!(ours.len(), paper.len());
                for (a, b) in ours.iter().zip(paper.iter()) {
                    // Largest measured gap: type 2's second u1 switch, 1.05478 vs printed 1.056.
                    assert!(
                        (a - b).abs() < 2e-3,
                        "type {}: switch {a} vs paper {b}",
                        s.kind
                    );
                }
            }
        }
        // No gravity, no friction: u1 is the only external torque, so it spends T/2 at each bound.
        let sched = e.schedule(&chain()).unwrap();
        let impulse: f64 = sched
            .arcs()
            .iter()
            .map(|a| a.u[0] * (a.end - a.start))
            .sum();
        assert!(
            impulse.abs() < 1e-8,
            "type {}: integral of u1 = {impulse:e}",
            s.kind
        );
    }
}

#[test]
fn shooting_and_switching_time_optimisation_agree() {
    let ch = chain();
    for s in solve_examples() {
        let (_, sw, t) = pmp::anchor(&s.e.structure).unwrap();
        let b = switching::solve(
            &ch,
            &s.e.rest_goal(),
            &s.e.structure,
            &sw,
            t,
            switching::DEFAULT_DT,
        )
        .unwrap();
        let dt = (b.t_final - s.e.t_final).abs();
        println!(
            "type {}: T shooting {:.13}, switching-time {:.13}, |dT| = {dt:.1e}",
            s.kind, s.e.t_final, b.t_final
        );
        // Measured |dT| <= 6.9e-13 s (type 1; shooting RK6 at 5e-3, switching-time RK4 at 5e-4); the bar is 1e-9 s.
        assert!(dt < 1e-9, "type {}: |dT| = {dt:e}", s.kind);
        assert!(b.terminal_error < 1e-9);
        for (x, y) in
            s.e.switches
                .iter()
                .flatten()
                .zip(b.switches.iter().flatten())
        {
            println!("  switch diff {:e}", (x - y).abs());
            // T is flat along the one-parameter family, so switch times agree less
            // tightly than T: measured <= 2.1e-7 s (type 4's middle u2 switch).
            assert!((x - y).abs() < 1e-6, "type {}: switch {x} vs {y}", s.kind);
        }
    }
}

#[test]
fn mirror_symmetry_holds() {
    let all = solve_examples();
    for s in &all {
        let e = &s.e;
        let t = e.t_final;
        let mirror_s = e.structure.mirror();
        if mirror_s == e.structure {
            // Self-mirrored (types 3 and 4): switches symmetric about T/2. Measured <= 2.2e-13.
            for v in &e.switches {
                for (a, b) in v.iter().zip(v.iter().rev()) {
                    println!("sym {:e}", (a + b - t).abs());
                    assert!(
                        (a + b - t).abs() < 1e-9,
                        "type {}: {a} + {b} != T = {t}",
                        s.kind
                    );
                }
            }
        } else if !s.mirror {
            let twin = all
                .iter()
                .find(|o| o.e.structure == mirror_s)
                .expect("twin solved");
            assert!(
                (twin.e.t_final - t).abs() < 1e-9,
                "type {}: twin T differs",
                s.kind
            );
            for (v, w) in e.switches.iter().zip(&twin.e.switches) {
                for (a, b) in v.iter().zip(w.iter().rev()) {
                    println!(
                        "twin {:e} dT {:e}",
                        (a - (t - b)).abs(),
                        (twin.e.t_final - t).abs()
                    );
                    // Measured <= 8.0e-13 s; twin T differ by 7.3e-13 s.
                    assert!(
                        (a - (t - b)).abs() < 1e-9,
                        "type {}: {a} vs T - {b}",
                        s.kind
                    );
                }
            }
        }
    }
}

#[test]
fn plans_replayed_in_the_reference_integrator_land_on_the_goal() {
    let ch = chain();
    for s in solve_examples() {
        let sched = s.e.schedule(&ch).unwrap();
        let mut eng = Reference::new(ch.clone());
        let r = sim::replay(&mut eng, &sched, &State::at_rest(&[0.0, 0.0]), 1e-4).unwrap();
        let err = r
            .final_state
            .interleaved()
            .iter()
            .zip(s.e.rest_goal().state())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        // The planner integrates with RK6 on a 5e-3 grid; the RK4 replay at 1e-4 lands within
        // 5.2e-11 of the goal (type 1).
        println!("type {}: replay error {err:e}", s.kind);
        assert!(err < 1e-9, "type {}: replay error {err:e}", s.kind);
        assert_eq!(r.torque_violations, 0);
        assert_eq!(r.max_abs_torque, vec![25.0, 9.0]);
    }
}

#[test]
fn a_wrong_costate_guess_is_not_certified() {
    // Propagating the type 3 solution with a perturbed costate: the extremal misses the
    // goal and its certificate must say so.
    let ch = chain();
    let s = paper_structures()[2].1.clone();
    let e = pmp::solve_anchor(&ch, &s, &pmp::Options::default()).unwrap();
    let mut bad = e.clone();
    bad.p0[3] *= 1.01;
    let c = pmp::certify(&ch, &bad);
    assert!(!c.optimal && c.terminal_error > 1e-4, "{c:?}");
}

#[test]
fn the_optimum_map_finds_the_type_1_type_3_crossing_and_shows_where_bang_bang_ends() {
    let ch = chain();
    let m = toparm::plan::indirect::map::run(&ch, &pmp::Options::default(), &|| {}).unwrap();
    let global: Vec<_> = m
        .boundaries
        .iter()
        .filter(|b| b.scope == "global")
        .collect();
    let cross = global
        .iter()
        .find(|b| b.kind == "crossing" && (b.phi_b - 0.76).abs() < 0.05)
        .expect("a crossing boundary near 0.76");
    // Paper: 0.76. Measured: 0.76098 (bracket < 1e-4).
    assert!(
        (cross.phi_b - 0.76).abs() < 5e-3 && cross.bracket <= 1e-4,
        "{cross:?}"
    );
    assert_eq!(
        (cross.below_type.as_str(), cross.above_type.as_str()),
        ("1", "3")
    );
    // Among psi_b = 0 structures, type 2 overtakes type 1 at 0.95574 (paper: 0.98); direct
    // solves bracket it: T1 < T2 at 0.9555, T2 < T1 at 0.9558.
    let b12 = m
        .boundaries
        .iter()
        .find(|b| b.scope == "psi_b=0")
        .expect("a psi_b = 0 boundary");
    assert!(
        b12.kind == "crossing" && (0.9555..0.9558).contains(&b12.phi_b),
        "{b12:?}"
    );
    assert_eq!(
        (b12.below_type.as_str(), b12.above_type.as_str()),
        ("1", "2")
    );
    // Type 3 -> type 4 (paper: 1.76): a structural transition. Type 3 is certified up to
    // ~1.7601, type 4 from ~1.7637; type 3's two middle u1 arcs and type 4's two middle
    // u2 arcs shrink like sqrt(|phi_b - phi*|), and their extrapolated ends meet:
    // measured 1.762477 and 1.762489.
    let b34 = m
        .boundaries
        .iter()
        .find(|b| b.scope == "psi_b=-2pi")
        .expect("a psi_b = -2 pi boundary");
    assert!(
        b34.kind == "transition" && (1.762..1.763).contains(&b34.phi_b),
        "{b34:?}"
    );
    let (x, y) = (
        b34.below_end_extrapolated.unwrap(),
        b34.above_start_extrapolated.unwrap(),
    );
    assert!((x - y).abs() < 1e-4, "{b34:?}");
    assert_eq!(
        (b34.below_type.as_str(), b34.above_type.as_str()),
        ("3", "4")
    );
    // The best is never slower than any certified candidate.
    for i in 0..m.grid.len() {
        if let Some(b) = m.best(i) {
            let tb = m.solutions[b][i].as_ref().unwrap().t_final;
            for f in 0..m.families.len() {
                if let Some(e) = &m.solutions[f][i] {
                    assert!(tb <= e.t_final + 1e-12);
                }
            }
        }
    }
    // Where type 1 is certified it beats the rigid motion (psi held at 0), by a margin
    // that vanishes as phi_b -> 0 (see type_1_degenerates_into_the_rigid_singular_motion).
    let m0 = ch.mass_matrix(&[0.0, 0.0]);
    let t1 = m.families.iter().position(|f| f.kind == "1").unwrap();
    for (i, e) in m.solutions[t1].iter().enumerate() {
        if let Some(e) = e {
            let t_rigid = 2.0 * (m.grid[i] * m0[0][0] / 25.0).sqrt();
            assert!(
                e.t_final < t_rigid,
                "phi_b {}: type 1 {} vs rigid {t_rigid}",
                m.grid[i],
                e.t_final
            );
        }
    }
}

#[test]
fn type_1_degenerates_into_the_rigid_singular_motion_as_phi_b_goes_to_zero() {
    // The rigid motion: psi = 0 held by u2 = (M12/M11) u1 (6.39 N m, inside the 9 N m
    // bound, so u2 is on a singular arc), u1 = +-25 N m switching at T/2.
    let ch = chain();
    let opts = pmp::Options::default();
    let s = paper_structures()[0].1.clone();
    let m0 = ch.mass_matrix(&[0.0, 0.0]);
    let r = m0[0][1] / m0[0][0];
    let mut ratios = Vec::new();
    for phi in [0.2, 0.1, 0.05] {
        let e = pmp::solve_structure(&ch, &Goal::new(phi, 0.0).unwrap(), &s, &opts).unwrap();
        assert!(e.certificate.optimal);
        let t_rigid = toparm::plan::indirect::rigid::time(&ch, phi).unwrap();
        // u1 saturates first: a = 25 / M11 (u2 = 25 M21/M11 = 6.39 N m < 9).
        assert!((t_rigid - 2.0 * (phi * m0[0][0] / 25.0).sqrt()).abs() < 1e-15);
        let sched = toparm::plan::indirect::rigid::schedule(&ch, phi)
            .unwrap()
            .unwrap();
        assert!((sched.arcs()[0].u[1] - 25.0 * r).abs() < 1e-12);
        let rep = sim::replay(
            &mut Reference::new(ch.clone()),
            &sched,
            &State::at_rest(&[0.0, 0.0]),
            1e-4,
        )
        .unwrap();
        let err = rep
            .final_state
            .interleaved()
            .iter()
            .zip([phi, 0.0, 0.0, 0.0])
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        println!("rigid replay error {err:e}");
        // psi stays exactly 0 and phi'' is piecewise constant, so RK4 is exact up to
        // round-off.
        assert!(err < 1e-12, "rigid motion misses the goal by {err:e}");
        let sm = e.samples(&ch);
        let h1 = sm.iter().map(|x| x.h[0].abs()).fold(0.0, f64::max);
        let h2 = sm.iter().map(|x| x.h[1].abs()).fold(0.0, f64::max);
        ratios.push(h2 / h1);
        let gain = (t_rigid - e.t_final) / e.t_final;
        println!(
            "phi_b {phi}: T1 {:.6} rigid {t_rigid:.6} gain {gain:.2e} max|h2|/max|h1| {:.3e}",
            e.t_final,
            h2 / h1
        );
        // Measured gains 3.63e-3 (0.2), 9.28e-4 (0.1), 2.34e-4 (0.05): gain / phi_b^2 =
        // 0.091, 0.093, 0.094.
        assert!(
            (0.08..0.11).contains(&(gain / (phi * phi))),
            "gain {gain:e}"
        );
    }
    // max|h2| / max|h1| ~ phi_b^2 (measured 0.228, 0.0600, 0.0152): h2 vanishes relative
    // to h1, the bang-bang u2 tends to the singular arc, and shooting loses its
    // structure below phi_b ~ 0.035 (a 0.5% change of p(0) flips it).
    for w in ratios.windows(2) {
        assert!((3.5..4.5).contains(&(w[0] / w[1])), "ratios {ratios:?}");
    }
}

#[test]
fn a_plan_through_a_joint_limit_is_not_certified() {
    // psi limited to [-6, 6] rad: type 3 must turn joint 2 to -2 pi = -6.283 rad.
    let text = include_str!("../models/geering_arm.toml").replace(
        "position_limits_rad = [-7.0, 7.0]",
        "position_limits_rad = [-6.0, 6.0]",
    );
    let ch = ArmSpec::from_toml(&text, Path::new("limited.toml"))
        .unwrap()
        .chain::<2>()
        .unwrap();
    let s = paper_structures()[2].1.clone();
    let e = pmp::solve_anchor(&ch, &s, &pmp::Options::default()).unwrap();
    assert!(
        e.certificate.consistent && e.certificate.joint_limit_violations > 0,
        "{:?}",
        e.certificate
    );
    assert!(!e.certificate.optimal);
    // With the shipped limits ([-7, 7]) the same plan is certified.
    let e = pmp::solve_anchor(&chain(), &s, &pmp::Options::default()).unwrap();
    assert_eq!(e.certificate.joint_limit_violations, 0);
    assert!(e.certificate.optimal);
}
