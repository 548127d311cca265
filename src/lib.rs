//! toparm: time-optimal motion planning for robot manipulators, validated in MuJoCo and Rapier.
// Index loops mirror the equations (M_ij, K_ab) in the numerical kernels.
#![allow(clippy::needless_range_loop)]
// Raw FFI lives in two modules only (sim::mujoco_ffi, nlp::ipopt_ffi), which allow it.
#![deny(unsafe_code)]

// The layers, bottom up: error, base, nlp, plan, sim, check, scenario, pipeline, output,
// cli. Each module imports only those before it in that order (tests/layers.rs checks).
// The declarations below are alphabetical, as rustfmt keeps them.
/// Core maths: the model, integrators, paths, geometry, schedules, units.
pub mod base;
/// The checks, one type each.
pub mod check;
/// What the commands do (the clap front end is `main.rs`).
pub mod cli;
pub mod error;
/// Nonlinear programming: IPOPT.
pub mod nlp;
/// Recordings, CSV files and reports.
pub mod output;
/// Plan, replay, judge.
pub mod pipeline;
/// The planners.
pub mod plan;
/// The scenario format, parsed.
pub mod scenario;
/// The engines that replay a plan.
pub mod sim;

pub use error::{Error, Result};
