//! Experiments: the one run loop, its configuration, and what it records.

pub mod claims;
pub mod compare;
mod config;
pub mod figures;
pub mod plot;
pub mod records;
pub mod report;
pub mod reproduce;
pub mod results;
mod runner;
mod verdict;

pub use config::RunConfig;
pub use records::{MetricsRow, OptionRow};
pub use runner::{
    run_experiment, run_trial, summarize, ExperimentResult, NoObserver, Observer, Output, Stat,
    Summary, TrialResult,
};
