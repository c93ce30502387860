//! Evaluating a trained policy option by option, on the task it was trained on or on a changed
//! one (a damaged arm, a new obstacle): what each option does when a robot deploys it (its mean
//! action) and when it is sampled as in training.
//!
//! Every option is evaluated on the same M contexts (common random numbers: differences
//! between options are not differences between context draws), drawn from a ChaCha8 stream of
//! the seed; option o's sampled actions come from a stream of its own, so an option's numbers
//! do not depend on how many options the policy has. Episodes run in parallel on the run loop's
//! worker pool, and the numbers are the same bits whatever the thread count.

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::ser::SerializeMap;
use serde::{Deserialize, Serialize};

use super::iteration_records::option_liveness;
use super::sampling::{check_policy_context_len, evaluate_on_pool, WorkerPool};
use crate::policy::MixedOptions;
use crate::task::{Evaluation, Task};
use crate::{Error, Result};

/// Episodes per option and pass when not told otherwise: 100. Our choice, because the standard
/// error of a mean over 100 episodes is a tenth of the episodes' spread, enough to rank options
/// whose rewards differ by a fraction of it, at 2 × 100 × K episodes (a fraction of one
/// training iteration's 500 for K ≤ 2, about four iterations' worth for K = 10).
pub const DEFAULT_EVAL_EPISODES: usize = 100;
/// The most episodes per option and pass: 100,000. Our choice, as the reaching task's
/// `MAX_DIVERSITY_SAMPLES`: more only makes an evaluation take hours (a typo, not a wish).
pub const MAX_EVAL_EPISODES: usize = 100_000;

/// The first ChaCha8 stream an evaluation draws from: far above every trial's stream (trial t
/// uses stream t), so that an evaluation with a run's seed never replays a trial's draws. The
/// contexts come from this stream of the seed, option o's sampled actions from stream
/// `EVAL_STREAM_BASE + 1 + o`.
pub const EVAL_STREAM_BASE: u64 = 1 << 40;

/// How an evaluation draws its episodes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EvalConfig {
    /// Episodes M per option in each pass (mean action, sampled action); at least 2, so that a
    /// standard deviation exists. Default [`DEFAULT_EVAL_EPISODES`].
    pub episodes: usize,
    /// Master seed of the draws. Default 1 (as [`super::RunConfig`]).
    pub seed: u64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            episodes: DEFAULT_EVAL_EPISODES,
            seed: 1,
        }
    }
}

impl EvalConfig {
    /// Checks the episode count.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] `episodes` outside 2 ..= [`MAX_EVAL_EPISODES`].
    pub fn validate(&self) -> Result<()> {
        if !(2..=MAX_EVAL_EPISODES).contains(&self.episodes) {
            return Err(Error::invalid(
                "episodes",
                self.episodes,
                format!(
                    "between 2 (a standard deviation needs two episodes) and \
                     {MAX_EVAL_EPISODES} episodes per option"
                ),
            ));
        }
        Ok(())
    }
}

/// The mean of one named reward term over a pass's episodes (an episode without the term
/// counts 0, so that the terms' means add up to the mean reward).
#[derive(Debug, Clone, PartialEq)]
pub struct TermMean {
    /// The term's name ([`crate::task::RewardTerm::name`]).
    pub name: String,
    /// Its mean.
    pub value: f64,
}

/// Reward terms in the order the task reports them; JSON: an object `{name: mean, …}`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TermMeans(pub Vec<TermMean>);

impl TermMeans {
    /// The mean of the term called `name`, if an episode had it.
    #[must_use]
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.iter().find(|t| t.name == name).map(|t| t.value)
    }
}

impl Serialize for TermMeans {
    fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(self.0.len()))?;
        for t in &self.0 {
            map.serialize_entry(&t.name, &t.value)?;
        }
        map.end()
    }
}

/// What one pass of M episodes of one option gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PassStats {
    /// Mean reward.
    pub mean_reward: f64,
    /// Sample standard deviation of the reward (divisor M − 1).
    pub std_reward: f64,
    /// The share of episodes the task counts as a success ([`Task::success`]); `None` when the
    /// task cannot tell.
    pub success_rate: Option<f64>,
    /// The mean of each reward term.
    pub terms: TermMeans,
}

