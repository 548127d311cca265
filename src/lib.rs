//! toparm: time-optimal motion planning for robot manipulators, validated in MuJoCo and Rapier.
// Index loops mirror the equations (M_ij, K_ab) in the numerical kernels.
#![allow(clippy::needless_range_loop)]
// Raw FFI lives in two modules only (sim::mujoco_ffi, nlp::ipopt_ffi), which allow it.
#![deny(unsafe_code)]

pub mod base;
pub mod check;
pub mod error;
pub mod nlp;

pub use error::{Error, Result};
pub mod app;
pub mod harness;
pub mod plan;
pub mod record;
pub mod report;
pub mod scenario;
pub mod sim;
