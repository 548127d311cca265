//! The CSV files of a run: each source's trajectory and the plan's schedule.

use super::{thinned, tracks};
use crate::base::atomic::write_atomic;
use crate::error::Result;
use crate::pipeline::Run;
use ::csv::Writer;
use std::path::Path;

/// Trajectory CSV columns, one row per sample of each source.
pub const TRAJECTORY_HEADER: [&str; 8] = [
    "source",
    "t_s",
    "u1_Nm",
    "u2_Nm",
    "phi_rad",
    "phi_dot_rad_s",
    "psi_rad",
    "psi_dot_rad_s",
];

/// Spacing of the trajectory CSV's rows (s): every step of a source with steps of at
/// least this, every 1 ms otherwise, and always the final state.
pub const CSV_SPACING_S: f64 = 1e-3;

/// Writes `OUT/<scenario>.trajectory.csv` (plan and every engine, a `source` column; u is
/// the torque applied from t_s on) and `OUT/<scenario>.schedule.csv` (the replay format).
pub fn write_csv(out: &Path, run: &Run) -> Result<()> {
    let s = run.scenario;
    let mut w = Writer::from_writer(Vec::new());
    w.write_record(TRAJECTORY_HEADER).expect("csv");
    for tr in tracks(run) {
        for k in thinned(&tr.times, CSV_SPACING_S) {
            let (t, st) = (tr.times[k], tr.states[k]);
            let u = &tr.torques[k.min(tr.torques.len() - 1)];
            let row = [
                tr.source.to_string(),
                format!("{t}"),
                format!("{}", u[0]),
                format!("{}", u[1]),
                format!("{}", st.q[0]),
                format!("{}", st.qd[0]),
                format!("{}", st.q[1]),
                format!("{}", st.qd[1]),
            ];
            w.write_record(row).expect("csv");
        }
    }
    let bytes = w.into_inner().expect("csv");
    write_atomic(&out.join(format!("{}.trajectory.csv", s.name())), &bytes)?;
    if let Ok(p) = run.plan() {
        p.schedule
            .write_csv(&out.join(format!("{}.schedule.csv", s.name())))?;
    }
    Ok(())
}
