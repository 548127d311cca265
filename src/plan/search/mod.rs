//! The global search among obstacles: [`grid`], the 2-link arm's branch and bound over
//! grid paths (the paper's sections 2.1 - 2.5); [`lattice`], the grid search for an arm
//! of any number of joints, which seeds the direct transcription; [`edges`], what both
//! share; [`spline`], the B-spline local optimisation of a grid path (section 2.6).

pub mod edges;
pub mod grid;
pub mod lattice;
pub mod spline;
