//! The crate's error type: every failure names the file, field or case and the value.

use std::path::PathBuf;

/// Everything that can go wrong in toparm, typed so that callers can match on it.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{context}: field `{field}` = {value}: {reason}")]
    Invalid {
        context: String,
        field: String,
        value: String,
        reason: String,
    },
    #[error("schedule: {0}")]
    Schedule(String),
    #[error("solver did not converge: {0}")]
    NoConvergence(String),
    /// IPOPT ended with a status other than `Solve_Succeeded`.
    #[error("IPOPT: {status}: {message}")]
    Solver {
        /// IPOPT's `ApplicationReturnStatus` name, e.g. `Maximum_Iterations_Exceeded`.
        status: &'static str,
        iterations: usize,
        message: String,
    },
    /// A wall-clock safety net ended the work: never a budget, so never a different plan.
    #[error("time limit: {0}")]
    TimeLimit(String),
    #[error("no certified solution: {0}")]
    NotCertified(String),
    #[error("engine {engine}: {message}")]
    Engine { engine: String, message: String },
    /// The global search found no motion that clears the obstacles.
    #[error("{0}")]
    NoPath(String),
    #[error("{0}")]
    Other(String),
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    /// The same error, its message prefixed with `ctx` (a file, a planner): the kind
    /// stays, so a caller can still tell "no path" from "did not converge".
    pub fn in_context(self, ctx: &str) -> Error {
        match self {
            Error::NoPath(m) => Error::NoPath(format!("{ctx}: {m}")),
            Error::NoConvergence(m) => Error::NoConvergence(format!("{ctx}: {m}")),
            Error::NotCertified(m) => Error::NotCertified(format!("{ctx}: {m}")),
            Error::Other(m) => Error::Other(format!("{ctx}: {m}")),
            Error::TimeLimit(m) => Error::TimeLimit(format!("{ctx}: {m}")),
            Error::Schedule(m) => Error::Schedule(format!("{ctx}: {m}")),
            Error::Solver {
                status,
                iterations,
                message,
            } => Error::Solver {
                status,
                iterations,
                message: format!("{ctx}: {message}"),
            },
            e => e,
        }
    }

    /// A field that failed validation.
    pub fn invalid(
        context: impl Into<String>,
        field: impl Into<String>,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Error::Invalid {
            context: context.into(),
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}
