//! The MuJoCo engine against the analytic model, the paper's schedules, bad input,
//! obstacles and torque limits. These run the real libmujoco 2.2.2. Every tolerance
//! comes from a measured error (written next to it) with margin.
#![cfg(feature = "mujoco")]

mod common;

use common::{capsules_to_polygon, Scratch};
use std::path::{Path, PathBuf};
use toparm::base::geometry::Obstacle;
use toparm::base::model::{ArmSpec, Chain};
use toparm::base::schedule::{Arc, Schedule};
use toparm::sim::mujoco::{Integrator, MujocoEngine};
use toparm::sim::{self, reference::Reference, Engine, State};
use toparm::Error;

fn xml() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/geering_arm.xml")
}

fn spec() -> ArmSpec {
    ArmSpec::geering()
}

fn chain() -> Chain<2> {
    spec().chain::<2>().unwrap()
}

fn engine(obstacles: &[Obstacle], integrator: Integrator) -> MujocoEngine {
    MujocoEngine::new(&spec(), &xml(), obstacles, integrator).unwrap()
}

/// A file `name` holding `text` in a fresh scratch folder, removed when the returned
/// folder is dropped.
fn temp_file(name: &str, text: &str) -> (Scratch, PathBuf) {
    let dir = Scratch::new("mujoco");
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    (dir, p)
}

fn shipped_xml_text() -> String {
    std::fs::read_to_string(xml()).unwrap()
}

#[test]
fn library_version_matches_the_headers_and_the_shipped_mjcf_matches_the_toml() {
    let v = toparm::sim::mujoco_ffi::version().unwrap();
    println!("libmujoco version {v}");
    assert_eq!(v as u32, toparm::sim::mujoco_ffi::sys::mjVERSION_HEADER);
    // The checks of MujocoEngine::new (counts, axes, ctrlrange, damping, capsules, M(q)).
    let e = MujocoEngine::new(&spec(), &xml(), &[], Integrator::Rk4).unwrap();
    assert_eq!(e.torque_limits(), [25.0, 9.0]);
    assert_eq!(e.name(), "mujoco");
}

// ---------------------------------------------------------------- (a), (b) dynamics

// mj_fullM and qacc against the model: tests/conformance.rs, on the 2-, 3- and 6-link
// arms.

// ---------------------------------------------------------------- (c) paper schedules

/// Worst final-state difference between MuJoCo and the reference at the same step over
/// the four paper schedules.
fn paper_replays(integrator: Integrator, dt: f64) -> f64 {
    let mut worst = 0.0f64;
    for ex in toparm::plan::indirect::paper::examples() {
        let s = ex.printed_schedule(&[25.0, 9.0]);
        let x0 = State::at_rest(&[0.0, 0.0]);
        let r = sim::replay(&mut Reference::new(chain()), &s, &x0, dt).unwrap();
        let m = sim::replay(&mut engine(&[], integrator), &s, &x0, dt).unwrap();
        worst = worst.max(m.final_state.max_abs_diff(&r.final_state));
    }
    worst
}

/// MuJoCo's RK4 takes the same steps as the reference's, cut at the same switches (its
/// accuracy against the converged reference is in tests/conformance.rs).
#[test]
fn rk4_reproduces_the_reference_on_the_papers_schedules() {
    let worst = paper_replays(Integrator::Rk4, 1e-3);
    // Measured: 2.1e-14 (type 4).
    assert!(worst <= 1e-11, "{worst:e}");
}

