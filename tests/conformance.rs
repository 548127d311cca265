//! Engine conformance as data: one table of engine set-ups ([`rows`]), each with the
//! errors it is measured to reach, and one test per property that runs every row. A new
//! engine or setting is a new row; a new property is a new test over all rows.
//!
//! The truth each engine is judged against is independent of it: the reference
//! integrator converged at dt = 1e-5 s (it agrees with 2e-5 s to ~1e-13), the model's
//! own acceleration, and closed-form capsule geometry (tests/common). Engine-specific
//! behaviour (MuJoCo's error handling and clamping, Rapier's contact counts and torque
//! modes) stays in tests/mujoco.rs and tests/rapier.rs.

mod common;

use common::{capsules_to_circle, capsules_to_polygon};
use std::path::{Path, PathBuf};
use toparm::base::geometry::Obstacle;
use toparm::base::model::ArmSpec;
use toparm::base::schedule::{Arc, Schedule};
use toparm::plan::indirect::paper;
use toparm::sim::reference::Reference;
use toparm::sim::{replay, Engine, EngineConfig, EngineKind, Replay, State};

const UMAX: [f64; 2] = [25.0, 9.0];

/// Builds an engine for an arm, its MJCF and obstacles.
type Build = fn(&ArmSpec, &Path, &[Obstacle]) -> toparm::Result<Box<dyn Engine>>;

/// How a row's engine is built and how long its steps are.
enum Setup {
    /// As a scenario file configures it.
    Config(EngineConfig),
    /// In code, for what a configuration cannot say, stepped at `dt`.
    Code { dt: f64, build: Build },
}

/// One engine set-up and the errors it is measured to reach (each limit is the
/// measurement with the margin written next to it).
struct Row {
    label: &'static str,
    setup: Setup,
    /// Worst final-state error on the four paper schedules against the converged
    /// reference (rad, rad/s).
    final_state: f64,
    /// Worst |clearance - closed form| over a replay's states, circle and polygon (m).
    clearance: f64,
    /// |qd / dt - model acceleration| / |acceleration| after one 1e-6 s step from rest.
    accel_rel: f64,
}

impl Row {
    fn dt(&self) -> f64 {
        match &self.setup {
            Setup::Config(c) => c.dt,
            Setup::Code { dt, .. } => *dt,
        }
    }

    fn build(
        &self,
        spec: &ArmSpec,
        mjcf: &Path,
        obstacles: &[Obstacle],
    ) -> toparm::Result<Box<dyn Engine>> {
        match &self.setup {
            Setup::Config(c) => c.build(spec, Some(mjcf), obstacles),
            Setup::Code { build, .. } => build(spec, mjcf, obstacles),
        }
    }
}

/// A row of the table: `label`, its set-up, then its limits in the order of [`Row`]'s
/// fields (final state, clearance, one step's acceleration).
fn row(label: &'static str, setup: Setup, final_state: f64, clearance: f64, accel_rel: f64) -> Row {
    Row {
        label,
        setup,
        final_state,
        clearance,
        accel_rel,
    }
}

/// `kind`'s default configuration.
fn defaults(kind: EngineKind) -> Setup {
    Setup::Config(EngineConfig::defaults(kind))
}

