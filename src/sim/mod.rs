//! Engines that replay a torque schedule open loop, behind one trait, and the replay
//! loop they share: steps cut exactly at every switch, torques and clearance checked.

/// MuJoCo 2.2.2 through FFI: the engine (safe code only).
#[cfg(feature = "mujoco")]
pub mod mujoco;
/// MuJoCo's raw bindings, the C error shim's declarations and the one safe owner of model + data.
#[cfg(feature = "mujoco")]
pub mod mujoco_ffi;
/// The arm as a Rapier multibody, with obstacles as colliders.
pub mod rapier;
pub mod reference;

use crate::base::schedule::Schedule;
use crate::error::{Error, Result};
use serde::Serialize;

/// Whether an engine is compiled into this build (MuJoCo is the cargo feature `mujoco`).
pub fn built(engine: &str) -> bool {
    matches!(engine, "reference" | "rapier") || (engine == "mujoco" && cfg!(feature = "mujoco"))
}

/// The error for an engine this build lacks.
pub fn not_built(engine: &str) -> Error {
    Error::Engine {
        engine: engine.into(),
        message: "not built into this binary (build with the cargo feature `mujoco`)".into(),
    }
}

/// Joint positions (rad) and rates (rad/s).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct State {
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
}

impl State {
    /// At rest at `q`.
    pub fn rest(q: &[f64]) -> Self {
        State {
            q: q.to_vec(),
            qd: vec![0.0; q.len()],
        }
    }
    /// The paper's order: [q1, q1', q2, q2', ...] (for the 2-link arm [phi, phi', psi, psi']).
    pub fn interleaved(&self) -> Vec<f64> {
        self.q
            .iter()
            .zip(&self.qd)
            .flat_map(|(a, b)| [*a, *b])
            .collect()
    }
    /// Max abs difference of all components.
    pub fn max_abs_diff(&self, o: &State) -> f64 {
        self.interleaved()
            .iter()
            .zip(o.interleaved())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    }
}

/// What an engine reports about one step it took.
#[derive(Clone, Debug, Default)]
pub struct StepReport {
    /// Joint torques the engine really applied during the step (N m).
    pub applied: Vec<f64>,
    /// Smallest signed distance between any link and any obstacle (m), where known.
    pub clearance: Option<f64>,
}

/// A physics engine (or integrator) that can replay torques open loop.
pub trait Engine {
    /// Short name used in reports ("reference", "mujoco", "rapier").
    fn name(&self) -> String;
    /// Puts the arm at `x`.
    fn reset(&mut self, x: &State) -> Result<()>;
    /// Advances by `dt` seconds with joint torques `u` (N m) held constant.
    fn step(&mut self, u: &[f64], dt: f64) -> Result<StepReport>;
    /// The current state.
    fn state(&self) -> State;
    /// Signed clearance at the current state (m), where the engine has obstacles.
    fn clearance(&self) -> Option<f64> {
        None
    }
    /// The engine's own torque limits (N m), e.g. MuJoCo's ctrlrange; the replay counts
    /// a violation against the tighter of these and the schedule's limits.
    fn torque_limits(&self) -> Option<Vec<f64>> {
        None
    }
}

/// One replay: the state after every step and what the checks found.
#[derive(Clone, Debug, Serialize)]
pub struct Replay {
    pub engine: String,
    /// Time of each recorded state, from 0 (s).
    pub times: Vec<f64>,
    pub states: Vec<State>,
    /// Torques as applied at each step (N m), one row per step.
    pub applied: Vec<Vec<f64>>,
    pub final_state: State,
    /// Max |u| as applied per joint (N m).
    pub max_abs_torque: Vec<f64>,
    /// Steps where an applied torque exceeded its limit.
    pub torque_violations: usize,
    /// Smallest signed clearance over the replay (m); None without obstacles.
    pub min_clearance: Option<f64>,
    /// Signed clearance after each step (m); empty without obstacles.
    pub clearances: Vec<f64>,
    pub steps: usize,
    pub wall_s: f64,
}

/// Tolerance on applied |u| beyond the limit before a step counts as a violation (N m):
/// engines apply the schedule's f64 torques, so anything beyond round-off is real.
pub const TORQUE_TOL: f64 = 1e-9;

/// Replays `schedule` from `x0` with steps no longer than `dt`, each ending exactly at
/// every switch.
pub fn replay(engine: &mut dyn Engine, schedule: &Schedule, x0: &State, dt: f64) -> Result<Replay> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::invalid("replay", "dt", dt, "must be finite and > 0"));
    }
    let start = std::time::Instant::now();
    engine.reset(x0)?;
    let n = schedule.dof();
    let mut times = vec![0.0];
    let mut states = vec![engine.state()];
    let mut applied = Vec::new();
    let mut max_abs = vec![0.0f64; n];
    let mut violations = 0;
    let mut min_clear = engine.clearance();
    let mut clearances = Vec::new();
    let limits: Vec<f64> = match engine.torque_limits() {
        Some(l) => schedule
            .limits()
            .iter()
            .zip(&l)
            .map(|(a, b)| a.min(*b))
            .collect(),
        None => schedule.limits().to_vec(),
    };
    for (arc, h, t) in schedule.steps(dt) {
        let rep = engine.step(&schedule.arcs()[arc].u, h)?;
        let s = engine.state();
        if let Some(bad) = s.interleaved().iter().position(|v| !v.is_finite()) {
            return Err(Error::Engine {
                engine: engine.name(),
                message: format!(
                    "state component {bad} is not finite at step {} (t = {t} s)",
                    times.len()
                ),
            });
        }
        let mut violated = false;
        for (j, &u) in rep.applied.iter().enumerate() {
            max_abs[j] = max_abs[j].max(u.abs());
            violated |= u.abs() > limits[j] + TORQUE_TOL;
        }
        violations += violated as usize;
        if let Some(c) = rep.clearance {
            min_clear = Some(min_clear.map_or(c, |m: f64| m.min(c)));
            clearances.push(c);
        }
        applied.push(rep.applied);
        times.push(t);
        states.push(s);
    }
    if let Some(c) = engine.clearance() {
        min_clear = Some(min_clear.map_or(c, |m: f64| m.min(c)));
    }
    let final_state = states.last().cloned().expect("at least the initial state");
    Ok(Replay {
        engine: engine.name(),
        steps: times.len() - 1,
        times,
        states,
        applied,
        final_state,
        max_abs_torque: max_abs,
        torque_violations: violations,
        min_clearance: min_clear,
        clearances,
        wall_s: start.elapsed().as_secs_f64(),
    })
}
