//! The reference engine: RK4 of the model's own dynamics.

use super::{Engine, State, StepReport};
use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::AnyChain;
use crate::error::{Error, Result};

/// RK4 on the analytic model of any number of joints; exact to round-off when steps end
/// at every switch. With obstacles, its clearance is the exact geometry of the link
/// capsules ([`crate::base::geometry::arm_clearance`]), a third opinion beside the
/// engines' own.
pub struct Reference {
    chain: AnyChain,
    q: Vec<f64>,
    qd: Vec<f64>,
    radii: Vec<f64>,
    obstacles: Vec<Obstacle>,
}

impl Reference {
    pub fn new(chain: impl Into<AnyChain>) -> Self {
        let chain = chain.into();
        let n = chain.dof();
        Reference {
            chain,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            radii: Vec::new(),
            obstacles: Vec::new(),
        }
    }
    /// With link capsules of `radii` (m) and obstacles for the clearance.
    pub fn with_obstacles(
        chain: impl Into<AnyChain>,
        radii: &[f64],
        obstacles: &[Obstacle],
    ) -> Self {
        Reference {
            radii: radii.to_vec(),
            obstacles: obstacles.to_vec(),
            ..Self::new(chain)
        }
    }
    fn clearance_now(&self) -> Option<f64> {
        let joints = self.chain.joint_positions(&self.q);
        arm_clearance(&joints, &self.radii, &self.obstacles)
    }
    fn check_len(&self, what: &str, v: &[f64]) -> Result<()> {
        let n = self.chain.dof();
        if v.len() != n {
            return Err(Error::Engine {
                engine: "reference".into(),
                message: format!("{what}: {} values for {n} joints", v.len()),
            });
        }
        Ok(())
    }
}

impl Engine for Reference {
    fn name(&self) -> String {
        "reference".into()
    }
    fn reset(&mut self, x: &State) -> Result<()> {
        self.check_len("reset: joint angles", &x.q)?;
        self.check_len("reset: joint rates", &x.qd)?;
        self.q.clone_from(&x.q);
        self.qd.clone_from(&x.qd);
        Ok(())
    }
    fn step(&mut self, u: &[f64], dt: f64) -> Result<StepReport> {
        self.check_len("step: torques", u)?;
        (self.q, self.qd) = self.chain.rk4_step(&self.q, &self.qd, u, dt);
        Ok(StepReport {
            applied: u.to_vec(),
            clearance: self.clearance_now(),
        })
    }
    fn clearance(&self) -> Option<f64> {
        self.clearance_now()
    }
    fn torque_limits(&self) -> Option<Vec<f64>> {
        Some(self.chain.umax())
    }
    fn state(&self) -> State {
        State {
            q: self.q.clone(),
            qd: self.qd.clone(),
        }
    }
}
