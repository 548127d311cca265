//! The crate's error type: every failure names the file, field or case and the value.
//! Each kind has its own process exit code ([`Error::exit_code`]).

mod ipopt_status;

pub use ipopt_status::IpoptStatus;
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
    /// A file that failed validation, with every problem found in it.
    #[error("{}", rejected(.path, .problems))]
    Rejected {
        path: PathBuf,
        problems: Vec<String>,
    },
    /// Scenario files refused before any work started: every problem of every file.
    #[error("{}", scenarios(.files, .problems))]
    Scenarios {
        /// How many files were loaded.
        files: usize,
        problems: Vec<Error>,
    },
    #[error("schedule: {0}")]
    Schedule(String),
    #[error("solver did not converge: {0}")]
    NoConvergence(String),
    /// IPOPT ended with a status other than `Solve_Succeeded`.
    #[error("IPOPT: {status}: {message}")]
    Solver {
        /// IPOPT's `ApplicationReturnStatus`; it prints as IPOPT's name, e.g.
        /// `Maximum_Iterations_Exceeded`.
        status: IpoptStatus,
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
    /// The command ran to the end, but its result did not settle to the tolerance asked
    /// for (`toparm path`'s T over the grid doublings): it exits 1, as a failed check.
    #[error("{0}")]
    Unconverged(String),
    /// An output (a recording, a plot) could not be made.
    #[error("{path}: {what}: {message}")]
    Output {
        path: PathBuf,
        /// What was being made: `recording`, `plotting failed`.
        what: &'static str,
        message: String,
    },
    /// Something toparm needs is not installed on this machine (the plot font).
    #[error("{0}")]
    Unavailable(String),
    /// `source`, in a context (a scenario, a planner): its kind and exit code are
    /// `source`'s ([`Error::root`]).
    #[error("{context}: {source}")]
    Context {
        context: String,
        #[source]
        source: Box<Error>,
    },
}

pub type Result<T> = std::result::Result<T, Error>;

/// The message of [`Error::Rejected`].
fn rejected(path: &std::path::Path, problems: &[String]) -> String {
    format!(
        "{}: {} problem{}:\n  {}",
        path.display(),
        problems.len(),
        if problems.len() == 1 { "" } else { "s" },
        problems.join("\n  ")
    )
}

/// The message of [`Error::Scenarios`].
fn scenarios(files: &usize, problems: &[Error]) -> String {
    let each: Vec<String> = problems.iter().map(Error::to_string).collect();
    format!(
        "{} of {files} scenario files rejected, nothing was run:\n{}",
        problems.len(),
        each.join("\n")
    )
}

/// The process exit codes: 0 success, 1 a result that failed its checks or did not
/// converge, 2 a usage error (clap's), and one code per error kind from 3 up. Stable:
/// listed in the README and `docs/architecture.md`.
pub mod exit {
    /// The command ran, but a check failed or the result did not converge.
    pub const FAILED: u8 = 1;
    /// The command line was not understood (clap's own code).
    pub const USAGE: u8 = 2;
    pub const IO: u8 = 3;
    pub const PARSE: u8 = 4;
    pub const INVALID: u8 = 5;
    pub const SCHEDULE: u8 = 6;
    pub const NO_CONVERGENCE: u8 = 7;
    pub const SOLVER: u8 = 8;
    pub const TIME_LIMIT: u8 = 9;
    pub const NOT_CERTIFIED: u8 = 10;
    pub const ENGINE: u8 = 11;
    pub const NO_PATH: u8 = 12;
    pub const OUTPUT: u8 = 13;
    pub const UNAVAILABLE: u8 = 14;
}

impl Error {
    /// The process exit code of this error's kind ([`exit`]). A wrapped error
    /// ([`Error::Context`]) exits with its own kind's code; rejected scenario files with
    /// the code their problems share, else [`exit::INVALID`].
    pub fn exit_code(&self) -> u8 {
        match self {
            Error::Io { .. } => exit::IO,
            Error::Parse { .. } => exit::PARSE,
            Error::Invalid { .. } | Error::Rejected { .. } => exit::INVALID,
            Error::Scenarios { problems, .. } => {
                let mut codes = problems.iter().map(Error::exit_code);
                match codes.next() {
                    Some(c) if codes.all(|d| d == c) => c,
                    _ => exit::INVALID,
                }
            }
            Error::Schedule(_) => exit::SCHEDULE,
            Error::NoConvergence(_) => exit::NO_CONVERGENCE,
            Error::Solver { .. } => exit::SOLVER,
            Error::TimeLimit(_) => exit::TIME_LIMIT,
            Error::NotCertified(_) => exit::NOT_CERTIFIED,
            Error::Engine { .. } => exit::ENGINE,
            Error::NoPath(_) => exit::NO_PATH,
            Error::Unconverged(_) => exit::FAILED,
            Error::Output { .. } => exit::OUTPUT,
            Error::Unavailable(_) => exit::UNAVAILABLE,
            Error::Context { source, .. } => source.exit_code(),
        }
    }

