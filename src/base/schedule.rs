//! Piecewise-constant torque schedules: the planners' output and the engines' input.

use crate::error::{Error, Result};
use std::path::Path;

/// One arc of constant torque on [start, end) (s, N m).
#[derive(Clone, Debug, PartialEq)]
pub struct Arc {
    pub start: f64,
    pub end: f64,
    pub u: Vec<f64>,
}

/// Contiguous arcs from t = 0, durations > 0, torques finite and within limits.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    arcs: Vec<Arc>,
    limits: Vec<f64>,
}

/// Tolerance on |u| beyond the limit, for torques that round-trip through text (N m).
const LIMIT_SLACK: f64 = 1e-9;

impl Schedule {
    /// Builds a schedule and checks its invariants against the torque limits (N m).
    pub fn new(arcs: Vec<Arc>, limits: &[f64]) -> Result<Self> {
        if arcs.is_empty() {
            return Err(Error::Schedule("no arcs".into()));
        }
        let mut t = 0.0;
        for (i, a) in arcs.iter().enumerate() {
            if !(a.start.is_finite() && a.end.is_finite()) {
                return Err(Error::Schedule(format!(
                    "arc {i}: times {} .. {} must be finite",
                    a.start, a.end
                )));
            }
            if a.start != t {
                let what = if i == 0 {
                    "must start at 0"
                } else if a.start > t {
                    "leaves a gap after the previous arc"
                } else {
                    "overlaps the previous arc"
                };
                return Err(Error::Schedule(format!(
                    "arc {i}: start_s = {} {what} (expected {t})",
                    a.start
                )));
            }
            if a.end <= a.start {
                return Err(Error::Schedule(format!(
                    "arc {i}: duration {} s must be > 0",
                    a.end - a.start
                )));
            }
            if a.u.len() != limits.len() {
                return Err(Error::Schedule(format!(
                    "arc {i}: {} torques for {} joints",
                    a.u.len(),
                    limits.len()
                )));
            }
            for (j, (&u, &m)) in a.u.iter().zip(limits).enumerate() {
                if !u.is_finite() {
                    return Err(Error::Schedule(format!(
                        "arc {i}: u{} = {u} is not finite",
                        j + 1
                    )));
                }
                if u.abs() > m + LIMIT_SLACK {
                    return Err(Error::Schedule(format!(
                        "arc {i}: u{} = {u} N m exceeds the limit {m} N m",
                        j + 1
                    )));
                }
            }
            t = a.end;
        }
        Ok(Schedule {
            arcs,
            limits: limits.to_vec(),
        })
    }

    /// Bang-bang schedule from switch times per joint and the sign of each joint's first
    /// arc (+1: +u_max). `switches[j]` must be increasing and inside (0, T).
    pub fn bang_bang(
        t_final: f64,
        switches: &[Vec<f64>],
        first_sign: &[f64],
        umax: &[f64],
    ) -> Result<Self> {
        let n = umax.len();
        let mut breaks: Vec<f64> = switches.iter().flatten().copied().collect();
        breaks.push(0.0);
        breaks.push(t_final);
        breaks.sort_by(f64::total_cmp);
        breaks.dedup();
        let mut arcs = Vec::new();
        for w in breaks.windows(2) {
            let mid = 0.5 * (w[0] + w[1]);
            let u = (0..n)
                .map(|j| {
                    let k = switches[j].iter().filter(|&&s| s <= mid).count();
                    let sign = if k % 2 == 0 {
                        first_sign[j]
                    } else {
                        -first_sign[j]
                    };
                    sign * umax[j]
                })
                .collect();
            arcs.push(Arc {
                start: w[0],
                end: w[1],
                u,
            });
        }
        Schedule::new(arcs, umax)
    }

