//! Scenario files (TOML): what a replay or a plan runs against. For now: the obstacles.

use crate::error::{Error, Result};
use crate::geometry::Obstacle;
use serde::Deserialize;
use std::path::Path;

/// A scenario: a name and obstacles in the arm's plane.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
}

impl Scenario {
    /// Reads and validates a scenario file; errors name the file and the field.
    pub fn from_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let s: Scenario = toml::from_str(&text).map_err(|e| Error::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        for (i, o) in s.obstacles.iter().enumerate() {
            o.validate(&format!("{}: obstacles[{i}]", path.display()))?;
        }
        Ok(s)
    }
}