/// The rows, with each limit's measurement (2-core VM, December 2026). Measured values
/// are deterministic up to libm rounding, so the margins are small: 2 - 5x.
fn rows() -> Vec<Row> {
    let mut v = vec![row(
        "reference, RK4 (default)",
        defaults(EngineKind::Reference),
        // Final state: measured 5.4e-13 (type 4).
        1e-12,
        // Clearance: measured 2.2e-16, toparm's geometry against the test's.
        1e-13,
        // One step: measured 1.1e-11 (RK4's O(dt) velocity terms).
        1e-10,
    )];
    #[cfg(feature = "mujoco")]
    {
        use toparm::sim::Integrator;
        // MuJoCo with another integrator, at a smaller step.
        let mujoco = |integrator| {
            Setup::Config(EngineConfig {
                dt: 1e-4,
                options: toparm::sim::EngineOptions::Mujoco(toparm::sim::MujocoOptions {
                    integrator,
                }),
            })
        };
        v.push(row(
            "MuJoCo, RK4 (default)",
            defaults(EngineKind::Mujoco),
            // Final state: measured 1.09e-9 (type 4; types 1-3: 5.9e-11, 1.5e-10, 2.3e-10).
            3e-9,
            // Clearance: measured 9.4e-10 (the triangle's 1e-9 m edge boxes; the circle exact).
            2e-9,
            // One step: measured 1.1e-11.
            1e-10,
        ));
        v.push(row(
            "MuJoCo, Euler",
            mujoco(Integrator::Euler),
            // Final state: measured 4.76e-3 (type 4; first order, see tests/mujoco.rs).
            5e-3,
            2e-9,
            // One step: measured 1.1e-15, one Euler step from rest is exactly a dt.
            1e-13,
        ));
        v.push(row(
            "MuJoCo, implicit",
            mujoco(Integrator::Implicit),
            // Final state: measured 4.78e-3 (no damping: the same as Euler to 2e-5).
            5e-3,
            2e-9,
            // One step: measured 1.1e-15.
            1e-13,
        ));
    }
    v.push(row(
        "Rapier, body torques, 10 substeps (default)",
        defaults(EngineKind::Rapier),
        // Final state: measured 3.17e-4 (type 3; types 1, 2, 4: 7.4e-5, 1.5e-4, 2.1e-4):
        // first order.
        5e-4,
        // Clearance: measured 1.2e-8 (parry's GJK on the triangle; the circle 0 off).
        5e-8,
        // One step: measured 1.2e-11.
        1e-10,
    ));
    let motors: Build = |s, _, o| {
        use toparm::sim::rapier::{RapierEngine, RapierOptions, TorqueMode};
        let opts = RapierOptions {
            torque_mode: TorqueMode::Motors,
            ..RapierOptions::default()
        };
        Ok(Box::new(RapierEngine::new(s, o, opts)?))
    };
    v.push(row(
        "Rapier, joint motors, 10 substeps",
        Setup::Code {
            dt: EngineConfig::defaults(EngineKind::Rapier).dt,
            build: motors,
        },
        // Final state: measured 5.16e-4 (type 4; types 1-3: 1.7e-5, 3.6e-5, 1.3e-4).
        1e-3,
        // Clearance: measured 1.2e-8.
        5e-8,
        // One step: measured 1.0e-11.
        1e-10,
    ));
    v
}

fn spec() -> ArmSpec {
    ArmSpec::geering()
}

fn mjcf() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models/geering_arm.xml")
}

fn rest() -> State {
    State::at_rest(&[0.0, 0.0])
}

fn engine(row: &Row, obstacles: &[Obstacle]) -> Box<dyn Engine> {
    row.build(&spec(), &mjcf(), obstacles)
        .unwrap_or_else(|e| panic!("{}: {e}", row.label))
}

fn run(row: &Row, obstacles: &[Obstacle], s: &Schedule) -> Replay {
    replay(engine(row, obstacles).as_mut(), s, &rest(), row.dt())
        .unwrap_or_else(|e| panic!("{}: {e}", row.label))
}

/// Runs `case` on every row and fails with every row's problem at once, after printing
/// the measured table.
fn over_rows(what: &str, case: impl Fn(&Row) -> Result<String, String>) {
    let mut failed = Vec::new();
    for row in rows() {
        match case(&row) {
            Ok(m) => println!("{what} | {} | {m}", row.label),
            Err(e) => {
                println!("{what} | {} | FAILED: {e}", row.label);
                failed.push(format!("{}: {e}", row.label));
            }
        }
    }
    assert!(failed.is_empty(), "{what}:\n  {}", failed.join("\n  "));
}

/// `m` where `value` is within `limit`, else `m` with the limit as the error.
fn within(m: String, value: f64, limit: f64) -> Result<String, String> {
    if value <= limit {
        Ok(m)
    } else {
        Err(format!("{m} exceeds {limit:.0e}"))
    }
}

