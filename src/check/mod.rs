//! Checks: one type per check ([`Check`]), listed once in [`CHECKS`], each judging
//! either the plan or one engine's replay of it against what the scenario expects.
//!
//! A check measures; it does not solve. The independent answers some checks compare
//! with (the switching-time method, a tie's other extremal) are computed in the plan
//! stage and handed over as the plan's [`crate::plan::outcome::Evidence`].
//!
//! To add a check: write a type in `plan.rs` or `engine.rs` that implements [`Check`]
//! (its name, the trial it judges, its default tolerance if it has one, and how it
//! measures), and add it to [`CHECKS`]. Scenario files can then name it in
//! `expect.must_fail`, and every trial of its kind runs it.

pub mod engine;
pub mod expect;
pub mod plan;

use crate::base::geometry::Obstacle;
use crate::base::model::{ArmSpec, Chain};
use crate::plan::outcome::Plan;
use crate::sim::{EngineConfig, EngineKind, Replay};
use expect::{EngineTolerances, Expect};
use serde::Serialize;

/// Which trial a check judges.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Judges {
    /// The plan itself (the trial `plan`).
    Plan,
    /// One engine's replay of the plan (the trials `reference`, `mujoco`, `rapier`).
    Engine,
}

/// What a check measured: its value, its limit, whether it passed, and why.
#[derive(Clone, Debug, Serialize)]
pub struct Outcome {
    pub name: &'static str,
    pub value: f64,
    pub limit: f64,
    pub passed: bool,
    pub detail: String,
}

impl Outcome {
    /// Passes when `value <= limit`.
    pub fn at_most(name: &'static str, value: f64, limit: f64, what: &str) -> Outcome {
        let passed = value <= limit;
        Outcome {
            name,
            value,
            limit,
            passed,
            detail: format!(
                "{what} = {value:.3e} {} {limit:.3e}",
                if passed { "<=" } else { "exceeds the limit" }
            ),
        }
    }
    /// Passes when `value >= limit`.
    pub fn at_least(name: &'static str, value: f64, limit: f64, what: &str) -> Outcome {
        let passed = value >= limit;
        Outcome {
            name,
            value,
            limit,
            passed,
            detail: format!(
                "{what} = {value:.6} {} {limit:.6}",
                if passed { ">=" } else { "is below the limit" }
            ),
        }
    }
    /// A yes/no outcome (value 0 when passed, 1 when not).
    pub fn flag(name: &'static str, passed: bool, detail: String) -> Outcome {
        Outcome {
            name,
            value: if passed { 0.0 } else { 1.0 },
            limit: 0.0,
            passed,
            detail,
        }
    }
}

/// The scenario as the checks see it.
#[derive(Clone, Copy, Debug)]
pub struct Setting<'a> {
    pub spec: &'a ArmSpec,
    pub chain: &'a Chain<2>,
    pub obstacles: &'a [Obstacle],
    /// The smallest signed link-obstacle distance allowed (m).
    pub margin: f64,
    pub expect: &'a Expect,
}

/// What a plan check judges.
#[derive(Clone, Copy, Debug)]
pub struct PlanCtx<'a> {
    pub setting: Setting<'a>,
    pub plan: &'a Plan,
}

/// What an engine check judges: the engine's replay, and the other engines' where they
/// ran.
#[derive(Clone, Copy, Debug)]
pub struct EngineCtx<'a> {
    pub setting: Setting<'a>,
    pub plan: &'a Plan,
    pub engine: &'a EngineConfig,
    /// The scenario's tolerances for this engine (None: the defaults).
    pub tolerances: &'a EngineTolerances,
    pub replay: &'a Replay,
    pub reference: Option<&'a Replay>,
    pub mujoco: Option<&'a Replay>,
}

/// One check.
pub trait Check: Sync {
    /// Its name, as scenario files and reports spell it.
    fn name(&self) -> &'static str;
    /// The trial it judges.
    fn judges(&self) -> Judges;
    /// Its limit where the scenario sets none (engine checks with a tolerance).
    fn default_limit(&self, _ctx: &EngineCtx) -> Option<f64> {
        None
    }
    /// A plan check's outcome; None where it does not apply.
    fn measure_plan(&self, _ctx: &PlanCtx) -> Option<Outcome> {
        None
    }
    /// An engine check's outcome; None where it does not apply.
    fn measure_engine(&self, _ctx: &EngineCtx) -> Option<Outcome> {
        None
    }
}

