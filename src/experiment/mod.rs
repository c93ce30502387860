//! Experiments: the one run loop, its configuration, and what it records.

mod config;
pub mod plot;
pub mod records;
mod runner;

pub use config::RunConfig;
pub use records::{MetricsRow, OptionRow};
pub use runner::{
    run_experiment, run_trial, summarize, ExperimentResult, NoObserver, Observer, Output, Stat,
    Summary, TrialResult,
};
