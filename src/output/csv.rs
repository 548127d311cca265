//! The CSV files of a run: each source's trajectory and the plan's schedule.

use super::{thinned, tracks};
use crate::base::atomic::write_atomic;
use crate::error::Result;
use crate::pipeline::Run;
use ::csv::Writer;
use std::path::Path;

/// Trajectory CSV columns for an n-joint arm, one row per sample of each source:
/// `source,t_s`, the torques `u1_Nm..un_Nm`, then each joint's angle and rate (`phi_rad,
/// phi_dot_rad_s,psi_rad,psi_dot_rad_s` for 2 joints, `q1_rad,q1_dot_rad_s,..` otherwise).
pub fn trajectory_header(n: usize) -> Vec<String> {
    let mut h = vec!["source".to_string(), "t_s".to_string()];
    h.extend((1..=n).map(|j| format!("u{j}_Nm")));
    for j in crate::base::units::joint_names(n) {
        h.push(format!("{j}_rad"));
        h.push(format!("{j}_dot_rad_s"));
    }
    h
}

/// Spacing of the trajectory CSV's rows (s): every step of a source with steps of at
/// least this, every 1 ms otherwise, and always the final state.
pub const CSV_SPACING_S: f64 = 1e-3;

/// Writes `OUT/<scenario>.trajectory.csv` (plan and every engine, a `source` column; u is
/// the torque applied from t_s on) and `OUT/<scenario>.schedule.csv` (the replay format).
pub fn write_csv(out: &Path, run: &Run) -> Result<()> {
    let s = run.scenario;
    let mut w = Writer::from_writer(Vec::new());
    w.write_record(trajectory_header(s.spec().dof()))
        .expect("csv");
    for tr in tracks(run) {
        for k in thinned(&tr.times, CSV_SPACING_S) {
            let (t, st) = (tr.times[k], tr.states[k]);
            let u = &tr.torques[k.min(tr.torques.len() - 1)];
            let mut row = vec![tr.source.to_string(), format!("{t}")];
            row.extend(u.iter().map(|v| format!("{v}")));
            for (q, qd) in st.q.iter().zip(&st.qd) {
                row.extend([format!("{q}"), format!("{qd}")]);
            }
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
