//! Speed of the bang-bang planner: one certified type-3 solve warm and cold, and the map.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use toparm::base::model::ArmSpec;
use toparm::plan::common::structure::{paper_structures, Goal};
use toparm::plan::indirect::{map, pmp};

fn bench(c: &mut Criterion) {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let opts = pmp::Options::default();
    let s3 = paper_structures()[2].1.clone();
    let goal = Goal::new(1.2, -std::f64::consts::TAU).unwrap();
    let neighbour = pmp::solve_structure(
        &chain,
        &Goal::new(1.19, -std::f64::consts::TAU).unwrap(),
        &s3,
        &opts,
    )
    .unwrap();
    c.bench_function("type3_warm_from_neighbour_0.01rad", |b| {
        b.iter(|| {
            let e = pmp::shoot_warm(
                &chain,
                &goal,
                &s3,
                toparm::base::model::to_array(&neighbour.p0),
                neighbour.t_final,
                neighbour.shooting().and_then(|s| s.jacobian),
                &opts,
            )
            .unwrap();
            assert!(e.certificate.optimal);
            black_box(e)
        })
    });
    c.bench_function("type3_one_recorded_propagation", |b| {
        b.iter(|| black_box(pmp::certify(&chain, &neighbour)))
    });
    c.bench_function("type3_cold_phi_1.2", |b| {
        b.iter(|| {
            let e = pmp::solve_structure(&chain, &goal, &s3, &opts).unwrap();
            assert!(e.certificate.optimal);
            black_box(e)
        })
    });
    let mut g = c.benchmark_group("map");
    g.sample_size(10);
    g.bench_function("optimum_map_full", |b| {
        b.iter(|| black_box(map::run(&chain, &opts, &|| {}).unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
