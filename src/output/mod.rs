//! Outputs: the Rerun recordings (`record`), the CSV files (`csv`) and the optimum map's
//! and the solver's reports (`report`) of a run. Nothing below imports them.

pub mod csv;
pub mod global;
pub mod record;
pub mod report;
pub mod suite;

use crate::base::model::State;
use crate::error::Result;
use crate::pipeline::Run;
use std::path::Path;

/// Indices of `times` (ascending, s) kept at `spacing`: the first sample at or after each
/// multiple of `spacing`, and the last one.
pub fn thinned(times: &[f64], spacing: f64) -> Vec<usize> {
    let mut next = 0.0;
    let mut keep = Vec::new();
    for (k, &t) in times.iter().enumerate() {
        if t + 1e-9 < next && k + 1 != times.len() {
            continue;
        }
        while next <= t + 1e-9 {
            next += spacing;
        }
        keep.push(k);
    }
    keep
}

/// One source's motion: times (s), states, torques (N m) from each time on.
pub struct Track<'a> {
    pub source: &'a str,
    pub times: Vec<f64>,
    pub states: Vec<&'a State>,
    pub torques: Vec<Vec<f64>>,
    pub clearance: Vec<f64>,
}

pub fn tracks<'a>(run: &'a Run) -> Vec<Track<'a>> {
    let mut v = Vec::new();
    if let Ok(p) = run.plan() {
        v.push(Track {
            source: "plan",
            times: p.samples.iter().map(|s| s.t).collect(),
            states: p.samples.iter().map(|s| &s.state).collect(),
            torques: p.samples.iter().map(|s| s.u.clone()).collect(),
            clearance: Vec::new(),
        });
        if let Some(f) = &p.free() {
            v.push(Track {
                source: "free",
                times: f.samples.iter().map(|s| s.t).collect(),
                states: f.samples.iter().map(|s| &s.state).collect(),
                torques: f.samples.iter().map(|s| s.u.clone()).collect(),
                clearance: Vec::new(),
            });
        }
    }
    for e in run.scenario.engines() {
        if let Some(Ok(r)) = run.replay(e.kind()) {
            // Step k applies applied[k] from times[k] to times[k + 1]; the last state
            // repeats the last torque.
            let mut torques = r.applied.clone();
            if let Some(last) = torques.last().cloned() {
                torques.push(last);
            }
            v.push(Track {
                source: e.kind().name(),
                times: r.times.clone(),
                states: r.states.iter().collect(),
                torques,
                clearance: r.clearances.clone(),
            });
        }
    }
    v
}

/// The files beside a recording: the trajectory and schedule CSVs, and a path plan's
/// phase-plane PNG.
pub fn write_files(out: &Path, run: &Run) -> Result<()> {
    csv::write_csv(out, run)?;
    if let Some(ph) = run.plan().ok().and_then(|p| p.phase()) {
        report::phase_png(
            ph,
            &format!("{}: phase plane", run.scenario.name()),
            &out.join(format!("{}.phase.png", run.scenario.name())),
        )?;
    }
    Ok(())
}
