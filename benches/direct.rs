//! Cost of the refinement after the global search: one refinement of one candidate (the
//! coarse direct solve, the mesh refinement until T settles to 1e-6, the exact touch
//! solve and the dense check) on `global_around`'s layout, seeded by the B-spline of the
//! candidate that leads to the touching optimum (`scenarios/optimal_around.toml`'s
//! control points, timed by the phase plane); and one coarse direct solve (40 intervals)
//! of the free type-3 problem from the straight joint-space line.

mod common;

use criterion::{criterion_group, criterion_main, Criterion};
use toparm::base::path::{BSpline, JointPath, Line};
use toparm::plan::common::State;
use toparm::plan::direct::optimal::{self, OptimalOptions, Seed, Setting};
use toparm::plan::direct::{self, DirectOptions, Mesh, Trajectory};
use toparm::plan::path::{self as phase, PhaseOptions};

fn timed(chain: &toparm::base::model::Chain<2>, p: &dyn JointPath<2>) -> Trajectory<2> {
    let sol = phase::solve(chain, p, &PhaseOptions::default()).unwrap();
    Trajectory::from_phase(chain, p, &sol)
}

fn bench(c: &mut Criterion) {
    let (chain, radii, obs, goal) = common::around();
    let path = BSpline::new(vec![
        [0.0, 0.0],
        [-0.57, 1.85],
        [0.33, 2.31],
        [0.85, 0.37],
        goal,
    ])
    .unwrap();
    let seed = Seed {
        label: "candidate".into(),
        goal: State::rest(goal),
        trajectory: timed(&chain, &path),
        bound: 0.0,
        floor: 0.0,
        extremal: None,
    };
    let setting = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: &obs,
        margin: 0.01,
        start: State::rest([0.0, 0.0]),
    };
    let opts = OptimalOptions::default();
    let free = optimal::pmp_free_exact(&chain, setting.start);
    let o = optimal::optimise(&setting, std::slice::from_ref(&seed), &opts, &free).unwrap();
    eprintln!(
        "global_around, one candidate: T = {:.9} s, exact {}, {} intervals, {} iterations, {:?}",
        o.report.t_final, o.report.exact, o.report.intervals, o.report.iterations, o.report.rounds
    );
    let mut g = c.benchmark_group("refinement");
    g.sample_size(10);
    g.bench_function("global_around_one_candidate", |b| {
        b.iter(|| optimal::optimise(&setting, std::slice::from_ref(&seed), &opts, &free).unwrap())
    });
    let line_goal = [0.76, -std::f64::consts::TAU];
    let line = timed(&chain, &Line::new([0.0, 0.0], line_goal).unwrap());
    let p = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: &[],
        margin: 0.0,
        start: State::rest([0.0, 0.0]),
    }
    .to(State::rest(line_goal));
    let mesh = Mesh::uniform(40, line.duration(), 5e-3);
    g.bench_function("type3_coarse_40_from_line", |b| {
        b.iter(|| direct::solve(&p, &mesh, &line, &DirectOptions::default()).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
