//! What the benches share: `scenarios/global_around.toml`'s layout.

use toparm::base::geometry::Obstacle;
use toparm::base::model::{ArmSpec, Chain};

/// `scenarios/global_around.toml`'s layout: the Geering arm's chain and capsule radii
/// (m), the disc it must clear, and the goal (rad), reached at rest from rest at the
/// origin.
pub fn around() -> (Chain<2>, Vec<f64>, Vec<Obstacle>, [f64; 2]) {
    let spec = ArmSpec::geering();
    let obstacles = vec![Obstacle::Circle {
        center_m: [0.44, 0.25],
        radius_m: 0.04,
    }];
    (
        spec.chain::<2>().unwrap(),
        spec.radii(),
        obstacles,
        [0.979, 0.0],
    )
}
