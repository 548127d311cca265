//! Outputs: the Rerun recordings and CSV files of a run (`record`), and the optimum
//! map's and the solver's reports (`report`). Nothing below imports them.

pub mod record;
pub mod report;
