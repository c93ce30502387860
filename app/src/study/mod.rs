//! `versatile study damage`: do the trained backups pay off when the robot or its task changes?
//!
//! For every learner of [`LEARNERS`] and every trial, one policy is trained on the healthy arm
//! (the default reaching task, thesis §5.2: 100 iterations of 500 new samples). Then, for each
//! change of [`changes::changes`], the policy adapts to the changed arm or task
//! ([`versatile::experiment::adapt`]): a selection of at most `budget` episodes among its
//! options (Intelligent-Trial-and-Error style), then a short fine-tuning. An **oracle** trains
//! REPS from scratch on each changed task with the full training budget (`oracle_trials` runs;
//! its reward is the best of them: the demanding bar, what retraining achieves at its best).
//! Every reward is then read relative to the oracle:
//!
//! relative = R_oracle / R (rewards are ≤ 0: 1 = as good as the best retraining from scratch,
//! 0.5 = twice its cost, > 1 = better than it).
//!
//! Layout of the results directory: `study.json` (the settings, seed, crate version; a run with
//! other settings is refused), `robots/` (the damaged URDFs), `train/<learner>/` and
//! `oracle/<change>/` (the run loop's usual files, resumable), `adapt/<learner>/trial-NNN.json`
//! (one file per trained policy, written as soon as its changes are done), then `summary.json`,
//! `figures/` and `DAMAGE.md` ([`report`]).

pub mod changes;
mod records;
pub mod report;

use records::{claim_dir, json_value, read_json};
pub use records::{ChangeRecord, OracleRecord, StudyResults, TrialRecord};

use std::path::{Path, PathBuf};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::progress::ProgressBarObserver;
use changes::{changed_task_config, changes, write_damaged_urdfs, Change};
use versatile::experiment::records::{to_json, write_atomic};
use versatile::experiment::{
    adapt, evaluate_options, run_experiment, AdaptConfig, EvalConfig, FineTune, NoObserver,
    Observer, Output, RunConfig,
};
use versatile::learner::Algorithm;
use versatile::policy::MixedOptions;
use versatile::robot::Backend;
use versatile::task::{ReachTask, ReachTaskConfig, Task};
use versatile::{Error, Result};

/// The learners of the study: (label, K). `reps-independent` is K independent REPS runs sharing
/// the same episodes — the naive way to get K solutions.
pub const LEARNERS: [(&str, usize); 9] = [
    ("reps", 1),
    ("reps-independent", 5),
    ("reps-independent", 10),
    ("hireps", 5),
    ("hireps", 10),
    ("lhireps-em", 5),
    ("lhireps-em", 10),
    ("lhireps", 5),
    ("lhireps", 10),
];

/// The directory name of a learner: `lhireps-em-k10`.
#[must_use]
pub fn learner_name(label: &str, options: usize) -> String {
    format!("{label}-k{options}")
}

/// The study's settings (all recorded in `study.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StudyConfig {
    /// Trained policies per learner.
    pub trials: usize,
    /// Oracle runs per changed task.
    pub oracle_trials: usize,
    /// Training iterations (healthy arm and oracle). Thesis §5.2: 100.
    pub iterations: usize,
    /// New samples per training iteration. Thesis §5.2: 500.
    pub samples: usize,
    /// Selection budget B (episodes). 10: the bar, a few dozen trials in Cully et al.
    pub budget: usize,
    /// Stop fraction of the selection (Cully et al.'s α = 0.9).
    pub fraction: f64,
    /// Fine-tuning iterations after the selection.
    pub finetune_iterations: usize,
    /// New samples per fine-tuning iteration.
    pub finetune_samples: usize,
    /// Episodes of every evaluation (per option, fresh contexts).
    pub eval_episodes: usize,
    /// The simulator.
    pub backend: Backend,
    /// The healthy arm.
    pub urdf: PathBuf,
    /// Master seed.
    pub seed: u64,
    /// The changes to run, by name; empty = every change of [`changes::changes`].
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub changes: Vec<String>,
    /// The crate version that made the results.
    pub version: String,
}

impl Default for StudyConfig {
    fn default() -> Self {
        Self {
            trials: 20,
            oracle_trials: 5,
            iterations: 100,
            samples: 500,
            budget: 10,
            fraction: versatile::experiment::DEFAULT_FRACTION,
            finetune_iterations: 10,
            finetune_samples: 100,
            eval_episodes: 20,
            backend: Backend::Analytic,
            urdf: PathBuf::from("robots/planar_3link.urdf"),
            seed: 1,
            changes: Vec::new(),
            version: env!("CARGO_PKG_VERSION").to_owned(),
        }
    }
}

