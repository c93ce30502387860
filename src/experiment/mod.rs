//! Experiments: the one run loop, its configuration, and what it records.

mod config;
mod guard;
mod iteration_records;
pub mod records;
mod runner;
mod sampling;
mod shard;
mod summary;
mod trial_files;

pub use config::{RunConfig, MAX_OPTIONS, MAX_SAMPLES};
pub use records::{metrics_csv, read_metrics_csv, MetricsRow, OptionRow, LOOP_COLUMNS};
pub use runner::{
    check_output_dir, run_experiment, run_trial, summarize, ExperimentResult, NoObserver, Observer,
    Observers, Output, RunWarning, Stat, Summary, TrialResult,
};
pub use shard::{run_trials, unfinished_trials};
