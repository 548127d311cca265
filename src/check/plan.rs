//! The checks of the trial `plan`: the plan against the model's limits, the obstacles,
//! its certificate, the independent answers and the scenario's expectations.

use super::{Outcome, PlanCheck, PlanCtx, Scene};
use crate::base::dynamics::Dynamics;
use crate::base::geometry::{arm_clearance, Obstacle};
use crate::base::model::{to_array, State};
use crate::base::units::fmt_angle;
use crate::error::Error;
use crate::plan::common::structure::paper_type;
use crate::plan::outcome::{Plan, PlanSample};
use crate::sim::TORQUE_TOL;

/// The smallest signed link-obstacle clearance over a plan's samples (m), exact capsule
/// geometry; infinite without obstacles.
pub fn samples_clearance(s: &Scene, samples: &[PlanSample]) -> f64 {
    let states = samples.iter().map(|x| &x.state);
    crate::with_chain!(s.chain, c => states_clearance(c, s.obstacles, states))
}

/// The smallest signed link-obstacle clearance of `model`'s link capsules over the
/// states (m); infinite without obstacles.
pub fn states_clearance<'a, const N: usize>(
    model: &impl Dynamics<N>,
    obstacles: &[Obstacle],
    states: impl Iterator<Item = &'a State>,
) -> f64 {
    let radii = model.link_radii();
    states
        .filter_map(|x| arm_clearance(&model.joint_positions(&to_array(&x.q)), &radii, obstacles))
        .fold(f64::INFINITY, f64::min)
}

/// Max excursion of any joint beyond `model`'s position limits over the states (rad, >= 0).
pub fn joint_limit_excursion<'a, const N: usize>(
    model: &impl Dynamics<N>,
    states: impl Iterator<Item = &'a State>,
) -> f64 {
    let limits = model.position_limits();
    let mut worst = 0.0f64;
    for st in states {
        for (j, q) in st.q.iter().enumerate() {
            let [lo, hi] = limits[j];
            worst = worst.max(lo - q).max(q - hi);
        }
    }
    worst
}

/// Max over joints of max |u_j| - limit_j (N m): > 0 means a limit was exceeded.
pub fn torque_excess(limits: &[f64], max_abs: &[f64]) -> f64 {
    max_abs
        .iter()
        .zip(limits)
        .map(|(u, l)| u - l)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// `plan`: the planner returned a plan (its outcome is made by the pipeline, which also
/// knows why there is none).
pub struct PlanMade;
impl PlanMade {
    pub fn outcome(plan: Result<&Plan, &str>) -> Outcome {
        match plan {
            Ok(p) => Outcome::flag("plan", true, p.label.clone()),
            Err(e) => Outcome::flag("plan", false, e.to_string()),
        }
    }
}
impl PlanCheck for PlanMade {
    fn name(&self) -> &'static str {
        "plan"
    }
    /// Made by the pipeline ([`PlanMade::outcome`]), which knows whether there is a plan.
    fn measure(&self, _ctx: &PlanCtx) -> Option<Outcome> {
        None
    }
}

/// `certificate`: the bang-bang extremal satisfies the minimum principle.
pub struct Certificate;
impl PlanCheck for Certificate {
    fn name(&self) -> &'static str {
        "certificate"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let k = ctx.plan.certificate()?;
        Some(Outcome::flag(
            "certificate",
            k.optimal,
            format!(
                "max |H| {:.1e}, switch residual {:.1e}, sign violations {}, joint-limit \
                 violations {}, terminal error {:.1e}: {}",
                k.hamiltonian_max_abs,
                k.switch_residual_max,
                k.sign_violations,
                k.joint_limit_violations,
                k.terminal_error,
                if k.optimal {
                    "certified extremal"
                } else {
                    "NOT certified"
                }
            ),
        ))
    }
}

