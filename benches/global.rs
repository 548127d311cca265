//! Cost of the global search's graph stage against the grid size m (cells per joint over
//! the joint limits [-4, 4] x [-7, 7]), on the obstacle layout of
//! scenarios/global_around.toml: building the grid (node and edge clearance, edge costs),
//! the t2 cost-to-go, and the branch-and-bound search for the first candidate. The
//! search statistics go to stderr, to set against the paper's edge count
//! q (3^n - 1) m^n (q = 3 departing edges at a 45-degree turn limit, n = 2).
//!
//! Also the local optimisation's unit of work, one cost evaluation's phase-plane solve
//! (the 11-point B-spline that `global_free_type3` ends with, grid 200, one pass, events
//! bisected 24 times), and a whole plan (search and local optimisation, no replays) on
//! `global_around`'s layout.

mod common;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use toparm::base::path::BSpline;
use toparm::plan::common::{Setting, State};
use toparm::plan::global::{plan, GlobalOptions};
use toparm::plan::path::{self as phase, PhaseOptions};
use toparm::plan::search::grid::{Grid, GridOptions, SearchStats};

fn bench(c: &mut Criterion) {
    let (chain, radii, obs, goal) = common::around();
    let bounds = [[-4.0, 4.0], [-7.0, 7.0]];
    let mut group = c.benchmark_group("global_search");
    for m in [16usize, 32, 64, 128] {
        let opts = GridOptions {
            bounds,
            spacing: [8.0 / m as f64, 14.0 / m as f64],
            turn_limit_deg: 45.0,
        };
        let setting = Setting {
            chain: &chain,
            radii: &radii,
            obstacles: &obs,
            margin: 0.01,
            start: State::rest([0.0, 0.0]),
        };
        let run = || {
            let g = Grid::new(&setting, &opts);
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

    // The control points of global_free_type3's optimum (toparm global --json), rounded.
    let control = vec![
        [0.0, 0.0],
        [0.0528, -0.1744],
        [0.2489, -0.8122],
        [0.4283, -1.4581],
        [0.5154, -2.0456],
        [0.4819, -2.6102],
        [0.3371, -3.1573],
        [0.1998, -3.8104],
        [0.2502, -4.6031],
        [0.4935, -5.4113],
        [0.76, -std::f64::consts::TAU],
    ];
    let spline = BSpline::new(control).unwrap();
    let inner = PhaseOptions {
        grid: 200,
        tol: f64::INFINITY,
        max_refinements: 0,
        bisections: 24,
        ..Default::default()
    };
    c.bench_function("optimiser_phase_solve_bspline11_grid200", |b| {
        b.iter(|| phase::solve(&chain, std::hint::black_box(&spline), &inner).unwrap())
    });

    let problem = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: &obs,
        margin: 0.01,
        start: State::rest([0.0, 0.0]),
    }
    .to(State::rest(goal));
    let opts = GlobalOptions::default();
    let mut whole = c.benchmark_group("global_plan");
    whole.sample_size(10);
    whole.bench_function("around_disc_0.979", |b| {
        b.iter(|| plan(&problem, &opts, &|_| {}).unwrap())
    });
    whole.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