    pub fn arcs(&self) -> &[Arc] {
        &self.arcs
    }
    pub fn limits(&self) -> &[f64] {
        &self.limits
    }
    pub fn dof(&self) -> usize {
        self.limits.len()
    }
    /// Final time (s).
    pub fn duration(&self) -> f64 {
        self.arcs.last().map_or(0.0, |a| a.end)
    }

    /// Torques at time t, right-continuous; the last arc holds at t = T.
    pub fn at(&self, t: f64) -> &[f64] {
        let i = self
            .arcs
            .partition_point(|a| a.end <= t)
            .min(self.arcs.len() - 1);
        &self.arcs[i].u
    }

    /// The steps of a replay: each arc cut into equal steps no longer than dt, so that
    /// every step ends exactly at each switch. Yields (arc index, step length, time at
    /// the end of the step), the last step of an arc ending exactly at the arc's end.
    pub fn steps(&self, dt: f64) -> impl Iterator<Item = (usize, f64, f64)> + '_ {
        self.arcs.iter().enumerate().flat_map(move |(i, a)| {
            let n = crate::base::ode::steps_for(a.end - a.start, dt);
            let h = (a.end - a.start) / n as f64;
            (0..n).map(move |k| {
                (
                    i,
                    h,
                    if k + 1 == n {
                        a.end
                    } else {
                        a.start + (k + 1) as f64 * h
                    },
                )
            })
        })
    }

    /// Reads a schedule CSV with header `start_s,end_s,u1_Nm,u2_Nm,...`.
    pub fn read_csv(path: &Path, limits: &[f64]) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse_csv(&text, limits).map_err(|e| match e {
            Error::Schedule(m) => Error::Parse {
                path: path.to_path_buf(),
                message: m,
            },
            e => e,
        })
    }

    /// Parses schedule CSV text (see [`Schedule::read_csv`]).
    pub fn parse_csv(text: &str, limits: &[f64]) -> Result<Self> {
        let n = limits.len();
        let mut rdr = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let header: Vec<String> = rdr
            .headers()
            .map_err(|e| Error::Schedule(format!("line 1: {e}")))?
            .iter()
            .map(str::to_string)
            .collect();
        let expected = Self::header(n);
        if header != expected {
            return Err(Error::Schedule(format!(
                "line 1: header `{}` must be `{}`",
                header.join(","),
                expected.join(",")
            )));
        }
        let mut arcs = Vec::new();
        let mut lines = Vec::new();
        for (k, rec) in rdr.records().enumerate() {
            let rec = rec.map_err(|e| Error::Schedule(format!("line {}: {e}", k + 2)))?;
            // The file's own line number (the reader skips blank lines): count the newlines
            // before the record, and any blank lines its position still points at.
            let line = rec.position().map_or(k + 2, |p| {
                let at = (p.byte() as usize).min(text.len());
                let skipped = text[at..]
                    .bytes()
                    .take_while(|&b| b == b'\n' || b == b'\r')
                    .filter(|&b| b == b'\n')
                    .count();
                1 + text[..at].bytes().filter(|&b| b == b'\n').count() + skipped
            });
            lines.push(line);
            let mut vals = Vec::with_capacity(n + 2);
            for (col, field) in rec.iter().enumerate() {
                let v: f64 = field.parse().map_err(|_| {
                    Error::Schedule(format!(
                        "line {line}: field `{}` = `{field}` is not a number",
                        expected[col]
                    ))
                })?;
                vals.push(v);
            }
            arcs.push(Arc {
                start: vals[0],
                end: vals[1],
                u: vals[2..].to_vec(),
            });
        }
        Schedule::new(arcs, limits).map_err(|e| match e {
            Error::Schedule(m) => Error::Schedule(match m.strip_prefix("arc ") {
                Some(rest) => {
                    let (idx, tail) = rest.split_once(':').unwrap_or((rest, ""));
                    let line = idx
                        .parse::<usize>()
                        .ok()
                        .and_then(|i| lines.get(i).copied())
                        .unwrap_or(0);
                    format!("line {line}:{tail}")
                }
                None => m,
            }),
            e => e,
        })
    }

    /// CSV header for `n` joints.
    pub fn header(n: usize) -> Vec<String> {
        let mut h = vec!["start_s".to_string(), "end_s".to_string()];
        h.extend((1..=n).map(|j| format!("u{j}_Nm")));
        h
    }

    /// Writes the schedule as CSV (shortest round-trip decimal digits), atomically.
    pub fn write_csv(&self, path: &Path) -> Result<()> {
        let mut text = Self::header(self.dof()).join(",") + "\n";
        for a in &self.arcs {
            let us: Vec<String> = a.u.iter().map(|u| format!("{u}")).collect();
            text += &format!("{},{},{}\n", a.start, a.end, us.join(","));
        }
        crate::base::atomic::write_atomic(path, text.as_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bang_bang_builds_contiguous_arcs_with_alternating_signs() {
        let s = Schedule::bang_bang(
            1.0,
            &[vec![0.5], vec![0.2, 0.7]],
            &[1.0, -1.0],
            &[25.0, 9.0],
        )
        .unwrap();
        let u: Vec<Vec<f64>> = s.arcs().iter().map(|a| a.u.clone()).collect();
        assert_eq!(
            u,
            vec![
                vec![25.0, -9.0],
                vec![25.0, 9.0],
                vec![-25.0, 9.0],
                vec![-25.0, -9.0]
            ]
        );
        assert_eq!(s.at(0.5), &[-25.0, 9.0]);
        assert_eq!(s.at(1.0), &[-25.0, -9.0]);
    }

    #[test]
    fn csv_errors_name_the_line_and_value() {
        let lim = [25.0, 9.0];
        let gap = "start_s,end_s,u1_Nm,u2_Nm\n0,0.5,25,9\n0.6,1,25,9\n";
        let e = Schedule::parse_csv(gap, &lim).unwrap_err().to_string();
        assert!(e.contains("line 3") && e.contains("gap"), "{e}");
        // Blank lines do not shift the reported line.
        let blank = "start_s,end_s,u1_Nm,u2_Nm\n\n0,0.5,25,9\n\n0.6,1,25,9\n";
        let e = Schedule::parse_csv(blank, &lim).unwrap_err().to_string();
        assert!(e.contains("line 5") && e.contains("gap"), "{e}");
        let nan = "start_s,end_s,u1_Nm,u2_Nm\n0,0.5,NaN,9\n";
        let e = Schedule::parse_csv(nan, &lim).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("not finite"), "{e}");
        let big = "start_s,end_s,u1_Nm,u2_Nm\n0,0.5,25,9.5\n";
        let e = Schedule::parse_csv(big, &lim).unwrap_err().to_string();
        assert!(e.contains("u2 = 9.5"), "{e}");
        let txt = "start_s,end_s,u1_Nm,u2_Nm\n0,0.5,abc,9\n";
        let e = Schedule::parse_csv(txt, &lim).unwrap_err().to_string();
        assert!(e.contains("u1_Nm") && e.contains("abc"), "{e}");
        let neg = "start_s,end_s,u1_Nm,u2_Nm\n0,-0.5,25,9\n";
        let e = Schedule::parse_csv(neg, &lim).unwrap_err().to_string();
        assert!(e.contains("duration"), "{e}");
    }

    #[test]
    fn csv_round_trips_exactly() {
        let s = Schedule::bang_bang(
            0.9755,
            &[vec![0.19, 0.48775, 0.7855], vec![0.48775]],
            &[1.0, -1.0],
            &[25.0, 9.0],
        )
        .unwrap();
        let path = std::env::temp_dir().join(format!("toparm-rt-{}.csv", std::process::id()));
        s.write_csv(&path).unwrap();
        let back = Schedule::read_csv(&path, &[25.0, 9.0]).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(s, back);
    }
}
