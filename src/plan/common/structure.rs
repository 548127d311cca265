//! Arc structures of any chain, and the goals and candidate structures of the 2-link arm.

use crate::error::{Error, Result};
use serde::Serialize;
use std::f64::consts::TAU;

pub use crate::base::units::{fmt_angle, parse_angle};
use std::fmt;

/// Rest-to-rest goal from (0, 0): joint 1 to `phi_b`, joint 2 to `psi_b` (rad).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Goal {
    pub phi_b: f64,
    pub psi_b: f64,
}

impl Goal {
    pub fn new(phi_b: f64, psi_b: f64) -> Result<Self> {
        for (name, v) in [("phi_b", phi_b), ("psi_b", psi_b)] {
            if !v.is_finite() {
                return Err(Error::invalid("goal", name, v, "must be finite"));
            }
        }
        if phi_b == 0.0 && psi_b == 0.0 {
            return Err(Error::invalid(
                "goal",
                "phi_b",
                phi_b,
                "the goal equals the start: there is no motion to plan",
            ));
        }
        Ok(Goal { phi_b, psi_b })
    }
    /// The goal angles [phi_b, psi_b] (rad).
    pub fn q(&self) -> [f64; 2] {
        [self.phi_b, self.psi_b]
    }
    /// Goal state [phi, phi', psi, psi'].
    pub fn state(&self) -> [f64; 4] {
        [self.phi_b, 0.0, self.psi_b, 0.0]
    }
}

/// The goals that reach `goal`'s arm pose: with `same_pose`, psi_b - 2 pi, psi_b and
/// psi_b + 2 pi (the elbow's windings), those inside `limits` (rad); `goal` itself always.
pub fn windings(goal: [f64; 2], same_pose: bool, limits: [[f64; 2]; 2]) -> Vec<[f64; 2]> {
    if !same_pose {
        return vec![goal];
    }
    [-1.0, 0.0, 1.0]
        .iter()
        .map(|k| [goal[0], goal[1] + k * TAU])
        .filter(|g| *g == goal || (0..2).all(|i| g[i] >= limits[i][0] && g[i] <= limits[i][1]))
        .collect()
}

/// The arc signs of each joint's torque, in time order: +1 at the upper limit, -1 at the
/// lower, 0 on a non-bang (singular or boundary) arc. One type for every joint count:
/// the 2-link shooting enumerates these, the direct solution's arcs have one
/// ([`super::arcs::Arcs::structure`]).
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Structure {
    pub u: Vec<Vec<i8>>,
}

impl Structure {
    /// The 2-link structure of `u1` and `u2`.
    pub fn new(u1: &[i8], u2: &[i8]) -> Self {
        Structure {
            u: vec![u1.to_vec(), u2.to_vec()],
        }
    }

    /// Parses `u1=+-+-,u2=-+` (`~` marks a non-bang arc): keys u1 to uN, each once.
    pub fn parse(s: &str) -> Result<Self> {
        Structure::parse_signs(s, true)
    }

    /// [`Structure::parse`], with `~` refused unless `non_bang`.
    fn parse_signs(s: &str, non_bang: bool) -> Result<Self> {
        let bad = |why: &str| Error::invalid("--structure", "structure", s, why);
        let mut u: Vec<Option<Vec<i8>>> = Vec::new();
        for part in s.split(',') {
            let (k, v) = part
                .trim()
                .split_once('=')
                .ok_or_else(|| bad("expected u1=<signs>,u2=<signs>"))?;
            let idx = k
                .trim()
                .strip_prefix('u')
                .and_then(|n| n.parse::<usize>().ok())
                .filter(|&n| n >= 1)
                .ok_or_else(|| bad("keys must be u1, u2, ..."))?
                - 1;
            let signs: Option<Vec<i8>> = v
                .trim()
                .chars()
                .map(|c| match c {
                    '+' => Some(1),
                    '-' => Some(-1),
                    '~' if non_bang => Some(0),
                    _ => None,
                })
                .collect();
            let signs = signs.ok_or_else(|| {
                bad(if non_bang {
                    "signs must be +, - or ~"
                } else {
                    "signs must be + or -"
                })
            })?;
            if signs.is_empty() || signs.windows(2).any(|w| w[0] == w[1]) {
                return Err(bad(
                    "each control needs at least one arc and alternating signs",
                ));
            }
            if u.len() <= idx {
                u.resize(idx + 1, None);
            }
            if u[idx].replace(signs).is_some() {
                return Err(bad("each key once"));
            }
        }
        let u: Option<Vec<Vec<i8>>> = u.into_iter().collect();
        u.map(|u| Structure { u })
            .ok_or_else(|| bad("every control from u1 to the last is needed"))
    }

    /// Parses a bang-bang structure of `joints` controls (`u1=+-+-,u2=-+` for the
    /// 2-link arm): every arc at a limit.
    pub fn parse_bang_bang(s: &str, joints: usize) -> Result<Self> {
        let bad = |why: String| Error::invalid("--structure", "structure", s, &why);
        let st = Structure::parse_signs(s, false)?;
        if st.joints() != joints {
            let last = format!("u{joints}");
            return Err(bad(format!("needs the controls u1 to {last}, each once")));
        }
        Ok(st)
    }

