//! The one run loop: sample → evaluate → update, per trial; trials in parallel.

use std::path::PathBuf;

use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::{DMatrix, DVector};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::guard::check_results_dir;
use super::records::{
    remove_stale_temp_files, to_csv, to_json, write_atomic, MetricsRow, OptionRow,
};
pub use super::summary::{summarize, Stat, Summary};
pub use super::trial_files::check_output_dir;
use super::trial_files::{
    load_trial, run_record, save_trial, trial_path, warnings_csv, TrialShape,
};
use super::RunConfig;
use crate::learner::{Batch, Learner, Update, UpdateReport};
use crate::policy::MixedOptions;
use crate::task::{Metric, Task};
use crate::{Error, Result};

/// Hooks into the loop; every method defaults to doing nothing.
pub trait Observer: Sync {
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
    let mut contexts = Vec::with_capacity(n);
    let mut actions = Vec::with_capacity(n);
    let mut options = Vec::with_capacity(n);
    for _ in 0..n {
        let s = task.sample_context(rng);
        let (o, a) = policy.sample(s.as_slice(), rng);
        contexts.push(s);
        actions.push(a);
        options.push(o);
    }
    // Episodes are deterministic given (s, a), so evaluating them in parallel keeps the bits.
    // One contiguous chunk per pooled worker; each chunk locks its own worker.
    let chunk = n.div_ceil(pool.workers.len()).max(1);
    let rewards = contexts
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

fn to_batch(parts: &[&Samples], context_dim: usize, action_dim: usize) -> Batch {
    let n: usize = parts.iter().map(|p| p.rewards.len()).sum();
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
pub fn run_trial<T: Task>(
    task: &T,
    config: &RunConfig,
    trial: usize,
    observer: &dyn Observer,
) -> Result<TrialResult> {
    config.validate()?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(trial as u64);
    let mut policy = task.initial_policy(config.options, &mut rng)?;
    let algo = config.algorithm.label().to_string();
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
            (Some(prev), true) => to_batch(&[prev, &fresh], task.context_dim(), task.action_dim()),
            _ => to_batch(&[&fresh], task.context_dim(), task.action_dim()),
        };
        let (probabilities, live) = live_options(&policy, &batch);
        let task_metrics = task.policy_metrics(&policy, &live);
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
            diversity: metric(&task_metrics, "diversity"),
            effective_samples: report.options.iter().map(|o| o.effective_samples).sum(),
            mean_reward: mean_of(fresh.rewards.iter().map(|r| r / scale)),
            kl_weights: report.kl_weights,
            kl_policy: report.kl_policy,
            best_option_reward_without_best_mode: metric(
                &task_metrics,
                "best_option_reward_without_best_mode",
            ),
            best_option_reward_without_two_best_modes: metric(
                &task_metrics,
                "best_option_reward_without_two_best_modes",
            ),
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
    /// Show a progress bar on stderr.
    pub progress: bool,
    /// Print the first warnings an update raises to stderr as they happen (every warning is
    /// recorded in the results either way).
    pub log_warnings: bool,
}

/// How many warnings a run prints to stderr before it points to `warnings.csv` instead
/// (LHiREPS raises κ routinely, thesis §4.2: a grid would print thousands of lines).
const MAX_LOGGED_WARNINGS: usize = 10;

/// Runs every trial (in parallel, one task worker per thread), writing each trial's results as
/// it finishes, then `metrics.csv`, `options.csv`, `policies.json` and `summary.json`.
pub fn run_experiment<T: Task>(
    task: &T,
    task_config: &serde_json::Value,
    config: &RunConfig,
    output: &Output,
    observer: &dyn Observer,
) -> Result<ExperimentResult> {
    config.validate()?;
    if let Some(dir) = &output.dir {
        if dir.exists() && !dir.is_dir() {
            return Err(Error::invalid(
                "output directory",
                dir.display(),
                "is a file, not a directory",
            ));
        }
        let record = run_record(task.name(), task_config, config)?;
        check_results_dir(dir, &record)?;
        std::fs::create_dir_all(dir.join("trials")).map_err(|e| Error::io(dir, e))?;
        // What an interrupted run left half-written; the files it stood for are rewritten.
        remove_stale_temp_files(dir)?;
        write_atomic(&dir.join("run.json"), &to_json(&record, "run.json")?)?;
    }
    let bar = if output.progress {
        let bar = ProgressBar::new((config.trials * config.iterations) as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{msg} [{elapsed_precise}] {wide_bar} {pos}/{len} iterations, ETA {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar.set_message(format!(
            "{} {} K={}",
            task.name(),
            config.algorithm.label(),
            config.options
        ));
        bar
    } else {
        ProgressBar::hidden()
    };
    struct Counting<'a> {
        bar: &'a ProgressBar,
        inner: &'a dyn Observer,
        log_warnings: bool,
        label: String,
        warnings_seen: std::sync::atomic::AtomicUsize,
    }
    impl Observer for Counting<'_> {
        fn iteration(&self, row: &MetricsRow) {
            self.bar.inc(1);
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
            if self.log_warnings && seen <= MAX_LOGGED_WARNINGS {
                self.bar.suspend(|| {
                    if seen < MAX_LOGGED_WARNINGS {
                        eprintln!(
                            "warning: {} trial {} iteration {}: {}",
                            self.label, w.trial, w.iteration, w.message
                        );
                    } else {
                        eprintln!(
                            "warning: {}: more warnings follow; they are listed in warnings.csv",
                            self.label
                        );
                    }
                });
            }
            self.inner.warning(w);
        }
    }
    let counting = Counting {
        bar: &bar,
        inner: observer,
        log_warnings: output.log_warnings,
        label: format!(
            "{} {} K={}",
            task.name(),
            config.algorithm.label(),
            config.options
        ),
        warnings_seen: std::sync::atomic::AtomicUsize::new(0),
    };
    let resumed = std::sync::atomic::AtomicUsize::new(0);
    let shape = TrialShape {
        iterations: config.iterations,
        options: config.options,
        action_dim: task.action_dim(),
    };
    let trials: Vec<TrialResult> = (0..config.trials)
        .into_par_iter()
        .map(|t| {
            if let (Some(dir), true) = (&output.dir, output.resume) {
                if let Some(done) = load_trial(dir, t, &shape) {
                    resumed.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    bar.inc(config.iterations as u64);
                    observer.trial_done(&done);
                    return Ok(done);
                }
                if trial_path(dir, t, ".json").exists() && output.log_warnings {
                    bar.suspend(|| {
                        eprintln!(
                            "warning: {}: trial {t}'s files are incomplete or unreadable; \
                             running it again",
                            dir.display()
                        );
                    });
                }
            }
            let result = run_trial(task, config, t, &counting)?;
            if let Some(dir) = &output.dir {
                save_trial(dir, &result)?;
            }
            Ok(result)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let summary = summarize(task.name(), config, &trials);
    if let Some(dir) = &output.dir {
        let rows: Vec<&MetricsRow> = trials.iter().flat_map(|t| &t.rows).collect();
        let option_rows: Vec<&OptionRow> = trials.iter().flat_map(|t| &t.option_rows).collect();
        write_atomic(&dir.join("metrics.csv"), &to_csv(&rows)?)?;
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