/// `second_method`: switching-time optimisation from the paper's printed schedule finds
/// the same T (where the plan's goal is the paper's). Measured |dT| <= 7e-13 s.
pub struct SecondMethod;
impl PlanCheck for SecondMethod {
    fn name(&self) -> &'static str {
        "second_method"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let e = ctx.plan.extremal()?;
        Some(match ctx.plan.evidence.second_method.as_ref()? {
            Ok(t) => {
                let mut k = Outcome::at_most(
                    "second_method",
                    (t - e.t_final).abs(),
                    1e-9,
                    "|T_shooting - T_switching-time| (s)",
                );
                k.detail += &format!(" (switching-time method T = {t:.12} s)");
                k
            }
            Err(err) => Outcome::flag(
                "second_method",
                false,
                format!("switching-time method: {err}"),
            ),
        })
    }
}

/// `plan_torque`: every arc's |u| within the model's limits.
pub struct PlanTorque;
impl PlanCheck for PlanTorque {
    fn name(&self) -> &'static str {
        "plan_torque"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let limits = ctx.scene.spec.torque_limits();
        let mut max_abs = vec![0.0f64; limits.len()];
        for a in ctx.plan.schedule.arcs() {
            for (m, u) in max_abs.iter_mut().zip(&a.u) {
                *m = m.max(u.abs());
            }
        }
        let excess = torque_excess(&limits, &max_abs);
        let mut t = Outcome::at_most("plan_torque", excess, TORQUE_TOL, "max |u| - limit (N m)");
        t.detail += &format!(" (max |u| {max_abs:?} against limits {limits:?} N m)");
        Some(t)
    }
}

/// `plan_joint_limits`: the planned motion inside the model's joint limits.
pub struct PlanJointLimits;
impl PlanCheck for PlanJointLimits {
    fn name(&self) -> &'static str {
        "plan_joint_limits"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let states = ctx.plan.samples.iter().map(|x| &x.state);
        let excursion = crate::with_chain!(ctx.scene.chain, c => joint_limit_excursion(c, states));
        Some(Outcome::at_most(
            "plan_joint_limits",
            excursion,
            0.0,
            "max excursion beyond the joint limits (rad)",
        ))
    }
}

/// `plan_clearance`: the planned motion's minimum exact capsule clearance >= the margin.
pub struct PlanClearance;
impl PlanCheck for PlanClearance {
    fn name(&self) -> &'static str {
        "plan_clearance"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        if ctx.scene.obstacles.is_empty() {
            return None;
        }
        Some(Outcome::at_least(
            "plan_clearance",
            samples_clearance(&ctx.scene, &ctx.plan.samples),
            ctx.scene.margin,
            "min signed clearance of the planned motion (m)",
        ))
    }
}

/// `vs_free_optimum`: global plans against the certified bang-bang optimum between the
/// same states, obstacles ignored (known only where the plan's own goal winding has
/// one): never below it (to the phase plane's own 1e-6 s tolerance), and at most
/// `expect.free_optimum_rel` above it where the scenario says.
pub struct VsFreeOptimum;
impl PlanCheck for VsFreeOptimum {
    fn name(&self) -> &'static str {
        "vs_free_optimum"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let x = ctx.scene.expect;
        let p = ctx.plan;
        let asked = x.free_optimum_rel.is_some() || x.free_optimum_collides;
        let Some(f) = p.free() else {
            return asked.then(|| {
                Outcome::flag(
                    "vs_free_optimum",
                    false,
                    "no certified bang-bang optimum between these states".into(),
                )
            });
        };
        let r = (p.t_final - f.t_final) / f.t_final;
        let rel = x.free_optimum_rel.unwrap_or(f64::INFINITY);
        let mut k = Outcome::flag(
            "vs_free_optimum",
            r >= -1e-6 && r <= rel,
            format!(
                "(T - T_free) / T_free = {r:.3e}, allowed [-1e-6, {rel}] (T = {:.6} s, free \
                 optimum {} T = {:.6} s)",
                p.t_final, f.label, f.t_final
            ),
        );
        k.value = r;
        k.limit = rel;
        Some(k)
    }
}

