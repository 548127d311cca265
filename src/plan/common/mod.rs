//! What every planning family shares: the state of a chain, the arcs of a bang-bang
//! torque, the goals and arc structures of the 2-link arm, and the step that predicts a
//! schedule's motion.

pub mod arcs;
pub mod replay;
pub mod structure;

use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::Chain;
use crate::base::path::JointPath;

pub use arcs::JointArcs;
pub use structure::{Goal, Structure};

pub use crate::base::state::State;

/// Step of the integrator that predicts a schedule's motion (s): RK4 with steps cut at
/// every switch agrees with dt = 1e-5 to 6e-14 on type 3.
pub const PREDICTION_DT: f64 = 1e-4;

/// The 2-link arm, its obstacles and limits: what the cost of a path needs. It holds
/// the `Chain<2>` that the 2-link family passes on to the minimum principle
/// (`indirect::pmp`, closed-form Jacobians).
pub struct World<'a> {
    pub chain: &'a Chain<2>,
    pub radii: &'a [f64],
    pub obstacles: &'a [Obstacle],
}

impl World<'_> {
    /// Clearance of the arm at `q` from every obstacle (m); infinite without obstacles.
    pub fn clearance(&self, q: [f64; 2]) -> f64 {
        arm_clearance(&self.chain.joint_positions(&q), self.radii, self.obstacles)
            .unwrap_or(f64::INFINITY)
    }
    /// The obstacle nearest to the arm at `q` (index) and its clearance (m).
    pub fn nearest_obstacle(&self, q: [f64; 2]) -> Option<(usize, f64)> {
        let joints = self.chain.joint_positions(&q);
        self.obstacles
            .iter()
            .enumerate()
            .map(|(k, o)| {
                let c = arm_clearance(&joints, self.radii, std::slice::from_ref(o))
                    .unwrap_or(f64::INFINITY);
                (k, c)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
    /// Smallest clearance over `samples` points of a path (m).
    pub fn path_clearance(&self, path: &dyn JointPath<2>, samples: usize) -> f64 {
        if self.obstacles.is_empty() {
            return f64::INFINITY;
        }
        (0..=samples)
            .map(|k| self.clearance(path.eval(k as f64 / samples as f64)[0]))
            .fold(f64::INFINITY, f64::min)
    }
}
