//! The Rapier engine: the arm as a Rapier 0.36 (`rapier2d-f64`) multibody.
//!
//! Built from the [`ArmSpec`], never from hand-copied numbers: a fixed base body at the
//! origin and one dynamic body per link, joined by multibody revolute joints (reduced
//! coordinates, so the joint coordinates are the state and are never wrapped). Each link
//! body gets explicit mass properties from [`body_mass_properties`] (the tip load folded
//! into the last link), and its joint damping is the model's viscous friction (zero for the
//! paper's arm; Rapier's default is 0.1 per DoF). Gravity comes from the model file; no body
//! sleeps.
//!
//! Obstacles are real colliders on the base; each link carries a capsule collider
//! (radius [`LinkSpec::radius_m`](crate::base::model::LinkSpec), from its joint to the next joint or
//! the tip) with zero density, as a sensor and in no collision group, so no contact force
//! ever acts and the bodies' mass properties stay exactly the model's. The signed distance
//! between every link and every obstacle comes from parry's contact query (negative on
//! overlap) at the end of every step (not of every substep).
//!
//! Rapier's multibody integrator is semi-implicit Euler, so the replay error is first order
//! in dt: see [`DEFAULT_DT`] and the measured table in `tests/rapier.rs`.

use super::{Engine, State, StepReport};
use crate::base::geometry::Obstacle;
use crate::base::model::{body_mass_properties, ArmSpec};
use crate::error::{Error, Result};
use rapier2d_f64::parry;
use rapier2d_f64::prelude::*;

/// Replay step (s) of the default options: with 10 substeps Rapier integrates at 1e-5 s
/// inside each step. The four paper examples' final states then match the reference to
/// 3.2e-4 at worst (body torques; 5.2e-4 with motors), inside the required 1e-3. Same error
/// as 1 substep at dt = 1e-5 but about 3x cheaper (8.5 vs 2.4 us per step, 10x fewer
/// steps), and 10x fewer recorded states.
pub const DEFAULT_DT: f64 = 1e-4;

/// How the joint torques reach Rapier.
///
/// Final-state error against the reference, max over the four paper examples (effective
/// step dt / substeps = 1e-5): body torques 3.2e-4, motors 5.2e-4. Motors are closer on
/// types 1-3 (by 2.5x-4x) but 2.4x worse on type 4, so the worst case, which every
/// tolerance must cover, favours body torques; they also keep the torque inside Rapier's
/// linearly implicit Coriolis solve, where a motor impulse bypasses it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TorqueMode {
    /// Equal and opposite body torques per joint: `u1` on link 1 (its reaction on the fixed
    /// base does nothing), `+u2` on link 2 and `-u2` on link 1; reset every step (Rapier's
    /// user torques accumulate). The default.
    BodyTorques,
    /// Force-based joint motors, saturated: a target velocity far out of reach in the sign
    /// of the torque and `max_force = |u|`, so the solver's impulse is clamped at exactly
    /// `|u| dt` per substep.
    Motors,
}

/// Options of the Rapier engine.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RapierOptions {
    /// Solver substeps per step (`num_solver_iterations`): Rapier integrates at
    /// dt / substeps, so the error falls as 1 / substeps (it equals a 1-substep run at that
    /// step), while the cost per step is about 1.5 + 0.7 substeps us.
    pub substeps: usize,
    pub torque_mode: TorqueMode,
}

impl Default for RapierOptions {
    /// The measured best: 10 substeps (see [`DEFAULT_DT`]) and body torques (see
    /// [`TorqueMode`]).
    fn default() -> Self {
        RapierOptions {
            substeps: 10,
            torque_mode: TorqueMode::BodyTorques,
        }
    }
}

/// Distance beyond which parry reports no contact (m); far beyond any arm, so every query
/// returns the signed distance.
const PREDICTION: f64 = 1.0e3;

/// Target speed of a saturated motor (rad/s): never reached, so the motor always pushes
/// with its full `max_force`.
const MOTOR_TARGET_VEL: f64 = 1.0e9;

/// Damping of a saturated motor (N m s / rad): large, so the motor is a rigid velocity
/// constraint whose impulse is always clamped at `max_force * dt`.
const MOTOR_DAMPING: f64 = 1.0e12;

/// The arm in Rapier; see the module docs.
pub struct RapierEngine {
    world: PhysicsWorld,
    links: Vec<RigidBodyHandle>,
    /// Joint handles; joint `i` drives link `i`.
    joints: Vec<MultibodyJointHandle>,
    link_colliders: Vec<ColliderHandle>,
    obstacle_colliders: Vec<ColliderHandle>,
    opts: RapierOptions,
    contact_steps: usize,
    steps: usize,
    /// The model's torque limits (N m).
    umax: Vec<f64>,
}