impl StudyConfig {
    /// Checks the numbers before anything runs.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the setting.
    pub fn validate(&self) -> Result<()> {
        self.selected_changes()?;
        for (name, value) in [
            ("trials", self.trials),
            ("oracle_trials", self.oracle_trials),
            ("iterations", self.iterations),
            ("samples", self.samples),
            ("budget", self.budget),
            ("eval_episodes", self.eval_episodes),
        ] {
            if value == 0 {
                return Err(Error::invalid(name, value, "must be at least 1"));
            }
        }
        if self.finetune_iterations > 0 && self.finetune_samples < 20 {
            return Err(Error::invalid(
                "finetune_samples",
                self.finetune_samples,
                "at least 20 new samples per fine-tuning iteration (2 per option of K = 10)",
            ));
        }
        Ok(())
    }

    /// The changes this study runs, in report order.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a name that is not a change, listing the names.
    pub fn selected_changes(&self) -> Result<Vec<Change>> {
        let all = changes();
        if let Some(bad) = self
            .changes
            .iter()
            .find(|n| !all.iter().any(|c| c.name == n.as_str()))
        {
            return Err(Error::invalid(
                "changes",
                bad,
                format!(
                    "one of {}",
                    all.iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        Ok(all
            .into_iter()
            .filter(|c| self.changes.is_empty() || self.changes.iter().any(|n| n == c.name))
            .collect())
    }

    fn run_config(
        &self,
        label: &str,
        options: usize,
        iterations: usize,
        samples: usize,
    ) -> Result<RunConfig> {
        Ok(RunConfig {
            algorithm: Algorithm::from_label(label)?,
            options,
            trials: self.trials,
            iterations,
            samples,
            reuse_previous: true,
            seed: self.seed,
            strict: false,
        })
    }

    fn healthy_task_config(&self) -> ReachTaskConfig {
        ReachTaskConfig {
            urdf: self.urdf.clone(),
            sim: versatile::robot::SimConfig::default().with_backend(self.backend),
            ..ReachTaskConfig::default()
        }
    }
}

/// The mean action of option `o` at context `s`.
fn mean_action(
    task: &ReachTask,
    policy: &MixedOptions,
    o: usize,
    s: f64,
) -> nalgebra::DVector<f64> {
    let context = nalgebra::DVector::from_element(1, s);
    let features = policy
        .option_features()
        .of(task.policy_context(&context).as_slice());
    policy.options()[o].mean(&features)
}

/// The step-50 point that option `o` passes nearest (mean action, middle context).
fn variant_of(task: &ReachTask, policy: &MixedOptions, o: usize) -> Result<usize> {
    let (lo, hi) = task.config().context_range;
    let s = 0.5 * (lo + hi);
    let mut worker = task.worker()?;
    let context = nalgebra::DVector::from_element(1, s);
    let rollout = task.rollout(&mut worker, &context, &mean_action(task, policy, o, s))?;
    let set = &task.config().via_points[task.config().diversity_via_point];
    let tip = rollout.tip[set.step];
    Ok(set
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| (i, (tip[0] - p[0]).hypot(tip[1] - p[1])))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map_or(0, |(i, _)| i))
}

/// Runs (or resumes) the study into `dir`.
///
/// # Errors
/// A bad setting, a directory of other settings, or any run's error.
pub fn run_study(
    config: &StudyConfig,
    dir: &Path,
    resume: bool,
    progress: bool,
) -> Result<StudyResults> {
    config.validate()?;
    claim_dir(dir, config, resume)?;
    let robots = dir.join("robots");
    write_damaged_urdfs(&config.urdf, &robots)?;
    let healthy_config = config.healthy_task_config();
    let healthy = ReachTask::new(healthy_config.clone())?;
    let all_changes = config.selected_changes()?;
    let eval = EvalConfig {
        episodes: config.eval_episodes,
        seed: config.seed,
    };
    let bar;
    let observer: &dyn Observer = if progress {
        bar = ProgressBarObserver::new();
        &bar
    } else {
        &NoObserver
    };

    // 1. Train every learner on the healthy arm.
    let mut trained: Vec<(String, &str, usize, Vec<MixedOptions>)> = Vec::new();
    for (label, k) in LEARNERS {
        let name = learner_name(label, k);
        let run = config.run_config(label, k, config.iterations, config.samples)?;
        let output = Output {
            dir: Some(dir.join("train").join(&name)),
            resume: true,
            log_warnings: false,
        };
        let result = run_experiment(
            &healthy,
            &json_value(&healthy_config)?,
            &run,
            &output,
            observer,
        )?;
        trained.push((
            name,
            label,
            k,
            result.trials.into_iter().map(|t| t.policy).collect(),
        ));
    }

    // 2. Evaluate every trained policy on the healthy task; find its variant.
    struct Healthy {
        report: versatile::experiment::OptionsReport,
        variant: usize,
    }
    let mut healthy_reports: Vec<Vec<Healthy>> = Vec::new();
    for (_, _, _, policies) in &trained {
        let reports = policies
            .par_iter()
            .map(|policy| {
                let report = evaluate_options(&healthy, policy, &eval)?;
                let best = report.best_option.unwrap_or(0);
                Ok(Healthy {
                    variant: variant_of(&healthy, policy, best)?,
                    report,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        healthy_reports.push(reports);
    }

    // 3. The oracles: REPS from scratch on every changed task (and variant).
    let mut oracles = Vec::new();
    let points = healthy_config.via_points[healthy_config.diversity_via_point]
        .points
        .len();
    for change in &all_changes {
        let variants = if change.per_variant() { points } else { 1 };
        for variant in 0..variants {
            let name = change.oracle_name(variant);
            let oracle_dir = dir.join("oracle").join(&name);
            let record_path = oracle_dir.join("oracle.json");
            if record_path.exists() {
                oracles.push(read_json::<OracleRecord>(&record_path)?);
                continue;
            }
            let task_config = changed_task_config(&healthy_config, change, variant, &robots)?;
            let task = ReachTask::new(task_config.clone())?;
            let run = RunConfig {
                trials: config.oracle_trials,
                ..config.run_config("reps", 1, config.iterations, config.samples)?
            };
            let output = Output {
                dir: Some(oracle_dir.clone()),
                resume: true,
                log_warnings: false,
            };
            let result =
                run_experiment(&task, &json_value(&task_config)?, &run, &output, observer)?;
            let rewards = result
                .trials
                .par_iter()
                .map(|t| {
                    let report = evaluate_options(&task, &t.policy, &eval)?;
                    Ok(report.options[0].mean_reward)
                })
                .collect::<Result<Vec<f64>>>()?;
            let record = OracleRecord {
                best: rewards.iter().copied().fold(f64::NAN, f64::max),
                median: median(&rewards),
                rewards,
                name,
            };
            write_atomic(&record_path, &to_json(&record, "oracle.json")?)?;
            oracles.push(record);
        }
    }

    // 4. Adapt every trained policy to every change; one file per policy, written when done.
    let mut jobs = Vec::new();
    for ((name, label, k, policies), reports) in trained.iter().zip(&healthy_reports) {
        for (trial, (policy, healthy_eval)) in policies.iter().zip(reports).enumerate() {
            jobs.push((name, *label, *k, trial, policy, healthy_eval));
        }
    }
    let adapt_bar = progress.then(|| {
        let bar = indicatif::ProgressBar::new(jobs.len() as u64);
        bar.set_message("adapt");
        bar
    });
    let trials = jobs
        .par_iter()
        .map(|(name, label, _k, trial, policy, healthy_eval)| {
            let path = dir
                .join("adapt")
                .join(name)
                .join(format!("trial-{trial:03}.json"));
            if path.exists() {
                let record = read_json::<TrialRecord>(&path)?;
                if let Some(bar) = &adapt_bar {
                    bar.inc(1);
                }
                return Ok(record);
            }
            let mut records = Vec::with_capacity(all_changes.len());
            for change in &all_changes {
                let variant = if change.per_variant() {
                    healthy_eval.variant
                } else {
                    0
                };
                let task = ReachTask::new(changed_task_config(
                    &healthy_config,
                    change,
                    variant,
                    &robots,
                )?)?;
                let adapt_config = AdaptConfig {
                    budget: config.budget,
                    fraction: config.fraction,
                    eval,
                    finetune: if config.finetune_iterations > 0 {
                        Some(FineTune {
                            learner: Algorithm::from_label(label)?,
                            iterations: config.finetune_iterations,
                            samples: config.finetune_samples,
                        })
                    } else {
                        None
                    },
                };
                let report = adapt(&task, policy, &healthy_eval.report, &adapt_config)?;
                records.push(ChangeRecord {
                    change: change.name.to_owned(),
                    variant,
                    reward_healthy: report.reward_healthy,
                    reward_before: report.reward_before,
                    reward_selected: report.reward_selected,
                    reward_finetuned: report.reward_finetuned,
                    success_before: report.success_before,
                    success_selected: report.success_selected,
                    success_finetuned: report.success_finetuned,
                    episodes_used: report.episodes_used,
                    selected_option: report.selected_option,
                    selection_curve: curve_of(&report.curve, true),
                    finetune_curve: curve_of(&report.curve, false),
                });
            }
            let best = healthy_eval.report.best_option.unwrap_or(0);
            let record = TrialRecord {
                learner: (*name).clone(),
                trial: *trial,
                healthy_reward: healthy_eval.report.options[best].mean_reward,
                healthy_best_option: best,
                variant: healthy_eval.variant,
                live_options: healthy_eval
                    .report
                    .options
                    .iter()
                    .filter(|o| o.live)
                    .count(),
                changes: records,
            };
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent).map_err(|e| Error::io(parent, e))?;
            }
            write_atomic(&path, &to_json(&record, "adapt record")?)?;
            if let Some(bar) = &adapt_bar {
                bar.inc(1);
            }
            Ok(record)
        })
        .collect::<Result<Vec<_>>>()?;
    if let Some(bar) = adapt_bar {
        bar.finish_and_clear();
    }
    Ok(StudyResults { trials, oracles })
}

/// The (episodes, reward) points of one phase of an adaptation curve.
fn curve_of(curve: &[versatile::experiment::CurvePoint], selection: bool) -> Vec<(usize, f64)> {
    curve
        .iter()
        .filter(|p| matches!(p.phase, versatile::experiment::Phase::Selection) == selection)
        .map(|p| (p.episodes, p.reward))
        .collect()
}

/// The q-quantile of the finite values (linear between order statistics), NaN when there is none.
#[must_use]
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let pos = q * (v.len() - 1) as f64;
    let (i, f) = (pos.floor() as usize, pos.fract());
    if i + 1 < v.len() {
        v[i] * (1.0 - f) + v[i + 1] * f
    } else {
        v[i]
    }
}

/// The median of the finite values, NaN when there is none.
#[must_use]
pub fn median(values: &[f64]) -> f64 {
    quantile(values, 0.5)
}

/// R_oracle / R for rewards ≤ 0 (1 = the oracle's reward; NaN when either is not finite).
#[must_use]
pub fn relative(reward: f64, oracle: f64) -> f64 {
    if !(reward.is_finite() && oracle.is_finite()) {
        return f64::NAN;
    }
    if reward >= 0.0 {
        return if oracle >= 0.0 { 1.0 } else { f64::INFINITY };
    }
    oracle / reward
}

/// The learner and changes whose rollouts `figures/rollouts-<change>.svg` shows: trial 0 of
/// LHiREPS-EM with K = 10 (the thesis's main learner) on a stuck elbow, a short link, the
/// removed point and the obstacle.
pub const ROLLOUT_FIGURES: (&str, usize, [&str; 4]) = (
    "lhireps-em",
    10,
    [
        "stuck-elbow+0.5",
        "short-link2",
        "removed-point",
        "obstacle",
    ],
);

/// Draws the live options' mean tip paths of one trained policy on changed arms (see
/// [`ROLLOUT_FIGURES`]), into `dir/figures/`.
///
/// # Errors
/// A policy file that cannot be read, a rollout that fails, a figure that cannot be written.
pub fn write_rollout_figures(
    config: &StudyConfig,
    dir: &Path,
    results: &StudyResults,
) -> Result<Vec<PathBuf>> {
    let (label, k, names) = ROLLOUT_FIGURES;
    let learner = learner_name(label, k);
    let policies: Vec<MixedOptions> =
        read_json(&dir.join("train").join(&learner).join("policies.json"))?;
    let (Some(policy), Some(record)) = (
        policies.first(),
        results
            .trials
            .iter()
            .find(|t| t.learner == learner && t.trial == 0),
    ) else {
        return Ok(Vec::new());
    };
    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures).map_err(|e| Error::io(&figures, e))?;
    let healthy = config.healthy_task_config();
    let mut written = Vec::new();
    for change in config
        .selected_changes()?
        .iter()
        .filter(|c| names.contains(&c.name))
    {
        let variant = if change.per_variant() {
            record.variant
        } else {
            0
        };
        let task = ReachTask::new(changed_task_config(
            &healthy,
            change,
            variant,
            &dir.join("robots"),
        )?)?;
        let path = figures.join(format!("rollouts-{}.svg", change.name));
        crate::arm_figure::write_arm_figure(&task, policy, &path)?;
        written.push(path);
    }
    Ok(written)
}
