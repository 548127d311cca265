//! Planners. `pmp`: the minimum principle by shooting (bang-bang); `switching`: an
//! independent switching-time optimisation of the same problem; `map`: the global
//! optimum over the target angle.

pub mod map;
pub mod pmp;
pub mod rigid;
pub mod structure;
pub mod switching;

pub use structure::{Goal, Structure};