#[test]
fn paper_schedules_land_on_the_converged_reference_with_exact_torques() {
    let schedules: Vec<_> = paper::examples()
        .iter()
        .map(|ex| ex.printed_schedule(&UMAX))
        .collect();
    let truth: Vec<State> = schedules
        .iter()
        .map(|s| {
            let mut r = Reference::new(spec().chain::<2>().unwrap());
            replay(&mut r, s, &rest(), 1e-5).unwrap().final_state
        })
        .collect();
    over_rows("final state vs converged reference", |row| {
        let mut errs = Vec::new();
        for (s, t) in schedules.iter().zip(&truth) {
            let r = run(row, &[], s);
            // Bang-bang at the limits: applied exactly, no violation.
            if r.max_abs_torque != UMAX || r.torque_violations != 0 {
                return Err(format!(
                    "max |u| {:?}, {} violations",
                    r.max_abs_torque, r.torque_violations
                ));
            }
            errs.push(r.final_state.max_abs_diff(t));
        }
        let worst = errs.iter().copied().fold(0.0, f64::max);
        let each: Vec<String> = errs.iter().map(|e| format!("{e:.2e}")).collect();
        let m = format!("worst {worst:.2e} (types 1-4: {})", each.join(" / "));
        within(m, worst, row.final_state)
    });
}

#[test]
fn clearance_equals_closed_form_capsule_geometry() {
    // Type 1 sweeps the tip through (0.5, 0.3): the circle and the triangle stay clear.
    let s = paper::examples()[0].printed_schedule(&UMAX);
    let (c, r) = ([1.2, 0.9], 0.1);
    let circle = Obstacle::Circle {
        center_m: c,
        radius_m: r,
    };
    let tri = vec![[0.5, 0.5], [0.9, 0.6], [0.6, 0.9]];
    let triangle = Obstacle::Polygon {
        vertices_m: tri.clone(),
    };
    let sp = spec();
    over_rows("clearance vs closed form", |row| {
        let mut worst = 0.0f64;
        for (o, hand) in [
            (
                &circle,
                &(|q: &[f64]| capsules_to_circle(&sp, q, c, r)) as &dyn Fn(&[f64]) -> f64,
            ),
            (&triangle, &|q: &[f64]| capsules_to_polygon(&sp, q, &tri)),
        ] {
            let rep = run(row, std::slice::from_ref(o), &s);
            // clearances[k] is the clearance after step k, at states[k + 1].
            if rep.clearances.len() != rep.steps {
                return Err(format!(
                    "{} clearances for {} steps",
                    rep.clearances.len(),
                    rep.steps
                ));
            }
            for (d, x) in rep.clearances.iter().zip(&rep.states[1..]) {
                worst = worst.max((d - hand(&x.q)).abs());
            }
            let min = rep.min_clearance.unwrap_or(f64::NAN);
            if min.is_nan() || min <= 0.0 {
                return Err(format!(
                    "min clearance {min} for an obstacle the arm misses"
                ));
            }
            // At a state set by reset, not reached by stepping.
            let mut e = engine(row, std::slice::from_ref(o));
            let q = [0.3, -1.1];
            e.reset(&State::at_rest(&q)).map_err(|e| e.to_string())?;
            let d = e.clearance().unwrap_or(f64::NAN);
            worst = worst.max((d - hand(&q)).abs());
        }
        let m = format!("worst {worst:.1e} m");
        within(m, worst, row.clearance)
    });
}

#[test]
fn obstacles_are_reported_never_solved() {
    // Type 3: link 1 passes over this circle at phi = 0.4, and far away a circle and a
    // triangle: overlap and distance alike leave the motion bit-for-bit unchanged.
    let s = paper::examples()[2].printed_schedule(&UMAX);
    let (r, a) = (0.05, 0.4f64);
    let swept = Obstacle::Circle {
        center_m: [0.3 * a.cos(), 0.3 * a.sin()],
        radius_m: r,
    };
    let far = [
        Obstacle::Circle {
            center_m: [5.0, 5.0],
            radius_m: 0.1,
        },
        Obstacle::Polygon {
            vertices_m: vec![[-5.0, -5.0], [-4.0, -5.0], [-4.0, -4.0]],
        },
    ];
    let deepest = -(r + spec().links[0].radius_m);
    over_rows("obstacles do not act", |row| {
        let bare = run(row, &[], &s);
        let far_run = run(row, &far, &s);
        let through = run(row, std::slice::from_ref(&swept), &s);
        if bare.min_clearance.is_some() {
            return Err("a clearance without obstacles".into());
        }
        for (what, x) in [("far", &far_run), ("swept", &through)] {
            if x.final_state != bare.final_state {
                return Err(format!(
                    "{what} obstacles moved the final state by {:.1e}",
                    x.final_state.max_abs_diff(&bare.final_state)
                ));
            }
        }
        let (f, t) = (
            far_run.min_clearance.unwrap(),
            through.min_clearance.unwrap(),
        );
        // The deepest overlap is link 1's axis through the centre, missed only by the
        // step sampling: measured 6e-6 - 1.1e-5 m off (every row); allowed 5e-5 m.
        let m = format!("far {f:.3} m; swept {t:.6} m (deepest {deepest})");
        if f > 4.0 && (t - deepest).abs() < 5e-5 {
            Ok(m)
        } else {
            Err(m)
        }
    });
}