/// `free_collides`: the free optimum comes within the margin of an obstacle (so the
/// search had to go around).
pub struct FreeCollides;
impl PlanCheck for FreeCollides {
    fn name(&self) -> &'static str {
        "free_collides"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        if !ctx.scene.expect.free_optimum_collides {
            return None;
        }
        let f = ctx.plan.free()?;
        let margin = ctx.scene.margin;
        let m = samples_clearance(&ctx.scene, &f.samples);
        let mut k = Outcome::flag(
            "free_collides",
            m < margin,
            format!(
                "the free optimum ({}, T = {:.6} s) comes within {m:.4} m of the obstacles \
                 (margin {margin} m)",
                f.label, f.t_final
            ),
        );
        k.value = m;
        k.limit = margin;
        Some(k)
    }
}

/// The KKT residual the `optimal` check allows (unscaled, s/rad and s per state unit):
/// measured <= 5.3e-11 on the suite's refined plans (IPOPT tol 1e-10); 1e-8 leaves a
/// factor of 190.
pub const KKT_LIMIT: f64 = 1e-8;
/// The constraint violation the `optimal` check allows (rad, rad/s, m): measured
/// <= 5.5e-13 on the suite's refined plans.
pub const VIOLATION_LIMIT: f64 = 1e-9;

/// `optimal`: the refinement converged to a KKT point of the transcription (residual and
/// violation within their limits, every clearance multiplier of the right sign, an exact
/// solve's own residuals too); its detail says whether the exact structure made the
/// plan. A refinement that was asked for and failed fails it with its reason. Not run
/// where no refinement was asked for.
pub struct Optimal;
impl PlanCheck for Optimal {
    fn name(&self) -> &'static str {
        "optimal"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let p = ctx.plan;
        if let Some(e) = p.refinement_error() {
            return Some(Outcome::flag(
                "optimal",
                false,
                format!(
                    "not refined: {e}; the plan is the search's motion (T_search = {})",
                    p.search_t().map_or("-".into(), |t| format!("{t:.6} s"))
                ),
            ));
        }
        let r = p.refinement()?;
        let signs = &r.clearance_multipliers;
        let exact_ok = !r.exact
            || (r.exact_kkt_residual.is_none_or(|k| k <= KKT_LIMIT)
                && r.exact_max_violation.is_none_or(|v| v <= VIOLATION_LIMIT));
        let passed = r.kkt_residual <= KKT_LIMIT
            && r.max_violation <= VIOLATION_LIMIT
            && signs.wrong_sign == 0
            && exact_ok;
        let mut k = Outcome::flag(
            "optimal",
            passed,
            format!(
                "KKT residual {:.1e} (limit {KKT_LIMIT:.0e}), violation {:.1e} (limit \
                 {VIOLATION_LIMIT:.0e}), {} clearance multiplier(s) of the wrong sign, on {} \
                 intervals; structure {}, {} contact(s); exact: {}",
                r.kkt_residual,
                r.max_violation,
                signs.wrong_sign,
                r.intervals,
                r.structure,
                r.contacts.len(),
                if r.exact {
                    format!("yes ({})", r.exact_note)
                } else {
                    format!("no ({})", r.exact_note)
                }
            ),
        );
        k.value = r.kkt_residual;
        k.limit = KKT_LIMIT;
        Some(k)
    }
}

/// A torque step inside a smooth arc larger than this fraction of the joint's range
/// (2 u_max) is chatter.
pub const CHATTER_JUMP: f64 = 0.1;

/// A joint's torque may vary by at most its switches plus this many full swings
/// (2 u_max): each switch is one swing, and the arcs held on a constraint add their own,
/// smooth variation (arm3_optimal_free's held wrist: 0.7 of a swing).
pub const CHATTER_SWINGS: f64 = 1.5;

/// A step of another joint's torque by more than this fraction of its range at the same
/// instant is a switch: the held torque follows it, and its step there is not chatter.
const SWITCH_STEP: f64 = 0.5;

