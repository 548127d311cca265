//! Speed of the phase-plane solver: the straight joint-space line from (0, 0) to
//! (0.76, -2 pi) on the paper's arm, rest to rest, at 1000 grid steps (one pass), the
//! case toppra 0.6 takes 14 ms for at 1000 grid points (docs/speed.md); and to 1e-9 s.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use toparm::base::model::ArmSpec;
use toparm::base::path::Line;
use toparm::plan::phase::{self, PhaseOptions};

fn bench(c: &mut Criterion) {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let line = Line::new([0.0, 0.0], [0.76, -std::f64::consts::TAU]).unwrap();
    let one = PhaseOptions {
        grid: 1000,
        tol: f64::INFINITY,
        ..Default::default()
    };
    c.bench_function("phase_line_0.76_-2pi_grid1000", |b| {
        b.iter(|| phase::solve(&chain, black_box(&line), &one).unwrap())
    });
    c.bench_function("phase_line_0.76_-2pi_tol_1e-6", |b| {
        let o = PhaseOptions {
            tol: 1e-6,
            ..Default::default()
        };
        b.iter(|| phase::solve(&chain, black_box(&line), &o).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
