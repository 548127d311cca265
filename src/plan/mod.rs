//! Planners, by method family, bottom up (`tests/layers.rs` holds the order: a module
//! imports only its own family and the families before it):
//! - [`common`]: the state, the planning problem ([`common::Setting`], [`common::Problem`]),
//!   goals and arc structures, shared constants;
//! - [`path`]: the phase plane on a given path (the paper's section 3);
//! - [`search`]: the grid searches among obstacles (the 2-D branch and bound and the
//!   n-D lattice) and the B-spline local optimisation (section 2);
//! - [`indirect`]: the minimum principle (section 4): shooting, the n-link adjoint and
//!   certificate, the switching-time method, the optimum map;
//! - [`direct`]: direct transcription, mesh refinement, structure extraction, the exact
//!   solve, the dense check and the optimiser that composes them;
//! - on top, the composition: [`global`] (the global planner, one entry with the 2-D grid
//!   branch and bound and the n-D lattice as its search strategies), [`point`] (point to
//!   point: the 2-link certified extremal, the direct plan from straight lines and a
//!   given path) and [`outcome`] (what a planner hands on).

pub mod common;
pub mod direct;
pub mod global;
pub mod indirect;
pub mod outcome;
pub mod path;
pub mod point;
pub mod search;

pub use common::{Goal, Structure};
