//! The global search's n-D lattice strategy, for an arm of any number of joints: the
//! fastest path on a joint-space lattice ([`crate::plan::search::lattice`]), splined
//! through its nodes and timed by the phase plane, seeds the direct transcription
//! ([`optimal::optimise`]) beside the caller's seeds.

use crate::base::path::CubicSpline;
use crate::error::Result;
use crate::plan::common::Problem;
use crate::plan::direct::optimal::{self, FreeSolver, Optimal, OptimalOptions, Seed};
use crate::plan::search::lattice::{self, LatticeOptions, LatticePath};

/// The lattice strategy's settings. The lattice keeps the problem's margin.
pub struct Lattice<'a, const N: usize> {
    /// The lattice: its box, spacing and turn limit.
    pub options: LatticeOptions<N>,
    /// The transcription's other seeds, tried before the grid path's.
    pub seeds: &'a [Seed<N>],
    pub refine: &'a OptimalOptions,
    /// Solves a structure without contacts exactly where it can ([`optimal::optimise`]).
    pub free_exact: &'a FreeSolver<'a, N>,
    /// Names the scenario in errors.
    pub ctx: &'a str,
}

/// The refined motion and the lattice path that seeded it.
pub struct LatticePlan<const N: usize> {
    pub optimal: Optimal<N>,
    pub lattice: LatticePath,
}

impl<const N: usize> super::Strategy<N> for Lattice<'_, N> {
    type Plan = LatticePlan<N>;
    fn plan(
        &self,
        problem: &Problem<N>,
        progress: &(dyn Fn(&str) + Sync),
    ) -> Result<LatticePlan<N>> {
        progress("grid search");
        let (seed, found) = self.seed(problem)?;
        progress("direct transcription");
        let mut seeds = self.seeds.to_vec();
        seeds.push(seed);
        let optimal = optimal::optimise(&problem.setting, &seeds, self.refine, self.free_exact)
            .map_err(|e| e.of_planner(&format!("{}: optimal planner", self.ctx)))?;
        Ok(LatticePlan {
            optimal,
            lattice: found,
        })
    }
}

impl<const N: usize> Lattice<'_, N> {
    /// The fastest lattice path from the start to the goal, splined through its nodes
    /// and timed by the phase plane; with the lattice's result.
    fn seed(&self, problem: &Problem<N>) -> Result<(Seed<N>, LatticePath)> {
        let goal = problem.goal.q;
        let found = lattice::search(problem, &self.options)
            .map_err(|e| e.in_context(&format!("{}: global search", self.ctx)))?;
        let path = CubicSpline::new(found.points_of::<N>(), "the grid path")?;
        let label = format!(
            "grid path ({} nodes, t2 = {:.6} s)",
            found.points.len(),
            found.t2_s
        );
        let seed =
            Seed::timed(problem.chain, label, &path, goal).map_err(|e| e.in_context(self.ctx))?;
        Ok((seed, found))
    }
}