/// Every check, in the order a trial runs them.
pub static CHECKS: &[&dyn Check] = &[
    &plan::PlanMade,
    &plan::Certificate,
    &plan::SecondMethod,
    &plan::PlanTorque,
    &plan::PlanJointLimits,
    &plan::PlanClearance,
    &plan::VsFreeOptimum,
    &plan::FreeCollides,
    &plan::Optimal,
    &plan::ExpectedT,
    &plan::Switches,
    &plan::PaperType,
    &plan::PsiB,
    &plan::Tie,
    &engine::Replayed,
    &engine::FinalVsPlan,
    &engine::FinalVsGoal,
    &engine::FinalVsReference,
    &engine::FinalVsMujoco,
    &engine::Torque,
    &engine::JointLimits,
    &engine::Clearance,
];

/// Every check's name.
pub fn names() -> Vec<&'static str> {
    CHECKS.iter().map(|c| c.name()).collect()
}

/// The check of a name.
pub fn find(name: &str) -> Option<&'static dyn Check> {
    CHECKS.iter().copied().find(|c| c.name() == name)
}

/// The plan trial's outcomes (after `plan` itself), in registry order.
pub fn plan_outcomes(ctx: &PlanCtx) -> Vec<Outcome> {
    CHECKS
        .iter()
        .filter(|c| c.judges() == Judges::Plan)
        .filter_map(|c| c.measure_plan(ctx))
        .collect()
}

/// An engine trial's outcomes (after `replay` itself), in registry order.
pub fn engine_outcomes(ctx: &EngineCtx) -> Vec<Outcome> {
    CHECKS
        .iter()
        .filter(|c| c.judges() == Judges::Engine)
        .filter_map(|c| c.measure_engine(ctx))
        .collect()
}

/// A trial's name: `plan` or the engine's.
pub fn trial_name(engine: Option<EngineKind>) -> &'static str {
    engine.map_or("plan", EngineKind::name)
}

/// The default tolerance of a final-state check (rad, rad/s): the engine's own part,
/// plus [`sampling_allowance`] on `final_vs_plan` and `final_vs_goal` for plans whose
/// torques were sampled into arcs of `sampled_s` (s). From measurements on the suite
/// (`docs/testing.md`, "Default tolerances"); a scenario may set its own.
pub fn default_tolerance(engine: &EngineConfig, check: &str, sampled_s: Option<f64>) -> f64 {
    let sampling = match (sampled_s, check) {
        (Some(h), "final_vs_plan" | "final_vs_goal") => sampling_allowance(engine.kind, h),
        _ => 0.0,
    };
    engine_tolerance(engine) + sampling
}

/// The part of a path or unrefined global plan's final-state error that its torque arcs
/// of `resolution_s` (s) make, not the engine: the plan's motion follows the continuous
/// torque profile, the replay its arcs' midpoint torques. Measured at 1 ms arcs on the
/// suite: reference and MuJoCo <= 3.8e-4, Rapier <= 6.8e-4 (`global_winding`); on
/// `global_winding` at 0.5 / 1 / 2 / 4 ms arcs 1.0e-4 / 3.8e-4 / 6.9e-4 / 9.2e-4
/// (Rapier 1.2e-3 at 4 ms). Allowed: 1e-3 (Rapier 2e-3) per ms of arc, never less than
/// at 1 ms.
pub fn sampling_allowance(engine: EngineKind, resolution_s: f64) -> f64 {
    let per_ms = if engine == EngineKind::Rapier {
        2e-3
    } else {
        1e-3
    };
    per_ms * (resolution_s / 1e-3).max(1.0)
}

/// The engine's own part of a final-state tolerance (rad, rad/s).
fn engine_tolerance(e: &EngineConfig) -> f64 {
    use crate::sim::Integrator;
    match e.kind {
        // RK4 at dt 1e-4 against the planner's RK6 prediction and the goal: <= 9.4e-11
        // on the suite; 1e-9 leaves a factor 10.
        EngineKind::Reference => 1e-9,
        EngineKind::Mujoco => match e.integrator.unwrap_or(Integrator::Rk4) {
            // RK4 cut at switches, dt 1e-3: <= 2.4e-9 on the suite (pi_psi0); RK4's error
            // goes as dt^4. 1e-8 at dt <= 1e-3 leaves a factor 4.
            Integrator::Rk4 => 1e-8 * (e.dt / 1e-3).powi(4).max(1.0),
            // Euler and implicit Euler are first order: 4.77e-3 at dt 1e-4 on type 4,
            // i.e. 48 dt; 100 dt leaves a factor 2.
            _ => 100.0 * e.dt,
        },
        // Rapier is first order: <= 3.2e-4 at dt 1e-4 with 10 substeps on the suite
        // (3.2 dt); 10 dt leaves a factor 3.
        EngineKind::Rapier => 10.0 * e.dt,
    }
}
