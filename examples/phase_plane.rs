//! The time-optimal motion of the paper's 2-link arm along a given path: the phase-plane
//! method on the straight joint-space line from rest at the origin to rest at
//! (1.0, -0.5) rad. Prints T, how the grid refinement converged and the switching
//! points on the velocity limit curve, then checks the schedule's torques against the
//! limits.
//!
//! Run with `cargo run --release --example phase_plane`.

use toparm::base::model::ArmSpec;
use toparm::base::path::Line;
use toparm::plan::path::{self as phase, PhaseOptions};

fn main() -> toparm::Result<()> {
    let chain = ArmSpec::geering().chain::<2>()?;
    let line = Line::new([0.0, 0.0], [1.0, -0.5])?;
    let sol = phase::solve(&chain, &line, &PhaseOptions::default())?;
    println!("T = {:.9} s ({:?})", sol.t_final, sol.method);
    for (grid, t) in &sol.convergence {
        println!("  grid {grid:>5}: T = {t:.9} s");
    }
    for p in &sol.switch_points {
        println!(
            "  switch at lambda = {:.6}, mu = {:.6} 1/s ({:?})",
            p.lambda, p.mu, p.kind
        );
    }
    assert!(
        sol.converged,
        "T changed by {} s on the last doubling",
        sol.t_change
    );
    // A time-optimal motion along a path saturates a torque almost everywhere.
    println!(
        "saturated {:.1} % of the time",
        100.0 * sol.saturated_fraction
    );
    let schedule = sol.schedule(&chain, &line, 1e-3)?;
    for arc in schedule.arcs() {
        for (u, lim) in arc.u.iter().zip(&chain.umax) {
            assert!(u.abs() <= lim * (1.0 + 1e-12), "torque {u} over {lim}");
        }
    }
    println!(
        "{} torque arcs, all within the limits",
        schedule.arcs().len()
    );
    Ok(())
}

#[test]
fn the_line_is_timed_and_its_torques_are_within_the_limits() {
    main().unwrap();
}
