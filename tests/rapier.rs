//! The Rapier engine against the reference: accuracy, convergence, colliders, torques, bad input.
//!
//! Measured on this machine (2 cores), final-state max abs error against the reference
//! (RK4, dt 1e-4, exact to ~1e-13), max over the four paper examples (type 1 / 2 / 3 / 4):
//!
//! | mode, substeps | dt 1e-3 | dt 1e-4 | dt 1e-5 |
//! |---|---|---|---|
//! | body torques, 1  | 3.1e-2 | 3.2e-3 | 3.2e-4 (7.4e-5 / 1.5e-4 / 3.2e-4 / 2.1e-4) |
//! | motors, 1        | 4.7e-2 | 5.1e-3 | 5.2e-4 (1.7e-5 / 3.6e-5 / 1.3e-4 / 5.2e-4) |
//! | body torques, 10 (default) | 3.2e-3 | 3.2e-4 | |
//! | motors, 10       | 5.1e-3 | 5.2e-4 | |
//!
//! n substeps at dt give the error of 1 substep at dt / n. Cost (type 4, release, no
//! obstacle / one obstacle): 2.4 / 2.7 us per replay step with 1 substep, 8.5 / 8.9 us with
//! 10 (about 1.5 + 0.7 n us): the default (10 substeps at dt 1e-4) is about 3x cheaper than
//! 1 substep at 1e-5 for the same error. Re-measure with
//! `cargo test --release --test rapier -- --ignored --nocapture`.

use toparm::base::geometry::Obstacle;
use toparm::base::model::ArmSpec;
use toparm::base::schedule::{Arc, Schedule};
use toparm::plan::paper;
use toparm::sim::rapier::{RapierEngine, RapierOptions, TorqueMode, DEFAULT_DT};
use toparm::sim::reference::Reference;
use toparm::sim::{replay, Engine, Replay, State};
use toparm::Error;

const UMAX: [f64; 2] = [25.0, 9.0];

fn rest() -> State {
    State::rest(&[0.0, 0.0])
}

fn reference_replay(spec: &ArmSpec, schedule: &Schedule) -> Replay {
    let mut r = Reference::new(spec.chain::<2>().unwrap());
    replay(&mut r, schedule, &rest(), 1e-4).unwrap()
}

fn rapier_replay(
    spec: &ArmSpec,
    obstacles: &[Obstacle],
    opts: RapierOptions,
    schedule: &Schedule,
    dt: f64,
) -> (Replay, RapierEngine) {
    let mut e = RapierEngine::new(spec, obstacles, opts).unwrap();
    let rep = replay(&mut e, schedule, &rest(), dt).unwrap();
    (rep, e)
}

/// Final-state error of each paper example against the reference.
fn paper_errors(opts: RapierOptions, dt: f64) -> Vec<f64> {
    let spec = ArmSpec::geering();
    paper::examples()
        .iter()
        .map(|ex| {
            let s = ex.printed_schedule(&UMAX);
            let truth = reference_replay(&spec, &s).final_state;
            rapier_replay(&spec, &[], opts, &s, dt)
                .0
                .final_state
                .max_abs_diff(&truth)
        })
        .collect()
}

fn sci(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.2e}"))
        .collect::<Vec<_>>()
        .join(" / ")
}

