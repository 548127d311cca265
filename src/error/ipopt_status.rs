//! IPOPT's `ApplicationReturnStatus`, typed.

use std::fmt;

/// How an IPOPT solve ended: its `ApplicationReturnStatus`. [`fmt::Display`] prints
/// IPOPT's own name (`Maximum_Iterations_Exceeded`), so messages read as IPOPT's log does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum IpoptStatus {
    SolveSucceeded,
    SolvedToAcceptableLevel,
    InfeasibleProblemDetected,
    SearchDirectionBecomesTooSmall,
    DivergingIterates,
    UserRequestedStop,
    FeasiblePointFound,
    MaximumIterationsExceeded,
    RestorationFailed,
    ErrorInStepComputation,
    MaximumCpuTimeExceeded,
    NotEnoughDegreesOfFreedom,
    InvalidProblemDefinition,
    InvalidOption,
    InvalidNumberDetected,
    UnrecoverableException,
    NonIpoptExceptionThrown,
    InsufficientMemory,
    InternalError,
    /// A code this table does not know (a newer IPOPT), kept as IPOPT returned it.
    Unknown(i32),
}

/// Every known status with its code and IPOPT's name (`IpReturnCodes_inc.h`).
const TABLE: [(IpoptStatus, i32, &str); 19] = [
    (IpoptStatus::SolveSucceeded, 0, "Solve_Succeeded"),
    (
        IpoptStatus::SolvedToAcceptableLevel,
        1,
        "Solved_To_Acceptable_Level",
    ),
    (
        IpoptStatus::InfeasibleProblemDetected,
        2,
        "Infeasible_Problem_Detected",
    ),
    (
        IpoptStatus::SearchDirectionBecomesTooSmall,
        3,
        "Search_Direction_Becomes_Too_Small",
    ),
    (IpoptStatus::DivergingIterates, 4, "Diverging_Iterates"),
    (IpoptStatus::UserRequestedStop, 5, "User_Requested_Stop"),
    (IpoptStatus::FeasiblePointFound, 6, "Feasible_Point_Found"),
    (
        IpoptStatus::MaximumIterationsExceeded,
        -1,
        "Maximum_Iterations_Exceeded",
    ),
    (IpoptStatus::RestorationFailed, -2, "Restoration_Failed"),
    (
        IpoptStatus::ErrorInStepComputation,
        -3,
        "Error_In_Step_Computation",
    ),
    (
        IpoptStatus::MaximumCpuTimeExceeded,
        -4,
        "Maximum_CpuTime_Exceeded",
    ),
    (
        IpoptStatus::NotEnoughDegreesOfFreedom,
        -10,
        "Not_Enough_Degrees_Of_Freedom",
    ),
    (
        IpoptStatus::InvalidProblemDefinition,
        -11,
        "Invalid_Problem_Definition",
    ),
    (IpoptStatus::InvalidOption, -12, "Invalid_Option"),
    (
        IpoptStatus::InvalidNumberDetected,
        -13,
        "Invalid_Number_Detected",
    ),
    (
        IpoptStatus::UnrecoverableException,
        -100,
        "Unrecoverable_Exception",
    ),
    (
        IpoptStatus::NonIpoptExceptionThrown,
        -101,
        "NonIpopt_Exception_Thrown",
    ),
    (IpoptStatus::InsufficientMemory, -102, "Insufficient_Memory"),
    (IpoptStatus::InternalError, -199, "Internal_Error"),
];

impl IpoptStatus {
    /// The status of IPOPT's return code.
    pub fn from_code(code: i32) -> Self {
        TABLE
            .iter()
            .find(|(_, c, _)| *c == code)
            .map_or(IpoptStatus::Unknown(code), |(s, _, _)| *s)
    }

    /// IPOPT's return code.
    pub fn code(self) -> i32 {
        match self {
            IpoptStatus::Unknown(c) => c,
            s => TABLE
                .iter()
                .find(|(t, _, _)| *t == s)
                .map_or(i32::MIN, |t| t.1),
        }
    }

    /// IPOPT's name of the status; `Unknown_Status` for a code the table lacks.
    pub fn name(self) -> &'static str {
        TABLE
            .iter()
            .find(|(t, _, _)| *t == self)
            .map_or("Unknown_Status", |t| t.2)
    }

    /// `Solve_Succeeded`: the only status `nlp::solve` accepts.
    pub fn succeeded(self) -> bool {
        self == IpoptStatus::SolveSucceeded
    }
}

impl fmt::Display for IpoptStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_code_round_trips_and_prints_ipopts_name() {
        for (s, c, name) in TABLE {
            assert_eq!(IpoptStatus::from_code(c), s);
            assert_eq!(s.code(), c);
            assert_eq!(s.to_string(), name);
        }
        assert_eq!(
            IpoptStatus::from_code(-1).to_string(),
            "Maximum_Iterations_Exceeded"
        );
        let u = IpoptStatus::from_code(42);
        assert_eq!(
            (u, u.code(), u.name()),
            (IpoptStatus::Unknown(42), 42, "Unknown_Status")
        );
    }
}
