//! The Rapier engine's own behaviour: its convergence in dt, substeps and torque modes,
//! contact counting, the model's gravity and friction, its bodies and bad input. What
//! every engine must do (final states, clearance, torque reporting) is in
//! tests/conformance.rs; the cost of each setting is in benches/replay.rs.
//!
//! Final-state max error against the reference, worst of the four paper examples
//! (measured on the 2-core VM; docs/engines.md):
//!
//! | mode, substeps | dt 1e-3 | dt 1e-4 | dt 1e-5 |
//! |---|---|---|---|
//! | body torques, 1  | 3.1e-2 | 3.2e-3 | 3.2e-4 |
//! | motors, 1        | 4.7e-2 | 5.1e-3 | 5.2e-4 |
//! | body torques, 10 (default) | 3.2e-3 | 3.2e-4 | |
//! | motors, 10       | 5.1e-3 | 5.2e-4 | |

mod common;

use common::capsules_to_circle;
use toparm::base::geometry::Obstacle;
use toparm::base::model::ArmSpec;
use toparm::base::schedule::{Arc, Schedule};
use toparm::plan::indirect::paper;
use toparm::sim::rapier::{RapierEngine, RapierOptions, TorqueMode, DEFAULT_DT};
use toparm::sim::reference::Reference;
use toparm::sim::{replay, Engine, Replay, State};
use toparm::Error;

const UMAX: [f64; 2] = [25.0, 9.0];

fn rest() -> State {
    State::at_rest(&[0.0, 0.0])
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
fn contact_steps_count_the_steps_in_overlap() {
    // (That the overlap is negative and pushes nothing holds for every engine:
    // tests/conformance.rs.) Type 3: link 1 passes over this circle at phi = 0.4.
    let spec = ArmSpec::geering();
    let s = paper::examples()[2].printed_schedule(&UMAX);
    let (r, a) = (0.05, 0.4f64);
    let c = [0.3 * a.cos(), 0.3 * a.sin()];
    let circle = [Obstacle::Circle {
        center_m: c,
        radius_m: r,
    }];
    let (rep, e) = rapier_replay(&spec, &circle, RapierOptions::default(), &s, DEFAULT_DT);
    let in_contact = rep.states[1..]
        .iter()
        .filter(|x| capsules_to_circle(&spec, &x.q, c, r) < 0.0)
        .count();
    assert!(in_contact > 0);
    assert_eq!(e.contact_steps(), in_contact);
    // Far from everything: no contact step.
    let far = [Obstacle::Circle {
        center_m: [5.0, 5.0],
        radius_m: 0.1,
    }];
    let (_, e) = rapier_replay(&spec, &far, RapierOptions::default(), &s, DEFAULT_DT);
    assert_eq!(e.contact_steps(), 0);
}

#[test]
fn polygon_overlap_is_negative() {
    // (Outside a polygon the distance is exact: tests/conformance.rs.) Arm along +x at
    // q = 0, a thin square across link 1: separating it needs 0.01 m + the capsule radius
    // (EPA; measured 0 off).
    let spec = ArmSpec::geering();
    let rad = spec.links[0].radius_m;
    let across = Obstacle::Polygon {
        vertices_m: vec![[0.1, -0.01], [0.2, -0.01], [0.2, 0.01], [0.1, 0.01]],
    };
    let e = RapierEngine::new(&spec, &[across], RapierOptions::default()).unwrap();
    let d = e.clearance().unwrap();
    assert!((d + (0.01 + rad)).abs() < 1e-9, "overlapping: {d}");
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
    // 1 to 6 links build; 0 and 7 are refused.
    for n in [0, 7] {
        let mut arm = spec.clone();
        arm.links = vec![spec.links[1].clone(); n];
        let e = RapierEngine::new(&arm, &[], opts).err().expect("refused");
        assert!(
            matches!(&e, Error::Invalid { field, .. } if field == "links"),
            "{e:?}"
        );
    }
    for n in [1, 3, 6] {
        let mut arm = spec.clone();
        arm.links = vec![spec.links[1].clone(); n];
        let mut e = RapierEngine::new(&arm, &[], opts).unwrap();
        assert!(
            e.step(&[0.0; 2], 1e-3).is_err() || n == 2,
            "{n} links, 2 torques"
        );
    }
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
        e.reset(&State::at_rest(&[0.0])),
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
    // The four paper schedules, each replayed on this thread, and again by engines moved
    // into four threads that replay at once: every state the same to the bit (Rapier
    // steps on one thread and holds no shared state).
    let spec = ArmSpec::geering();
    let obstacles = [Obstacle::Circle {
        center_m: [0.0, -0.9],
        radius_m: 0.1,
    }];
    let schedules: Vec<Schedule> = paper::examples()
        .iter()
        .map(|ex| ex.printed_schedule(&UMAX))
        .collect();
    let run = |mut e: RapierEngine, s: &Schedule| {
        let r = replay(&mut e, s, &rest(), DEFAULT_DT).unwrap();
        format!("{:?} {:?} {:?}", r.states, r.applied, r.clearances)
    };
    let new = || RapierEngine::new(&spec, &obstacles, RapierOptions::default()).unwrap();
    let here: Vec<String> = schedules.iter().map(|s| run(new(), s)).collect();
    let there: Vec<String> = std::thread::scope(|t| {
        let hs: Vec<_> = schedules
            .iter()
            .map(|s| {
                let e = new();
                t.spawn(move || run(e, s))
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (k, (a, b)) in here.iter().zip(&there).enumerate() {
        assert!(a.len() > 1000, "paper example {k}: a replay of many steps");
        assert!(a == b, "paper example {k}: this thread vs four at once");
    }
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
