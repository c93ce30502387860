//! The one run loop: sample → evaluate → update, per trial; trials in parallel.

use std::path::PathBuf;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::iteration_records::{
    fill_best_option_reward, live_options, metrics_row, option_rows_of, task_columns,
    IterationView, TrialLabels,
};
use super::records::{metrics_csv, to_csv, to_json, write_atomic, MetricsRow, OptionRow};
use super::sampling::{draw, iteration_batch, Samples, WorkerPool};
pub use super::summary::{summarize, Stat, Summary};
pub use super::trial_files::check_output_dir;
use super::trial_files::{
    load_trial, prepare_results_dir, save_trial, trial_path, warnings_csv, TrialShape,
};
use super::RunConfig;
use crate::learner::{Batch, Learner, LearnerMemory, Update, UpdateReport};
use crate::policy::MixedOptions;
use crate::task::{Metric, Task};
use crate::{Error, Result};

/// Hooks into the loop; every method but [`Observer::message`] defaults to doing nothing.
/// Several observers compose with [`Observers`].
pub trait Observer: Sync {
    /// Before any trial of [`run_experiment`] runs: how many iterations the run reports in all
    /// (trials × iterations; those of trials loaded on resume come with
    /// [`Observer::trial_done`] alone) and a label (`task learner K=…`), e.g. to size a
    /// progress bar.
    fn run_started(&self, _total_iterations: usize, _label: &str) {}
    /// When every trial of [`run_experiment`] has finished or failed, before its files are
    /// written.
    fn run_finished(&self) {}
    /// After each iteration of a trial.
    fn iteration(&self, _row: &MetricsRow) {}
    /// After each iteration, before [`Observer::iteration`]: that iteration's per-option rows
    /// (the row's `best_option_reward` is only known once the trial ends; a live display can
    /// take the best option of the moment from these).
    fn iteration_options(&self, _rows: &[OptionRow]) {}
    /// After a trial finished (or was loaded on resume).
    fn trial_done(&self, _trial: &TrialResult) {}
    /// When an update raised a warning (also recorded in the trial's results).
    fn warning(&self, _warning: &RunWarning) {}
    /// A line for the user ([`Output::log_warnings`]: the first warnings, a trial that runs
    /// again on resume). Default: printed to stderr; a display that draws on the terminal
    /// (a progress bar) prints it without tearing its drawing.
    fn message(&self, line: &str) {
        eprintln!("{line}");
    }
}

/// Several observers as one: every hook goes to each, in order, except
/// [`Observer::message`], which goes to the first alone (put the one that draws on the
/// terminal, e.g. a progress bar, first), so that a line is printed once.
#[derive(Clone, Copy)]
pub struct Observers<'a>(pub &'a [&'a dyn Observer]);

impl Observer for Observers<'_> {
    fn run_started(&self, total_iterations: usize, label: &str) {
        for o in self.0 {
            o.run_started(total_iterations, label);
        }
    }
    fn run_finished(&self) {
        for o in self.0 {
            o.run_finished();
        }
    }
    fn iteration(&self, row: &MetricsRow) {
        for o in self.0 {
            o.iteration(row);
        }
    }
    fn iteration_options(&self, rows: &[OptionRow]) {
        for o in self.0 {
            o.iteration_options(rows);
        }
    }
    fn trial_done(&self, trial: &TrialResult) {
        for o in self.0 {
            o.trial_done(trial);
        }
    }
    fn warning(&self, warning: &RunWarning) {
        for o in self.0 {
            o.warning(warning);
        }
    }
    fn message(&self, line: &str) {
        match self.0.first() {
            Some(first) => first.message(line),
            None => eprintln!("{line}"),
        }
    }
}

/// A warning an update raised (`warnings.csv`): a dual that needed κ raised, a gating kept, an
/// update that failed and kept the old policy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunWarning {
    /// Trial index.
    pub trial: usize,
    /// Iteration index.
    pub iteration: usize,
    /// What happened.
    pub message: String,
}

/// The observer that observes nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoObserver;
impl Observer for NoObserver {}

/// Everything one trial produced.
#[derive(Debug, Clone)]
pub struct TrialResult {
    /// Trial index.
    pub trial: usize,
    /// One row per iteration.
    pub rows: Vec<MetricsRow>,
    /// One row per iteration × option.
    pub option_rows: Vec<OptionRow>,
    /// The trained policy.
    pub policy: MixedOptions,
    /// Metrics of the trained policy (task metrics, `active_options`, `best_option_reward`).
    pub final_metrics: Vec<Metric>,
    /// Every warning the trial's updates raised, in order.
    pub warnings: Vec<RunWarning>,
}