#[test]
fn one_step_from_rest_gives_the_model_acceleration() {
    let sp = spec();
    let chain = sp.chain::<2>().unwrap();
    let q = [0.3, 0.5];
    let u = [20.0, -9.0];
    let acc = chain.accel(&q, &[0.0, 0.0], &u);
    let dt = 1e-6;
    over_rows("one step from rest", |row| {
        let mut e = engine(row, &[]);
        e.reset(&State::at_rest(&q)).map_err(|e| e.to_string())?;
        e.step(&u, dt).map_err(|e| e.to_string())?;
        let qd = e.state().qd;
        let rel = (0..2)
            .map(|i| (qd[i] / dt - acc[i]).abs() / acc[i].abs())
            .fold(0.0, f64::max);
        let m = format!("relative error {rel:.1e}");
        within(m, rel, row.accel_rel)
    });
}

#[test]
fn a_request_beyond_the_limits_is_reported_as_requested() {
    // A schedule written for stronger motors: the replay must see the request, so the
    // torque check can fail it, whatever the engine then applies.
    let arcs = vec![
        Arc {
            start: 0.0,
            end: 0.1,
            u: vec![30.0, 9.5],
        },
        Arc {
            start: 0.1,
            end: 0.2,
            u: vec![-25.0, -12.0],
        },
    ];
    let s = Schedule::new(arcs, &[30.0, 12.0]).unwrap();
    over_rows("torque beyond the limits", |row| {
        let r = run(row, &[], &s);
        let m = format!(
            "max |u| {:?}, {} of {} steps over the limits",
            r.max_abs_torque, r.torque_violations, r.steps
        );
        if r.max_abs_torque == [30.0, 12.0] && r.torque_violations == r.steps {
            Ok(m)
        } else {
            Err(m)
        }
    });
}

// ------------------------------------------------------------------ arms of 2, 3, 6 links

/// The arms the engines are held to: the paper's (2 links) and the shipped 3- and 6-link
/// models, each with MuJoCo's model generated from its file.
fn arms() -> Vec<ArmSpec> {
    ["geering_arm", "planar3", "planar6"]
        .iter()
        .map(|n| {
            let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(format!("models/{n}.toml"));
            ArmSpec::from_file(&p).unwrap_or_else(|e| panic!("{e}"))
        })
        .collect()
}

/// A bang-bang schedule over 0.5 s: four arcs, joint j's sign alternating from arc to
/// arc and starting with (-1)^j, at `BANG_FRACTION` of each limit (at the full limits the
/// light outer links of the 6-link chain spin up to chaos within 0.5 s).
fn bang_bang(spec: &ArmSpec) -> Schedule {
    let umax: Vec<f64> = spec
        .torque_limits()
        .iter()
        .map(|m| BANG_FRACTION * m)
        .collect();
    let ends = [0.0, 0.12, 0.27, 0.39, 0.5];
    let arcs = (0..4)
        .map(|k| Arc {
            start: ends[k],
            end: ends[k + 1],
            u: (umax.iter().enumerate())
                .map(|(j, m)| if (k + j) % 2 == 0 { *m } else { -m })
                .collect(),
        })
        .collect();
    Schedule::new(arcs, &spec.torque_limits()).unwrap()
}

/// The fraction of each torque limit [`bang_bang`] applies.
const BANG_FRACTION: f64 = 0.1;

