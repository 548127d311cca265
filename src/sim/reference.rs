//! The reference engine: RK4 of the model's own dynamics.

use super::{Engine, State, StepReport};
use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::{xdot, Chain};
use crate::base::ode::rk4;
use crate::error::Result;

/// RK4 on the analytic model; exact to round-off when steps end at every switch.
/// With obstacles, its clearance is the exact geometry of the link capsules
/// ([`crate::base::geometry::arm_clearance`]), a third opinion beside the engines' own.
pub struct Reference {
    chain: Chain<2>,
    x: [f64; 4],
    radii: Vec<f64>,
    obstacles: Vec<Obstacle>,
}

impl Reference {
    pub fn new(chain: Chain<2>) -> Self {
        Reference {
            chain,
            x: [0.0; 4],
            radii: Vec::new(),
            obstacles: Vec::new(),
        }
    }
    /// With link capsules of `radii` (m) and obstacles for the clearance.
    pub fn with_obstacles(chain: Chain<2>, radii: &[f64], obstacles: &[Obstacle]) -> Self {
        Reference {
            radii: radii.to_vec(),
            obstacles: obstacles.to_vec(),
            ..Self::new(chain)
        }
    }
    fn clearance_now(&self) -> Option<f64> {
        let joints = self.chain.joint_positions(&[self.x[0], self.x[2]]);
        arm_clearance(&joints, &self.radii, &self.obstacles)
    }
}

impl Engine for Reference {
    fn name(&self) -> String {
        "reference".into()
    }
    fn reset(&mut self, x: &State) -> Result<()> {
        self.x = [x.q[0], x.qd[0], x.q[1], x.qd[1]];
        Ok(())
    }
    fn step(&mut self, u: &[f64], dt: f64) -> Result<StepReport> {
        let uu = [u[0], u[1]];
        self.x = rk4(&self.x, dt, |x| xdot(&self.chain, x, &uu));
        Ok(StepReport {
            applied: u.to_vec(),
            clearance: self.clearance_now(),
        })
    }
    fn clearance(&self) -> Option<f64> {
        self.clearance_now()
    }
    fn torque_limits(&self) -> Option<Vec<f64>> {
        Some(self.chain.umax.to_vec())
    }
    fn state(&self) -> State {
        State {
            q: vec![self.x[0], self.x[2]],
            qd: vec![self.x[1], self.x[3]],
        }
    }
}
