//! Using a trained policy's options as backups when the robot or its task changed: pick, within
//! a small budget of episodes, an option that still works, then optionally fine-tune.
//!
//! **Selection**, in the spirit of Intelligent Trial and Error (Cully et al. 2015, "Robots that
//! can adapt like animals"): the options are the repertoire, and their mean rewards on the
//! healthy task ([`super::evaluate_options`]) are the prior predictions. Each trial is one
//! episode of an option's mean action at a context drawn from the task; after it, the tried
//! option's prediction becomes the mean of its observed rewards, and the next trial goes to the
//! option with the highest prediction, tried or not (so an option that did worse than the
//! others' predictions is left, one that still leads is tried again at other contexts).
//!
//! Untried options keep their healthy prediction: there is no kernel over options (ITE's
//! Gaussian process relates neighbouring behaviours of a dense map of thousands; the options of
//! a mixed policy are a handful of deliberately different solutions, thesis §5.2, whose
//! parameters say little about how alike they fail).
//!
//! **Stop rule.** With h the best healthy prediction and f the fraction (default 0.9, ITE's
//! α), selection stops as soon as the best observed mean reward r satisfies
//! r ≥ h − (1 − f)·|h|: for positive rewards this is ITE's r ≥ f·h; for the reaching task's
//! negative rewards it allows a loss of (1 − f) of |h| (h = −200, f = 0.9: r ≥ −220). Otherwise
//! it stops when the budget B is spent: selection never runs more than B episodes.
//!
//! The selected option is the tried option with the best observed mean reward. It and the
//! healthy-best option are then evaluated on the changed task with fresh episodes (not counted
//! in the budget), at the same contexts. **Fine-tuning** (optional) runs I iterations of a
//! learner with S samples each from the trained policy on the changed task
//! ([`super::run_trial_from`]).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::evaluate::{
    check_policy_fits, mean_action_pass, EvalConfig, EvalContexts, OptionsReport, PassStats,
    EVAL_STREAM_BASE,
};
use super::sampling::WorkerPool;
use super::{run_trial_from, NoObserver, RunConfig, RunWarning};
use crate::learner::{Algorithm, Batch, Learner, RunShape, Update};
use crate::policy::MixedOptions;
use crate::task::Task;
use crate::{Error, Result};

/// The default fraction f of the best healthy prediction at which selection stops: 0.9, the α
/// of Cully et al. (2015).
pub const DEFAULT_FRACTION: f64 = 0.9;
/// The largest selection budget: 100,000 episodes. Our choice: a budget is meant to be small
/// (ITE stops after a few dozen trials); a larger number is a typo.
pub const MAX_BUDGET: usize = 100_000;

/// The selection's ChaCha8 stream: just below the evaluation's streams, so that its contexts
/// are neither an evaluation's nor a trial's.
const SELECTION_STREAM: u64 = EVAL_STREAM_BASE - 1;

/// Fine-tuning after the selection: `iterations` updates of `learner` with `samples` new samples
/// each (and the previous iteration's reused, as in training), from the trained policy.
///
/// The run loop also computes the task's final metrics of the fine-tuned policy (the reaching
/// task's leave-one-out diversity runs episodes); those evaluation episodes are not counted in
/// [`AdaptReport::finetune_episodes`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FineTune<L = Algorithm> {
    /// The learner (the run's own algorithm, typically).
    pub learner: L,
    /// Iterations I; 0 leaves the policy as it is.
    pub iterations: usize,
    /// New samples S per iteration.
    pub samples: usize,
}

/// The settings of [`adapt`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdaptConfig<L = Algorithm> {
    /// The most selection episodes B (at least 1).
    pub budget: usize,
    /// The fraction f of the stop rule, in [0, 1]. Default [`DEFAULT_FRACTION`].
    pub fraction: f64,
    /// Episodes M of the fresh evaluations, and the seed of every draw (selection, evaluation,
    /// fine-tuning, each from a stream of its own).
    pub eval: EvalConfig,
    /// Fine-tuning after the selection, if any.
    pub finetune: Option<FineTune<L>>,
}

impl<L> AdaptConfig<L> {
    /// Selection with budget `budget`, the default fraction and evaluation, no fine-tuning.
    #[must_use]
    pub fn with_budget(budget: usize) -> Self {
        Self {
            budget,
            fraction: DEFAULT_FRACTION,
            eval: EvalConfig::default(),
            finetune: None,
        }
    }

    /// Checks the budget, the fraction and the evaluation (fine-tuning is checked by the run
    /// loop when it starts).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the setting.
    pub fn validate(&self) -> Result<()> {
        if self.budget == 0 || self.budget > MAX_BUDGET {
            return Err(Error::invalid(
                "budget",
                self.budget,
                format!("between 1 and {MAX_BUDGET} selection episodes"),
            ));
        }
        if !(0.0..=1.0).contains(&self.fraction) {
            return Err(Error::invalid(
                "fraction",
                self.fraction,
                "a number in [0, 1] (the share of the best healthy prediction to reach)",
            ));
        }
        self.eval.validate()
    }
}

