//! Checks: one type per check, listed once in [`CHECKS`]. A [`PlanCheck`] judges the
//! plan and is handed only the plan ([`PlanCtx`]); an [`EngineCheck`] judges one engine's
//! replay of it ([`EngineCtx`]). So a check that says it judges the plan cannot measure
//! an engine: its method never sees a replay.
//!
//! A check measures; it does not solve. The independent answers some checks compare
//! with (the switching-time method, a tie's other extremal) are computed in the plan
//! stage and handed over as the plan's [`crate::plan::outcome::Evidence`].
//!
//! To add a check: write a type in `plan.rs` that implements [`PlanCheck`], or in
//! `engine.rs` one that implements [`EngineCheck`] (its name, how it measures, and for an
//! engine check its default tolerance if it has one), and add it to [`CHECKS`]. Scenario
//! files can then name it in `expect.must_fail`, and every trial of its kind runs it.

pub mod engine;
pub mod expect;
pub mod plan;

use crate::base::geometry::Obstacle;
use crate::base::model::{AnyChain, ArmSpec};
use crate::plan::outcome::Plan;
use crate::sim::{EngineConfig, EngineKind, EngineMap, EngineOptions, Replay, State};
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
    /// A final-state check's: the part (position or velocity) nearer its limit.
    pub value: f64,
    pub limit: f64,
    pub passed: bool,
    pub detail: String,
    /// Final-state checks: the joint positions' error and limit (rad), judged apart.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub position: Option<Part>,
    /// Final-state checks: the joint rates' error and limit (rad/s), judged apart.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Part>,
}

/// One part of a final-state check: its measured error and its limit.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Part {
    pub value: f64,
    pub limit: f64,
    pub passed: bool,
}

/// A final-state quantity apart in joint positions (rad) and joint rates (rad/s): an
/// error, an estimate or a limit.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PosVel {
    pub position: f64,
    pub velocity: f64,
}

impl PosVel {
    pub const ZERO: PosVel = PosVel {
        position: 0.0,
        velocity: 0.0,
    };
    /// The same value in both parts.
    pub fn both(v: f64) -> PosVel {
        PosVel {
            position: v,
            velocity: v,
        }
    }
    /// max |a.q - b.q| and max |a.qd - b.qd|; infinite where a component is not finite
    /// or the states have different lengths (so a broken state never reads as close).
    pub fn between(a: &State, b: &State) -> PosVel {
        let part = |x: &[f64], y: &[f64]| {
            if x.len() != y.len() {
                return f64::INFINITY;
            }
            let d: Vec<f64> = x.iter().zip(y).map(|(a, b)| a - b).collect();
            crate::base::ode::max_abs(&d)
        };
        PosVel {
            position: part(&a.q, &b.q),
            velocity: part(&a.qd, &b.qd),
        }
    }
    /// Both parts times `k`.
    pub fn times(self, k: f64) -> PosVel {
        self.map(|v| v * k)
    }
    /// Part by part.
    pub fn plus(self, o: PosVel) -> PosVel {
        PosVel {
            position: self.position + o.position,
            velocity: self.velocity + o.velocity,
        }
    }
    /// Part by part.
    pub fn min(self, o: PosVel) -> PosVel {
        PosVel {
            position: self.position.min(o.position),
            velocity: self.velocity.min(o.velocity),
        }
    }
    /// `f` of each part.
    pub fn map(self, f: impl Fn(f64) -> f64) -> PosVel {
        PosVel {
            position: f(self.position),
            velocity: f(self.velocity),
        }
    }
    /// Whether both parts are at most `limit`'s (false for NaN).
    pub fn within(self, limit: PosVel) -> bool {
        self.position <= limit.position && self.velocity <= limit.velocity
    }
    /// The larger part (infinite where one is NaN).
    pub fn max(self) -> f64 {
        crate::base::ode::max_abs(&[self.position, self.velocity])
    }
}

impl std::fmt::Display for PosVel {
    /// E.g. "1.2e-4 rad / 3.4e-3 rad/s".
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:.1e} rad / {:.1e} rad/s", self.position, self.velocity)
    }
}

/// What "the final states match" means for a user: the ceiling of every default
/// final-state limit, in joint positions (rad) and rates (rad/s) apart.
pub type Ceiling = PosVel;