/// Each built engine's final-state error on each arm's bang-bang schedule against the
/// reference converged at dt = 1e-5 s, at its default step, with MuJoCo's generated model.
/// `limit(arm, engine)` gives each measured value with its margin.
#[test]
fn every_arm_lands_on_the_converged_reference_in_every_engine() {
    // (arm, engine) -> limit: the measurement (2-core VM, December 2026) with a margin
    // of 3 - 5x. The reference's own step error grows with the motion's speed (max |qd|
    // 0.7, 11.7 and 12.9 rad/s on the three arms); MuJoCo's RK4 at dt 1e-3 meets 1e-8 on
    // the 2- and 3-link arms, 9.5e-8 on the 6-link chain's faster outer links.
    let limit = |arm: &str, kind: EngineKind| match (kind, arm) {
        // Measured 2.1e-15, 4.2e-13, 9.2e-12.
        (EngineKind::Reference, "geering_arm") => 1e-14,
        (EngineKind::Reference, "planar3") => 2e-12,
        (EngineKind::Reference, _) => 4e-11,
        // Measured 8.8e-14, 4.2e-9, 9.5e-8.
        (EngineKind::Mujoco, "geering_arm") => 4e-13,
        (EngineKind::Mujoco, "planar3") => 2e-8,
        (EngineKind::Mujoco, _) => 4e-7,
        // First order (see the next test). Measured 5.5e-7, 4.8e-5, 8.1e-5.
        (EngineKind::Rapier, "geering_arm") => 2e-6,
        (EngineKind::Rapier, "planar3") => 2e-4,
        (EngineKind::Rapier, _) => 3e-4,
    };
    let mut failed = Vec::new();
    for arm in arms() {
        let s = bang_bang(&arm);
        let x0 = State::at_rest(&vec![0.0; arm.dof()]);
        let mut truth = Reference::new(arm.any_chain().unwrap());
        let truth = replay(&mut truth, &s, &x0, 1e-5).unwrap().final_state;
        for kind in EngineKind::ALL.into_iter().filter(|k| k.built()) {
            let cfg = EngineConfig::defaults(kind);
            let mut e = cfg.build(&arm, None, &[]).unwrap();
            let r = replay(e.as_mut(), &s, &x0, cfg.dt).unwrap();
            let err = r.final_state.max_abs_diff(&truth);
            let ok = err <= limit(&arm.name, kind) && r.torque_violations == 0;
            let fastest = r
                .states
                .iter()
                .flat_map(|x| &x.qd)
                .fold(0.0f64, |a, b| a.max(b.abs()));
            println!(
                "{} ({} links) | {kind} dt {:.0e} | final state error {err:.2e} | max |qd| {fastest:.1} rad/s",
                arm.name,
                arm.dof(),
                cfg.dt,
            );
            if !ok {
                failed.push(format!("{} {kind}: {err:.2e}", arm.name));
            }
        }
    }
    assert!(failed.is_empty(), "{failed:?}");
}

/// Rapier is first order on every arm: its error falls about 10x when dt does.
#[test]
fn rapier_converges_at_first_order_on_every_arm() {
    for arm in arms() {
        let s = bang_bang(&arm);
        let x0 = State::at_rest(&vec![0.0; arm.dof()]);
        let mut truth = Reference::new(arm.any_chain().unwrap());
        let truth = replay(&mut truth, &s, &x0, 1e-5).unwrap().final_state;
        let cfg = EngineConfig::defaults(EngineKind::Rapier);
        let err = |dt: f64| {
            let mut e = cfg.build(&arm, None, &[]).unwrap();
            let r = replay(e.as_mut(), &s, &x0, dt).unwrap();
            r.final_state.max_abs_diff(&truth)
        };
        let (e3, e4) = (err(1e-3), err(1e-4));
        println!(
            "{} ({} links) | Rapier error {e3:.2e} at dt 1e-3, {e4:.2e} at 1e-4, ratio {:.2}",
            arm.name,
            arm.dof(),
            e3 / e4
        );
        // Measured 10.00, 10.07, 10.10.
        assert!(
            (9.0..11.0).contains(&(e3 / e4)),
            "{}: {e3:e} / {e4:e}",
            arm.name
        );
    }
}

