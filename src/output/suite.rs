//! The suite's per-engine record (`suite.json`'s `engines` entries, the columns of
//! `suite.csv` and the table): each engine's final state, its error against the plan in
//! positions and rates apart, and the step it needed.

use crate::check::PosVel;
use crate::pipeline::Run;
use crate::sim::EngineKind;
use serde_json::{json, Value};

/// One engine's entry in `suite.json`; None where it did not replay. The fields before
/// `error_vs_plan_position` are the original contract; the rest extend it:
/// - `error_vs_plan`: max |x(T) - x_plan(T)| over every component (rad, rad/s);
/// - `error_vs_plan_position` (rad), `error_vs_plan_velocity` (rad/s): the same, apart;
/// - `dt_s`, `substeps` (Rapier), `refinements`: the step the replay needed, and how many
///   times the scenario's step was halved to reach it;
/// - `step_error`: its estimated final-state error `{position, velocity}`, from its own
///   convergence (null without one);
/// - `ceiling`: the ceiling of its default final-state limits `{position, velocity}`.
pub fn engine_json(run: &Run, kind: EngineKind) -> Option<Value> {
    let r = run.replay(kind)?.ok()?;
    let c = run.convergence(kind)?.ok()?;
    let err = run
        .plan()
        .ok()
        .map(|p| PosVel::between(&r.final_state, p.predicted_final()));
    Some(json!({
        "engine": kind.name(),
        "final_state": r.final_state.interleaved(),
        "error_vs_plan": err.map(PosVel::max),
        "max_abs_torque": r.max_abs_torque,
        "min_clearance": r.min_clearance,
        "steps": r.steps,
        "wall_s": r.wall_s,
        "error_vs_plan_position": err.map(|e| e.position),
        "error_vs_plan_velocity": err.map(|e| e.velocity),
        "dt_s": c.config.dt,
        "substeps": c.config.substeps(),
        "refinements": c.refinements,
        "step_error": c.estimate,
        "ceiling": run.scenario.ceiling(kind),
    }))
}

/// The step of an engine's entry, for the table: e.g. "1e-4" or, for Rapier, "1e-4/640"
/// (dt in s / substeps), with `*` where it was refined.
pub fn step_label(entry: &Value) -> String {
    let dt = entry["dt_s"]
        .as_f64()
        .map_or("-".into(), |d| format!("{d:.0e}"));
    let mut s = match entry["substeps"].as_u64() {
        Some(n) => format!("{dt}/{n}"),
        None => dt,
    };
    if entry["refinements"].as_u64().is_some_and(|n| n > 0) {
        s.push('*');
    }
    s
}
