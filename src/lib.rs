//! toparm: time-optimal motion planning for robot manipulators, validated in MuJoCo and Rapier.

pub mod dual;
pub mod error;
pub mod model;

pub use error::{Error, Result};
pub mod ode;
pub mod schedule;
pub mod sim;
pub mod geometry;
pub mod paper;
pub mod plan;
pub mod report;
pub mod app;
pub mod scenario;