/// MuJoCo's mass matrix (`mj_fullM`) and accelerations (`qacc`) equal the model's on
/// every arm, at random states and torques.
#[cfg(feature = "mujoco")]
#[test]
fn mujoco_mass_matrix_and_acceleration_equal_the_model_on_every_arm() {
    use rand::{Rng, SeedableRng};
    use toparm::sim::mujoco::{Integrator, MujocoEngine};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(15);
    for arm in arms() {
        let n = arm.dof();
        let chain = arm.any_chain().unwrap();
        let e = MujocoEngine::generated(&arm, &[], Integrator::Rk4).unwrap();
        let umax = arm.torque_limits();
        let (mut worst_m, mut worst_a) = (0.0f64, 0.0f64);
        for _ in 0..50 {
            let q: Vec<f64> = (0..n).map(|_| rng.gen_range(-3.0..3.0)).collect();
            let qd: Vec<f64> = (0..n).map(|_| rng.gen_range(-5.0..5.0)).collect();
            let u: Vec<f64> = umax.iter().map(|m| rng.gen_range(-*m..*m)).collect();
            let (mj, an) = (e.mass_matrix(&q).unwrap(), chain.mass_matrix(&q));
            let scale = an.iter().flatten().fold(0.0f64, |a, b| a.max(b.abs()));
            for (r, a) in mj.iter().flatten().zip(an.iter().flatten()) {
                worst_m = worst_m.max((r - a).abs() / scale);
            }
            let x = State {
                q: q.clone(),
                qd: qd.clone(),
            };
            let (mj, an) = (e.forward_accel(&x, &u).unwrap(), chain.accel(&q, &qd, &u));
            let scale = an.iter().fold(1.0f64, |a, b| a.max(b.abs()));
            for (r, a) in mj.iter().zip(&an) {
                worst_a = worst_a.max((r - a).abs() / scale);
            }
        }
        println!(
            "{} ({n} links) | mj_fullM vs model {worst_m:.1e} | qacc vs model {worst_a:.1e} \
             (relative to the largest entry)",
            arm.name
        );
        // Measured up to 1.3e-15 (mass matrix) and 1.1e-14 (qacc, 6 links).
        assert!(worst_m <= 1e-14 && worst_a <= 1e-13, "{}", arm.name);
    }
}

/// Every link's capsule counts in every engine's clearance: on each arm's bang-bang
/// motion, a circle and a triangle that only the outer links come near, against the
/// closed-form capsule geometry.
#[test]
fn every_links_capsule_counts_in_every_engines_clearance() {
    // Measured (2-core VM, December 2026) on the 2-, 3- and 6-link arms: reference
    // 5.6e-17 m; MuJoCo 3.6e-16, 6.9e-10, 1.7e-9 m (its 1e-9 m edge boxes); Rapier
    // 1.9e-16, 8.1e-9, 1.2e-8 m (parry's polygon distance). Limits 3 - 4x those.
    let limit = |kind: EngineKind| match kind {
        EngineKind::Reference => 1e-13,
        EngineKind::Mujoco => 6e-9,
        EngineKind::Rapier => 5e-8,
    };
    let mut failed = Vec::new();
    for arm in arms() {
        let s = bang_bang(&arm);
        let x0 = State::at_rest(&vec![0.0; arm.dof()]);
        // Beyond the tip at rest, on the x axis, and a triangle below it.
        let reach: f64 = arm.links.iter().map(|l| l.length_m).sum();
        let (c, r) = ([reach + 0.15, 0.0], 0.05);
        let tri = vec![
            [0.5 * reach, -0.35],
            [0.6 * reach, -0.5],
            [0.8 * reach, -0.3],
        ];
        let obstacles = [
            Obstacle::Circle {
                center_m: c,
                radius_m: r,
            },
            Obstacle::Polygon {
                vertices_m: tri.clone(),
            },
        ];
        for kind in EngineKind::ALL.into_iter().filter(|k| k.built()) {
            let cfg = EngineConfig::defaults(kind);
            let mut e = cfg.build(&arm, None, &obstacles).unwrap();
            let rep = replay(e.as_mut(), &s, &x0, cfg.dt).unwrap();
            let mut worst = 0.0f64;
            for (d, x) in rep.clearances.iter().zip(&rep.states[1..]) {
                let truth =
                    capsules_to_circle(&arm, &x.q, c, r).min(capsules_to_polygon(&arm, &x.q, &tri));
                worst = worst.max((d - truth).abs());
            }
            println!(
                "{} ({} links) | {kind} | clearance vs closed form {worst:.1e} m (min {:.3} m)",
                arm.name,
                arm.dof(),
                rep.min_clearance.unwrap_or(f64::NAN)
            );
            if worst > limit(kind) || rep.clearances.len() != rep.steps {
                failed.push(format!("{} {kind}: {worst:.1e}", arm.name));
            }
        }
    }
    assert!(failed.is_empty(), "{failed:?}");
}