/// The links of `spec` as dynamic bodies with the model's mass properties, each with its
/// sensor capsule, joined to `base` and to each other by multibody revolute joints: the
/// bodies, the joints (joint `i` drives link `i`) and the capsules.
fn insert_links(
    world: &mut PhysicsWorld,
    base: RigidBodyHandle,
    spec: &ArmSpec,
) -> Result<(
    Vec<RigidBodyHandle>,
    Vec<MultibodyJointHandle>,
    Vec<ColliderHandle>,
)> {
    let n = spec.dof();
    let mut links = Vec::with_capacity(n);
    let mut joints = Vec::with_capacity(n);
    let mut link_colliders = Vec::with_capacity(n);
    let mut parent = base;
    let mut anchor = Vector::ZERO; // joint position on the parent body
    let mut x = 0.0; // joint position in the initial (q = 0) pose, along +x
    for l in &spec.links {
        let (m, s, j) = body_mass_properties(l);
        let com = s / m;
        let i_com = j - m * com * com;
        let body = world.insert_body(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(x, 0.0))
                .additional_mass_properties(MassProperties::new(Vector::new(com, 0.0), m, i_com))
                .can_sleep(false),
        );
        let capsule = ColliderBuilder::capsule_from_endpoints(
            Vector::ZERO,
            Vector::new(l.length_m, 0.0),
            l.radius_m,
        )
        .density(0.0)
        .sensor(true)
        .collision_groups(InteractionGroups::none())
        .solver_groups(InteractionGroups::none());
        link_colliders.push(world.insert_collider(capsule, Some(body)));
        let joint = RevoluteJointBuilder::new()
            .local_anchor1(anchor)
            .local_anchor2(Vector::ZERO)
            .contacts_enabled(false);
        let h = world
            .insert_multibody_joint(parent, body, joint)
            .ok_or_else(|| Error::Engine {
                engine: "rapier".into(),
                message: format!("cannot join link `{}` to its parent", l.name),
            })?;
        links.push(body);
        joints.push(h);
        parent = body;
        anchor = Vector::new(l.length_m, 0.0);
        x += l.length_m;
    }
    Ok((links, joints, link_colliders))
}

/// The obstacles as real colliders on `base`.
fn insert_obstacles(
    world: &mut PhysicsWorld,
    base: RigidBodyHandle,
    obstacles: &[Obstacle],
) -> Result<Vec<ColliderHandle>> {
    let mut obstacle_colliders = Vec::with_capacity(obstacles.len());
    for (i, o) in obstacles.iter().enumerate() {
        let builder = match o {
            Obstacle::Circle { center_m, radius_m } => {
                ColliderBuilder::ball(*radius_m).translation(Vector::new(center_m[0], center_m[1]))
            }
            Obstacle::Polygon { vertices_m } => {
                let pts = vertices_m.iter().map(|v| Vector::new(v[0], v[1])).collect();
                ColliderBuilder::convex_polyline(pts).ok_or_else(|| {
                    Error::invalid(
                        format!("rapier: obstacles[{i}]"),
                        "vertices_m",
                        format!("{vertices_m:?}"),
                        "Rapier rejects this convex polygon",
                    )
                })?
            }
        };
        obstacle_colliders.push(world.insert_collider(builder, Some(base)));
    }
    Ok(obstacle_colliders)
}

impl RapierEngine {
    /// Builds the arm of `spec` (1 to 6 links) and the `obstacles` in a Rapier world.
    pub fn new(spec: &ArmSpec, obstacles: &[Obstacle], opts: RapierOptions) -> Result<Self> {
        spec.validate(&spec.name)?;
        let n = spec.dof();
        if opts.substeps == 0 {
            return Err(Error::invalid(
                "rapier options",
                "substeps",
                0,
                "must be >= 1",
            ));
        }
        for (i, o) in obstacles.iter().enumerate() {
            o.validate(&format!("rapier: obstacles[{i}]"))?;
        }

        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(spec.gravity_mps2[0], spec.gravity_mps2[1]);
        world.integration_parameters.num_solver_iterations = opts.substeps;

        let base = world.insert_body(RigidBodyBuilder::fixed());
        let (links, joints, link_colliders) = insert_links(&mut world, base, spec)?;
        let obstacle_colliders = insert_obstacles(&mut world, base, obstacles)?;

        let mut engine = RapierEngine {
            world,
            links,
            joints,
            link_colliders,
            obstacle_colliders,
            opts,
            contact_steps: 0,
            steps: 0,
            umax: spec.torque_limits(),
        };
        engine.settle(spec)?;
        engine.reset(&State::at_rest(&vec![0.0; n]))?;
        Ok(engine)
    }