/// Distance from point p to segment ab (m).
fn point_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let t = (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)).clamp(0.0, 1.0);
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Hand-computed signed distance between the arm's capsules at `q` and a circle (m).
fn capsules_to_circle(spec: &ArmSpec, q: &[f64], center: [f64; 2], radius: f64) -> f64 {
    let pts = spec.chain::<2>().unwrap().joint_positions(&[q[0], q[1]]);
    (0..2)
        .map(|i| point_segment(center, pts[i], pts[i + 1]) - spec.links[i].radius_m - radius)
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn paper_examples_match_the_reference_at_the_default_dt() {
    let errs = paper_errors(RapierOptions::default(), DEFAULT_DT);
    // Required 1e-3; measured 7.4e-5, 1.5e-4, 3.2e-4, 2.1e-4 (types 1-4).
    for (k, e) in errs.iter().enumerate() {
        assert!(
            *e < 1e-3,
            "type {}: final-state error {e:.3e} (all: {})",
            k + 1,
            sci(&errs)
        );
    }
}

#[test]
fn the_default_torque_mode_has_the_smaller_worst_case_error() {
    let worst = |mode| {
        let opts = RapierOptions {
            torque_mode: mode,
            ..RapierOptions::default()
        };
        paper_errors(opts, DEFAULT_DT)
            .into_iter()
            .fold(0.0, f64::max)
    };
    let (body, motors) = (worst(TorqueMode::BodyTorques), worst(TorqueMode::Motors));
    // Measured: body torques 3.17e-4, motors 5.16e-4.
    assert_eq!(
        RapierOptions::default().torque_mode,
        TorqueMode::BodyTorques
    );
    assert!(
        body < motors,
        "body torques {body:.3e}, motors {motors:.3e}"
    );
    // Motors must stay usable too: required 1e-3, measured 5.16e-4.
    assert!(motors < 1e-3, "motors {motors:.3e}");
}

#[test]
fn error_is_first_order_in_dt() {
    let spec = ArmSpec::geering();
    let ex = &paper::examples()[2];
    let s = ex.printed_schedule(&UMAX);
    let truth = reference_replay(&spec, &s).final_state;
    for opts in [
        RapierOptions::default(),
        RapierOptions {
            substeps: 1,
            torque_mode: TorqueMode::BodyTorques,
        },
        RapierOptions {
            substeps: 1,
            torque_mode: TorqueMode::Motors,
        },
    ] {
        let err = |dt| {
            rapier_replay(&spec, &[], opts, &s, dt)
                .0
                .final_state
                .max_abs_diff(&truth)
        };
        let (coarse, fine) = (err(1e-3), err(1e-4));
        // At least 8x per 10x; measured 9.97 (default), 9.90 (body torques, 1 substep),
        // 9.99 (motors, 1 substep).
        assert!(
            coarse / fine >= 8.0,
            "{opts:?}: error {coarse:.3e} at 1e-3, {fine:.3e} at 1e-4"
        );
    }
}

#[test]
fn link_colliders_do_not_change_the_dynamics() {
    let spec = ArmSpec::geering();
    let s = paper::examples()[3].printed_schedule(&UMAX);
    let far = [
        Obstacle::Circle {
            center_m: [5.0, 5.0],
            radius_m: 0.1,
        },
        Obstacle::Polygon {
            vertices_m: vec![[-5.0, -5.0], [-4.0, -5.0], [-4.0, -4.0]],
        },
    ];
    for mode in [TorqueMode::BodyTorques, TorqueMode::Motors] {
        let opts = RapierOptions {
            torque_mode: mode,
            ..RapierOptions::default()
        };
        let (bare, _) = rapier_replay(&spec, &[], opts, &s, DEFAULT_DT);
        let (with, e) = rapier_replay(&spec, &far, opts, &s, DEFAULT_DT);
        // Measured: bit-identical.
        assert_eq!(bare.final_state, with.final_state, "{mode:?}");
        assert!(bare.min_clearance.is_none());
        assert!(with.min_clearance.unwrap() > 4.0);
        assert_eq!(e.contact_steps(), 0);
    }
}

#[test]
fn a_circle_the_arm_sweeps_through_shows_contact_and_does_not_push() {
    let spec = ArmSpec::geering();
    // Type 3: phi goes 0 -> 0.76, so link 1 passes over this circle at phi = 0.4.
    let s = paper::examples()[2].printed_schedule(&UMAX);
    let (r, a) = (0.05, 0.4f64);
    let circle = [Obstacle::Circle {
        center_m: [0.3 * a.cos(), 0.3 * a.sin()],
        radius_m: r,
    }];
    let (bare, _) = rapier_replay(&spec, &[], RapierOptions::default(), &s, DEFAULT_DT);
    let (rep, e) = rapier_replay(&spec, &circle, RapierOptions::default(), &s, DEFAULT_DT);
    let min = rep.min_clearance.unwrap();
    assert!(
        min < 0.0 && e.contact_steps() > 0,
        "min clearance {min}, contact steps {}",
        e.contact_steps()
    );
    // Every step's clearance by hand from the states: same minimum (measured 0 off) and
    // the same number of steps in contact.
    let by_hand: Vec<f64> = rep
        .states
        .iter()
        .map(|x| capsules_to_circle(&spec, &x.q, circle_center(&circle), r))
        .collect();
    let hand_min = by_hand.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(
        (min - hand_min).abs() < 1e-9,
        "min clearance {min}, by hand {hand_min}"
    );
    assert_eq!(
        e.contact_steps(),
        by_hand[1..].iter().filter(|&&d| d < 0.0).count()
    );
    // The deepest overlap is the link's axis through the centre, -(r + capsule radius),
    // missed only by the step sampling (measured 7.6e-6 off at dt 1e-4).
    let deepest = -(r + spec.links[0].radius_m);
    assert!(
        (min - deepest).abs() < 5e-5,
        "min clearance {min}, expected {deepest}"
    );
    // Overlap pushes nothing: measured bit-identical to the run without the circle.
    assert_eq!(rep.final_state, bare.final_state);
}

fn circle_center(o: &[Obstacle]) -> [f64; 2] {
    match &o[0] {
        Obstacle::Circle { center_m, .. } => *center_m,
        Obstacle::Polygon { .. } => unreachable!(),
    }
}

#[test]
fn a_far_circle_gives_the_hand_computed_clearance() {
    let spec = ArmSpec::geering();
    let s = paper::examples()[0].printed_schedule(&UMAX);
    let (c, r) = ([1.0, -0.9], 0.2);
    let circle = [Obstacle::Circle {
        center_m: c,
        radius_m: r,
    }];
    let (rep, mut e) = rapier_replay(&spec, &circle, RapierOptions::default(), &s, DEFAULT_DT);
    let by_hand = rep
        .states
        .iter()
        .map(|x| capsules_to_circle(&spec, &x.q, c, r))
        .fold(f64::INFINITY, f64::min);
    let min = rep.min_clearance.unwrap();
    // Measured 0 off (min over the replay) and 2.2e-16 (at the reset state below); 1e-13
    // leaves a few hundred ulps for another libm's rounding.
    assert!(
        min > 0.0 && (min - by_hand).abs() < 1e-13,
        "min clearance {min}, by hand {by_hand}"
    );
    assert_eq!(e.contact_steps(), 0);
    // At a reset state too.
    let q = [0.3, -1.1];
    e.reset(&State::rest(&q)).unwrap();
    let want = capsules_to_circle(&spec, &q, c, r);
    let got = e.clearance().unwrap();
    assert!(
        (got - want).abs() < 1e-13,
        "clearance {got}, by hand {want}"
    );
}

#[test]
fn polygon_clearance_is_signed() {
    let spec = ArmSpec::geering();
    let rad = spec.links[0].radius_m;
    // Arm along +x at q = 0. A square 0.5 m above link 1, and a thin one across it.
    let above = Obstacle::Polygon {
        vertices_m: vec![[0.2, 0.5], [0.4, 0.5], [0.4, 0.7], [0.2, 0.7]],
    };
    let across = Obstacle::Polygon {
        vertices_m: vec![[0.1, -0.01], [0.2, -0.01], [0.2, 0.01], [0.1, 0.01]],
    };
    let mut e = RapierEngine::new(&spec, &[above], RapierOptions::default()).unwrap();
    let d = e.clearance().unwrap();
    // GJK on a capsule and a polygon: measured 1.1e-12 off.
    assert!((d - (0.5 - rad)).abs() < 1e-9, "separated: {d}");
    let q = [0.1, -0.4];
    e.reset(&State::rest(&q)).unwrap();
    // By hand: the arm's segments do not cross the square's edges, so each segment-edge
    // distance is the smallest of the four endpoint-to-segment distances.
    let pts = spec.chain::<2>().unwrap().joint_positions(&q);
    let sq = [[0.2, 0.5], [0.4, 0.5], [0.4, 0.7], [0.2, 0.7]];
    let mut want = f64::INFINITY;
    for i in 0..2 {
        for k in 0..4 {
            let (a, b) = (pts[i], pts[i + 1]);
            let (c, d) = (sq[k], sq[(k + 1) % 4]);
            let dist = point_segment(a, c, d)
                .min(point_segment(b, c, d))
                .min(point_segment(c, a, b))
                .min(point_segment(d, a, b));
            want = want.min(dist - spec.links[i].radius_m);
        }
    }
    let d = e.clearance().unwrap();
    // Measured 6.0e-12 off.
    assert!((d - want).abs() < 1e-9, "rotated: {d}, by hand {want}");
    let e = RapierEngine::new(&spec, &[across], RapierOptions::default()).unwrap();
    let d = e.clearance().unwrap();
    // Separating the thin square needs 0.01 + the capsule radius (EPA; measured 0 off).
    assert!((d + (0.01 + rad)).abs() < 1e-9, "overlapping: {d}");
}

#[test]
fn torques_are_reported_as_applied() {
    let spec = ArmSpec::geering();
    let s = paper::examples()[1].printed_schedule(&UMAX);
    let (rep, _) = rapier_replay(&spec, &[], RapierOptions::default(), &s, DEFAULT_DT);
    assert_eq!(rep.max_abs_torque, vec![25.0, 9.0]);
    assert_eq!(rep.torque_violations, 0);
    // A request above the model's limits is applied and reported as it is, so the replay
    // loop's check against the limits sees it.
    for mode in [TorqueMode::BodyTorques, TorqueMode::Motors] {
        let mut e = RapierEngine::new(
            &spec,
            &[],
            RapierOptions {
                torque_mode: mode,
                ..RapierOptions::default()
            },
        )
        .unwrap();
        let u = [30.0, -12.0];
        let r = e.step(&u, 1e-4).unwrap();
        assert_eq!(r.applied, u.to_vec());
        assert!(r
            .applied
            .iter()
            .zip(spec.torque_limits())
            .all(|(a, m)| a.abs() > m));
    }
}

#[test]
fn one_step_from_rest_gives_the_model_acceleration() {
    let spec = ArmSpec::geering();
    let chain = spec.chain::<2>().unwrap();
    let q = [0.3, 0.5];
    let u = [30.0, -9.0];
    let acc = chain.accel(&q, &[0.0, 0.0], &u);
    for mode in [TorqueMode::BodyTorques, TorqueMode::Motors] {
        let mut e = RapierEngine::new(
            &spec,
            &[],
            RapierOptions {
                substeps: 1,
                torque_mode: mode,
            },
        )
        .unwrap();
        e.reset(&State::rest(&q)).unwrap();
        let dt = 1e-6;
        e.step(&u, dt).unwrap();
        let qd = e.state().qd;
        for i in 0..2 {
            let rel = (qd[i] / dt - acc[i]).abs() / acc[i].abs();
            // At rest there are no Coriolis terms: exact up to round-off (measured 2.2e-16).
            assert!(
                rel < 1e-12,
                "{mode:?} joint {i}: {} vs {}",
                qd[i] / dt,
                acc[i]
            );
        }
    }
}

#[test]
fn gravity_and_friction_come_from_the_model() {
    let mut spec = ArmSpec::geering();
    spec.gravity_mps2 = [1.5, -9.81];
    spec.links[0].viscous_friction_nms = 0.8;
    spec.links[1].viscous_friction_nms = 0.3;
    spec.validate("test").unwrap();
    let s = paper::examples()[0].printed_schedule(&UMAX);
    let truth = reference_replay(&spec, &s).final_state;
    let plain = reference_replay(&ArmSpec::geering(), &s).final_state;
    let (rep, _) = rapier_replay(&spec, &[], RapierOptions::default(), &s, DEFAULT_DT);
    let err = rep.final_state.max_abs_diff(&truth);
    // Measured 2.6e-5; the changed model moves the final state by 3.5 (so it really acts).
    assert!(err < 2e-4, "error {err:.3e}");
    assert!(plain.max_abs_diff(&truth) > 0.1);
}

#[test]
fn bodies_follow_the_joint_coordinates() {
    let spec = ArmSpec::geering();
    let chain = spec.chain::<2>().unwrap();
    let s = paper::examples()[3].printed_schedule(&UMAX);
    let (rep, mut e) = rapier_replay(&spec, &[], RapierOptions::default(), &s, DEFAULT_DT);
    let check = |e: &RapierEngine, q: &[f64]| {
        let pts = chain.joint_positions(&[q[0], q[1]]);
        let abs = [q[0], q[0] + q[1]];
        for (i, (p, th)) in e.link_poses().iter().enumerate() {
            let d = (p[0] - pts[i][0]).abs().max((p[1] - pts[i][1]).abs());
            let da = ((th - abs[i] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI)
                .abs();
            // Measured 0 off (positions and angles).
            assert!(
                d < 1e-12 && da < 1e-12,
                "link {i}: position off by {d}, angle by {da}"
            );
        }
    };
    check(&e, &rep.final_state.q);
    // psi ends at -2 pi: the joint coordinate is not wrapped.
    assert!(rep.final_state.q[1] < -6.0, "{:?}", rep.final_state);
    let x = State {
        q: vec![-0.7, 2.9],
        qd: vec![1.25, -3.5],
    };
    e.reset(&x).unwrap();
    assert_eq!(e.state(), x, "reset is exact");
    check(&e, &x.q);
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let spec = ArmSpec::geering();
    let opts = RapierOptions::default();
    let mut three = spec.clone();
    three.links.push(spec.links[1].clone());
    assert!(matches!(
        RapierEngine::new(&three, &[], opts),
        Err(Error::Invalid { .. })
    ));
    let mut one = spec.clone();
    one.links.pop();
    assert!(matches!(
        RapierEngine::new(&one, &[], opts),
        Err(Error::Invalid { .. })
    ));
    let mut heavy = spec.clone();
    heavy.links[0].mass_kg = -1.0;
    assert!(matches!(
        RapierEngine::new(&heavy, &[], opts),
        Err(Error::Invalid { .. })
    ));
    assert!(matches!(
        RapierEngine::new(
            &spec,
            &[],
            RapierOptions {
                substeps: 0,
                ..opts
            }
        ),
        Err(Error::Invalid { .. })
    ));
    let clockwise = Obstacle::Polygon {
        vertices_m: vec![[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]],
    };
    assert!(matches!(
        RapierEngine::new(&spec, &[clockwise], opts),
        Err(Error::Invalid { .. })
    ));

    let mut e = RapierEngine::new(&spec, &[], opts).unwrap();
    let nan_state = State {
        q: vec![0.0, f64::NAN],
        qd: vec![0.0, 0.0],
    };
    assert!(matches!(e.reset(&nan_state), Err(Error::Engine { .. })));
    assert!(matches!(
        e.reset(&State::rest(&[0.0])),
        Err(Error::Engine { .. })
    ));
    assert!(matches!(
        e.step(&[f64::NAN, 0.0], 1e-4),
        Err(Error::Engine { .. })
    ));
    assert!(matches!(e.step(&[1.0], 1e-4), Err(Error::Engine { .. })));
    assert!(matches!(
        e.step(&[1.0, 0.0], 0.0),
        Err(Error::Engine { .. })
    ));
    assert!(matches!(
        e.step(&[1.0, 0.0], f64::NAN),
        Err(Error::Engine { .. })
    ));
    // Through the replay loop.
    let s = Schedule::new(
        vec![Arc {
            start: 0.0,
            end: 0.01,
            u: vec![25.0, 9.0],
        }],
        &UMAX,
    )
    .unwrap();
    assert!(replay(&mut e, &s, &nan_state, DEFAULT_DT).is_err());
    let inf_rate = State {
        q: vec![0.0, 0.0],
        qd: vec![f64::INFINITY, 0.0],
    };
    assert!(replay(&mut e, &s, &inf_rate, DEFAULT_DT).is_err());
    // The engine is still usable afterwards.
    let ok = replay(&mut e, &s, &rest(), DEFAULT_DT).unwrap();
    assert!(ok.final_state.q[0] > 0.0);
}

#[test]
fn the_engine_can_move_between_threads() {
    fn send<T: Send>(_: &T) {}
    send(&RapierEngine::new(&ArmSpec::geering(), &[], RapierOptions::default()).unwrap());
}

/// The default's claim: 10 substeps at dt = 1e-4 are as accurate as 1 substep at 1e-5
/// (and cost a third as much; see benches/replay.rs). Worst of the four paper examples.
#[test]
fn ten_substeps_are_as_accurate_as_a_tenth_of_the_step() {
    let worst = |substeps, dt| {
        let opts = RapierOptions {
            substeps,
            ..RapierOptions::default()
        };
        paper_errors(opts, dt).into_iter().fold(0.0, f64::max)
    };
    let (sub, fine) = (worst(10, 1e-4), worst(1, 1e-5));
    // Measured 3.167e-4 and 3.168e-4 (ratio 0.9997); 1 % allowed.
    assert!(
        (sub / fine - 1.0).abs() < 1e-2,
        "10 substeps at 1e-4: {sub:.3e}, 1 substep at 1e-5: {fine:.3e}"
    );
}