impl<L: Learner> AdaptConfig<L> {
    /// Checks the fine-tuning of a policy of `options` options as the run loop will
    /// ([`RunConfig::validate`]), so that a bad setting is refused before any episode runs.
    /// Nothing to check without fine-tuning or with 0 iterations.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the setting: `samples` below 2 or below the number
    /// of options (most options would never be sampled), or the learner's own refusal.
    pub fn validate_finetune(&self, options: usize) -> Result<()> {
        let Some(finetune) = self.finetune.as_ref().filter(|f| f.iterations > 0) else {
            return Ok(());
        };
        if finetune.samples < options.max(2) {
            return Err(Error::invalid(
                "samples",
                finetune.samples,
                format!(
                    "at least 2 new samples per fine-tuning iteration, and at least the \
                     policy's {options} options (or most options would never be sampled)"
                ),
            ));
        }
        finetune_run(finetune, options, self.eval.seed).validate()
    }
}

/// Why selection stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SelectionStop {
    /// An option's observed mean reward reached the threshold.
    Threshold,
    /// The budget was spent first.
    Budget,
}

/// One selection episode.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SelectionTrial {
    /// Episodes spent so far, this one included (1, 2, …).
    pub episode: usize,
    /// The option tried.
    pub option: usize,
    /// Its prediction when it was chosen (healthy mean reward, or its observed mean).
    pub prediction: f64,
    /// The context of the episode.
    pub context: Vec<f64>,
    /// The episode's reward on the changed task.
    pub reward: f64,
}

/// What [`select_option`] found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Selection {
    /// The tried option with the best observed mean reward.
    pub selected_option: usize,
    /// Selection episodes run (at most the budget).
    pub episodes_used: usize,
    /// Why selection stopped.
    pub stop: SelectionStop,
    /// The stop rule's threshold h − (1 − f)·|h|.
    pub threshold: f64,
    /// The option with the best healthy prediction, h's option.
    pub healthy_best_option: usize,
    /// h: the best healthy prediction.
    pub healthy_best_reward: f64,
    /// Every episode, in order.
    pub trials: Vec<SelectionTrial>,
}

/// Selection only: tries options of `policy` on `changed_task` until one reaches the threshold
/// or `config.budget` episodes are spent (module documentation).
///
/// # Errors
/// A bad `config` ([`AdaptConfig::validate`]: a budget of 0, a fraction outside [0, 1]), a
/// policy that does not fit the task ([`check_policy_fits`]), a `healthy` report of another
/// number of options or without a live option, an episode that fails.
pub fn select_option<T: Task, L>(
    changed_task: &T,
    policy: &MixedOptions,
    healthy: &OptionsReport,
    config: &AdaptConfig<L>,
) -> Result<Selection> {
    config.validate()?;
    check_policy_fits(changed_task, policy)?;
    if healthy.options.len() != policy.len() {
        return Err(Error::ShapeMismatch {
            what: "healthy evaluation",
            expected: format!("{} options (the policy's)", policy.len()),
            found: format!("{} options", healthy.options.len()),
        });
    }
    let ranking = healthy.ranking();
    let Some(&healthy_best_option) = ranking.first() else {
        return Err(Error::invalid(
            "healthy evaluation",
            "no live option",
            "selection needs at least one live option",
        ));
    };
    let h = healthy.options[healthy_best_option].mean_reward;
    let threshold = h - (1.0 - config.fraction) * h.abs();
    let mut rng = ChaCha8Rng::seed_from_u64(config.eval.seed);
    rng.set_stream(SELECTION_STREAM);
    let mut worker = changed_task.worker()?;
    // (sum, count) of each option's observed rewards.
    let mut observed = vec![(0.0_f64, 0_usize); policy.len()];
    let prediction = |o: usize, observed: &[(f64, usize)]| match observed[o] {
        (_, 0) => healthy.options[o].mean_reward,
        (sum, n) => sum / n as f64,
    };
    let mut trials = Vec::new();
    let mut stop = SelectionStop::Budget;
    for episode in 1..=config.budget {
        let option = best_by(&ranking, |o| prediction(o, &observed));
        let s = changed_task.sample_context(&mut rng);
        let x = changed_task.policy_context(&s);
        let action = policy.options()[option].mean(&policy.option_features().of(x.as_slice()));
        let reward = changed_task.evaluate(&mut worker, &s, &action)?.reward;
        if !reward.is_finite() {
            return Err(Error::NonFiniteReward {
                index: episode - 1,
                value: reward,
            });
        }
        trials.push(SelectionTrial {
            episode,
            option,
            prediction: prediction(option, &observed),
            context: s.as_slice().to_vec(),
            reward,
        });
        observed[option].0 += reward;
        observed[option].1 += 1;
        let best = best_observed(&ranking, &observed);
        if best.1 >= threshold {
            stop = SelectionStop::Threshold;
            break;
        }
    }
    Ok(Selection {
        selected_option: best_observed(&ranking, &observed).0,
        episodes_used: trials.len(),
        stop,
        threshold,
        healthy_best_option,
        healthy_best_reward: h,
        trials,
    })
}

