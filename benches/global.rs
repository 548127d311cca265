//! Cost of the global search's graph stage against the grid size m (cells per joint over
//! the joint limits [-4, 4] x [-7, 7]), on the obstacle layout of
//! scenarios/global_around.toml: building the grid (node and edge clearance, edge costs),
//! the t2 cost-to-go, and the branch-and-bound search for the first candidate. The
//! search statistics go to stderr, to set against the paper's edge count
//! q (3^n - 1) m^n (q = 3 departing edges at a 45-degree turn limit, n = 2).

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use toparm::geometry::Obstacle;
use toparm::model::ArmSpec;
use toparm::plan::grid::{Grid, GridOptions, SearchStats};

fn bench(c: &mut Criterion) {
    let spec = ArmSpec::geering();
    let chain = spec.chain::<2>().unwrap();
    let radii = spec.radii();
    let obs = vec![Obstacle::Circle {
        center_m: [0.44, 0.25],
        radius_m: 0.04,
    }];
    let bounds = [[-4.0, 4.0], [-7.0, 7.0]];
    let goal = [0.979, 0.0];
    let mut group = c.benchmark_group("global_search");
    for m in [16usize, 32, 64, 128] {
        let opts = GridOptions {
            bounds,
            spacing: [8.0 / m as f64, 14.0 / m as f64],
            turn_limit_deg: 45.0,
            margin: 0.01,
        };
        let run = || {
            let g = Grid::new(&chain, &radii, &obs, [0.0, 0.0], &opts);
            let gn = g.nearest(goal).unwrap();
            let h2 = g.cost_to_go(&[gn]);
            let mut st = SearchStats::default();
            let p = g.search(
                g.nearest([0.0, 0.0]).unwrap(),
                &[gn],
                &[goal],
                &h2,
                &[],
                f64::INFINITY,
                &mut st,
            );
            (g, st, p)
        };
        let (g, st, p) = run();
        let (_, edges, free_edges) = g.free_counts(0.01);
        eprintln!(
            "m = {m}: {} nodes, {edges} edges ({free_edges} free), paper's q (3^n - 1) m^n = {}; \
             first search: {} states expanded, {} edges relaxed, path of {} nodes",
            g.count(),
            3 * 8 * m * m,
            st.expanded,
            st.relaxed,
            p.map_or(0, |p| p.nodes.len())
        );
        group.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| b.iter(run));
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
