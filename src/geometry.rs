//! Obstacles in the arm's plane (m). Engines turn them into their own colliders.

use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};

/// A static obstacle in the plane of the arm.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "shape", rename_all = "lowercase", deny_unknown_fields)]
pub enum Obstacle {
    /// A disc (m).
    Circle { center_m: [f64; 2], radius_m: f64 },
    /// A convex polygon, vertices counter-clockwise (m).
    Polygon { vertices_m: Vec<[f64; 2]> },
}

impl Obstacle {
    /// Checks the shape; `ctx` names the obstacle in errors (e.g. "scenarios/x.toml: obstacles[2]").
    pub fn validate(&self, ctx: &str) -> Result<()> {
        match self {
            Obstacle::Circle { center_m, radius_m } => {
                if !(center_m.iter().all(|v| v.is_finite())) {
                    return Err(Error::invalid(
                        ctx,
                        "center_m",
                        format!("{center_m:?}"),
                        "must be finite",
                    ));
                }
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return Err(Error::invalid(
                        ctx,
                        "radius_m",
                        radius_m,
                        "must be finite and > 0",
                    ));
                }
            }
            Obstacle::Polygon { vertices_m } => {
                if vertices_m.len() < 3 || vertices_m.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(Error::invalid(
                        ctx,
                        "vertices_m",
                        format!("{vertices_m:?}"),
                        "needs at least 3 finite vertices",
                    ));
                }
                let n = vertices_m.len();
                for i in 0..n {
                    let (a, b, c) = (
                        vertices_m[i],
                        vertices_m[(i + 1) % n],
                        vertices_m[(i + 2) % n],
                    );
                    let cross = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
                    if cross <= 0.0 {
                        return Err(Error::invalid(
                            ctx,
                            "vertices_m",
                            format!("{vertices_m:?}"),
                            "must be convex and counter-clockwise",
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}
