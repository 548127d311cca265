//! The global planner among obstacles (the paper's section 2): one entry, [`plan`], for
//! every joint count, and two search strategies ([`Strategy`]):
//! - [`grid`]: the 2-D grid branch and bound for a 2-joint arm ([`GlobalOptions`]):
//!   candidates in distinct tubes, bounded by t3 and t4, each optimised as a B-spline,
//!   then (optionally) the direct transcription seeded by them and by the free optima;
//! - [`lattice`]: the n-D lattice for any number of joints ([`Lattice`]): the fastest
//!   grid path, splined and timed, seeds the direct transcription.

pub mod grid;
pub mod lattice;

use crate::error::Result;
use crate::plan::common::Problem;

pub use grid::{Candidate, GlobalOptions, GlobalPlan, Optimised, Stages, Verdict};
pub use lattice::{Lattice, LatticePlan};

/// A search strategy of the global planner for an arm of `N` joints, and the plan it
/// makes.
pub trait Strategy<const N: usize> {
    type Plan;
    /// The global plan of `problem`; `progress` hears each stage as it starts.
    fn plan(&self, problem: &Problem<N>, progress: &(dyn Fn(&str) + Sync)) -> Result<Self::Plan>;
}

/// The global plan of `problem` by `strategy` (the 2-D grid for 2 joints, the n-D
/// lattice for any number); `progress` hears each stage as it starts.
pub fn plan<const N: usize, S: Strategy<N>>(
    problem: &Problem<N>,
    strategy: &S,
    progress: &(dyn Fn(&str) + Sync),
) -> Result<S::Plan> {
    strategy.plan(problem, progress)
}
