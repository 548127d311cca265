//! The checks of an engine's trial: its replay's final state against the plan, the goal
//! and the other engines, its applied torques, joint positions and clearance.

use super::plan::{joint_limit_excursion, torque_excess};
use super::{default_tolerance, Ceiling, EngineCheck, EngineCtx, Outcome, PosVel};
use crate::error::Error;
use crate::sim::{EngineConfig, EngineKind, Replay, TORQUE_TOL};
use serde::Serialize;
use std::sync::Arc;

/// How an engine's replay converged: the step it needed and its estimated final-state
/// error there (made by the pipeline, which replays and refines).
#[derive(Clone, Debug, Serialize)]
pub struct Convergence {
    /// The step of the replay the checks judge: the scenario's, or refined from it.
    pub config: EngineConfig,
    /// How many times the step was halved in all (Rapier's substeps doubled, the others'
    /// dt halved), in one or more refined replays (`levels`).
    pub refinements: usize,
    /// Its estimated final-state error (rad, rad/s), Richardson's from the replay
    /// before (or, unrefined, a second replay at 2 dt or half steps); None where the
    /// second replay failed (`why`).
    pub estimate: Option<PosVel>,
    /// Every step tried, the scenario's first, with its estimate.
    pub levels: Vec<(EngineConfig, Option<PosVel>)>,
    /// Why the step was not refined further while the estimate was above the target
    /// (the bound reached: [`Error::Unconverged`]; a replay failed: its error, in
    /// context), or why there is no estimate. Serialized as its message.
    #[serde(serialize_with = "message")]
    pub why: Option<Arc<Error>>,
}

/// An error as its message (`Error` is not `Serialize`).
fn message<S: serde::Serializer>(e: &Option<Arc<Error>>, s: S) -> Result<S::Ok, S::Error> {
    e.as_ref().map(ToString::to_string).serialize(s)
}

impl Convergence {
    /// Whether the estimate is within `ceiling` (false without one).
    pub fn within(&self, ceiling: Ceiling) -> bool {
        self.estimate.is_some_and(|e| e.within(ceiling))
    }
    /// E.g. "dt 1e-4 s, 640 substeps (refined 6 times; step error 1.9e-1 -> 3.0e-3
    /// rad/s)".
    pub fn describe(&self) -> String {
        let mut s = self.config.describe();
        let first = self.levels.first().and_then(|l| l.1);
        match (self.refinements, first, self.estimate) {
            (0, _, Some(e)) => s += &format!(" (step error {e})"),
            (n, Some(a), Some(b)) => {
                s += &format!(" (step halved {n} times; step error {a} -> {b})");
            }
            (n, _, _) => s += &format!(" (step halved {n} times; no step-error estimate)"),
        }
        if let Some(w) = &self.why {
            s += &format!("; {w}");
        }
        s
    }
}

/// `replay`: the engine ran the schedule to the end, and its step converged: the
/// estimated final-state error at the step it needed is within the ceiling (its outcome
/// is made by the pipeline, which also knows why an engine could not).
pub struct Replayed;
impl Replayed {
    /// The replay alone (no convergence known: `toparm replay`, a failed replay).
    pub fn outcome(r: Result<&Replay, &str>) -> Outcome {
        match r {
            Ok(r) => Outcome::flag(
                "replay",
                true,
                format!("{} steps in {:.3} s", r.steps, r.wall_s),
            ),
            Err(e) => Outcome::flag("replay", false, e.to_string()),
        }
    }
    /// The replay at the step it needed; fails where even that step's estimated error
    /// exceeds `ceiling`.
    pub fn converged(r: &Replay, c: &Convergence, ceiling: Ceiling) -> Outcome {
        let ok = c.within(ceiling) || c.estimate.is_none();
        let mut detail = format!("{} steps in {:.3} s at {}", r.steps, r.wall_s, c.describe());
        if !ok {
            detail += &format!(
                ": the step error exceeds the ceiling {ceiling}, so the replay has not \
                 converged to a final state that can be judged"
            );
        }
        Outcome::flag("replay", ok, detail)
    }
}
impl EngineCheck for Replayed {
    fn name(&self) -> &'static str {
        "replay"
    }
    /// Made by the pipeline ([`Replayed::converged`]), which knows how the replay
    /// converged or why it failed.
    fn measure(&self, _ctx: &EngineCtx) -> Option<Outcome> {
        None
    }
}

