//! What every planning family shares: the state of a chain, the planning problem (the
//! arm among its obstacles, [`Setting`] and [`Problem`]), the arcs of a bang-bang torque,
//! the goals and arc structures of the 2-link arm, and the step that predicts a
//! schedule's motion.

pub mod arcs;
pub mod hold;
pub mod replay;
pub mod setting;
pub mod structure;

pub use arcs::JointArcs;
pub use setting::{Problem, Setting};
pub use structure::{Goal, Structure};

pub use crate::base::state::State;

/// Step of the integrator that predicts a schedule's motion (s): RK4 with steps cut at
/// every switch agrees with dt = 1e-5 to 6e-14 on type 3.
pub const PREDICTION_DT: f64 = 1e-4;
