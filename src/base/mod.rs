//! The bottom layer: the dynamics trait every planner asks of an arm (`dynamics`), the
//! planar chain that implements it (`model`), integrators, geometric paths, obstacle geometry,
//! torque schedules, units and angles, dual numbers, atomic file writes. Nothing here
//! imports anything above it (planners, engines, checks, scenarios, outputs).

pub mod atomic;
pub mod dual;
pub mod dynamics;
/// Macros the two FFI modules share (safe code only).
pub mod ffi;
pub mod geometry;
pub mod model;
pub mod ode;
pub mod path;
pub mod schedule;
pub mod state;
pub mod units;
