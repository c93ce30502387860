//! Experiments: the one run loop, its configuration, and what it records.

mod arm_figure;
pub mod claims;
pub mod compare;
mod config;
pub mod figures;
mod guard;
pub mod plot;
mod progress;
pub mod records;
pub mod report;
pub mod reproduce;
pub mod results;
mod runner;
mod summary;
mod trial_files;
mod verdict;

pub use arm_figure::write_arm_figure;
pub use config::{RunConfig, MAX_OPTIONS, MAX_SAMPLES};
pub use progress::ProgressBarObserver;
pub use records::{metrics_csv, read_metrics_csv, MetricsRow, OptionRow, LOOP_COLUMNS};
pub use runner::{
    check_output_dir, run_experiment, run_trial, summarize, ExperimentResult, NoObserver, Observer,
    Observers, Output, RunWarning, Stat, Summary, TrialResult,
};
