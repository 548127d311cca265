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
use crate::base::model::{AnyChain, ArmSpec};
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
        let verdict = if passed { "<=" } else { "exceeds the limit" };
        let detail = format!("{what} = {value:.3e} {verdict} {limit:.3e}");
        Outcome::compared(name, value, limit, passed, detail)
    }
    /// Passes when `value >= limit`.
    pub fn at_least(name: &'static str, value: f64, limit: f64, what: &str) -> Outcome {
        let passed = value >= limit;
        let verdict = if passed { ">=" } else { "is below the limit" };
        let detail = format!("{what} = {value:.6} {verdict} {limit:.6}");
        Outcome::compared(name, value, limit, passed, detail)
    }
    fn compared(name: &'static str, value: f64, limit: f64, passed: bool, detail: String) -> Self {
        Outcome {
            name,
            value,
            limit,
            passed,
            detail,
        }
    }
    /// A yes/no outcome (value 0 when passed, 1 when not).
    pub fn flag(name: &'static str, passed: bool, detail: String) -> Outcome {
        Outcome::compared(name, if passed { 0.0 } else { 1.0 }, 0.0, passed, detail)
    }
}

/// The scenario as the checks see it.
#[derive(Clone, Copy, Debug)]
pub struct Setting<'a> {
    pub spec: &'a ArmSpec,
    pub chain: &'a AnyChain,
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
    /// Each engine's estimated final-state error from its own convergence (rad, rad/s),
    /// by [`EngineKind::index`], where the pipeline could make one (see
    /// [`richardson_estimate`]).
    pub estimates: [Option<f64>; 3],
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

/// The factor on the step-error estimates in a default final-state limit. The estimate
/// is the leading term of the error; the factor covers what it misses (higher-order
/// terms, the steps cut at switches). On the suite the measured error against the
/// reference (itself within 1e-12 of its dt = 1e-5 s limit) was 0.98 - 1.02 times the
/// estimate for Rapier and 0.95 - 1.38 times for MuJoCo's RK4 (docs/testing.md, "Default
/// tolerances"); 3 leaves a factor of 2.2.
pub const RICHARDSON_FACTOR: f64 = 3.0;

/// The part of every default final-state limit that is not a step error (rad, rad/s):
/// the planners' own prediction and terminal accuracy (<= 9.4e-11 on the suite) and
/// round-off.
pub const LIMIT_FLOOR: f64 = 1e-9;

/// The estimated error of an engine's final state at step dt from its replays at dt and
/// 2 dt (rad, rad/s): Richardson's |x_dt - x_2dt| / (2^p - 1) for an integrator of
/// order p ([`EngineConfig::order`]).
pub fn richardson_estimate(
    order: i32,
    at_dt: &crate::sim::State,
    at_2dt: &crate::sim::State,
) -> f64 {
    at_dt.max_abs_diff(at_2dt) / (2f64.powi(order) - 1.0)
}

/// The estimated error of an engine's final state from its replay and one whose every
/// step is at most half as long (rad, rad/s): |x_h - x_(h/2)| 2^p / (2^p - 1), an upper
/// estimate where the second replay's steps are shorter still.
pub fn richardson_estimate_halved(
    order: i32,
    replay: &crate::sim::State,
    halved: &crate::sim::State,
) -> f64 {
    let r = 2f64.powi(order);
    replay.max_abs_diff(halved) * r / (r - 1.0)
}

/// A default final-state limit, and how it was made (for the check's detail).
#[derive(Clone, Debug)]
pub struct DefaultLimit {
    pub limit: f64,
    pub how: String,
}