/// The option of `candidates` with the highest `value` (the lower index on a tie).
fn best_by(candidates: &[usize], value: impl Fn(usize) -> f64) -> usize {
    let mut best = candidates[0];
    for &o in candidates {
        let (v, b) = (value(o), value(best));
        if v > b || (v == b && o < best) {
            best = o;
        }
    }
    best
}

/// The tried option with the best observed mean reward, and that mean.
fn best_observed(candidates: &[usize], observed: &[(f64, usize)]) -> (usize, f64) {
    let tried: Vec<usize> = candidates
        .iter()
        .copied()
        .filter(|&o| observed[o].1 > 0)
        .collect();
    let mean = |o: usize| observed[o].0 / observed[o].1 as f64;
    let o = best_by(&tried, mean);
    (o, mean(o))
}

/// Which part of the adaptation a [`CurvePoint`] belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// After a selection episode.
    Selection,
    /// After a fine-tuning iteration.
    Finetune,
}

/// A point of the adaptation curve.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CurvePoint {
    /// Selection or fine-tuning.
    pub phase: Phase,
    /// Episodes on the changed task so far (selection episodes, then plus S per iteration).
    pub episodes: usize,
    /// The best option so far: in selection the tried option with the best observed mean; in
    /// fine-tuning the option with the best mean reward of the iteration's samples.
    pub option: usize,
    /// Its reward: in selection its observed mean over its mean-action episodes; in
    /// fine-tuning the mean reward of its sampled episodes that iteration (exploration noise
    /// included, as `options.csv` reports it).
    pub reward: f64,
}

/// Everything [`adapt`] found.
#[derive(Debug, Clone, Serialize)]
pub struct AdaptReport {
    /// The selected option.
    pub selected_option: usize,
    /// Selection episodes run (at most the budget); the fresh evaluations are not counted.
    pub episodes_used: usize,
    /// Why selection stopped.
    pub stop: SelectionStop,
    /// The stop rule's threshold.
    pub threshold: f64,
    /// The option with the best healthy mean reward.
    pub healthy_best_option: usize,
    /// The selected option's healthy mean reward (its prior prediction).
    pub reward_healthy: f64,
    /// The healthy-best option's mean reward on the changed task (fresh episodes): what the
    /// robot would get without adapting.
    pub reward_before: f64,
    /// Its success rate on the changed task.
    pub success_before: Option<f64>,
    /// The selected option's mean reward on the changed task (fresh episodes, the same
    /// contexts as `reward_before`).
    pub reward_selected: f64,
    /// Its success rate on the changed task.
    pub success_selected: Option<f64>,
    /// The selected option of the fine-tuned policy on the same contexts; `None` without
    /// fine-tuning.
    pub reward_finetuned: Option<f64>,
    /// Its success rate.
    pub success_finetuned: Option<f64>,
    /// Episodes of the fine-tuning iterations (I × S).
    pub finetune_episodes: usize,
    /// The fresh evaluations in full: the healthy-best option, the selected option, the
    /// fine-tuned selected option.
    pub before: PassStats,
    /// See `before`.
    pub selected: PassStats,
    /// See `before`.
    pub finetuned: Option<PassStats>,
    /// Every selection episode.
    pub trace: Vec<SelectionTrial>,
    /// The best reward after each selection episode, then after each fine-tuning iteration.
    pub curve: Vec<CurvePoint>,
    /// Warnings of the fine-tuning updates (as `warnings.csv` lists a run's).
    pub finetune_warnings: Vec<RunWarning>,
    /// The fine-tuned policy (the trained one with I = 0); `None` without fine-tuning.
    #[serde(skip)]
    pub finetuned_policy: Option<MixedOptions>,
}

/// A learner lent to the run loop without cloning it.
struct Lent<'a, L>(&'a L);

impl<L: Learner> Learner for Lent<'_, L> {
    fn name(&self) -> &'static str {
        self.0.name()
    }
    fn check(&self, shape: &RunShape) -> Result<()> {
        self.0.check(shape)
    }
    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        self.0.update(policy, batch)
    }
    fn update_with_memory(
        &self,
        policy: &MixedOptions,
        batch: &Batch,
        memory: &mut crate::learner::LearnerMemory,
    ) -> Result<Update> {
        self.0.update_with_memory(policy, batch, memory)
    }
}

