//! Part of a run, for one shard of a cluster job: only some of its trials, each written to the
//! results directory as it finishes; and the check that a directory holds every trial, so that a
//! merge can finish the run from the files without running anything.
//!
//! A trial's results depend only on the master seed and the trial index (trial t draws from
//! ChaCha8 stream t), so trials run in any process, in any order, give the same bits; finishing
//! a directory whose trials came from several shards with [`super::run_experiment`] and
//! [`Output::resume`] writes the same `metrics.csv` and `summary.json` as one unsharded run.

use rayon::prelude::*;
use serde::de::DeserializeOwned;
use serde::Serialize;

use super::runner::run_or_load_trials;
use super::trial_files::{load_trial, prepare_results_dir, TrialShape};
use super::{Observer, Output, RunConfig};
use crate::learner::Learner;
use crate::task::Task;
use crate::{Error, Result};

/// Runs the trials `trials` (indices below `config.trials`) of a run into `output.dir`, as
/// [`super::run_experiment`] would run them: `run.json` first (refusing a directory of other
/// settings), then each trial's files as it finishes; with `output.resume`, trials already
/// finished there are loaded instead. Writes no `metrics.csv` or `summary.json`: those belong
/// to the whole run, written once every trial is there.
///
/// Returns how many of `trials` were already finished (loaded, not run).
///
/// # Errors
/// An invalid `config`, no `output.dir`, a trial index out of range, a directory of other
/// settings, a task or (with [`RunConfig::strict`]) an update that fails, or a file that
/// cannot be written.
pub fn run_trials<T, L>(
    task: &T,
    task_config: &serde_json::Value,
    config: &RunConfig<L>,
    trials: &[usize],
    output: &Output,
    observer: &dyn Observer,
) -> Result<usize>
where
    T: Task,
    L: Learner + Serialize + DeserializeOwned,
{
    config.validate()?;
    let dir = output.dir.as_ref().ok_or_else(|| {
        Error::invalid(
            "output directory",
            "none",
            "a shard writes its trials to a directory",
        )
    })?;
    if let Some(&t) = trials.iter().find(|&&t| t >= config.trials) {
        return Err(Error::invalid(
            "trial",
            t,
            format!("the run has trials 0 to {}", config.trials - 1),
        ));
    }
    prepare_results_dir(dir, task.name(), task_config, config)?;
    let (_, loaded) = run_or_load_trials(task, config, trials, output, observer)?;
    Ok(loaded)
}

/// The trials of a run of `config` (with actions of `action_dim`) whose files in `dir` are
/// missing, incomplete or unreadable, in order: the trials [`super::run_experiment`] with
/// [`Output::resume`] would run rather than load.
#[must_use]
pub fn unfinished_trials<L>(
    dir: &std::path::Path,
    config: &RunConfig<L>,
    action_dim: usize,
) -> Vec<usize> {
    let shape = TrialShape {
        iterations: config.iterations,
        options: config.options,
        action_dim,
    };
    (0..config.trials)
        .into_par_iter()
        .filter(|&t| load_trial(dir, t, &shape).is_none())
        .collect()
}