    /// Settles the root as fixed (the multibody starts with a free root), then sets the
    /// joint damping to the model's viscous friction (Rapier's default is 0.1 per DoF).
    fn settle(&mut self, spec: &ArmSpec) -> Result<()> {
        let n = spec.dof();
        let bodies = &self.world.bodies;
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints[0])
            .expect("joint just inserted");
        mb.forward_kinematics(bodies, true);
        if mb.ndofs() != n {
            return Err(Error::Engine {
                engine: "rapier".into(),
                message: format!(
                    "the multibody has {} DoFs, expected {n} (fixed base, {n} revolute joints)",
                    mb.ndofs()
                ),
            });
        }
        for (i, l) in spec.links.iter().enumerate() {
            let dof = self.dof_index(i);
            let (mb, _) = self
                .world
                .multibody_joints
                .get_mut(self.joints[0])
                .expect("joint exists");
            mb.damping_mut()[dof] = l.viscous_friction_nms;
        }
        Ok(())
    }

    /// Index of joint `i`'s DoF in the multibody's generalized coordinates.
    fn dof_index(&self, i: usize) -> usize {
        let (mb, link) = self
            .world
            .multibody_joints
            .get(self.joints[i])
            .expect("joint exists");
        mb.link(link).expect("link exists").assembly_id()
    }

    /// The options this engine was built with.
    pub fn options(&self) -> RapierOptions {
        self.opts
    }

    /// Steps since the last reset whose end state had a link overlapping an obstacle
    /// (signed distance < 0).
    pub fn contact_steps(&self) -> usize {
        self.contact_steps
    }

    /// Steps since the last reset.
    pub fn steps(&self) -> usize {
        self.steps
    }

    /// Signed distance of every link to every obstacle at the current state (m), row per
    /// link, column per obstacle.
    pub fn distances(&self) -> Vec<Vec<f64>> {
        self.link_colliders
            .iter()
            .zip(&self.links)
            .map(|(&lc, &lb)| {
                let link = &self.world.colliders[lc];
                // The body's current pose (reset moves bodies without syncing colliders).
                let pose1 = *self.world.bodies[lb].position()
                    * link.position_wrt_parent().copied().unwrap_or_default();
                self.obstacle_colliders
                    .iter()
                    .map(|&oc| {
                        let obs = &self.world.colliders[oc];
                        signed_distance(&pose1, link.shape(), obs.position(), obs.shape())
                    })
                    .collect()
            })
            .collect()
    }

    /// World poses of the link bodies (joint position (m) and absolute angle (rad)), as
    /// Rapier has them.
    pub fn link_poses(&self) -> Vec<([f64; 2], f64)> {
        self.links
            .iter()
            .map(|&h| {
                let p = self.world.bodies[h].position();
                ([p.translation.x, p.translation.y], p.rotation.angle())
            })
            .collect()
    }

    fn engine_err(&self, message: String) -> Error {
        Error::Engine {
            engine: self.name(),
            message,
        }
    }
}

/// Signed distance between two shapes (m): parry's contact distance, negative on overlap.
fn signed_distance(
    pos1: &Pose,
    s1: &dyn parry::shape::Shape,
    pos2: &Pose,
    s2: &dyn parry::shape::Shape,
) -> f64 {
    match parry::query::contact(pos1, s1, pos2, s2, PREDICTION) {
        Ok(Some(c)) => c.dist,
        // Farther than PREDICTION, or a pair without a contact query: plain distance
        // (exact when separated).
        _ => parry::query::distance(pos1, s1, pos2, s2).map_or(f64::INFINITY, |d| d.distance),
    }
}

impl Engine for RapierEngine {
    fn name(&self) -> String {
        "rapier".into()
    }
    fn torque_limits(&self) -> Option<Vec<f64>> {
        Some(self.umax.clone())
    }

