//! Goals and bang-bang arc structures of the 2-link arm.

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

/// Signs of the arcs of each control (+1: +u_max, -1: -u_max), in time order.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub struct Structure {
    pub u: [Vec<i8>; 2],
}

impl Structure {
    pub fn new(u1: &[i8], u2: &[i8]) -> Self {
        Structure {
            u: [u1.to_vec(), u2.to_vec()],
        }
    }

    /// Parses `u1=+-+-,u2=-+`.
    pub fn parse(s: &str) -> Result<Self> {
        let bad = |why: &str| Error::invalid("--structure", "structure", s, why);
        let mut u: [Option<Vec<i8>>; 2] = [None, None];
        for part in s.split(',') {
            let (k, v) = part
                .trim()
                .split_once('=')
                .ok_or_else(|| bad("expected u1=<signs>,u2=<signs>"))?;
            let idx = match k.trim() {
                "u1" => 0,
                "u2" => 1,
                _ => return Err(bad("keys must be u1 and u2")),
            };
            let signs: Option<Vec<i8>> = v
                .trim()
                .chars()
                .map(|c| match c {
                    '+' => Some(1),
                    '-' => Some(-1),
                    _ => None,
                })
                .collect();
            let signs = signs.ok_or_else(|| bad("signs must be + or -"))?;
            if signs.is_empty() || signs.windows(2).any(|w| w[0] == w[1]) {
                return Err(bad(
                    "each control needs at least one arc and alternating signs",
                ));
            }
            u[idx] = Some(signs);
        }
        match u {
            [Some(a), Some(b)] => Ok(Structure { u: [a, b] }),
            _ => Err(bad("both u1 and u2 are needed")),
        }
    }

    /// Number of switches of control `i`.
    pub fn switches(&self, i: usize) -> usize {
        self.u[i].len() - 1
    }

    /// The time-reversed, negated structure: u~(t) = -u(T - t).
    pub fn mirror(&self) -> Self {
        let f = |v: &Vec<i8>| v.iter().rev().map(|s| -s).collect();
        Structure {
            u: [f(&self.u[0]), f(&self.u[1])],
        }
    }

    /// All signs flipped: the structure for the goal (-phi_b, -psi_b).
    pub fn negated(&self) -> Self {
        let f = |v: &Vec<i8>| v.iter().map(|s| -s).collect();
        Structure {
            u: [f(&self.u[0]), f(&self.u[1])],
        }
    }

    /// `{"u1": "+-", "u2": "-+-"}` strings.
    pub fn signs(&self, i: usize) -> String {
        self.u[i]
            .iter()
            .map(|&s| if s > 0 { '+' } else { '-' })
            .collect()
    }
}

impl fmt::Display for Structure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "u1={},u2={}", self.signs(0), self.signs(1))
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
        assert!(Structure::parse("u1=+-").is_err());
    }
}