/// The value of the metric called `name`, NaN when there is none.
pub(super) fn metric(metrics: &[Metric], name: &str) -> f64 {
    metrics
        .iter()
        .find(|m| m.name == name)
        .map_or(f64::NAN, |m| m.value)
}

/// The learner's step on `batch`, or, when it fails on its batch and the run is not strict,
/// the old policy kept with a warning that says why.
fn update_or_keep<L: Learner>(
    config: &RunConfig<L>,
    policy: &MixedOptions,
    batch: &Batch,
    memory: &mut LearnerMemory,
) -> Result<Update> {
    update_or_keep_with(&config.algorithm, config.strict, policy, batch, memory)
}

/// [`update_or_keep`] for a learner and a strictness given apart from a run's configuration.
pub(super) fn update_or_keep_with<L: Learner>(
    learner: &L,
    strict: bool,
    policy: &MixedOptions,
    batch: &Batch,
    memory: &mut LearnerMemory,
) -> Result<Update> {
    match learner.update_with_memory(policy, batch, memory) {
        Ok(update) => Ok(update),
        Err(e) if e.is_update_failure() && !strict => Ok(kept_policy(policy, &e)),
        Err(e) => Err(e),
    }
}

/// The step taken when an update fails on its batch: the old policy, and a warning that says why.
fn kept_policy(policy: &MixedOptions, error: &Error) -> Update {
    Update {
        policy: policy.clone(),
        report: UpdateReport {
            kl_weights: 0.0,
            kl_policy: 0.0,
            kappa: f64::NAN,
            warnings: vec![format!(
                "update failed, policy kept for this iteration: {error}"
            )],
            ..UpdateReport::default()
        },
    }
}

/// Hands the update's warnings to the observer and keeps them for the trial's results.
fn record_warnings(
    report: &UpdateReport,
    trial: usize,
    iteration: usize,
    observer: &dyn Observer,
    warnings: &mut Vec<RunWarning>,
) {
    for message in &report.warnings {
        let warning = RunWarning {
            trial,
            iteration,
            message: message.clone(),
        };
        observer.warning(&warning);
        warnings.push(warning);
    }
}

/// The trained policy's metrics: the task's (on the options live in the last batch), then
/// `active_options` and the last row's `best_option_reward`.
fn trained_policy_metrics<T: Task>(
    task: &T,
    policy: &MixedOptions,
    last_batch: &Batch,
    rows: &[MetricsRow],
    rng: &mut ChaCha8Rng,
) -> Result<Vec<Metric>> {
    let (_, live) = live_options(policy, last_batch);
    let mut metrics = task.policy_metrics(policy, &live);
    let mut worker = task.worker()?;
    metrics.extend(task.final_metrics(&mut worker, policy, &live, rng)?);
    metrics.push(Metric::new(
        "active_options",
        live.iter().filter(|l| **l).count() as f64,
    ));
    metrics.push(Metric::new(
        "best_option_reward",
        rows.last().map_or(f64::NAN, |r| r.best_option_reward),
    ));
    Ok(metrics)
}

/// Runs one trial: `config.iterations` updates from the task's initial policy.
///
/// # Errors
/// An invalid `config` ([`RunConfig::validate`]), a task that fails, or (with
/// [`RunConfig::strict`]) an update that fails.
pub fn run_trial<T: Task, L: Learner>(
    task: &T,
    config: &RunConfig<L>,
    trial: usize,
    observer: &dyn Observer,
) -> Result<TrialResult> {
    config.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(trial as u64);
    let policy = task.initial_policy(config.options, &mut rng)?;
    train_trial(task, config, trial, policy, rng, observer)
}

/// Runs one trial as [`run_trial`] does, but from `policy` instead of the task's initial
/// policy (e.g. to fine-tune a trained policy on a changed task). Trial t draws from the same
/// stream as in [`run_trial`], minus the draws of [`Task::initial_policy`].
///
/// # Errors
/// As [`run_trial`]; [`Error::ShapeMismatch`] when `policy` does not have `config.options`
/// options or does not fit the task ([`super::check_policy_fits`]).
pub fn run_trial_from<T: Task, L: Learner>(
    task: &T,
    config: &RunConfig<L>,
    trial: usize,
    policy: MixedOptions,
    observer: &dyn Observer,
) -> Result<TrialResult> {
    config.validate()?;
    if policy.len() != config.options {
        return Err(Error::ShapeMismatch {
            what: "starting policy",
            expected: format!("{} options (the run's `options`)", config.options),
            found: format!("{} options", policy.len()),
        });
    }
    super::check_policy_fits(task, &policy)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(trial as u64);
    train_trial(task, config, trial, policy, rng, observer)
}