/// One option's evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OptionReport {
    /// The option's index in the policy.
    pub option: usize,
    /// Whether the option is live by the run loop's rule ([`super::option_liveness`]): its
    /// gating probability over the evaluation's contexts exceeds [`super::LIVE_PROBABILITY`].
    pub live: bool,
    /// Its gating probability p(o), averaged over the evaluation's contexts.
    pub gating_probability: f64,
    /// Mean reward of the mean-action episodes: what a robot that deploys the option executes.
    pub mean_reward: f64,
    /// Standard deviation (divisor M − 1) of the mean-action episodes' rewards.
    pub std_reward: f64,
    /// Share of successful mean-action episodes; `None` when the task cannot tell.
    pub success_rate: Option<f64>,
    /// Mean of each reward term over the mean-action episodes.
    pub terms: TermMeans,
    /// Mean reward of the sampled episodes (actions drawn from the option, as in training).
    pub sampled_mean_reward: f64,
    /// Standard deviation of the sampled episodes' rewards.
    pub sampled_std_reward: f64,
    /// Share of successful sampled episodes.
    pub sampled_success_rate: Option<f64>,
    /// Mean of each reward term over the sampled episodes.
    pub sampled_terms: TermMeans,
}

/// Every option of a policy evaluated on one task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OptionsReport {
    /// The task's name.
    pub task: String,
    /// Episodes per option and pass.
    pub episodes: usize,
    /// The seed of the draws.
    pub seed: u64,
    /// One report per option, in the policy's order.
    pub options: Vec<OptionReport>,
    /// The live option with the highest `mean_reward` (the lower index on a tie); `None` only
    /// when no option is live.
    pub best_option: Option<usize>,
}

impl OptionsReport {
    /// The live options, best `mean_reward` first (the lower index on a tie).
    #[must_use]
    pub fn ranking(&self) -> Vec<usize> {
        let mut live: Vec<&OptionReport> = self.options.iter().filter(|o| o.live).collect();
        live.sort_by(|a, b| {
            b.mean_reward
                .total_cmp(&a.mean_reward)
                .then(a.option.cmp(&b.option))
        });
        live.iter().map(|o| o.option).collect()
    }
}

/// Refuses a policy that cannot act on `task`: actions of another size than the task's, or
/// option or gating features of another context size than the task's policy context
/// ([`Task::policy_context`]).
///
/// # Errors
/// [`Error::ShapeMismatch`] naming both sizes.
pub fn check_policy_fits<T: Task>(task: &T, policy: &MixedOptions) -> Result<()> {
    if policy.action_dim() != task.action_dim() {
        return Err(Error::ShapeMismatch {
            what: "policy actions",
            expected: format!(
                "{} entries per action (the {} task's action size)",
                task.action_dim(),
                task.name()
            ),
            found: format!("{} entries per action", policy.action_dim()),
        });
    }
    // Any context shows the size of the policy's view; this draw touches no other stream.
    let x = task.policy_context(&task.sample_context(&mut ChaCha8Rng::seed_from_u64(0)));
    let option_features = policy.option_features().dim(x.len());
    let gating_features = policy.gating_features().dim(x.len());
    let found_option = policy.options()[0].feature_dim();
    let found_gating = policy.gating().parameters().ncols();
    if option_features != found_option || gating_features != found_gating {
        return Err(Error::ShapeMismatch {
            what: "policy context features",
            expected: format!(
                "{option_features} option features ({:?}) and {gating_features} gating features \
                 ({:?}) of the {} task's {}-value policy context",
                policy.option_features(),
                policy.gating_features(),
                task.name(),
                x.len()
            ),
            found: format!("{found_option} option features and {found_gating} gating features"),
        });
    }
    Ok(())
}

/// The contexts of an evaluation: as the task draws them and as the policy sees them.
pub(super) struct EvalContexts {
    pub(super) raw: Vec<DVector<f64>>,
    pub(super) policy_view: Vec<DVector<f64>>,
}

impl EvalContexts {
    /// M contexts from the seed's context stream.
    pub(super) fn draw<T: Task>(task: &T, config: &EvalConfig) -> Result<Self> {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(EVAL_STREAM_BASE);
        let mut raw = Vec::with_capacity(config.episodes);
        let mut policy_view: Vec<DVector<f64>> = Vec::with_capacity(config.episodes);
        for _ in 0..config.episodes {
            let s = task.sample_context(&mut rng);
            let x = task.policy_context(&s);
            check_policy_context_len(task, policy_view.first(), &x)?;
            raw.push(s);
            policy_view.push(x);
        }
        Ok(Self { raw, policy_view })
    }

    /// Option o's mean action at every context.
    pub(super) fn mean_actions(&self, policy: &MixedOptions, o: usize) -> Vec<DVector<f64>> {
        let option = &policy.options()[o];
        let features = policy.option_features();
        self.policy_view
            .iter()
            .map(|x| option.mean(&features.of(x.as_slice())))
            .collect()
    }