/// The default ceiling: 1e-3 rad and 1e-2 rad/s (docs/testing.md, "Final-state ceilings").
/// 1e-3 rad at the joint is 1 mm at 1 m of reach; 1e-2 rad/s left at T moves the arm
/// 1e-3 rad in the next 0.1 s, so a rest-to-rest plan still ends at rest to the
/// position ceiling a tenth of a second later.
pub const DEFAULT_CEILING: Ceiling = PosVel {
    position: 1e-3,
    velocity: 1e-2,
};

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
            position: None,
            velocity: None,
        }
    }
    /// A final-state check: positions and rates each at most their limit. `value` and
    /// `limit` are the part nearer (or further beyond) its limit; `what` names the
    /// measure, e.g. "max |x(T) - x_plan(T)|".
    pub fn final_state(name: &'static str, error: PosVel, limit: PosVel, what: &str) -> Outcome {
        let part = |value: f64, limit: f64| Part {
            value,
            limit,
            passed: value <= limit,
        };
        let (p, v) = (
            part(error.position, limit.position),
            part(error.velocity, limit.velocity),
        );
        let verdict = |x: &Part| if x.passed { "<=" } else { "exceeds the limit" };
        let detail = format!(
            "{what}: positions {:.3e} rad {} {:.3e}, rates {:.3e} rad/s {} {:.3e}",
            p.value,
            verdict(&p),
            p.limit,
            v.value,
            verdict(&v),
            v.limit
        );
        // The binding part: the larger ratio of error to limit (NaN binds).
        let ratio = |x: &Part| {
            let r = x.value / x.limit;
            if r.is_nan() {
                f64::INFINITY
            } else {
                r
            }
        };
        let bind = if ratio(&v) > ratio(&p) { v } else { p };
        let mut o = Outcome::compared(name, bind.value, bind.limit, p.passed && v.passed, detail);
        o.position = Some(p);
        o.velocity = Some(v);
        o
    }
    /// A yes/no outcome (value 0 when passed, 1 when not).
    pub fn flag(name: &'static str, passed: bool, detail: String) -> Outcome {
        Outcome::compared(name, if passed { 0.0 } else { 1.0 }, 0.0, passed, detail)
    }
}

/// The scenario as the checks see it.
#[derive(Clone, Copy, Debug)]
pub struct Scene<'a> {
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
    pub scene: Scene<'a>,
    pub plan: &'a Plan,
}

/// What an engine check judges: the engine's replay, and the other engines' where they
/// ran.
#[derive(Clone, Copy, Debug)]
pub struct EngineCtx<'a> {
    pub scene: Scene<'a>,
    pub plan: &'a Plan,
    pub engine: &'a EngineConfig,
    /// The scenario's tolerances for this engine (None: the defaults).
    pub tolerances: &'a EngineTolerances,
    pub replay: &'a Replay,
    /// Every engine's replay where it ran (this engine's too).
    pub replays: EngineMap<Option<&'a Replay>>,
    /// Each engine's estimated final-state error from its own convergence (rad, rad/s),
    /// where the pipeline could make one (see [`richardson_estimate`]).
    pub estimates: EngineMap<Option<PosVel>>,
    /// The ceiling of this engine's default final-state limits (rad, rad/s).
    pub ceiling: Ceiling,
}

/// A check of the trial `plan`: it is handed the plan and the scenario, no replay.
pub trait PlanCheck: Sync {
    /// Its name, as scenario files and reports spell it.
    fn name(&self) -> &'static str;
    /// Its outcome; None where it does not apply.
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome>;
}

/// A check of an engine's trial: it is handed that engine's replay.
pub trait EngineCheck: Sync {
    /// Its name, as scenario files and reports spell it.
    fn name(&self) -> &'static str;
    /// Its limit where the scenario sets none (checks with a tolerance).
    fn default_limit(&self, _ctx: &EngineCtx) -> Option<f64> {
        None
    }
    /// Its outcome; None where it does not apply.
    fn measure(&self, ctx: &EngineCtx) -> Option<Outcome>;
}

/// One check of the registry: the variant is the trial it judges.
#[derive(Clone, Copy)]
pub enum Check {
    Plan(&'static dyn PlanCheck),
    Engine(&'static dyn EngineCheck),
}

impl Check {
    /// Its name, as scenario files and reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            Check::Plan(c) => c.name(),
            Check::Engine(c) => c.name(),
        }
    }
    /// The trial it judges.
    pub fn judges(self) -> Judges {
        match self {
            Check::Plan(_) => Judges::Plan,
            Check::Engine(_) => Judges::Engine,
        }
    }
    /// The plan check, if it is one.
    pub fn plan(self) -> Option<&'static dyn PlanCheck> {
        match self {
            Check::Plan(c) => Some(c),
            Check::Engine(_) => None,
        }
    }
    /// The engine check, if it is one.
    pub fn engine(self) -> Option<&'static dyn EngineCheck> {
        match self {
            Check::Engine(c) => Some(c),
            Check::Plan(_) => None,
        }
    }
}