    fn reset(&mut self, x: &State) -> Result<()> {
        let n = self.joints.len();
        if x.q.len() != n || x.qd.len() != n {
            return Err(self.engine_err(format!(
                "reset: state has {} positions and {} rates, expected {n} and {n}",
                x.q.len(),
                x.qd.len()
            )));
        }
        if let Some(bad) = x.interleaved().iter().position(|v| !v.is_finite()) {
            return Err(self.engine_err(format!(
                "reset: state component {bad} is not finite: {:?}",
                x.interleaved()
            )));
        }
        let dofs: Vec<usize> = (0..n).map(|i| self.dof_index(i)).collect();
        let links: Vec<_> = (self.joints.iter())
            .map(|&j| self.world.multibody_joints.get(j).expect("joint exists").1)
            .collect();
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(self.joints[0])
            .expect("joint exists");
        // Coordinates: subtract the current value (exactly 0), then add the target (exact).
        let mut back = vec![0.0; mb.ndofs()];
        let mut to = vec![0.0; mb.ndofs()];
        for i in 0..n {
            back[dofs[i]] = -mb.link(links[i]).expect("link exists").joint().coords()[DIM];
            to[dofs[i]] = x.q[i];
        }
        mb.apply_displacements(&back);
        mb.apply_displacements(&to);
        {
            let mut v = mb.generalized_velocity_mut();
            for i in 0..n {
                v[dofs[i]] = x.qd[i];
            }
        }
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
        for &h in &self.links {
            let rb = &mut self.world.bodies[h];
            rb.reset_torques(false);
            rb.reset_forces(false);
        }
        self.contact_steps = 0;
        self.steps = 0;
        Ok(())
    }

    fn step(&mut self, u: &[f64], dt: f64) -> Result<StepReport> {
        if u.len() != self.joints.len() {
            return Err(self.engine_err(format!(
                "step: {} torques for {} joints",
                u.len(),
                self.joints.len()
            )));
        }
        if let Some(bad) = u.iter().position(|v| !v.is_finite()) {
            return Err(self.engine_err(format!(
                "step: torque u{} = {} is not finite",
                bad + 1,
                u[bad]
            )));
        }
        if !(dt.is_finite() && dt > 0.0) {
            return Err(self.engine_err(format!("step: dt = {dt} must be finite and > 0")));
        }
        self.world.integration_parameters.dt = dt;
        match self.opts.torque_mode {
            TorqueMode::BodyTorques => {
                // Joint i's torque acts +u_i on link i and -u_i on link i-1 (the base for
                // joint 1, which is fixed).
                let net = (0..u.len()).map(|i| u[i] - u.get(i + 1).copied().unwrap_or(0.0));
                for (h, t) in self.links.iter().zip(net) {
                    let rb = &mut self.world.bodies[*h];
                    rb.reset_torques(false);
                    rb.add_torque(t, false);
                }
            }
            TorqueMode::Motors => {
                for (i, &ui) in u.iter().enumerate() {
                    let (mb, link) = self
                        .world
                        .multibody_joints
                        .get_mut(self.joints[i])
                        .expect("joint exists");
                    let data = &mut mb.link_mut(link).expect("link exists").joint.data;
                    let target = if ui >= 0.0 {
                        MOTOR_TARGET_VEL
                    } else {
                        -MOTOR_TARGET_VEL
                    };
                    data.set_motor_model(JointAxis::AngX, MotorModel::ForceBased);
                    data.set_motor(JointAxis::AngX, 0.0, target, 0.0, MOTOR_DAMPING);
                    data.set_motor_max_force(JointAxis::AngX, ui.abs());
                }
            }
        }
        self.world.step();
        self.steps += 1;
        let s = self.state();
        if let Some(bad) = s.interleaved().iter().position(|v| !v.is_finite()) {
            return Err(self.engine_err(format!(
                "state component {bad} is not finite after step {}",
                self.steps
            )));
        }
        let clearance = self.clearance();
        if clearance.is_some_and(|c| c < 0.0) {
            self.contact_steps += 1;
        }
        Ok(StepReport {
            applied: u.to_vec(),
            clearance,
        })
    }

    fn state(&self) -> State {
        let (mb, _) = self
            .world
            .multibody_joints
            .get(self.joints[0])
            .expect("joint exists");
        let v = mb.generalized_velocity();
        let n = self.joints.len();
        let mut q = vec![0.0; n];
        let mut qd = vec![0.0; n];
        for i in 0..n {
            let (mb, link) = self
                .world
                .multibody_joints
                .get(self.joints[i])
                .expect("joint exists");
            let l = mb.link(link).expect("link exists");
            q[i] = l.joint().coords()[DIM];
            qd[i] = v[l.assembly_id()];
        }
        State { q, qd }
    }

    fn clearance(&self) -> Option<f64> {
        if self.obstacle_colliders.is_empty() {
            return None;
        }
        Some(
            self.distances()
                .iter()
                .flatten()
                .copied()
                .fold(f64::INFINITY, f64::min),
        )
    }
}
