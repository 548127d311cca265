//! The checks of an engine's trial: its replay's final state against the plan, the goal
//! and the other engines, its applied torques, joint positions and clearance.

use super::plan::{joint_limit_excursion, torque_excess};
use super::{default_tolerance, Check, EngineCtx, Judges, Outcome};
use crate::sim::{EngineKind, Replay, TORQUE_TOL};

/// `replay`: the engine ran the schedule to the end (its outcome is made by the
/// pipeline, which also knows why an engine could not).
pub struct Replayed;
impl Replayed {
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
}
impl Check for Replayed {
    fn name(&self) -> &'static str {
        "replay"
    }
    fn judges(&self) -> Judges {
        Judges::Engine
    }
}

/// A final-state check's limit: the scenario's, else the default (with how it was made).
fn limit(
    given: Option<f64>,
    name: &str,
    partner: Option<EngineKind>,
    ctx: &EngineCtx,
) -> (f64, Option<String>) {
    if let Some(l) = given {
        return (l, None);
    }
    let own = ctx.estimates[ctx.engine.kind.index()];
    let other = match partner {
        Some(k) => ctx.estimates[k.index()],
        None => Some(0.0),
    };
    let d = default_tolerance(ctx.engine, name, ctx.plan.sampled_s, own, other);
    (d.limit, Some(d.how))
}

macro_rules! final_state_check {
    ($(#[$doc:meta])* $ty:ident, $name:literal, $field:ident, $what:literal, $partner:expr, |$ctx:ident| $other:expr) => {
        $(#[$doc])*
        pub struct $ty;
        impl Check for $ty {
            fn name(&self) -> &'static str {
                $name
            }
            fn judges(&self) -> Judges {
                Judges::Engine
            }
            fn default_limit(&self, ctx: &EngineCtx) -> Option<f64> {
                Some(limit(None, $name, $partner, ctx).0)
            }
            fn measure_engine(&self, $ctx: &EngineCtx) -> Option<Outcome> {
                let other: Option<&crate::sim::State> = $other;
                let (lim, how) = limit($ctx.tolerances.$field, $name, $partner, $ctx);
                let mut k = Outcome::at_most(
                    $name,
                    $ctx.replay.final_state.max_abs_diff(other?),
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
    |ctx| (ctx.engine.kind != EngineKind::Reference)
        .then_some(ctx.reference)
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
    |ctx| (ctx.engine.kind == EngineKind::Rapier)
        .then_some(ctx.mujoco)
        .flatten()
        .map(|r| &r.final_state)
);

/// `torque`: |u| as applied within the model's limits at every step (the replay's own
/// max |u|).
pub struct Torque;
impl Check for Torque {
    fn name(&self) -> &'static str {
        "torque"
    }
    fn judges(&self) -> Judges {
        Judges::Engine
    }
    fn measure_engine(&self, ctx: &EngineCtx) -> Option<Outcome> {
        let limits = ctx.setting.spec.torque_limits();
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
impl Check for JointLimits {
    fn name(&self) -> &'static str {
        "joint_limits"
    }
    fn judges(&self) -> Judges {
        Judges::Engine
    }
    fn measure_engine(&self, ctx: &EngineCtx) -> Option<Outcome> {
        Some(Outcome::at_most(
            "joint_limits",
            joint_limit_excursion(ctx.setting.chain, ctx.replay.states.iter()),
            0.0,
            "max excursion beyond the joint limits (rad)",
        ))
    }
}

/// `clearance`: the engine's own minimum signed clearance >= the margin.
pub struct Clearance;
impl Check for Clearance {
    fn name(&self) -> &'static str {
        "clearance"
    }
    fn judges(&self) -> Judges {
        Judges::Engine
    }
    fn measure_engine(&self, ctx: &EngineCtx) -> Option<Outcome> {
        Some(Outcome::at_least(
            "clearance",
            ctx.replay.min_clearance?,
            ctx.setting.margin,
            "min signed clearance (m)",
        ))
    }
}