/// The default limit of a final-state check (rad, rad/s) where the scenario sets none:
/// [`RICHARDSON_FACTOR`] x (this engine's estimated step error + its partner's) +
/// [`LIMIT_FLOOR`], plus [`sampling_allowance`] on `final_vs_plan` and `final_vs_goal`
/// for plans whose torques were sampled into arcs of `sampled_s` (s). The partner is the
/// reference or MuJoCo for `final_vs_reference` and `final_vs_mujoco`, nothing for the
/// plan and the goal. So the limit grows with what each engine's own convergence says its
/// error is on this motion, not with a fixed guess. Without an estimate (a failed
/// replay at 2 dt) the fixed measured default ([`fixed_tolerance`]) stands in.
pub fn default_tolerance(
    engine: &EngineConfig,
    check: &str,
    sampled_s: Option<f64>,
    own: Option<f64>,
    partner: Option<f64>,
) -> DefaultLimit {
    let sampling = match (sampled_s, check) {
        (Some(h), "final_vs_plan" | "final_vs_goal") => sampling_allowance(engine.kind, h),
        _ => 0.0,
    };
    let arcs = if sampling > 0.0 {
        format!(" + {sampling:.0e} for the sampled torque arcs")
    } else {
        String::new()
    };
    match (own, partner) {
        (Some(a), Some(b)) => DefaultLimit {
            limit: RICHARDSON_FACTOR * (a + b) + LIMIT_FLOOR + sampling,
            how: format!(
                "default limit {RICHARDSON_FACTOR} x (step error {a:.1e} + {b:.1e}, each from a \
                 second replay at 2 dt or half steps) + {LIMIT_FLOOR:.0e}{arcs}"
            ),
        },
        _ => DefaultLimit {
            limit: fixed_tolerance(engine) + sampling,
            how: format!("fixed default limit (no step-error estimate){arcs}"),
        },
    }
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

/// The fixed final-state tolerance of an engine (rad, rad/s), measured on the suite:
/// used where no step-error estimate could be made.
pub fn fixed_tolerance(e: &EngineConfig) -> f64 {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_default_limit_is_the_estimates_times_the_factor_plus_the_floor() {
        let rapier = EngineConfig::defaults(EngineKind::Rapier);
        let d = default_tolerance(&rapier, "final_vs_reference", None, Some(3e-4), Some(1e-13));
        assert!((d.limit - (RICHARDSON_FACTOR * (3e-4 + 1e-13) + LIMIT_FLOOR)).abs() < 1e-18);
        assert!(
            d.how.contains("3e-4") || d.how.contains("3.0e-4"),
            "{}",
            d.how
        );
        // Sampled torques add their allowance to the plan and goal checks only.
        let sampled =
            default_tolerance(&rapier, "final_vs_plan", Some(1e-3), Some(3e-4), Some(0.0));
        assert!((sampled.limit - (RICHARDSON_FACTOR * 3e-4 + LIMIT_FLOOR + 2e-3)).abs() < 1e-15);
        let not = default_tolerance(
            &rapier,
            "final_vs_mujoco",
            Some(1e-3),
            Some(3e-4),
            Some(0.0),
        );
        assert!((not.limit - (RICHARDSON_FACTOR * 3e-4 + LIMIT_FLOOR)).abs() < 1e-15);
        // Without an estimate the fixed measured default stands in.
        let f = default_tolerance(&rapier, "final_vs_plan", None, None, Some(0.0));
        assert_eq!(f.limit, fixed_tolerance(&rapier));
        assert!(f.how.contains("fixed"), "{}", f.how);
    }

    #[test]
    fn richardson_divides_the_difference_by_two_to_the_order_minus_one() {
        let a = crate::sim::State::rest(&[1.0, 0.0]);
        let b = crate::sim::State::rest(&[1.0 + 1.5e-3, 0.0]);
        assert!((richardson_estimate(1, &a, &b) - 1.5e-3).abs() < 1e-15);
        assert!((richardson_estimate(4, &a, &b) - 1e-4).abs() < 1e-15);
        // The halved form: 1.5e-3 apart at h and h / 2, first order: 3e-3 at h.
        assert!((richardson_estimate_halved(1, &a, &b) - 3e-3).abs() < 1e-15);
    }
}
