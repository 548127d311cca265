//! The reference engine: RK4 of the model's own dynamics.

use super::{Engine, State, StepReport};
use crate::base::dynamics::Dynamics;
use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::{to_array, AnyChain};
use crate::base::ode::rk4_second_order;
use crate::error::{Error, Result};

/// RK4 on any model ([`Dynamics`]) of any number of joints; exact to round-off when steps
/// end at every switch. With obstacles, its clearance is the exact geometry of the link
/// capsules ([`crate::base::geometry::arm_clearance`]), a third opinion beside the
/// engines' own.
pub struct Reference {
    model: Box<dyn Stepper>,
    q: Vec<f64>,
    qd: Vec<f64>,
    radii: Vec<f64>,
    obstacles: Vec<Obstacle>,
}

/// A model with its joint count fixed at compile time, seen through slices: the engine
/// asks it once per step (the RK4 stages inside are monomorphised).
trait Stepper: Send + Sync {
    fn dof(&self) -> usize;
    /// One RK4 step of length `h` (s) from (q, qd) under constant torques `u`.
    fn rk4_step(&self, q: &[f64], qd: &[f64], u: &[f64], h: f64) -> (Vec<f64>, Vec<f64>);
    fn joint_positions(&self, q: &[f64]) -> Vec<[f64; 2]>;
    fn torque_limits(&self) -> Vec<f64>;
}

struct Typed<M, const N: usize>(M);

impl<M: Dynamics<N> + Send, const N: usize> Stepper for Typed<M, N> {
    fn dof(&self) -> usize {
        N
    }
    fn rk4_step(&self, q: &[f64], qd: &[f64], u: &[f64], h: f64) -> (Vec<f64>, Vec<f64>) {
        let u: [f64; N] = to_array(u);
        let (q, qd) = rk4_second_order(&to_array(q), &to_array(qd), h, |q, qd| {
            self.0.accel(q, qd, &u)
        });
        (q.to_vec(), qd.to_vec())
    }
    fn joint_positions(&self, q: &[f64]) -> Vec<[f64; 2]> {
        self.0.joint_positions(&to_array(q))
    }
    fn torque_limits(&self) -> Vec<f64> {
        self.0.torque_limits().to_vec()
    }
}

impl Reference {
    /// The engine on a planar chain (the closed form).
    pub fn new(chain: impl Into<AnyChain>) -> Self {
        crate::with_chain!(chain.into(), c => Self::with_model(c))
    }
    /// The engine on any model with `N` joints.
    pub fn with_model<M: Dynamics<N> + Send + 'static, const N: usize>(model: M) -> Self {
        Reference {
            model: Box::new(Typed(model)),
            q: vec![0.0; N],
            qd: vec![0.0; N],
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
        let joints = self.model.joint_positions(&self.q);
        arm_clearance(&joints, &self.radii, &self.obstacles)
    }
    fn check_len(&self, what: &str, v: &[f64]) -> Result<()> {
        let n = self.model.dof();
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
        (self.q, self.qd) = self.model.rk4_step(&self.q, &self.qd, u, dt);
        Ok(StepReport {
            applied: u.to_vec(),
            clearance: self.clearance_now(),
        })
    }
    fn clearance(&self) -> Option<f64> {
        self.clearance_now()
    }
    fn torque_limits(&self) -> Option<Vec<f64>> {
        Some(self.model.torque_limits())
    }
    fn state(&self) -> State {
        State {
            q: self.q.clone(),
            qd: self.qd.clone(),
        }
    }
}