/// A final-state check's limit (rad, rad/s): the scenario's (both parts), else the
/// default under the engine's ceiling (with how it was made).
fn limit(
    given: Option<f64>,
    name: &str,
    partner: Option<EngineKind>,
    ctx: &EngineCtx,
) -> (PosVel, Option<String>) {
    if let Some(l) = given {
        return (PosVel::both(l), None);
    }
    let own = ctx.estimates[ctx.engine.kind()];
    let other = match partner {
        Some(k) => ctx.estimates[k],
        None => Some(PosVel::ZERO),
    };
    let d = default_tolerance(
        ctx.engine,
        name,
        ctx.plan.sampled_s,
        own,
        other,
        ctx.ceiling,
    );
    (d.limit, Some(d.how))
}

macro_rules! final_state_check {
    ($(#[$doc:meta])* $ty:ident, $name:literal, $field:ident, $what:literal, $partner:expr, |$ctx:ident| $other:expr) => {
        $(#[$doc])*
        pub struct $ty;
        impl EngineCheck for $ty {
            fn name(&self) -> &'static str {
                $name
            }
            fn default_limit(&self, ctx: &EngineCtx) -> Option<f64> {
                Some(limit(None, $name, $partner, ctx).0.max())
            }
            fn measure(&self, $ctx: &EngineCtx) -> Option<Outcome> {
                let other: Option<&crate::sim::State> = $other;
                let (lim, how) = limit($ctx.tolerances.$field, $name, $partner, $ctx);
                let mut k = Outcome::final_state(
                    $name,
                    PosVel::between(&$ctx.replay.final_state, other?),
                    lim,
                    $what,
                );
                if let Some(h) = how {
                    k.detail += &format!(" ({h})");
                }
                Some(k)
            }
        }
    };
}

final_state_check!(
    /// `final_vs_plan`: the replay's final state against the plan's predicted one.
    FinalVsPlan,
    "final_vs_plan",
    final_vs_plan,
    "max |x(T) - x_plan(T)|",
    None,
    |ctx| Some(ctx.plan.predicted_final())
);
final_state_check!(
    /// `final_vs_goal`: the replay's final state against the goal.
    FinalVsGoal,
    "final_vs_goal",
    final_vs_goal,
    "max |x(T) - goal|",
    None,
    |ctx| ctx.plan.goal.as_ref()
);
final_state_check!(
    /// `final_vs_reference`: MuJoCo or Rapier against the reference integrator.
    FinalVsReference,
    "final_vs_reference",
    final_vs_reference,
    "max |x(T) - x_reference(T)|",
    Some(EngineKind::Reference),
    |ctx| (ctx.engine.kind() != EngineKind::Reference)
        .then_some(ctx.replays[EngineKind::Reference])
        .flatten()
        .map(|r| &r.final_state)
);
final_state_check!(
    /// `final_vs_mujoco`: Rapier against MuJoCo.
    FinalVsMujoco,
    "final_vs_mujoco",
    final_vs_mujoco,
    "max |x(T) - x_mujoco(T)|",
    Some(EngineKind::Mujoco),
    |ctx| (ctx.engine.kind() == EngineKind::Rapier)
        .then_some(ctx.replays[EngineKind::Mujoco])
        .flatten()
        .map(|r| &r.final_state)
);

/// `torque`: |u| as applied within the model's limits at every step (the replay's own
/// max |u|).
pub struct Torque;
impl EngineCheck for Torque {
    fn name(&self) -> &'static str {
        "torque"
    }
    fn measure(&self, ctx: &EngineCtx) -> Option<Outcome> {
        let limits = ctx.scene.spec.torque_limits();
        let max_abs = &ctx.replay.max_abs_torque;
        let mut t = Outcome::at_most(
            "torque",
            torque_excess(&limits, max_abs),
            TORQUE_TOL,
            "max |u applied| - limit (N m)",
        );
        t.detail += &format!(" (max |u| {max_abs:.4?} against limits {limits:?} N m)");
        Some(t)
    }
}

/// `joint_limits`: joint positions within the model's limits at every step.
pub struct JointLimits;
impl EngineCheck for JointLimits {
    fn name(&self) -> &'static str {
        "joint_limits"
    }
    fn measure(&self, ctx: &EngineCtx) -> Option<Outcome> {
        let states = ctx.replay.states.iter();
        let excursion = crate::with_chain!(ctx.scene.chain, c => joint_limit_excursion(c, states));
        Some(Outcome::at_most(
            "joint_limits",
            excursion,
            0.0,
            "max excursion beyond the joint limits (rad)",
        ))
    }
}

/// `clearance`: the engine's own minimum signed clearance >= the margin.
pub struct Clearance;
impl EngineCheck for Clearance {
    fn name(&self) -> &'static str {
        "clearance"
    }
    fn measure(&self, ctx: &EngineCtx) -> Option<Outcome> {
        Some(Outcome::at_least(
            "clearance",
            ctx.replay.min_clearance?,
            ctx.scene.margin,
            "min signed clearance (m)",
        ))
    }
}
