//! The one run loop: sample → evaluate → update, per trial; trials in parallel.

use std::path::PathBuf;

use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use super::records::{
    check_task_columns, metrics_csv, to_csv, to_json, write_atomic, MetricsRow, OptionRow,
};
pub use super::summary::{summarize, Stat, Summary};
pub use super::trial_files::check_output_dir;
use super::trial_files::{
    load_trial, prepare_results_dir, save_trial, trial_path, warnings_csv, TrialShape,
};
use super::RunConfig;
use crate::learner::{Batch, Learner, Update, UpdateReport};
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

/// One iteration's new samples.
struct Samples {
    /// What the policy saw ([`Task::policy_context`]); the batch's contexts.
    contexts: Vec<DVector<f64>>,
    actions: Vec<DVector<f64>>,
    options: Vec<usize>,
    rewards: Vec<f64>,
}

/// Task workers kept for a whole trial (one per chunk of a batch), so that a simulator is built
/// once per trial and thread instead of once per rayon job and iteration.
struct WorkerPool<W> {
    workers: Vec<std::sync::Mutex<Option<W>>>,
}

impl<W: Send> WorkerPool<W> {
    fn new(size: usize) -> Self {
        Self {
            workers: (0..size.max(1))
                .map(|_| std::sync::Mutex::new(None))
                .collect(),
        }
    }
}

fn draw<T: Task>(
    task: &T,
    policy: &MixedOptions,
    n: usize,
    rng: &mut ChaCha8Rng,
    pool: &WorkerPool<T::Worker>,
) -> Result<Samples> {
    let mut raw = Vec::with_capacity(n);
    let mut contexts: Vec<DVector<f64>> = Vec::with_capacity(n);
    let mut actions = Vec::with_capacity(n);
    let mut options = Vec::with_capacity(n);
    for _ in 0..n {
        let s = task.sample_context(rng);
        let x = task.policy_context(&s);
        if let Some(first) = contexts.first().filter(|f| f.len() != x.len()) {
            return Err(Error::invalid(
                "policy context",
                format!("{} values", x.len()),
                format!(
                    "the {} task's policy_context must return as many values for every \
                     context (it returned {} before)",
                    task.name(),
                    first.len()
                ),
            ));
        }
        let (o, a) = policy.sample(x.as_slice(), rng);
        raw.push(s);
        contexts.push(x);
        actions.push(a);
        options.push(o);
    }
    // Episodes are deterministic given (s, a), so evaluating them in parallel keeps the bits.
    // One contiguous chunk per pooled worker; each chunk locks its own worker.
    let chunk = n.div_ceil(pool.workers.len()).max(1);
    // The task evaluates the context it drew, not the policy's view of it.
    let rewards = raw
        .par_chunks(chunk)
        .zip(actions.par_chunks(chunk))
        .zip(pool.workers.par_iter())
        .map(|((ss, aa), slot)| -> Result<Vec<f64>> {
            let mut guard = slot.lock().map_err(|_| Error::WorkerPanicked {
                task: task.name().to_string(),
            })?;
            if guard.is_none() {
                *guard = Some(task.worker()?);
            }
            let worker = guard.as_mut().expect("just created");
            ss.iter()
                .zip(aa)
                .map(|(s, a)| task.evaluate(worker, s, a).map(|e| e.reward))
                .collect()
        })
        .collect::<Result<Vec<Vec<f64>>>>()?
        .concat();
    Ok(Samples {
        contexts,
        actions,
        options,
        rewards,
    })
}

fn to_batch(parts: &[&Samples], action_dim: usize) -> Batch {
    let n: usize = parts.iter().map(|p| p.rewards.len()).sum();
    // The policy's context dimension (the task's featurisation of its contexts).
    let context_dim = parts
        .iter()
        .find_map(|p| p.contexts.first())
        .map_or(0, DVector::len);
    let mut batch = Batch {
        contexts: DMatrix::zeros(n, context_dim),
        actions: DMatrix::zeros(n, action_dim),
        rewards: Vec::with_capacity(n),
        options: Vec::with_capacity(n),
    };
    let mut i = 0;
    for p in parts {
        for k in 0..p.rewards.len() {
            batch
                .contexts
                .row_mut(i)
                .copy_from(&p.contexts[k].transpose());
            batch
                .actions
                .row_mut(i)
                .copy_from(&p.actions[k].transpose());
            i += 1;
        }
        batch.rewards.extend_from_slice(&p.rewards);
        batch.options.extend_from_slice(&p.options);
    }
    batch
}