/// Every check, in the order a trial runs them.
pub static CHECKS: &[Check] = &[
    Check::Plan(&plan::PlanMade),
    Check::Plan(&plan::Certificate),
    Check::Plan(&plan::SecondMethod),
    Check::Plan(&plan::PlanTorque),
    Check::Plan(&plan::PlanJointLimits),
    Check::Plan(&plan::PlanClearance),
    Check::Plan(&plan::VsFreeOptimum),
    Check::Plan(&plan::FreeCollides),
    Check::Plan(&plan::Optimal),
    Check::Plan(&plan::Chatter),
    Check::Plan(&plan::ExpectedT),
    Check::Plan(&plan::Switches),
    Check::Plan(&plan::PaperType),
    Check::Plan(&plan::PsiB),
    Check::Plan(&plan::Tie),
    Check::Engine(&engine::Replayed),
    Check::Engine(&engine::FinalVsPlan),
    Check::Engine(&engine::FinalVsGoal),
    Check::Engine(&engine::FinalVsReference),
    Check::Engine(&engine::FinalVsMujoco),
    Check::Engine(&engine::Torque),
    Check::Engine(&engine::JointLimits),
    Check::Engine(&engine::Clearance),
];

/// Every check's name.
pub fn names() -> Vec<&'static str> {
    CHECKS.iter().map(|c| c.name()).collect()
}

/// The check of a name.
pub fn find(name: &str) -> Option<Check> {
    CHECKS.iter().copied().find(|c| c.name() == name)
}

/// The plan trial's outcomes (after `plan` itself), in registry order.
pub fn plan_outcomes(ctx: &PlanCtx) -> Vec<Outcome> {
    CHECKS
        .iter()
        .filter_map(|c| c.plan())
        .filter_map(|c| c.measure(ctx))
        .collect()
}

