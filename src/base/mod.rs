//! The bottom layer: the arm's dynamics, integrators, geometric paths, obstacle geometry,
//! torque schedules, units and angles, dual numbers, atomic file writes. Nothing here
//! imports anything above it (planners, engines, checks, scenarios, outputs).

pub mod atomic;
pub mod dual;
/// Macros the two FFI modules share (safe code only).
pub mod ffi;
pub mod geometry;
pub mod model;
pub mod ode;
pub mod path;
pub mod schedule;
pub mod units;