/// Selects a backup option of `policy` for `changed_task` within `config.budget` episodes
/// ([`select_option`]), evaluates it and the healthy-best option there with fresh episodes and,
/// with `config.finetune`, fine-tunes the policy on the changed task (module documentation).
///
/// `healthy` is the policy's evaluation on the task it was trained on
/// ([`super::evaluate_options`]): the prior predictions.
///
/// # Errors
/// As [`select_option`]; a fine-tuning the run loop refuses ([`RunConfig::validate`]: e.g.
/// fewer than 2 samples, or fewer samples than options); an episode or update that fails.
pub fn adapt<T: Task, L: Learner>(
    changed_task: &T,
    policy: &MixedOptions,
    healthy: &OptionsReport,
    config: &AdaptConfig<L>,
) -> Result<AdaptReport> {
    // A fine-tuning the run loop would refuse is refused before any episode runs.
    config.validate_finetune(policy.len())?;
    let selection = select_option(changed_task, policy, healthy, config)?;
    let contexts = EvalContexts::draw(changed_task, &config.eval)?;
    let pool = WorkerPool::new(rayon::current_num_threads());
    let (hb, sel) = (selection.healthy_best_option, selection.selected_option);
    let before = mean_action_pass(changed_task, policy, hb, &contexts, &pool)?;
    let selected = if sel == hb {
        before.clone()
    } else {
        mean_action_pass(changed_task, policy, sel, &contexts, &pool)?
    };
    let mut curve: Vec<CurvePoint> = Vec::new();
    let mut observed = vec![(0.0_f64, 0_usize); policy.len()];
    let tried: Vec<usize> = (0..policy.len()).collect();
    for t in &selection.trials {
        observed[t.option].0 += t.reward;
        observed[t.option].1 += 1;
        let (option, reward) = best_observed(&tried, &observed);
        curve.push(CurvePoint {
            phase: Phase::Selection,
            episodes: t.episode,
            option,
            reward,
        });
    }
    let mut report = AdaptReport {
        selected_option: sel,
        episodes_used: selection.episodes_used,
        stop: selection.stop,
        threshold: selection.threshold,
        healthy_best_option: hb,
        reward_healthy: healthy.options[sel].mean_reward,
        reward_before: before.mean_reward,
        success_before: before.success_rate,
        reward_selected: selected.mean_reward,
        success_selected: selected.success_rate,
        reward_finetuned: None,
        success_finetuned: None,
        finetune_episodes: 0,
        before,
        selected,
        finetuned: None,
        trace: selection.trials,
        curve,
        finetune_warnings: Vec::new(),
        finetuned_policy: None,
    };
    let Some(finetune) = &config.finetune else {
        return Ok(report);
    };
    let (tuned, finetuned) = if finetune.iterations == 0 {
        (policy.clone(), report.selected.clone())
    } else {
        let run = finetune_run(finetune, policy.len(), config.eval.seed);
        // Trial 0 draws from stream 0 of the seed: neither the selection's nor the evaluation's.
        let trial = run_trial_from(changed_task, &run, 0, policy.clone(), &NoObserver)?;
        let scale = changed_task.reward_normaliser().unwrap_or(1.0);
        let k = policy.len();
        for (i, rows) in trial.option_rows.chunks(k).enumerate() {
            let best = rows
                .iter()
                .filter(|r| r.mean_reward.is_finite())
                .max_by(|a, b| a.mean_reward.total_cmp(&b.mean_reward));
            if let Some(best) = best {
                report.curve.push(CurvePoint {
                    phase: Phase::Finetune,
                    episodes: report.episodes_used + (i + 1) * finetune.samples,
                    option: best.option,
                    reward: best.mean_reward * scale,
                });
            }
        }
        report.finetune_episodes = finetune.iterations * finetune.samples;
        report.finetune_warnings = trial.warnings;
        let finetuned = mean_action_pass(changed_task, &trial.policy, sel, &contexts, &pool)?;
        (trial.policy, finetuned)
    };
    report.reward_finetuned = Some(finetuned.mean_reward);
    report.success_finetuned = finetuned.success_rate;
    report.finetuned = Some(finetuned);
    report.finetuned_policy = Some(tuned);
    Ok(report)
}

/// The run loop's configuration of a fine-tuning of a K-option policy: one trial.
fn finetune_run<L: Learner>(
    finetune: &FineTune<L>,
    options: usize,
    seed: u64,
) -> RunConfig<Lent<'_, L>> {
    RunConfig {
        algorithm: Lent(&finetune.learner),
        options,
        trials: 1,
        iterations: finetune.iterations,
        samples: finetune.samples,
        reuse_previous: true,
        seed,
        strict: false,
    }
}
