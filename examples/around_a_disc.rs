//! The global planner among obstacles: the paper's 2-link arm to (0.979, 0) rad round a
//! disc that the free optimum's sweep crosses. The grid's branch and bound proposes
//! candidates, the B-spline stage optimises them locally, and the refinement (IPOPT's
//! direct transcription, then the exact structure) gives the plan. The plan's torques
//! are then replayed open loop in the reference engine, which must land the arm at the
//! goal with every link clear of the disc.
//!
//! Run with `cargo run --release --example around_a_disc`.

use toparm::base::geometry::Obstacle;
use toparm::base::model::ArmSpec;
use toparm::plan::common::{Setting, State as PlanState};
use toparm::plan::global::{self, GlobalOptions};
use toparm::sim::reference::Reference;
use toparm::sim::{replay, State};

fn main() -> toparm::Result<()> {
    let spec = ArmSpec::geering();
    let chain = spec.chain::<2>()?;
    let radii = spec.radii();
    let obstacles = [Obstacle::Circle {
        center_m: [0.44, 0.25],
        radius_m: 0.04,
    }];
    let goal = [0.979, 0.0];
    let setting = Setting {
        chain: &chain,
        radii: &radii,
        obstacles: &obstacles,
        margin: 0.01,
        start: PlanState::rest([0.0, 0.0]),
    };
    let opts = GlobalOptions::default();
    let plan = global::plan(&setting.to(PlanState::rest(goal)), &opts, &|_| {})?;
    println!(
        "search: T = {:.6} s on the B-spline path",
        plan.solution.t_final
    );
    let refined = match &plan.refined {
        Some(Ok(r)) => r,
        Some(Err(e)) => panic!("the refinement failed: {e}"),
        None => panic!("no refinement was asked for"),
    };
    let r = &refined.report;
    println!(
        "refined: T = {:.9} s, structure {}, exact = {} ({})",
        r.t_final, r.structure, r.exact, r.exact_note
    );
    assert!(
        r.t_final < plan.solution.t_final,
        "the refinement is faster than the search"
    );
    // Open loop in the reference engine (RK4 of the model at 0.1 ms).
    let mut engine = Reference::new(chain.clone());
    let rep = replay(
        &mut engine,
        &refined.schedule,
        &State::at_rest(&[0.0, 0.0]),
        1e-4,
    )?;
    let miss = (0..2)
        .map(|j| (rep.final_state.q[j] - goal[j]).abs())
        .fold(0.0, f64::max);
    let clearance = rep
        .states
        .iter()
        .map(|x| setting.clearance([x.q[0], x.q[1]]))
        .fold(f64::INFINITY, f64::min);
    println!("replay: final angles off by {miss:.2e} rad, smallest clearance {clearance:.6} m");
    // The plan is judged to 1e-3 rad (the suite's position ceiling) and the margin.
    assert!(miss < 1e-3, "the replay misses the goal by {miss} rad");
    assert!(
        clearance >= 0.0099,
        "the replay comes within {clearance} m of the disc"
    );
    Ok(())
}

#[test]
fn the_refined_plan_goes_round_the_disc_and_lands() {
    main().unwrap();
}