/// The iterations of a trial from `policy`, drawing from `rng`, and the trained policy's
/// metrics.
fn train_trial<T: Task, L: Learner>(
    task: &T,
    config: &RunConfig<L>,
    trial: usize,
    mut policy: MixedOptions,
    mut rng: ChaCha8Rng,
    observer: &dyn Observer,
) -> Result<TrialResult> {
    let labels = TrialLabels {
        algo: config.algorithm.name().to_string(),
        options: config.options,
        trial,
    };
    let scale = task.reward_normaliser().unwrap_or(1.0);
    let k = config.options;
    let pool = WorkerPool::new(rayon::current_num_threads());
    let mut previous: Option<Samples> = None;
    let mut rows = Vec::with_capacity(config.iterations);
    let mut option_rows = Vec::with_capacity(config.iterations * k);
    let mut last_batch = Batch::default();
    let mut warnings = Vec::new();
    let mut memory = LearnerMemory::default();
    for iteration in 0..config.iterations {
        let fresh = draw(task, &policy, config.samples, &mut rng, &pool)?;
        let reused = previous.as_ref().filter(|_| config.reuse_previous);
        let batch = iteration_batch(reused, &fresh, task.action_dim());
        let (probabilities, live) = live_options(&policy, &batch);
        let task_metrics = task_columns(task, &policy, &live, &rows)?;
        let update = update_or_keep(config, &policy, &batch, &mut memory)?;
        record_warnings(&update.report, trial, iteration, observer, &mut warnings);
        let view = IterationView {
            iteration,
            fresh: &fresh,
            scale,
            batch_len: batch.len(),
            probabilities: &probabilities,
            live: &live,
            report: &update.report,
        };
        option_rows.extend(option_rows_of(&labels, &view));
        let row = metrics_row(&labels, &view, task_metrics);
        observer.iteration_options(&option_rows[iteration * k..]);
        observer.iteration(&row);
        rows.push(row);
        policy = update.policy;
        previous = Some(fresh);
        last_batch = batch;
    }
    fill_best_option_reward(&mut rows, &option_rows, k, config.iterations);
    let final_metrics = trained_policy_metrics(task, &policy, &last_batch, &rows, &mut rng)?;
    let result = TrialResult {
        trial,
        rows,
        option_rows,
        policy,
        final_metrics,
        warnings,
    };
    observer.trial_done(&result);
    Ok(result)
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct ExperimentResult {
    /// Trials in order.
    pub trials: Vec<TrialResult>,
    /// The summary.
    pub summary: Summary,
    /// Trials loaded from a previous run's files instead of being run (`Output::resume`).
    pub resumed_trials: usize,
}

/// Where a run writes, and how.
#[derive(Debug, Clone, Default)]
pub struct Output {
    /// Results directory; `None` = keep results in memory only.
    pub dir: Option<PathBuf>,
    /// Reuse trials already finished in `dir/trials/` instead of running them again.
    pub resume: bool,
    /// Print the first warnings an update raises to stderr as they happen (every warning is
    /// recorded in the results either way).
    pub log_warnings: bool,
}

/// How many warnings a run prints to stderr before it points to `warnings.csv` instead
/// (LHiREPS raises κ routinely, thesis §4.2: a grid would print thousands of lines).
const MAX_LOGGED_WARNINGS: usize = 10;

/// Passes a trial's hooks on to the run's observer, counting warnings so that only the first
/// [`MAX_LOGGED_WARNINGS`] are printed (through the observer).
struct WarningCounter<'a> {
    inner: &'a dyn Observer,
    log_warnings: bool,
    label: &'a str,
    warnings_seen: std::sync::atomic::AtomicUsize,
}
impl Observer for WarningCounter<'_> {
    fn iteration(&self, row: &MetricsRow) {
        self.inner.iteration(row);
    }
    fn iteration_options(&self, rows: &[OptionRow]) {
        self.inner.iteration_options(rows);
    }
    fn trial_done(&self, trial: &TrialResult) {
        self.inner.trial_done(trial);
    }
    fn warning(&self, w: &RunWarning) {
        let seen = self
            .warnings_seen
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        if self.log_warnings && seen < MAX_LOGGED_WARNINGS {
            self.inner.message(&format!(
                "warning: {} trial {} iteration {}: {}",
                self.label, w.trial, w.iteration, w.message
            ));
        } else if self.log_warnings && seen == MAX_LOGGED_WARNINGS {
            self.inner.message(&format!(
                "warning: {}: more warnings follow; they are listed in warnings.csv",
                self.label
            ));
        }
        self.inner.warning(w);
    }
    fn message(&self, line: &str) {
        self.inner.message(line);
    }
}

