//! Speed of the phase-plane solver: the straight joint-space line from (0, 0) to
//! (0.76, -2 pi) on the paper's arm, rest to rest, at 1000 grid steps (one pass), the
//! case toppra 0.6 takes 14 ms for at 1000 grid points (docs/speed.md); and to 1e-9 s.
//! Then the 3-link arm along its suite spline (scenarios/paths/arm3_spline.csv) and the
//! 6-link chain along its suite B-spline (scenarios/arm6_path_bspline.toml), one pass at
//! 1000 grid steps.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use toparm::base::model::ArmSpec;
use toparm::base::path::{BSpline, CubicSpline, Line};
use toparm::plan::path::{self as phase, PhaseOptions};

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
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = |n: &str| ArmSpec::from_file(root.join("models").join(n)).unwrap();
    let arm3 = model("planar3.toml").chain::<3>().unwrap();
    let spline = CubicSpline::<3>::from_csv(&root.join("scenarios/paths/arm3_spline.csv")).unwrap();
    c.bench_function("phase_arm3_spline_grid1000", |b| {
        b.iter(|| phase::solve(&arm3, black_box(&spline), &one).unwrap())
    });
    let arm6 = model("planar6.toml").chain::<6>().unwrap();
    let bspline = BSpline::<6>::new(vec![
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.3, -0.4, 0.5, -0.3, 0.4, -0.2],
        [0.7, -0.9, 0.8, -0.6, 0.5, 0.3],
        [1.0, -1.2, 0.6, -0.2, -0.3, 0.6],
        [1.3, -1.0, 0.2, 0.4, -0.6, 0.5],
    ])
    .unwrap();
    c.bench_function("phase_arm6_bspline_grid1000", |b| {
        b.iter(|| phase::solve(&arm6, black_box(&bspline), &one).unwrap())
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = bench
}
criterion_main!(benches);