    /// The error itself, through any [`Error::Context`] around it: its kind.
    pub fn root(&self) -> &Error {
        match self {
            Error::Context { source, .. } => source.root(),
            e => e,
        }
    }

    /// `self` inside `context`, printed `context: self`, its kind kept.
    pub fn within(self, context: impl Into<String>) -> Error {
        Error::Context {
            context: context.into(),
            source: Box::new(self),
        }
    }

    /// The same error, its message prefixed with `ctx` (a file, a planner): the kind
    /// stays, so a caller can still tell "no path" from "did not converge".
    pub fn in_context(self, ctx: &str) -> Error {
        match self {
            Error::NoPath(m) => Error::NoPath(format!("{ctx}: {m}")),
            Error::NoConvergence(m) => Error::NoConvergence(format!("{ctx}: {m}")),
            Error::NotCertified(m) => Error::NotCertified(format!("{ctx}: {m}")),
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

    /// A planner's failure inside `context` (a scenario and its planner), of its own
    /// kind: the safety net stays a plain [`Error::TimeLimit`] (its message prefixed),
    /// any other failure reads as the planner's ([`Error::Context`]).
    pub fn of_planner(self, context: &str) -> Error {
        match self {
            Error::TimeLimit(_) => self.in_context(context),
            e => e.within(context),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_kind_has_its_own_exit_code_and_a_wrapped_error_keeps_it() {
        let no_path = || Error::NoPath("no collision-free path exists".into());
        let all = [
            Error::Io {
                path: "x".into(),
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            },
            Error::Parse {
                path: "x".into(),
                message: "m".into(),
            },
            Error::invalid("c", "f", 1, "r"),
            Error::Schedule("s".into()),
            Error::NoConvergence("n".into()),
            Error::Solver {
                status: IpoptStatus::MaximumIterationsExceeded,
                iterations: 2,
                message: "m".into(),
            },
            Error::TimeLimit("t".into()),
            Error::NotCertified("c".into()),
            Error::Engine {
                engine: "mujoco".into(),
                message: "m".into(),
            },
            no_path(),
            Error::Output {
                path: "x.rrd".into(),
                what: "recording",
                message: "m".into(),
            },
            Error::Unavailable("font".into()),
        ];
        let codes: Vec<u8> = all.iter().map(Error::exit_code).collect();
        let mut distinct = codes.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), codes.len(), "{codes:?}");
        assert!(codes.iter().all(|&c| c >= 3), "{codes:?}");
        assert_eq!(Error::Unconverged("u".into()).exit_code(), exit::FAILED);
        let wrapped = no_path().within("global_gap: optimal planner");
        assert_eq!(wrapped.exit_code(), exit::NO_PATH);
        assert!(matches!(wrapped.root(), Error::NoPath(_)));
        assert_eq!(
            wrapped.to_string(),
            "global_gap: optimal planner: no collision-free path exists"
        );
        let rejected = |m: &str| Error::Rejected {
            path: "a.toml".into(),
            problems: vec![m.into()],
        };
        assert_eq!(rejected("p").to_string(), "a.toml: 1 problem:\n  p");
        let mixed = Error::Scenarios {
            files: 3,
            problems: vec![rejected("p"), no_path()],
        };
        assert_eq!(mixed.exit_code(), exit::INVALID);
        let parse = Error::Scenarios {
            files: 3,
            problems: vec![Error::Parse {
                path: "b.toml".into(),
                message: "m".into(),
            }],
        };
        assert_eq!(parse.exit_code(), exit::PARSE);
        assert_eq!(
            parse.to_string(),
            "1 of 3 scenario files rejected, nothing was run:\nb.toml: m"
        );
    }
}