/// Runs every trial (in parallel, one task worker per thread), writing each trial's results as
/// it finishes, then `metrics.csv`, `options.csv`, `policies.json` and `summary.json`.
///
/// Any [`Learner`] runs here; with a results directory its settings go into `run.json`, and a
/// `resume` with other settings is refused ([`Error::ResultsMismatch`] naming the setting).
pub fn run_experiment<T, L>(
    task: &T,
    task_config: &serde_json::Value,
    config: &RunConfig<L>,
    output: &Output,
    observer: &dyn Observer,
) -> Result<ExperimentResult>
where
    T: Task,
    L: Learner + Serialize + DeserializeOwned,
{
    config.validate()?;
    if let Some(dir) = &output.dir {
        prepare_results_dir(dir, task.name(), task_config, config)?;
    }
    let all: Vec<usize> = (0..config.trials).collect();
    let (trials, resumed) = run_or_load_trials(task, config, &all, output, observer)?;
    let summary = summarize(task.name(), config, &trials);
    if let Some(dir) = &output.dir {
        let rows: Vec<&MetricsRow> = trials.iter().flat_map(|t| &t.rows).collect();
        let option_rows: Vec<&OptionRow> = trials.iter().flat_map(|t| &t.option_rows).collect();
        write_atomic(&dir.join("metrics.csv"), &metrics_csv(&rows)?)?;
        write_atomic(&dir.join("options.csv"), &to_csv(&option_rows)?)?;
        let warnings: Vec<&RunWarning> = trials.iter().flat_map(|t| &t.warnings).collect();
        write_atomic(&dir.join("warnings.csv"), &warnings_csv(&warnings)?)?;
        let policies: Vec<&MixedOptions> = trials.iter().map(|t| &t.policy).collect();
        write_atomic(&dir.join("policies.json"), &to_json(&policies, "policies")?)?;
        write_atomic(&dir.join("summary.json"), &to_json(&summary, "summary")?)?;
    }
    Ok(ExperimentResult {
        trials,
        summary,
        resumed_trials: resumed,
    })
}

/// Runs the trials `trials` of a run (in parallel), or with [`Output::resume`] loads those
/// already finished in `output.dir`; saves each trial it runs as it finishes. Returns the trials
/// in the order given and how many were loaded. The one place a trial is run or resumed, for
/// [`run_experiment`] and for a shard's [`super::run_trials`].
pub(super) fn run_or_load_trials<T, L>(
    task: &T,
    config: &RunConfig<L>,
    trials: &[usize],
    output: &Output,
    observer: &dyn Observer,
) -> Result<(Vec<TrialResult>, usize)>
where
    T: Task,
    L: Learner,
{
    let label = format!(
        "{} {} K={}",
        task.name(),
        config.algorithm.name(),
        config.options
    );
    let counting = WarningCounter {
        inner: observer,
        log_warnings: output.log_warnings,
        label: &label,
        warnings_seen: std::sync::atomic::AtomicUsize::new(0),
    };
    observer.run_started(trials.len() * config.iterations, &label);
    let resumed = std::sync::atomic::AtomicUsize::new(0);
    let shape = TrialShape {
        iterations: config.iterations,
        options: config.options,
        action_dim: task.action_dim(),
    };
    let results: Result<Vec<TrialResult>> = trials
        .par_iter()
        .map(|&t| {
            if let (Some(dir), true) = (&output.dir, output.resume) {
                if let Some(done) = load_trial(dir, t, &shape) {
                    resumed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    observer.trial_done(&done);
                    return Ok(done);
                }
                if trial_path(dir, t, ".json").exists() && output.log_warnings {
                    observer.message(&format!(
                        "warning: {}: trial {t}'s files are incomplete or unreadable; \
                         running it again",
                        dir.display()
                    ));
                }
            }
            let result = run_trial(task, config, t, &counting)?;
            if let Some(dir) = &output.dir {
                save_trial(dir, &result)?;
            }
            Ok(result)
        })
        .collect();
    observer.run_finished();
    Ok((results?, resumed.into_inner()))
}