#[test]
fn euler_is_first_order_on_the_papers_schedules() {
    // First order: the error falls by ~10 when dt does.
    let s = toparm::plan::indirect::paper::examples()[2].printed_schedule(&[25.0, 9.0]);
    let x0 = State::at_rest(&[0.0, 0.0]);
    let r = sim::replay(&mut Reference::new(chain()), &s, &x0, 1e-4).unwrap();
    let e3 = sim::replay(&mut engine(&[], Integrator::Euler), &s, &x0, 1e-3)
        .unwrap()
        .final_state
        .max_abs_diff(&r.final_state);
    let e4 = sim::replay(&mut engine(&[], Integrator::Euler), &s, &x0, 1e-4)
        .unwrap()
        .final_state
        .max_abs_diff(&r.final_state);
    println!(
        "MuJoCo Euler, paper type 3: error {e3:.3e} at dt 1e-3, {e4:.3e} at dt 1e-4, ratio {:.2}",
        e3 / e4
    );
    // Measured: ratio 10.
    assert!((8.0..12.0).contains(&(e3 / e4)), "{e3:e} / {e4:e}");
}

// ---------------------------------------------------------------- (d) bad input

fn expect_err<T>(r: toparm::Result<T>) -> Error {
    match r {
        Ok(_) => panic!("expected an error"),
        Err(e) => e,
    }
}

#[test]
fn missing_xml_is_an_io_error_naming_the_file() {
    let p = Path::new("/nonexistent/dir/no_such_arm.xml");
    let e = expect_err(MujocoEngine::new(&spec(), p, &[], Integrator::Rk4));
    println!("{e}");
    assert!(matches!(&e, Error::Io { path, .. } if path == p), "{e:?}");
    assert!(e.to_string().contains("no_such_arm.xml"));
}

/// The error the engine gives for the shipped MJCF with `from` replaced by `to`, written
/// as `file`, and that file's path (its folder is gone by then).
fn edited_xml_error(file: &str, from: &str, to: &str) -> (Error, PathBuf) {
    let text = shipped_xml_text().replace(from, to);
    assert_ne!(
        text,
        shipped_xml_text(),
        "{from:?} is not in the shipped file"
    );
    let (_dir, p) = temp_file(file, &text);
    let e = expect_err(MujocoEngine::new(&spec(), &p, &[], Integrator::Rk4));
    println!("{e}");
    (e, p)
}

/// An `Error::Invalid`'s context, field, value and reason.
fn invalid(e: &Error) -> [&str; 4] {
    match e {
        Error::Invalid {
            context,
            field,
            value,
            reason,
        } => [context, field, value, reason],
        _ => panic!("{e:?}"),
    }
}

#[test]
fn malformed_xml_gives_mujocos_message_and_the_file_name() {
    let (e, p) = edited_xml_error("malformed_arm.xml", "</worldbody>", "</worldbod>");
    let Error::Parse { path, message } = &e else {
        panic!("{e:?}")
    };
    assert_eq!(path, &p);
    assert!(
        message.contains("XML parse error"),
        "MuJoCo's own message: {message}"
    );
    assert!(e.to_string().contains("malformed_arm.xml"));

    // A schema error (unknown attribute) comes from MuJoCo's MJCF reader, with its line.
    let (e, _) = edited_xml_error(
        "schema_error_arm.xml",
        r#"<joint name="psi"/>"#,
        r#"<joint name="psi" stiffnes="3"/>"#,
    );
    assert!(
        matches!(&e, Error::Parse { message, .. } if message.contains("stiffnes")),
        "{e:?}"
    );
    assert!(e.to_string().contains("schema_error_arm.xml"));
}

#[test]
fn ctrlrange_that_differs_from_the_torque_limit_is_refused() {
    let (e, _) = edited_xml_error(
        "wrong_ctrlrange_arm.xml",
        r#"ctrlrange="-9 9""#,
        r#"ctrlrange="-8 8""#,
    );
    let [context, field, value, reason] = invalid(&e);
    assert!(context.contains("wrong_ctrlrange_arm.xml"));
    assert!(
        field.contains("u2") && field.contains("ctrlrange"),
        "{field}"
    );
    assert_eq!(value, "-8 8");
    assert!(reason.contains("torque_limit_Nm = 9"), "{reason}");

    let (e, _) = edited_xml_error(
        "unlimited_ctrl_arm.xml",
        r#"<motor gear="1" ctrllimited="true"/>"#,
        r#"<motor gear="1" ctrllimited="false"/>"#,
    );
    assert_eq!(invalid(&e)[2], "unlimited");
}

