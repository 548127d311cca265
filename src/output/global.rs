//! The reports of `toparm global --json`, one serialisable struct per case: no plan, a
//! 3-link arm's lattice search seeding the direct planner, and the 2-link global search.
//!
//! [`print_json`] prints a report through a [`serde_json::Value`], whose maps keep their
//! keys sorted: every object of the document, the report's own and those nested in it,
//! lists its keys in byte order, as the command always has.

use crate::pipeline::Trial;
use crate::plan::direct::optimal::Refinement;
use crate::plan::global::{Candidate, GlobalPlan, Stages};
use crate::plan::outcome::Plan;
use crate::plan::search::grid::SearchStats;
use crate::plan::search::lattice::LatticePath;
use serde::Serialize;
use serde_json::{Map, Value};
use std::path::Path;

/// What every report ends with: the verdict of the trials and the recording.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Verdict<'a> {
    pub passed: bool,
    pub trials: &'a [Trial],
    pub recording: &'a Path,
}

/// A scenario that got no plan: why, and what was still judged and recorded.
#[derive(Debug, Serialize)]
pub struct NoPlanReport<'a> {
    pub scenario: &'a str,
    pub error: String,
    #[serde(flatten)]
    pub verdict: Verdict<'a>,
}

/// A 3-link arm's global search: the grid's fastest path seeded the direct planner.
#[derive(Debug, Serialize)]
pub struct LatticeReport<'a> {
    pub scenario: &'a str,
    #[serde(rename = "T")]
    pub t: f64,
    pub refinement: Option<&'a Refinement>,
    pub lattice: &'a LatticePath,
    /// Each engine's minimum signed clearance (m).
    pub min_clearance: &'a Map<String, Value>,
    pub solve_s: f64,
    #[serde(flatten)]
    pub verdict: Verdict<'a>,
}

impl<'a> LatticeReport<'a> {
    pub fn new(
        scenario: &'a str,
        p: &'a Plan,
        lattice: &'a LatticePath,
        min_clearance: &'a Map<String, Value>,
        verdict: Verdict<'a>,
    ) -> Self {
        LatticeReport {
            scenario,
            t: p.t_final,
            refinement: p.refinement(),
            lattice,
            min_clearance,
            solve_s: p.solve_s,
            verdict,
        }
    }
}

/// The 2-link arm's global search: the plan, its search, its refinement and checks.
#[derive(Debug, Serialize)]
pub struct GlobalReport<'a> {
    pub scenario: &'a str,
    /// The plan's T (s).
    #[serde(rename = "T")]
    pub t: f64,
    /// The search's B-spline motion's T (s).
    #[serde(rename = "T_search")]
    pub t_search: Option<f64>,
    pub refinement: Option<&'a Refinement>,
    pub refinement_error: Option<String>,
    pub goal: [f64; 2],
    /// The free optimum between the same states (s); null where the plan's own goal
    /// winding has no certified one.
    #[serde(rename = "free_optimum_T")]
    pub free_optimum_t: Option<f64>,
    /// Each engine's minimum signed clearance (m).
    pub min_clearance: &'a Map<String, Value>,
    pub candidates: &'a [Candidate],
    pub best: usize,
    pub search: &'a SearchStats,
    pub epsilon_s: f64,
    pub epsilon_from_sensitivity: bool,
    pub upper_bound_s: f64,
    pub v_max: f64,
    pub stages: &'a Stages,
    pub solve_s: f64,
    pub control_points: &'a [[f64; 2]],
    pub final_fallbacks: &'a [String],
    pub spacing_rad: [f64; 2],
    pub coarser_spacings_rad: &'a [[f64; 2]],
    #[serde(flatten)]
    pub verdict: Verdict<'a>,
}

impl<'a> GlobalReport<'a> {
    pub fn new(
        scenario: &'a str,
        p: &'a Plan,
        g: &'a GlobalPlan,
        min_clearance: &'a Map<String, Value>,
        verdict: Verdict<'a>,
    ) -> Self {
        GlobalReport {
            scenario,
            t: p.t_final,
            t_search: p.search_t(),
            refinement: p.refinement(),
            refinement_error: p.refinement_error().map(|e| e.to_string()),
            goal: g.goal,
            free_optimum_t: p.free().map(|f| f.t_final),
            min_clearance,
            candidates: &g.candidates,
            best: g.best,
            search: &g.search,
            epsilon_s: g.epsilon,
            epsilon_from_sensitivity: g.epsilon_from_sensitivity,
            upper_bound_s: g.upper_bound,
            v_max: g.v_max,
            stages: &g.stages,
            solve_s: p.solve_s,
            control_points: &g.path.control,
            final_fallbacks: &g.final_fallbacks,
            spacing_rad: g.spacing,
            coarser_spacings_rad: &g.coarser_spacings,
            verdict,
        }
    }
}

/// `report` as one pretty-printed JSON document, its objects' keys sorted (see the
/// module doc).
pub fn to_json(report: &impl Serialize) -> String {
    let v = serde_json::to_value(report).expect("a report serialises");
    serde_json::to_string_pretty(&v).expect("json")
}

/// Prints `report` on stdout ([`to_json`]).
pub fn print_json(report: &impl Serialize) {
    println!("{}", to_json(report));
}
