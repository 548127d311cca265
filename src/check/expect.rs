//! What a scenario expects of its plan and replays: the `[expect]` and `[tolerances]`
//! tables of a scenario file (serde), which the checks judge against.

use crate::base::units::Angle;
use crate::sim::EngineKind;
use serde::{Deserialize, Serialize};

/// Per-engine tolerances; each missing one takes the measured default of
/// [`super::default_tolerance`], capped at the engine's ceiling.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EngineTolerances {
    /// max |x(T) - x_plan(T)| over the state components (rad, rad/s).
    #[serde(default)]
    pub final_vs_plan: Option<f64>,
    /// max |x(T) - goal| (rad, rad/s).
    #[serde(default)]
    pub final_vs_goal: Option<f64>,
    /// max |x(T) - x_reference(T)| (rad, rad/s).
    #[serde(default)]
    pub final_vs_reference: Option<f64>,
    /// max |x(T) - x_mujoco(T)| (rad, rad/s): Rapier against MuJoCo.
    #[serde(default)]
    pub final_vs_mujoco: Option<f64>,
    /// This engine's ceiling on every default final-state limit in joint positions (rad);
    /// default `[tolerances].position_ceiling_rad`.
    #[serde(default)]
    pub position_ceiling_rad: Option<f64>,
    /// This engine's ceiling in joint rates (rad/s); default
    /// `[tolerances].velocity_ceiling_rad_s`.
    #[serde(default)]
    pub velocity_ceiling_rad_s: Option<f64>,
}

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Tolerances {
    /// The ceiling on every default final-state limit in joint positions (rad), every
    /// engine; default [`super::DEFAULT_CEILING`].
    #[serde(default)]
    pub position_ceiling_rad: Option<f64>,
    /// The same in joint rates (rad/s).
    #[serde(default)]
    pub velocity_ceiling_rad_s: Option<f64>,
    #[serde(default)]
    pub reference: EngineTolerances,
    #[serde(default)]
    pub mujoco: EngineTolerances,
    #[serde(default)]
    pub rapier: EngineTolerances,
}

impl Tolerances {
    pub fn get(&self, kind: EngineKind) -> &EngineTolerances {
        match kind {
            EngineKind::Reference => &self.reference,
            EngineKind::Mujoco => &self.mujoco,
            EngineKind::Rapier => &self.rapier,
        }
    }
    /// The ceiling of `kind`'s default final-state limits: its own table's, else the
    /// scenario's, else [`super::DEFAULT_CEILING`].
    pub fn ceiling(&self, kind: EngineKind) -> super::Ceiling {
        let e = self.get(kind);
        let d = super::DEFAULT_CEILING;
        super::Ceiling {
            position: e
                .position_ceiling_rad
                .or(self.position_ceiling_rad)
                .unwrap_or(d.position),
            velocity: e
                .velocity_ceiling_rad_s
                .or(self.velocity_ceiling_rad_s)
                .unwrap_or(d.velocity),
        }
    }
}

/// A tie between the plan and another extremal (a boundary of the optimum map).
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TieSpec {
    /// The other extremal's goal psi_b (rad); default the scenario's.
    #[serde(default)]
    pub psi_b_rad: Option<Angle>,
    /// Its arc structure.
    pub structure: String,
    /// |T_plan - T_other| must not exceed this (s).
    pub tol_s: f64,
}

/// A check that must fail (negative scenarios): where, and optionally why.
#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MustFail {
    /// The check's name, e.g. "clearance" or "torque" (see [`super::CHECKS`]).
    pub check: String,
    /// The trials it must fail in ("plan" or engine names); default: `plan` for a plan
    /// check, every engine for an engine check, every trial for `plan` itself.
    #[serde(default)]
    pub trials: Option<Vec<String>>,
    /// A fragment the failing check's message must contain (the reason).
    #[serde(default)]
    pub reason: Option<String>,
}

/// What the scenario expects of the plan.
#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// The paper's printed T (s) and the allowed |T - paper T| (s).
    #[serde(default, rename = "T_s")]
    pub t_s: Option<f64>,
    #[serde(default, rename = "T_tol_s")]
    pub t_tol_s: Option<f64>,
    /// T must not exceed this (s): a claim of speed, e.g. against another planner's T.
    #[serde(default, rename = "T_max_s")]
    pub t_max_s: Option<f64>,
    /// The paper's printed switch times (s), per control, and the allowed error (s).
    #[serde(default)]
    pub switches_u1_s: Option<Vec<f64>>,
    #[serde(default)]
    pub switches_u2_s: Option<Vec<f64>>,
    #[serde(default)]
    pub switch_tol_s: Option<f64>,
    /// The paper's type of the plan's structure, e.g. "3" or "1'".
    #[serde(default, rename = "type")]
    pub paper_type: Option<String>,
    /// The psi_b (rad) the plan must end at (with `same_pose`, the winding that wins).
    #[serde(default)]
    pub psi_b_rad: Option<Angle>,
    #[serde(default)]
    pub tie: Option<TieSpec>,
    /// Global plans: T within this fraction above the certified bang-bang optimum
    /// between the same states (never below it).
    #[serde(default)]
    pub free_optimum_rel: Option<f64>,
    /// Global plans: the free (bang-bang) optimum must come closer to the obstacles than
    /// the margin (so that the search had to go around).
    #[serde(default)]
    pub free_optimum_collides: bool,
    /// Checks that must fail; every other check must pass.
    #[serde(default)]
    pub must_fail: Vec<MustFail>,
}