    /// Number of joints.
    pub fn joints(&self) -> usize {
        self.u.len()
    }

    /// Number of switches of control `i`.
    pub fn switches(&self, i: usize) -> usize {
        self.u[i].len() - 1
    }

    /// Every arc at a limit.
    pub fn bang_bang(&self) -> bool {
        self.u.iter().all(|j| j.iter().all(|s| *s != 0))
    }

    /// The time-reversed, negated structure: u~(t) = -u(T - t).
    pub fn mirror(&self) -> Self {
        Structure {
            u: self
                .u
                .iter()
                .map(|v| v.iter().rev().map(|s| -s).collect())
                .collect(),
        }
    }

    /// All signs flipped: the structure for the goal (-phi_b, -psi_b).
    pub fn negated(&self) -> Self {
        Structure {
            u: self
                .u
                .iter()
                .map(|v| v.iter().map(|s| -s).collect())
                .collect(),
        }
    }

    /// Control `i`'s signs as `+-~`.
    pub fn signs(&self, i: usize) -> String {
        self.u[i]
            .iter()
            .map(|&s| match s {
                1 => '+',
                -1 => '-',
                _ => '~',
            })
            .collect()
    }
}

impl fmt::Display for Structure {
    /// `u1=+-+-,u2=-+`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for i in 0..self.joints() {
            let sep = if i == 0 { "" } else { "," };
            write!(f, "{sep}u{}={}", i + 1, self.signs(i))?;
        }
        Ok(())
    }
}

/// The paper's type number of a structure, if it is one of the four or their mirror twins
/// ("1'" = the mirror twin of type 1; "3-" = type 3 negated, for psi_b = +2 pi).
pub fn paper_type(s: &Structure) -> Option<String> {
    for (k, base) in paper_structures() {
        if *s == base {
            return Some(k.to_string());
        }
        if base.mirror() != base && *s == base.mirror() {
            return Some(format!("{k}'"));
        }
        if *s == base.negated() {
            return Some(format!("{k}-"));
        }
    }
    None
}

/// The paper's four structures.
pub fn paper_structures() -> [(u8, Structure); 4] {
    [
        (1, Structure::new(&[1, -1], &[-1, 1, -1])),
        (2, Structure::new(&[1, -1, 1], &[-1, 1, -1])),
        (3, Structure::new(&[1, -1, 1, -1], &[-1, 1])),
        (4, Structure::new(&[1, -1], &[-1, 1, -1, 1])),
    ]
}

/// The candidate structures for a goal's psi_b: the paper's for psi_b = 0 and -2 pi (with
/// the mirror twins of types 1 and 2), the negated -2 pi ones for +2 pi, all of them
/// (and their twins and negations) otherwise.
pub fn candidates(psi_b: f64) -> Vec<Structure> {
    let [(_, t1), (_, t2), (_, t3), (_, t4)] = paper_structures();
    let near = |v: f64| (psi_b - v).abs() < 1e-9;
    let mut c = if near(0.0) {
        vec![t1.clone(), t1.mirror(), t2.clone(), t2.mirror()]
    } else if near(-TAU) {
        vec![t3, t4]
    } else if near(TAU) {
        vec![t3.negated(), t4.negated()]
    } else {
        let mut all = Vec::new();
        for (_, s) in paper_structures() {
            for v in [s.clone(), s.mirror(), s.negated(), s.mirror().negated()] {
                if !all.contains(&v) {
                    all.push(v);
                }
            }
        }
        all
    };
    c.dedup();
    c
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn structures_parse_print_and_mirror() {
        let s = Structure::parse("u1=+-+-,u2=-+").unwrap();
        assert_eq!(s.to_string(), "u1=+-+-,u2=-+");
        assert_eq!(s.mirror(), s, "type 3 is its own mirror");
        let t1 = Structure::parse("u1=+-,u2=-+-").unwrap();
        assert_eq!(t1.mirror().to_string(), "u1=+-,u2=+-+");
        assert!(Structure::parse("u1=++,u2=-").is_err());
        assert!(Structure::parse("u2=+-").is_err(), "u1 is missing");
        assert!(Structure::parse_bang_bang("u1=+-", 2).is_err());
        let non_bang = Structure::parse_bang_bang("u1=+-,u2=~", 2).unwrap_err();
        assert!(
            non_bang.to_string().contains("signs must be + or -"),
            "{non_bang}"
        );
        assert!(Structure::parse("u1=+-,u1=-+").is_err());
        let s3 = Structure::parse("u1=+-,u2=-~+,u3=+").unwrap();
        assert_eq!(s3.to_string(), "u1=+-,u2=-~+,u3=+");
        assert!(!s3.bang_bang());
        assert_eq!(s3.negated().to_string(), "u1=-+,u2=+~-,u3=-");
    }
}
