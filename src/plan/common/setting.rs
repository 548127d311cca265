//! The planning problem, one type for every joint count: the arm among its obstacles
//! from a start state ([`Setting`]), and with a goal state ([`Problem`]). Every planner
//! that meets obstacles (the grid searches, the B-spline optimisation, the direct
//! transcription) reads its arm, capsules, obstacles and margin from here.

use crate::base::dynamics::Dynamics;
use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::Chain;
use crate::base::path::JointPath;
use crate::base::state::State;

/// The arm and its surroundings: an `N`-joint chain among obstacles, from `start`.
///
/// `M` is the arm's model, any [`Dynamics`]; the planar closed form by default.
#[derive(Debug)]
pub struct Setting<'a, const N: usize, M = Chain<N>> {
    pub chain: &'a M,
    /// Capsule radius per link (m).
    pub radii: &'a [f64],
    pub obstacles: &'a [Obstacle],
    /// The clearance each link capsule must keep from each obstacle (m).
    pub margin: f64,
    /// The start state (rad, rad/s).
    pub start: State<[f64; N]>,
}

impl<const N: usize, M> Clone for Setting<'_, N, M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<const N: usize, M> Copy for Setting<'_, N, M> {}

impl<'a, const N: usize, M> Setting<'a, N, M> {
    /// The minimum-time problem to `goal` (rad, rad/s) from here.
    pub fn to(self, goal: State<[f64; N]>) -> Problem<'a, N, M> {
        Problem {
            setting: self,
            goal,
        }
    }
}

/// A minimum-time problem: a [`Setting`] and the goal state (rad, rad/s). Its setting's
/// fields read through it (`p.chain`, `p.start`).
#[derive(Debug)]
pub struct Problem<'a, const N: usize, M = Chain<N>> {
    pub setting: Setting<'a, N, M>,
    pub goal: State<[f64; N]>,
}

impl<const N: usize, M> Clone for Problem<'_, N, M> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<const N: usize, M> Copy for Problem<'_, N, M> {}

impl<'a, const N: usize, M> std::ops::Deref for Problem<'a, N, M> {
    type Target = Setting<'a, N, M>;
    fn deref(&self) -> &Setting<'a, N, M> {
        &self.setting
    }
}

impl<const N: usize, M: Dynamics<N>> Setting<'_, N, M> {
    /// Clearance of the arm at `q` (rad) from every obstacle (m); infinite without
    /// obstacles.
    pub fn clearance(&self, q: [f64; N]) -> f64 {
        arm_clearance(&self.chain.joint_positions(&q), self.radii, self.obstacles)
            .unwrap_or(f64::INFINITY)
    }
    /// The obstacle nearest to the arm at `q` (rad): its index and clearance (m).
    pub fn nearest_obstacle(&self, q: [f64; N]) -> Option<(usize, f64)> {
        let joints = self.chain.joint_positions(&q);
        self.obstacles
            .iter()
            .enumerate()
            .map(|(k, o)| {
                let c = arm_clearance(&joints, self.radii, std::slice::from_ref(o))
                    .unwrap_or(f64::INFINITY);
                (k, c)
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
    }
    /// Smallest clearance over `samples` + 1 evenly spaced points of a path (m).
    pub fn path_clearance(&self, path: &dyn JointPath<N>, samples: usize) -> f64 {
        if self.obstacles.is_empty() {
            return f64::INFINITY;
        }
        (0..=samples)
            .map(|k| self.clearance(path.eval(k as f64 / samples as f64)[0]))
            .fold(f64::INFINITY, f64::min)
    }
}