/// The value of the metric called `name`, NaN when there is none.
pub(super) fn metric(metrics: &[Metric], name: &str) -> f64 {
    metrics
        .iter()
        .find(|m| m.name == name)
        .map_or(f64::NAN, |m| m.value)
}

/// The task's metrics of `policy` as `metrics.csv` columns; the names must be valid columns
/// and the same, in the same order, as in the trial's earlier rows.
fn task_columns<T: Task>(
    task: &T,
    policy: &MixedOptions,
    live: &[bool],
    rows: &[MetricsRow],
) -> Result<Vec<(String, f64)>> {
    let columns: Vec<(String, f64)> = task
        .policy_metrics(policy, live)
        .into_iter()
        .map(|m| (m.name.into_owned(), m.value))
        .collect();
    let names = || columns.iter().map(|(n, _)| n.as_str());
    match rows.first() {
        None => check_task_columns(names())?,
        Some(first) if !names().eq(first.task_metrics.iter().map(|(n, _)| n.as_str())) => {
            return Err(Error::invalid(
                "task metrics",
                format!("{:?}", names().collect::<Vec<_>>()),
                format!(
                    "the {} task reported {:?} in iteration 0 of this trial: a task must \
                     report the same metrics, in the same order, every iteration (they are \
                     the columns of metrics.csv)",
                    task.name(),
                    first
                        .task_metrics
                        .iter()
                        .map(|(n, _)| n)
                        .collect::<Vec<_>>()
                ),
            ))
        }
        Some(_) => {}
    }
    Ok(columns)
}

/// p(o) over `contexts` and which options are live (p(o) > 1e-10).
fn live_options(policy: &MixedOptions, batch: &Batch) -> (Vec<f64>, Vec<bool>) {
    let contexts: Vec<Vec<f64>> = (0..batch.len()).map(|i| batch.context(i)).collect();
    let p = policy.option_probabilities(contexts.iter().map(Vec::as_slice));
    let live = p.iter().map(|p| *p > 1e-10).collect();
    (p, live)
}

