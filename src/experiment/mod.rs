//! Experiments: the one run loop, its configuration, and what it records.

mod adapt;
mod ask_tell;
mod config;
mod evaluate;
mod guard;
mod iteration_records;
pub mod records;
mod runner;
mod sampling;
mod settings_dir;
mod shard;
mod summary;
mod trial_files;

pub use adapt::{
    adapt, select_option, AdaptConfig, AdaptReport, CurvePoint, FineTune, Phase, Selection,
    SelectionStop, SelectionTrial, DEFAULT_FRACTION, MAX_BUDGET,
};
pub use ask_tell::{AskTell, Asked};
pub use config::{RunConfig, MAX_OPTIONS, MAX_SAMPLES};
pub use evaluate::{
    check_policy_fits, evaluate_options, EvalConfig, OptionReport, OptionsReport, PassStats,
    TermMean, TermMeans, DEFAULT_EVAL_EPISODES, EVAL_STREAM_BASE, MAX_EVAL_EPISODES,
};
pub use iteration_records::{option_liveness, LIVE_PROBABILITY};
pub use records::{metrics_csv, read_metrics_csv, MetricsRow, OptionRow, LOOP_COLUMNS};
pub use runner::{
    check_output_dir, run_experiment, run_trial, run_trial_from, summarize, ExperimentResult,
    NoObserver, Observer, Observers, Output, RunWarning, Stat, Summary, TrialResult,
};
pub use settings_dir::prepare_settings_dir;
pub use shard::{run_trials, unfinished_trials};
