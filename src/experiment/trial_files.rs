//! A run's files: `run.json`, each trial's `trials/trial-NNN.*` (written as the trial finishes,
//! read back on resume) and `warnings.csv`.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::guard::check_results_dir;
use super::records::{
    metrics_csv, read_metrics_csv, remove_stale_temp_files, to_csv, to_json, write_atomic,
    MetricsRow, OptionRow,
};
use super::{RunConfig, RunWarning, TrialResult};
use crate::policy::MixedOptions;
use crate::task::Metric;
use crate::{Error, Result};

#[derive(Serialize)]
struct RunRecord<'a, L> {
    task: &'a str,
    task_config: &'a serde_json::Value,
    config: &'a RunConfig<L>,
    seed: u64,
    crate_version: &'static str,
}

/// The `run.json` a run of `config` on a task writes.
pub(crate) fn run_record<L: Serialize>(
    task: &str,
    task_config: &serde_json::Value,
    config: &RunConfig<L>,
) -> Result<serde_json::Value> {
    let record = RunRecord {
        task,
        task_config,
        config,
        seed: config.seed,
        crate_version: env!("CARGO_PKG_VERSION"),
    };
    serde_json::to_value(&record).map_err(|e| Error::Serialization {
        what: "run.json".into(),
        reason: e.to_string(),
    })
}

/// Refuses `dir` if it holds results of other settings than a run of `config` on the task.
///
/// # Errors
/// [`Error::ResultsMismatch`] naming the first setting that differs; nothing is written.
pub fn check_output_dir<L: Serialize + DeserializeOwned>(
    dir: &Path,
    task: &str,
    task_config: &serde_json::Value,
    config: &RunConfig<L>,
) -> Result<()> {
    check_results_dir::<L>(dir, &run_record(task, task_config, config)?)
}

/// Makes `dir` ready for a run of `config` on the task: refuses a file or a directory of other
/// settings ([`check_output_dir`]), creates `dir/trials/`, removes what an interrupted run left
/// half-written (the files it stood for are rewritten) and writes `run.json`.
pub(super) fn prepare_results_dir<L: Serialize + DeserializeOwned>(
    dir: &Path,
    task: &str,
    task_config: &serde_json::Value,
    config: &RunConfig<L>,
) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::invalid(
            "output directory",
            dir.display(),
            "is a file, not a directory",
        ));
    }
    let record = run_record(task, task_config, config)?;
    check_results_dir::<L>(dir, &record)?;
    std::fs::create_dir_all(dir.join("trials")).map_err(|e| Error::io(dir, e))?;
    remove_stale_temp_files(dir)?;
    write_atomic(&dir.join("run.json"), &to_json(&record, "run.json")?)
}

pub(super) fn trial_path(dir: &Path, trial: usize, suffix: &str) -> PathBuf {
    dir.join("trials").join(format!("trial-{trial:03}{suffix}"))
}

/// The part of a trial kept as JSON; its rows go to CSV files beside it (CSV keeps NaN and
/// every bit of an f64).
#[derive(Serialize, Deserialize)]
struct TrialRecord {
    trial: usize,
    policy: MixedOptions,
    final_metrics: Vec<Metric>,
    #[serde(default)]
    warnings: Vec<RunWarning>,
}

/// Writes a finished trial: the two CSV files first, the JSON last, so that a JSON file marks a
/// complete trial.
pub(super) fn save_trial(dir: &Path, result: &TrialResult) -> Result<()> {
    let t = result.trial;
    let rows: Vec<&MetricsRow> = result.rows.iter().collect();
    write_atomic(&trial_path(dir, t, ".metrics.csv"), &metrics_csv(&rows)?)?;
    write_atomic(
        &trial_path(dir, t, ".options.csv"),
        &to_csv(&result.option_rows)?,
    )?;
    let record = TrialRecord {
        trial: t,
        policy: result.policy.clone(),
        final_metrics: result.final_metrics.clone(),
        warnings: result.warnings.clone(),
    };
    write_atomic(&trial_path(dir, t, ".json"), &to_json(&record, "trial")?)
}

/// What a trial loaded on resume must hold to count as finished.
pub(super) struct TrialShape {
    pub(super) iterations: usize,
    pub(super) options: usize,
    pub(super) action_dim: usize,
}

/// A trial written by [`save_trial`], if its files are readable and complete: one metrics row
/// per iteration and one option row per iteration and option, in order, and a policy of the
/// run's shape. Anything else (a file cut short, edited or from another run) is `None`, and the
/// trial runs again.
pub(super) fn load_trial(dir: &Path, trial: usize, shape: &TrialShape) -> Option<TrialResult> {
    let record: TrialRecord =
        serde_json::from_slice(&std::fs::read(trial_path(dir, trial, ".json")).ok()?).ok()?;
    fn read_csv<T: serde::de::DeserializeOwned>(path: PathBuf) -> Option<Vec<T>> {
        let mut r = csv::Reader::from_path(path).ok()?;
        r.deserialize()
            .collect::<std::result::Result<Vec<T>, _>>()
            .ok()
    }
    let rows = read_metrics_csv(&trial_path(dir, trial, ".metrics.csv")).ok()?;
    let option_rows: Vec<OptionRow> = read_csv(trial_path(dir, trial, ".options.csv"))?;
    let k = shape.options;
    let complete = record.trial == trial
        && rows.len() == shape.iterations
        && rows
            .iter()
            .enumerate()
            .all(|(i, r)| r.trial == trial && r.iteration == i && r.options == k)
        && option_rows.len() == shape.iterations * k
        && option_rows
            .iter()
            .enumerate()
            .all(|(i, r)| r.trial == trial && r.iteration == i / k && r.option == i % k)
        && record.policy.len() == k
        && record.policy.action_dim() == shape.action_dim;
    complete.then_some(TrialResult {
        trial,
        rows,
        option_rows,
        policy: record.policy,
        final_metrics: record.final_metrics,
        warnings: record.warnings,
    })
}

/// `warnings.csv`: a header even when there is no warning, so that an empty file means "none".
pub(super) fn warnings_csv(warnings: &[&RunWarning]) -> Result<Vec<u8>> {
    if warnings.is_empty() {
        return Ok(b"trial,iteration,message\n".to_vec());
    }
    to_csv(warnings)
}
