//! Replay cost per engine. Criterion's throughput is steps per second.
//! - `replay_type3`: the planned type-3 schedule (T = 0.9756 s) replayed open loop at each
//!   engine's default step, with the obstacle_clear scenario's obstacles (so the clearance
//!   queries are in the cost).
//! - `step_type3`: `Engine::step` alone over the same steps (no replay bookkeeping), for
//!   MuJoCo's two integrators with and without obstacles.
//! - `rapier_substeps`: the cost of Rapier's substeps and torque modes at dt = 1e-4 on the
//!   type-4 schedule, with no obstacle and with one far circle; the accuracy side of
//!   these settings is asserted in tests/rapier.rs.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::path::Path;
use toparm::base::geometry::Obstacle;
use toparm::base::schedule::Schedule;
use toparm::plan::indirect::paper;
use toparm::scenario::Scenario;
use toparm::sim::rapier::{RapierEngine, RapierOptions, TorqueMode, DEFAULT_DT};
use toparm::sim::{self, Engine, State};

const UMAX: [f64; 2] = [25.0, 9.0];

fn replay(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let s = Scenario::from_file(&root.join("scenarios/obstacle_clear.toml")).expect("scenario");
    let sched = Schedule::read_csv(&root.join("scenarios/schedules/planned_type3.csv"), &UMAX)
        .expect("schedule");
    let x0 = State::at_rest(&[0.0, 0.0]);
    let mut g = c.benchmark_group("replay_type3");
    for setup in s.built_engines_only().engines() {
        let mut e = setup
            .build(s.spec(), s.mjcf(), s.obstacles())
            .expect("engine");
        let steps = sim::replay(e.as_mut(), &sched, &x0, setup.dt)
            .expect("replay")
            .steps;
        g.throughput(Throughput::Elements(steps as u64));
        g.bench_function(
            format!("{} ({}, {steps} steps)", setup.kind(), setup.describe()),
            |b| b.iter(|| sim::replay(e.as_mut(), &sched, &x0, setup.dt).expect("replay")),
        );
    }
    g.finish();
}

/// Steps `e` through `sched` at `dt` from `x0`, the engine's own work only.
fn steps_only(e: &mut dyn Engine, sched: &Schedule, x0: &State, dt: f64) {
    e.reset(x0).expect("reset");
    for (arc, h, _) in sched.steps(dt) {
        std::hint::black_box(e.step(&sched.arcs()[arc].u, h).expect("step"));
    }
}

#[cfg(feature = "mujoco")]
fn step(c: &mut Criterion) {
    use toparm::sim::mujoco::{Integrator, MujocoEngine};
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let spec = toparm::base::model::ArmSpec::geering();
    let xml = root.join("models/geering_arm.xml");
    let sched = paper::examples()[2].printed_schedule(&UMAX);
    let x0 = State::at_rest(&[0.0, 0.0]);
    let obstacles = [
        Obstacle::Circle {
            center_m: [1.2, 0.9],
            radius_m: 0.1,
        },
        Obstacle::Polygon {
            vertices_m: vec![[1.0, -1.0], [1.4, -1.0], [1.2, -0.6]],
        },
    ];
    let mut g = c.benchmark_group("step_type3");
    for (integrator, dt, obs) in [
        (Integrator::Rk4, 1e-3, &[][..]),
        (Integrator::Euler, 1e-4, &[][..]),
        (Integrator::Rk4, 1e-3, &obstacles[..]),
    ] {
        let mut e = MujocoEngine::new(&spec, &xml, obs, integrator).expect("engine");
        let steps = sched.steps(dt).count();
        g.throughput(Throughput::Elements(steps as u64));
        let id = format!("mujoco {integrator} dt {dt:e}, {} obstacles", obs.len());
        g.bench_function(id, |b| b.iter(|| steps_only(&mut e, &sched, &x0, dt)));
    }
    g.finish();
}

#[cfg(not(feature = "mujoco"))]
fn step(_: &mut Criterion) {}

fn rapier_substeps(c: &mut Criterion) {
    let spec = toparm::base::model::ArmSpec::geering();
    let sched = paper::examples()[3].printed_schedule(&UMAX);
    let x0 = State::at_rest(&[0.0, 0.0]);
    let far = [Obstacle::Circle {
        center_m: [5.0, 5.0],
        radius_m: 0.1,
    }];
    let mut g = c.benchmark_group("rapier_substeps");
    g.throughput(Throughput::Elements(sched.steps(DEFAULT_DT).count() as u64));
    for mode in [TorqueMode::BodyTorques, TorqueMode::Motors] {
        for substeps in [1, 2, 4, 10, 16] {
            for obs in [&far[..0], &far[..]] {
                let opts = RapierOptions {
                    substeps,
                    torque_mode: mode,
                };
                let mut e = RapierEngine::new(&spec, obs, opts).expect("engine");
                let id = BenchmarkId::new(format!("{mode:?}, {} obstacles", obs.len()), substeps);
                g.bench_function(id, |b| {
                    b.iter(|| steps_only(&mut e, &sched, &x0, DEFAULT_DT))
                });
            }
        }
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = replay, step, rapier_substeps
}
criterion_main!(benches);