/// Each joint's total variation of a schedule in full swings (2 u_max).
pub fn swings(sched: &crate::base::schedule::Schedule) -> Vec<f64> {
    let arcs = sched.arcs();
    (0..sched.dof())
        .map(|j| {
            let range = 2.0 * sched.limits()[j];
            arcs.windows(2)
                .map(|w| (w[1].u[j] - w[0].u[j]).abs())
                .sum::<f64>()
                / range
        })
        .collect()
}

/// `chatter`: inside every non-bang arc of a refined plan, no joint's torque steps by more
/// than [`CHATTER_JUMP`] of its range between consecutive arcs of the schedule, except
/// where another joint switches; and each joint's total variation is at most its switches
/// plus [`CHATTER_SWINGS`] full swings. Not run where no refinement was made.
pub struct Chatter;
impl PlanCheck for Chatter {
    fn name(&self) -> &'static str {
        "chatter"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let r = ctx.plan.refinement()?;
        let sched = &ctx.plan.schedule;
        let arcs = sched.arcs();
        let lim = sched.limits();
        let n = sched.dof();
        let step = |k: usize, j: usize| (arcs[k + 1].u[j] - arcs[k].u[j]).abs() / (2.0 * lim[j]);
        let mut jumps = vec![0usize; n];
        for a in &r.arcs {
            let j = a.joint - 1;
            for k in 0..arcs.len().saturating_sub(1) {
                let inside = arcs[k].start >= a.start && arcs[k + 1].end <= a.end;
                let switch = (0..n).any(|i| i != j && step(k, i) > SWITCH_STEP);
                if inside && !switch && step(k, j) > CHATTER_JUMP {
                    jumps[j] += 1;
                }
            }
        }
        let tv = swings(sched);
        // Each joint's switches: its arcs less one (a non-bang arc's ends count).
        let switches: Vec<usize> = crate::plan::common::Structure::parse(&r.structure)
            .map(|st| st.u.iter().map(|u| u.len().saturating_sub(1)).collect())
            .unwrap_or_default();
        let over: Vec<usize> = (0..n)
            .filter(|&j| tv[j] > switches.get(j).copied().unwrap_or(0) as f64 + CHATTER_SWINGS)
            .collect();
        let passed = jumps.iter().all(|&c| c == 0) && over.is_empty();
        let joints: Vec<String> = (0..n)
            .map(|j| {
                format!(
                    "u{}: {} step(s) > {:.0} % inside smooth arcs, variation {:.2} swings for {} \
                     switch(es)",
                    j + 1,
                    jumps[j],
                    CHATTER_JUMP * 100.0,
                    tv[j],
                    switches.get(j).copied().unwrap_or(0)
                )
            })
            .collect();
        let mut k = Outcome::flag("chatter", passed, joints.join("; "));
        k.value = jumps.iter().sum::<usize>() as f64;
        k.limit = 0.0;
        Some(k)
    }
}

/// `T`: the expected T (`expect.T_s` within `expect.T_tol_s`), and the most T may take
/// (`expect.T_max_s`).
pub struct ExpectedT;
impl PlanCheck for ExpectedT {
    fn name(&self) -> &'static str {
        "T"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let x = ctx.scene.expect;
        let t = ctx.plan.t_final;
        let near = match (x.t_s, x.t_tol_s) {
            (Some(want), Some(tol)) => {
                let mut k = Outcome::at_most("T", (t - want).abs(), tol, "|T - expected T| (s)");
                k.detail += &format!(" (T = {t:.10} s, expected {want} s)");
                Some(k)
            }
            _ => None,
        };
        let most = x.t_max_s.map(|m| Outcome::at_most("T", t, m, "T (s)"));
        match (near, most) {
            (Some(a), Some(b)) => Some(Outcome {
                passed: a.passed && b.passed,
                detail: format!("{}; {}", a.detail, b.detail),
                ..a
            }),
            (a, b) => a.or(b),
        }
    }
}