#[test]
fn wrong_joint_count_is_refused() {
    let hand = r#"<body name="hand" pos="0.25 0 0">"#;
    let third = format!("{hand}\n          <joint name=\"wrist\"/>");
    let (e, _) = edited_xml_error("three_joints_arm.xml", hand, &third);
    let [context, field, value, _] = invalid(&e);
    assert!(context.contains("three_joints_arm.xml"));
    assert_eq!((field, value), ("nq", "3"));
}

#[test]
fn inertia_that_differs_from_the_toml_is_refused() {
    let (e, _) = edited_xml_error("wrong_mass_arm.xml", r#"mass="15""#, r#"mass="14""#);
    assert!(invalid(&e)[1].contains("mass matrix"), "{e:?}");
}

#[test]
fn integrator_names_parse_and_unknown_ones_are_refused() {
    assert_eq!("rk4".parse::<Integrator>().unwrap(), Integrator::Rk4);
    assert_eq!("Euler".parse::<Integrator>().unwrap(), Integrator::Euler);
    assert_eq!(
        "implicit".parse::<Integrator>().unwrap(),
        Integrator::Implicit
    );
    let e = "rk45".parse::<Integrator>().unwrap_err();
    println!("{e}");
    assert!(e.to_string().contains("rk4, euler, implicit"));
}

#[test]
fn a_mujoco_runtime_error_is_an_error_not_an_exit() {
    // nstack 76 fits RK4 (the compiler's own check passes) but not the implicit integrator:
    // 2.2.2 calls mju_error("Stack overflow") inside mj_step, whose default handler exits.
    let text = shipped_xml_text().replace("<compiler", "<size nstack=\"76\"/>\n  <compiler");
    let (_dir, p) = temp_file("small_stack_arm.xml", &text);
    let mut e = MujocoEngine::new(&spec(), &p, &[], Integrator::Implicit).unwrap();
    e.reset(&State::at_rest(&[0.0, 0.0])).unwrap();
    let err = e.step(&[1.0, 1.0], 1e-3).unwrap_err();
    println!("{err}");
    assert!(
        matches!(&err, Error::Engine { engine, message } if engine == "mujoco" && message.contains("Stack overflow")),
        "{err:?}"
    );
    // The interrupted data refuses to go on until reset...
    let again = e.step(&[1.0, 1.0], 1e-3).unwrap_err();
    assert!(again.to_string().contains("reset first"), "{again}");
    // ...and after a reset it is usable (and fails the same clean way).
    e.reset(&State::at_rest(&[0.0, 0.0])).unwrap();
    assert!(e
        .step(&[1.0, 1.0], 1e-3)
        .unwrap_err()
        .to_string()
        .contains("Stack overflow"));
    // The same file with RK4 steps fine: the failure was the stack, not the model.
    let mut ok = MujocoEngine::new(&spec(), &p, &[], Integrator::Rk4).unwrap();
    ok.reset(&State::at_rest(&[0.0, 0.0])).unwrap();
    ok.step(&[1.0, 1.0], 1e-3).unwrap();
}

#[test]
fn a_mujoco_warning_fails_the_step_and_the_replay() {
    // |qvel| > 1e10 makes mj_step warn (BADQVEL) and silently reset the state to qpos0.
    let mut e = engine(&[], Integrator::Rk4);
    e.reset(&State {
        q: vec![0.1, 0.2],
        qd: vec![2e10, 0.0],
    })
    .unwrap();
    let err = e.step(&[0.0, 0.0], 1e-3).unwrap_err();
    println!("{err}");
    assert!(err.to_string().contains("BADQVEL"), "{err}");
    let s = toparm::plan::indirect::paper::examples()[0].printed_schedule(&[25.0, 9.0]);
    let err = sim::replay(
        &mut e,
        &s,
        &State {
            q: vec![0.0, 0.0],
            qd: vec![0.0, 2e10],
        },
        1e-3,
    )
    .unwrap_err();
    assert!(err.to_string().contains("BADQVEL"), "{err}");
    // Non-finite input never reaches MuJoCo.
    assert!(matches!(
        e.reset(&State {
            q: vec![f64::NAN, 0.0],
            qd: vec![0.0, 0.0]
        }),
        Err(Error::Invalid { .. })
    ));
    e.reset(&State::at_rest(&[0.0, 0.0])).unwrap();
    assert!(matches!(
        e.step(&[f64::INFINITY, 0.0], 1e-3),
        Err(Error::Invalid { .. })
    ));
    assert!(matches!(
        e.step(&[0.0, 0.0], 0.0),
        Err(Error::Invalid { .. })
    ));
}

// ---------------------------------------------------------------- (e) obstacles

#[test]
fn polygon_clearance_is_negative_inside() {
    // (Outside a polygon the distance is exact: tests/conformance.rs.)
    let s = toparm::plan::indirect::paper::examples()[0].printed_schedule(&[25.0, 9.0]);
    let x0 = State::at_rest(&[0.0, 0.0]);
    // A square the tip passes through: negative while it does.
    let sq = vec![[0.45, 0.25], [0.55, 0.25], [0.55, 0.35], [0.45, 0.35]];
    let mut e = engine(&[Obstacle::Polygon { vertices_m: sq }], Integrator::Rk4);
    let r = sim::replay(&mut e, &s, &x0, 1e-3).unwrap();
    println!(
        "square in the sweep: min clearance {:.6}",
        r.min_clearance.unwrap()
    );
    assert!(r.min_clearance.unwrap() < 0.0);

    // A large square that holds link 1 entirely (no edge is touched): still negative.
    let big = vec![[-0.2, -0.2], [0.5, -0.2], [0.5, 0.2], [-0.2, 0.2]];
    let e = engine(&[Obstacle::Polygon { vertices_m: big }], Integrator::Rk4);
    let pairs = e.pair_clearances(&[0.0, 1.5]).unwrap();
    // The depth inside comes from MPR: -0.53 reported where the true depth is 0.23 m.
    println!("link 1 inside a square: {pairs:?}");
    assert!(pairs[0].distance < 0.0, "link 1 inside: {pairs:?}");
    assert!(
        pairs[1].distance < 0.0,
        "link 2 crosses the edge: {pairs:?}"
    );
    let e = engine(&[], Integrator::Rk4);
    assert_eq!(e.clearance_at(&[0.0, 0.0]).unwrap(), None);
    assert_eq!(e.clearance(), None);
}

/// MuJoCo 2.2.2 reports a capsule-box pair only within a bound set by the box's size:
/// with 1 m edge boxes a triangle 2 m from the shoulder had no contact and the replay
/// failed. Triangles from 0.7 to 141 m away: every distance exact.
#[test]
fn far_polygons_are_reported_at_their_exact_distance() {
    for d in [0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 15.0, 30.0, 100.0] {
        let tri = vec![[-d - 1.0, -d - 1.0], [-d, -d - 1.0], [-d, -d]];
        let q = [0.0, 0.0];
        let e = engine(
            &[Obstacle::Polygon {
                vertices_m: tri.clone(),
            }],
            Integrator::Rk4,
        );
        let got = e.clearance_at(&q).unwrap().unwrap();
        let want = capsules_to_polygon(&spec(), &q, &tri);
        // The nearest vertex (-d, -d) to the shoulder, minus the capsule radius.
        assert!((want - (d * 2f64.sqrt() - 0.03)).abs() < 1e-12);
        // Measured 0 off at every distance; 1e-9 allows for the 1e-9 m edge boxes.
        assert!((got - want).abs() < 1e-9, "at {d} m: {got} vs {want}");
    }
}

#[test]
fn obstacle_input_is_validated() {
    let bad = Obstacle::Polygon {
        vertices_m: vec![[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]],
    }; // clockwise
    let e = expect_err(MujocoEngine::new(&spec(), &xml(), &[bad], Integrator::Rk4));
    println!("{e}");
    assert!(
        matches!(&e, Error::Invalid { context, .. } if context == "obstacles[0]"),
        "{e:?}"
    );
}

// ---------------------------------------------------------------- (f) torques

#[test]
fn a_request_beyond_the_limit_is_reported_not_clamped_silently() {
    let mut e = engine(&[], Integrator::Rk4);
    e.reset(&State::at_rest(&[0.0, 0.0])).unwrap();
    let rep = e.step(&[0.0, 9.5], 1e-3).unwrap();
    assert_eq!(rep.applied, vec![0.0, 9.5], "the request is reported");
    let limits = e.torque_limits();
    assert!(
        rep.applied[1].abs() > limits[1] + sim::TORQUE_TOL,
        "counts as a violation against the motor's limit"
    );
    assert_eq!(e.clamped_steps(), 1);
    // What MuJoCo did apply is the clamped 9 N m: the state equals a step with 9.
    let mut clamped = engine(&[], Integrator::Rk4);
    clamped.reset(&State::at_rest(&[0.0, 0.0])).unwrap();
    let rep9 = clamped.step(&[0.0, 9.0], 1e-3).unwrap();
    assert_eq!(rep9.applied, vec![0.0, 9.0]);
    assert_eq!(e.state(), clamped.state());

    // Through replay: a schedule written for a 9.5 N m motor on this 9 N m arm.
    let arcs = vec![
        Arc {
            start: 0.0,
            end: 0.1,
            u: vec![25.0, 9.5],
        },
        Arc {
            start: 0.1,
            end: 0.2,
            u: vec![-25.0, -9.0],
        },
    ];
    let s = Schedule::new(arcs, &[25.0, 9.5]).unwrap();
    let mut e = engine(&[], Integrator::Rk4);
    let r = sim::replay(&mut e, &s, &State::at_rest(&[0.0, 0.0]), 1e-3).unwrap();
    assert_eq!(r.max_abs_torque, vec![25.0, 9.5]);
    let over_motor = r
        .applied
        .iter()
        .filter(|u| {
            u.iter()
                .zip(&limits)
                .any(|(v, m)| v.abs() > m + sim::TORQUE_TOL)
        })
        .count();
    assert_eq!(
        over_motor, 100,
        "the 100 steps of the first arc exceed the motor's 9 N m"
    );
    assert_eq!(e.clamped_steps(), 100);
    // The replay counts violations against the engine's own limits too.
    assert_eq!(r.torque_violations, 100);
}

#[test]
fn generated_models_pass_the_model_check_and_a_wrong_link_count_is_refused() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for m in [
        "geering_arm",
        "geering_arm_friction",
        "geering_arm_tilted",
        "planar3",
        "planar6",
    ] {
        let spec = ArmSpec::from_file(root.join(format!("models/{m}.toml"))).unwrap();
        let e = MujocoEngine::generated(&spec, &[], Integrator::Rk4)
            .unwrap_or_else(|e| panic!("{m}: {e}"));
        assert_eq!(e.sim().nq(), spec.dof(), "{m}");
    }
    // The 3-link model's MJCF checked against the 2-link arm: refused by joint count.
    let three = ArmSpec::from_file(root.join("models/planar3.toml")).unwrap();
    let (_dir, p) = temp_file(
        "planar3.xml",
        &toparm::sim::mjcf::generate(&three, "models/planar3.toml"),
    );
    let e = expect_err(MujocoEngine::new(&spec(), &p, &[], Integrator::Rk4));
    println!("{e}");
    let [_, field, value, reason] = invalid(&e);
    assert_eq!((field, value), ("nq", "3"), "{reason}");
}