    /// One action drawn from option o at every context, from option o's stream of `seed`.
    fn sampled_actions(&self, policy: &MixedOptions, o: usize, seed: u64) -> Vec<DVector<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(EVAL_STREAM_BASE + 1 + o as u64);
        let option = &policy.options()[o];
        let features = policy.option_features();
        self.policy_view
            .iter()
            .map(|x| option.sample(&features.of(x.as_slice()), &mut rng))
            .collect()
    }
}

/// The statistics of one pass's episodes.
///
/// # Errors
/// [`Error::NonFiniteReward`] for an episode whose reward is not finite (its index in the pass).
pub(super) fn pass_stats<T: Task>(task: &T, episodes: &[Evaluation]) -> Result<PassStats> {
    if let Some((index, e)) = episodes
        .iter()
        .enumerate()
        .find(|(_, e)| !e.reward.is_finite())
    {
        return Err(Error::NonFiniteReward {
            index,
            value: e.reward,
        });
    }
    let n = episodes.len() as f64;
    let mean = episodes.iter().map(|e| e.reward).sum::<f64>() / n;
    let variance = episodes
        .iter()
        .map(|e| (e.reward - mean).powi(2))
        .sum::<f64>()
        / (n - 1.0).max(1.0);
    let successes: Option<Vec<bool>> = episodes.iter().map(|e| task.success(e)).collect();
    let success_rate = successes.map(|s| s.iter().filter(|s| **s).count() as f64 / n);
    let mut terms: Vec<TermMean> = Vec::new();
    for e in episodes {
        for t in &e.terms {
            match terms.iter_mut().find(|m| m.name == t.name) {
                Some(m) => m.value += t.value,
                None => terms.push(TermMean {
                    name: t.name.to_string(),
                    value: t.value,
                }),
            }
        }
    }
    terms.iter_mut().for_each(|t| t.value /= n);
    Ok(PassStats {
        mean_reward: mean,
        std_reward: variance.sqrt(),
        success_rate,
        terms: TermMeans(terms),
    })
}

/// Option o's mean-action episodes at `contexts`.
pub(super) fn mean_action_pass<T: Task>(
    task: &T,
    policy: &MixedOptions,
    o: usize,
    contexts: &EvalContexts,
    pool: &WorkerPool<T::Worker>,
) -> Result<PassStats> {
    let actions = contexts.mean_actions(policy, o);
    let episodes = evaluate_on_pool(task, &contexts.raw, &actions, pool, |e| e)?;
    pass_stats(task, &episodes)
}

/// Evaluates every option of `policy` on `task`: M episodes of its mean action and M episodes
/// of actions sampled from it, at the same M sampled contexts for every option.
///
/// `mean_reward`, `std_reward`, `success_rate` and `terms` are those of the mean-action
/// episodes, what a robot that deploys the option executes; the `sampled_` ones include the
/// option's exploration noise, as in training. The best option is the live option with the
/// highest `mean_reward`.
///
/// # Errors
/// A bad `config` ([`EvalConfig::validate`]), a policy that does not fit the task
/// ([`check_policy_fits`]), an episode that fails or whose reward is not finite.
pub fn evaluate_options<T: Task>(
    task: &T,
    policy: &MixedOptions,
    config: &EvalConfig,
) -> Result<OptionsReport> {
    config.validate()?;
    check_policy_fits(task, policy)?;
    let contexts = EvalContexts::draw(task, config)?;
    let (probabilities, live) =
        option_liveness(policy, contexts.policy_view.iter().map(|x| x.as_slice()));
    let pool = WorkerPool::new(rayon::current_num_threads());
    let mut options = Vec::with_capacity(policy.len());
    for o in 0..policy.len() {
        let deployed = mean_action_pass(task, policy, o, &contexts, &pool)?;
        let actions = contexts.sampled_actions(policy, o, config.seed);
        let episodes = evaluate_on_pool(task, &contexts.raw, &actions, &pool, |e| e)?;
        let sampled = pass_stats(task, &episodes)?;
        options.push(OptionReport {
            option: o,
            live: live[o],
            gating_probability: probabilities[o],
            mean_reward: deployed.mean_reward,
            std_reward: deployed.std_reward,
            success_rate: deployed.success_rate,
            terms: deployed.terms,
            sampled_mean_reward: sampled.mean_reward,
            sampled_std_reward: sampled.std_reward,
            sampled_success_rate: sampled.success_rate,
            sampled_terms: sampled.terms,
        });
    }
    let mut report = OptionsReport {
        task: task.name().to_string(),
        episodes: config.episodes,
        seed: config.seed,
        options,
        best_option: None,
    };
    report.best_option = report.ranking().first().copied();
    Ok(report)
}