/// `switches`: the expected switch times (`expect.switches_u1_s`, `..._u2_s`).
pub struct Switches;
impl PlanCheck for Switches {
    fn name(&self) -> &'static str {
        "switches"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let x = ctx.scene.expect;
        if x.switches_u1_s.is_none() && x.switches_u2_s.is_none() {
            return None;
        }
        let tol = x.switch_tol_s.unwrap_or(0.0);
        let Some(got) = ctx.plan.extremal().map(|e| e.switches.clone()) else {
            return Some(Outcome::flag(
                "switches",
                false,
                "the plan has no switch times".into(),
            ));
        };
        let mut worst = 0.0f64;
        let mut counts = Vec::new();
        for (i, want) in [&x.switches_u1_s, &x.switches_u2_s].into_iter().enumerate() {
            if let Some(w) = want {
                if w.len() != got[i].len() {
                    counts.push(format!(
                        "u{} has {} switches, expected {}",
                        i + 1,
                        got[i].len(),
                        w.len()
                    ));
                } else {
                    for (a, b) in got[i].iter().zip(w) {
                        worst = worst.max((a - b).abs());
                    }
                }
            }
        }
        let mut k = if counts.is_empty() {
            Outcome::at_most("switches", worst, tol, "max |switch - expected| (s)")
        } else {
            Outcome::flag("switches", false, counts.join("; "))
        };
        k.detail += &format!(" (u1 {:.4?}, u2 {:.4?} s)", got[0], got[1]);
        Some(k)
    }
}

/// `type`: the paper's type of the plan's structure (`expect.type`).
pub struct PaperType;
impl PlanCheck for PaperType {
    fn name(&self) -> &'static str {
        "type"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let want = ctx.scene.expect.paper_type.as_ref()?;
        let got = ctx.plan.extremal().and_then(|e| paper_type(&e.structure));
        Some(Outcome::flag(
            "type",
            got.as_deref() == Some(want.as_str()),
            format!(
                "plan is type {}, expected type {want}",
                got.as_deref().unwrap_or("(none)")
            ),
        ))
    }
}

/// `psi_b`: the winding the plan ends at (`expect.psi_b_rad`).
pub struct PsiB;
impl PlanCheck for PsiB {
    fn name(&self) -> &'static str {
        "psi_b"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let want = ctx.scene.expect.psi_b_rad?;
        let got = ctx.plan.goal.as_ref().map(|g| g.q[1]);
        Some(Outcome::flag(
            "psi_b",
            got.is_some_and(|v| (v - want.0).abs() < 1e-9),
            format!(
                "plan ends at psi_b = {}, expected {}",
                got.map_or("(none)".into(), fmt_angle),
                fmt_angle(want.0)
            ),
        ))
    }
}

/// `tie`: the plan's T equals another extremal's (`expect.tie`; a boundary of the map).
pub struct Tie;
impl PlanCheck for Tie {
    fn name(&self) -> &'static str {
        "tie"
    }
    fn measure(&self, ctx: &PlanCtx) -> Option<Outcome> {
        let tie = ctx.scene.expect.tie.as_ref()?;
        let p = ctx.plan;
        Some(match ctx.plan.evidence.tie.as_ref()? {
            Ok((t, what)) => {
                let mut k =
                    Outcome::at_most("tie", (p.t_final - t).abs(), tie.tol_s, "|T - T_other| (s)");
                k.detail += &format!(
                    " (plan {} T = {:.9} s, {what} T = {t:.9} s)",
                    p.label, p.t_final
                );
                k
            }
            Err(e) => Outcome::flag("tie", false, tie_failure(e)),
        })
    }
}

/// Why the tie's other extremal is missing: "<description>: not certified" where it was
/// found but not certified (a bare [`Error::NotCertified`] of its description), else its
/// solve's error.
fn tie_failure(e: &Error) -> String {
    match e {
        Error::NotCertified(what) => format!("{what}: not certified"),
        e => e.to_string(),
    }
}