fn mean_of(values: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values.filter(|v| v.is_finite()) {
        sum += v;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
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
    let mut policy = task.initial_policy(config.options, &mut rng)?;
    let algo = config.algorithm.name().to_string();
    let scale = task.reward_normaliser().unwrap_or(1.0);
    let k = config.options;
    let pool = WorkerPool::new(rayon::current_num_threads());
    let mut previous: Option<Samples> = None;
    let mut rows = Vec::with_capacity(config.iterations);
    let mut option_rows = Vec::with_capacity(config.iterations * k);
    let mut last_batch = Batch::default();
    let mut warnings = Vec::new();
    for iteration in 0..config.iterations {
        let fresh = draw(task, &policy, config.samples, &mut rng, &pool)?;
        let batch = match (&previous, config.reuse_previous) {
            (Some(prev), true) => to_batch(&[prev, &fresh], task.action_dim()),
            _ => to_batch(&[&fresh], task.action_dim()),
        };
        let (probabilities, live) = live_options(&policy, &batch);
        let task_metrics = task_columns(task, &policy, &live, &rows)?;
        let update = match config.algorithm.update(&policy, &batch) {
            Ok(update) => update,
            Err(e) if e.is_update_failure() && !config.strict => kept_policy(&policy, &e),
            Err(e) => return Err(e),
        };
        let report = &update.report;
        for message in &report.warnings {
            let warning = RunWarning {
                trial,
                iteration,
                message: message.clone(),
            };
            observer.warning(&warning);
            warnings.push(warning);
        }
        let live_reports: Vec<_> = report.options.iter().filter(|o| !o.dead).collect();
        let gating = report.gating.as_ref();
        for (o, &gating_probability) in probabilities.iter().enumerate().take(k) {
            let mean_reward = mean_of(
                fresh
                    .rewards
                    .iter()
                    .zip(&fresh.options)
                    .filter(|(_, oo)| **oo == o)
                    .map(|(r, _)| r / scale),
            );
            let r = report.options.get(o);
            option_rows.push(OptionRow {
                algo: algo.clone(),
                options: k,
                trial,
                iteration,
                option: o,
                mean_reward,
                gating_probability,
                effective_samples: r.map_or(batch.len(), |r| r.effective_samples),
                eta: r.map_or(f64::NAN, |r| r.eta),
                xi: r.map_or(f64::NAN, |r| r.xi),
                kappa: r.map_or(f64::NAN, |r| r.kappa),
                kl_weights: r.map_or(f64::NAN, |r| r.kl_weights),
                dead: r.is_some_and(|r| r.dead),
            });
        }
        let row = MetricsRow {
            algo: algo.clone(),
            options: k,
            trial,
            iteration,
            best_option_reward: f64::NAN, // filled in once the last iteration names the best option
            active_options: live.iter().filter(|l| **l).count(),
            effective_samples: report.options.iter().map(|o| o.effective_samples).sum(),
            mean_reward: mean_of(fresh.rewards.iter().map(|r| r / scale)),
            kl_weights: report.kl_weights,
            kl_policy: report.kl_policy,
            kappa: report.kappa,
            eta: mean_of(live_reports.iter().map(|o| o.eta)),
            xi: mean_of(live_reports.iter().map(|o| o.xi)),
            gating_eta: gating.map_or(f64::NAN, |g| g.eta),
            gating_beta: gating.map_or(f64::NAN, |g| g.beta),
            gating_kl: gating.map_or(f64::NAN, |g| g.kl),
            gating_entropy: gating.map_or(f64::NAN, |g| g.entropy),
            dead_options: report.dead_options,
            at_bound: report.at_bound.join(";"),
            warnings: report.warnings.len(),
            task_metrics,
        };
        observer.iteration_options(&option_rows[iteration * k..]);
        observer.iteration(&row);
        rows.push(row);
        policy = update.policy;
        previous = Some(fresh);
        last_batch = batch;
    }
    // The best option is the one with the highest mean reward in the last iteration.
    let last = &option_rows[(config.iterations - 1) * k..];
    let best = last
        .iter()
        .filter(|r| r.mean_reward.is_finite())
        .max_by(|a, b| a.mean_reward.total_cmp(&b.mean_reward))
        .map(|r| r.option);
    if let Some(best) = best {
        for (it, row) in rows.iter_mut().enumerate() {
            row.best_option_reward = option_rows[it * k + best].mean_reward;
        }
    }
    let (_, live) = live_options(&policy, &last_batch);
    let mut final_metrics = task.policy_metrics(&policy, &live);
    let mut worker = task.worker()?;
    final_metrics.extend(task.final_metrics(&mut worker, &policy, &live, &mut rng)?);
    final_metrics.push(Metric::new(
        "active_options",
        live.iter().filter(|l| **l).count() as f64,
    ));
    final_metrics.push(Metric::new(
        "best_option_reward",
        rows.last().map_or(f64::NAN, |r| r.best_option_reward),
    ));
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
    let label = format!(
        "{} {} K={}",
        task.name(),
        config.algorithm.name(),
        config.options
    );
    /// Counts warnings so that only the first ones are printed, through the observer.
    struct Counting<'a> {
        inner: &'a dyn Observer,
        log_warnings: bool,
        label: &'a str,
        warnings_seen: std::sync::atomic::AtomicUsize,
    }
    impl Observer for Counting<'_> {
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
    let counting = Counting {
        inner: observer,
        log_warnings: output.log_warnings,
        label: &label,
        warnings_seen: std::sync::atomic::AtomicUsize::new(0),
    };
    observer.run_started(config.trials * config.iterations, &label);
    let resumed = std::sync::atomic::AtomicUsize::new(0);
    let shape = TrialShape {
        iterations: config.iterations,
        options: config.options,
        action_dim: task.action_dim(),
    };
    let trials: Result<Vec<TrialResult>> = (0..config.trials)
        .into_par_iter()
        .map(|t| {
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
        .collect::<Result<_>>();
    observer.run_finished();
    let trials: Vec<TrialResult> = trials?;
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
        resumed_trials: resumed.into_inner(),
    })
}
