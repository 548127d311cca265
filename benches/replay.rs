//! Replay cost per engine: the planned type-3 schedule (T = 0.9756 s) replayed open loop
//! at each engine's default step, with the obstacle_clear scenario's obstacles (so the
//! clearance queries are in the cost). Criterion's throughput is steps per second.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::path::Path;
use toparm::base::schedule::Schedule;
use toparm::scenario::Scenario;
use toparm::sim::{self, State};

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let s = Scenario::from_file(&root.join("scenarios/obstacle_clear.toml")).expect("scenario");
    let sched = Schedule::read_csv(
        &root.join("scenarios/schedules/planned_type3.csv"),
        &[25.0, 9.0],
    )
    .expect("schedule");
    let x0 = State::rest(&[0.0, 0.0]);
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
            format!("{} ({}, {steps} steps)", setup.kind, setup.describe()),
            |b| b.iter(|| sim::replay(e.as_mut(), &sched, &x0, setup.dt).expect("replay")),
        );
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