/// An engine trial's outcomes (after `replay` itself), in registry order.
pub fn engine_outcomes(ctx: &EngineCtx) -> Vec<Outcome> {
    CHECKS
        .iter()
        .filter_map(|c| c.engine())
        .filter_map(|c| c.measure(ctx))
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

/// The pipeline refines an engine's step until its estimated final-state error is at
/// most this fraction of the ceiling, in positions and in rates: on the suite the
/// measured error against the reference was at most 1.38 times the estimate (MuJoCo's
/// RK4; Rapier 0.98 - 1.02), so the error is then at most 0.97 of the ceiling.
pub const REFINE_BELOW: f64 = 0.7;

/// The part of every default final-state limit that is not a step error (rad, rad/s):
/// the planners' own prediction and terminal accuracy (<= 9.4e-11 on the suite) and
/// round-off.
pub const LIMIT_FLOOR: f64 = 1e-9;

/// The estimated error of an engine's final state at step dt from its replays at dt and
/// 2 dt (rad, rad/s): Richardson's |x_dt - x_2dt| / (2^p - 1) for an integrator of
/// order p ([`EngineConfig::order`]), positions and rates apart.
pub fn richardson_estimate(
    order: i32,
    at_dt: &crate::sim::State,
    at_2dt: &crate::sim::State,
) -> PosVel {
    PosVel::between(at_dt, at_2dt).times(1.0 / (2f64.powi(order) - 1.0))
}

/// The estimated error of an engine's final state from its replay and one whose every
/// step is at most half as long (rad, rad/s): |x_h - x_(h/2)| 2^p / (2^p - 1), an upper
/// estimate where the second replay's steps are shorter still.
pub fn richardson_estimate_halved(
    order: i32,
    replay: &crate::sim::State,
    halved: &crate::sim::State,
) -> PosVel {
    let r = 2f64.powi(order);
    PosVel::between(replay, halved).times(r / (r - 1.0))
}

/// A default final-state limit, and how it was made (for the check's detail).
#[derive(Clone, Debug)]
pub struct DefaultLimit {
    pub limit: PosVel,
    pub how: String,
}

/// The default limit of a final-state check (rad, rad/s) where the scenario sets none,
/// positions and rates apart: [`RICHARDSON_FACTOR`] x (this engine's estimated step
/// error + its partner's) + [`LIMIT_FLOOR`], plus [`sampling_allowance`] on
/// `final_vs_plan` and `final_vs_goal` for plans whose torques were sampled into arcs of
/// `sampled_s` (s), and never above `ceiling`. The partner is the reference or MuJoCo
/// for `final_vs_reference` and `final_vs_mujoco`, nothing for the plan and the goal. So
/// the limit grows with what each engine's own convergence says its error is on this
/// motion, not with a fixed guess, up to what "the final states match" means
/// ([`Ceiling`]); the pipeline refines an engine's step until its estimate is well
/// inside the ceiling. Without an estimate (a failed second replay) the fixed measured
/// default ([`fixed_tolerance`]) stands in, under the same ceiling.
pub fn default_tolerance(
    engine: &EngineConfig,
    check: &str,
    sampled_s: Option<f64>,
    own: Option<PosVel>,
    partner: Option<PosVel>,
    ceiling: Ceiling,
) -> DefaultLimit {
    let sampling = match (sampled_s, check) {
        (Some(h), "final_vs_plan" | "final_vs_goal") => sampling_allowance(engine.kind(), h),
        _ => 0.0,
    };
    let arcs = if sampling > 0.0 {
        format!(" + {sampling:.0e} for the sampled torque arcs")
    } else {
        String::new()
    };
    let (raw, how) = match (own, partner) {
        (Some(a), Some(b)) => (
            a.plus(b)
                .times(RICHARDSON_FACTOR)
                .map(|v| v + LIMIT_FLOOR + sampling),
            format!(
                "default limit {RICHARDSON_FACTOR} x (step error {a} + {b}, each from a \
                 second replay at 2 dt or half steps) + {LIMIT_FLOOR:.0e}{arcs}"
            ),
        ),
        _ => (
            PosVel::both(fixed_tolerance(engine) + sampling),
            format!("fixed default limit (no step-error estimate){arcs}"),
        ),
    };
    let limit = raw.min(ceiling);
    let capped = if limit != raw {
        format!(", at most the ceiling {ceiling}")
    } else {
        String::new()
    };
    DefaultLimit {
        limit,
        how: format!("{how}{capped}"),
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
    match e.options {
        // RK4 at dt 1e-4 against the planner's RK6 prediction and the goal: <= 9.4e-11
        // on the suite; 1e-9 leaves a factor 10.
        EngineOptions::Reference => 1e-9,
        EngineOptions::Mujoco(m) => match m.integrator {
            // RK4 cut at switches, dt 1e-3: <= 2.4e-9 on the suite (pi_psi0); RK4's error
            // goes as dt^4. 1e-8 at dt <= 1e-3 leaves a factor 4.
            Integrator::Rk4 => 1e-8 * (e.dt / 1e-3).powi(4).max(1.0),
            // Euler and implicit Euler are first order: 4.77e-3 at dt 1e-4 on type 4,
            // i.e. 48 dt; 100 dt leaves a factor 2.
            _ => 100.0 * e.dt,
        },
        // Rapier is first order: <= 3.2e-4 at dt 1e-4 with 10 substeps on the suite
        // (3.2 dt); 10 dt leaves a factor 3.
        EngineOptions::Rapier(_) => 10.0 * e.dt,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LOOSE: Ceiling = PosVel {
        position: 1.0,
        velocity: 1.0,
    };

    #[test]
    fn a_default_limit_is_the_estimates_times_the_factor_plus_the_floor() {
        let rapier = EngineConfig::defaults(EngineKind::Rapier);
        let (a, b) = (PosVel::both(3e-4), PosVel::both(1e-13));
        let d = default_tolerance(&rapier, "final_vs_reference", None, Some(a), Some(b), LOOSE);
        let want = RICHARDSON_FACTOR * (3e-4 + 1e-13) + LIMIT_FLOOR;
        assert!((d.limit.position - want).abs() < 1e-18);
        assert!((d.limit.velocity - want).abs() < 1e-18);
        assert!(d.how.contains("3.0e-4"), "{}", d.how);
        // Sampled torques add their allowance to the plan and goal checks only.
        let z = Some(PosVel::ZERO);
        let sampled = default_tolerance(&rapier, "final_vs_plan", Some(1e-3), Some(a), z, LOOSE);
        let want = RICHARDSON_FACTOR * 3e-4 + LIMIT_FLOOR + 2e-3;
        assert!((sampled.limit.position - want).abs() < 1e-15);
        let not = default_tolerance(&rapier, "final_vs_mujoco", Some(1e-3), Some(a), z, LOOSE);
        assert!((not.limit.velocity - (RICHARDSON_FACTOR * 3e-4 + LIMIT_FLOOR)).abs() < 1e-15);
        // Without an estimate the fixed measured default stands in.
        let f = default_tolerance(&rapier, "final_vs_plan", None, None, z, LOOSE);
        assert_eq!(f.limit, PosVel::both(fixed_tolerance(&rapier)));
        assert!(f.how.contains("fixed"), "{}", f.how);
    }

    #[test]
    fn the_ceiling_caps_each_part_of_a_default_limit_apart() {
        let rapier = EngineConfig::defaults(EngineKind::Rapier);
        // arm6_optimal_line's Rapier estimate at the default step: 5e-4 rad, 1.9e-1 rad/s.
        let own = PosVel {
            position: 5e-4,
            velocity: 1.9e-1,
        };
        let z = Some(PosVel::ZERO);
        let d = default_tolerance(
            &rapier,
            "final_vs_plan",
            None,
            Some(own),
            z,
            DEFAULT_CEILING,
        );
        // Positions: 3 x 5e-4 + 1e-9 is above 1e-3, so the ceiling binds; rates: too.
        assert_eq!(d.limit, DEFAULT_CEILING);
        assert!(d.how.contains("at most the ceiling"), "{}", d.how);
        let small = PosVel {
            position: 1e-5,
            velocity: 1.9e-1,
        };
        let d = default_tolerance(
            &rapier,
            "final_vs_plan",
            None,
            Some(small),
            z,
            DEFAULT_CEILING,
        );
        assert!((d.limit.position - (3e-5 + LIMIT_FLOOR)).abs() < 1e-15);
        assert_eq!(d.limit.velocity, 1e-2);
        // The fixed default is capped too: 10 dt + 4 x 2e-3 for 4 ms arcs = 9e-3.
        let f = default_tolerance(
            &rapier,
            "final_vs_plan",
            Some(4e-3),
            None,
            z,
            DEFAULT_CEILING,
        );
        assert_eq!(f.limit.position, 1e-3);
        assert!((f.limit.velocity - 9e-3).abs() < 1e-15);
    }

    #[test]
    fn a_final_state_outcome_judges_positions_and_rates_apart() {
        let plan = State::at_rest(&[0.4, -0.1]);
        // At the goal to 5.2e-4 rad, the wrist still turning at -0.186 rad/s.
        let replay = State {
            q: vec![0.4 + 5.2e-4, -0.1],
            qd: vec![0.0, -0.186],
        };
        let e = PosVel::between(&replay, &plan);
        assert!((e.position - 5.2e-4).abs() < 1e-12 && (e.velocity - 0.186).abs() < 1e-12);
        let k = Outcome::final_state(
            "final_vs_plan",
            e,
            DEFAULT_CEILING,
            "max |x(T) - x_plan(T)|",
        );
        assert!(!k.passed, "{}", k.detail);
        assert!(k.position.unwrap().passed && !k.velocity.unwrap().passed);
        // The binding part is the rates'.
        assert_eq!((k.value, k.limit), (e.velocity, 1e-2));
        assert!(
            k.detail.contains("rates 1.860e-1 rad/s exceeds the limit"),
            "{}",
            k.detail
        );
        // A NaN never reads as close.
        let nan = State {
            q: vec![f64::NAN, -0.1],
            qd: vec![0.0, 0.0],
        };
        let k = Outcome::final_state("final_vs_plan", PosVel::between(&nan, &plan), LOOSE, "x");
        assert!(!k.passed && k.value.is_infinite(), "{}", k.detail);
    }

    #[test]
    fn richardson_divides_the_difference_by_two_to_the_order_minus_one() {
        let a = crate::sim::State::at_rest(&[1.0, 0.0]);
        let b = crate::sim::State::at_rest(&[1.0 + 1.5e-3, 0.0]);
        assert!((richardson_estimate(1, &a, &b).position - 1.5e-3).abs() < 1e-15);
        assert!((richardson_estimate(4, &a, &b).position - 1e-4).abs() < 1e-15);
        assert_eq!(richardson_estimate(4, &a, &b).velocity, 0.0);
        // The halved form: 1.5e-3 apart at h and h / 2, first order: 3e-3 at h.
        assert!((richardson_estimate_halved(1, &a, &b).position - 3e-3).abs() < 1e-15);
    }
}
