//! Experiments: experiment files, runs, tables like the paper's, CSV, plots and the
//! report, and the accuracy machinery (analytic references).
//!
//! `lagrt experiment FILE.toml` calls [`run_file`]; the TUI can call [`run`] in the
//! background with a progress callback and a cancel flag.

pub mod accuracy;
#[cfg(feature = "plot")]
pub mod plot;
pub mod process;
pub mod report;
pub mod runner;
pub mod spec;
pub mod stability;
pub mod surface_error;
pub mod tables;

pub use runner::{merge, run, run_file, Event, RunOptions, Shard, Summary};
pub use spec::Experiment;
