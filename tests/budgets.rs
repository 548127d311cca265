//! The optimal planner's IPOPT failures: an iteration budget that ends every solve is a
//! clear planning error naming IPOPT's status, and the wall-clock safety net ends the
//! plan with a typed `time limit` error instead of a plan made some other way.

use std::path::Path;
use toparm::base::model::ArmSpec;
use toparm::base::path::Line;
use toparm::error::Error;
use toparm::plan::common::State;
use toparm::plan::direct::optimal::{self, OptimalOptions, Seed};
use toparm::plan::direct::{Setting, Trajectory};
use toparm::plan::path::{self as phase, PhaseOptions};
use toparm::scenario::Scenario;

mod common;

/// Two seeds to the type-3 goal of the paper's arm: the straight line and a detour.
fn seeds(chain: &toparm::base::model::Chain<2>, goal: [f64; 2]) -> Vec<Seed<2>> {
    let line = Line::new([0.0, 0.0], goal).unwrap();
    let bent = toparm::base::path::BSpline::new(vec![
        [0.0, 0.0],
        [0.2, -1.0],
        [0.5, -3.5],
        [0.7, -5.5],
        goal,
    ])
    .unwrap();
    [
        Box::new(line) as Box<dyn toparm::base::path::JointPath<2>>,
        Box::new(bent),
    ]
    .iter()
    .enumerate()
    .map(|(k, path)| {
        let sol = phase::solve(chain, path.as_ref(), &PhaseOptions::default()).unwrap();
        Seed {
            label: format!("seed {k}"),
            goal: State::rest(goal),
            trajectory: Trajectory::from_phase(chain, path.as_ref(), &sol),
            bound: 0.0,
            floor: 0.0,
            extremal: None,
        }
    })
    .collect()
}

#[test]
fn the_safety_net_ends_the_plan_with_a_time_limit_error_not_another_seed() {
    let chain = ArmSpec::geering().chain::<2>().unwrap();
    let goal = [0.76, -std::f64::consts::TAU];
    let setting = Setting {
        chain: &chain,
        radii: &[0.02, 0.02],
        obstacles: &[],
        margin: 0.0,
        start: State::rest([0.0, 0.0]),
    };
    let seeds = seeds(&chain, goal);
    let free = optimal::pmp_free_exact(&chain, setting.start);
    // At the defaults the same seeds plan (the control for what follows).
    let planned = optimal::optimise(&setting, &seeds, &OptimalOptions::default(), &free);
    assert!(planned.is_ok(), "{:?}", planned.err());
    // A guard of 0 s ends the first solve at its first iteration: the planner must not
    // take that for a seed's failure and go on with the next one, nor retry.
    let mut opts = OptimalOptions::default();
    opts.refine.direct.solver.time_guard_s = 0.0;
    match optimal::optimise(&setting, &seeds, &opts, &free) {
        Err(Error::TimeLimit(m)) => assert!(m.contains("safety net"), "{m}"),
        Err(e) => panic!("not a time limit: {e}"),
        Ok(o) => panic!("planned T = {} past the safety net", o.report.t_final),
    }
}

#[test]
fn an_iteration_budget_that_ends_every_solve_is_a_planning_error_naming_the_status() {
    let dir = common::Scratch::new("budgets");
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/planar3.toml");
    let file = dir.join("arm3_two_iterations.toml");
    std::fs::write(
        &file,
        format!(
            "name = \"arm3_two_iterations\"\n\
             model = {:?}\n\
             goal = {{ q_rad = [1.0, -0.8, 0.6] }}\n\
             planner = {{ kind = \"optimal\", max_iterations = 2 }}\n",
            models.display().to_string()
        ),
    )
    .unwrap();
    let s = Scenario::from_file(&file).unwrap();
    let e = toparm::pipeline::plan(&s).expect_err("two IPOPT iterations cannot plan");
    let m = e.to_string();
    assert!(
        m.contains("Maximum_Iterations_Exceeded") && m.contains("arm3_two_iterations"),
        "{m}"
    );
    assert!(!matches!(e, Error::TimeLimit(_)), "{m}");
}
