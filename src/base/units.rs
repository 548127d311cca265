//! Units and angles: radians in, radians out, with multiples of pi as users write them.

use serde::de::{self, Deserializer, Visitor};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Parses an angle in radians, accepting multiples of pi: `0.76`, `-2pi`, `pi/2`, `2*pi`, `-pi`.
pub fn parse_angle(s: &str) -> std::result::Result<f64, String> {
    let t = s.trim().to_ascii_lowercase().replace(' ', "");
    if let Ok(v) = t.parse::<f64>() {
        return Ok(v);
    }
    let bad = || format!("`{s}` is not an angle: use radians such as 0.76, -2pi, pi/2");
    let (num, den) = match t.split_once('/') {
        Some((a, b)) => (a.to_string(), b.parse::<f64>().map_err(|_| bad())?),
        None => (t.clone(), 1.0),
    };
    let coef = num.strip_suffix("pi").ok_or_else(bad)?;
    let coef = coef.strip_suffix('*').unwrap_or(coef);
    let c = match coef {
        "" | "+" => 1.0,
        "-" => -1.0,
        c => c.parse::<f64>().map_err(|_| bad())?,
    };
    Ok(c * PI / den)
}

/// Formats an angle, as a multiple of pi where it is one.
pub fn fmt_angle(v: f64) -> String {
    let k = v / PI;
    if (k - k.round()).abs() < 1e-12 && k.round() != 0.0 {
        match k.round() as i64 {
            1 => "pi".into(),
            -1 => "-pi".into(),
            n => format!("{n}pi"),
        }
    } else {
        format!("{v}")
    }
}

/// The names of an n-joint arm's joints in files and recordings: the paper's `phi`, `psi`
/// for 2 joints (the names users' scripts know), `q1..qn` otherwise.
pub fn joint_names(n: usize) -> Vec<String> {
    if n == 2 {
        vec!["phi".into(), "psi".into()]
    } else {
        (1..=n).map(|j| format!("q{j}")).collect()
    }
}

/// Whether `header` names an n-joint arm's joint columns with `suffix` (e.g. `_rad`):
/// [`joint_names`], or `q1..qn` for 2 joints too.
pub fn is_joint_header(header: &[String], n: usize, suffix: &str) -> bool {
    let with = |names: Vec<String>| -> Vec<String> {
        names.into_iter().map(|j| format!("{j}{suffix}")).collect()
    };
    let generic: Vec<String> = (1..=n).map(|j| format!("q{j}")).collect();
    header == with(joint_names(n)).as_slice() || header == with(generic).as_slice()
}

/// An angle in a scenario file: a number (rad) or a multiple of pi such as `"-2pi"`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Angle(pub f64);

impl<'de> Deserialize<'de> for Angle {
    fn deserialize<D: Deserializer<'de>>(d: D) -> std::result::Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Angle;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("an angle in radians: a number or a string such as \"-2pi\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> std::result::Result<Angle, E> {
                Ok(Angle(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> std::result::Result<Angle, E> {
                Ok(Angle(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<Angle, E> {
                parse_angle(v).map(Angle).map_err(E::custom)
            }
        }
        d.deserialize_any(V)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::TAU;

    #[test]
    fn angles_parse_multiples_of_pi() {
        assert_eq!(parse_angle("-2pi").unwrap(), -TAU);
        assert_eq!(parse_angle("pi").unwrap(), PI);
        assert_eq!(parse_angle("pi/2").unwrap(), PI / 2.0);
        assert_eq!(parse_angle("2*pi").unwrap(), TAU);
        assert_eq!(parse_angle("0.76").unwrap(), 0.76);
        assert!(parse_angle("two").is_err());
    }
}
