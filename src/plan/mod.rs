//! Planners. `pmp`: the minimum principle by shooting (bang-bang); `switching`: an
//! independent switching-time optimisation of the same problem; `map`: the global
//! optimum over the target angle; `rigid`: the rigid-arm motion (psi held at 0), the
//! singular limit of type 1; `structure`: goals and arc structures; `phase`: the
//! phase-plane method on a given path; `grid` and `global`: the global search among
//! obstacles (branch and bound on a grid, then B-spline local optimisation); `lattice`:
//! the grid search for an arm of any number of joints (the 3-link arm's 3-D grid), which
//! seeds the direct transcription.

pub mod adjoint;
pub mod direct;
pub mod exact;
pub mod global;
pub mod grid;
pub mod lattice;
pub mod map;
pub mod optimal;
pub mod outcome;
pub mod paper;
pub mod phase;
pub mod pmp;
pub mod rigid;
pub mod structure;
pub mod switching;

pub use structure::{Goal, Structure};
