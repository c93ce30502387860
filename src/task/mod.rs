//! Tasks: what turns a context and an action into a reward.
//!
//! A task never sees the learner. The run loop asks it for contexts, hands it actions and
//! collects [`Evaluation`]s.

use nalgebra::DVector;
use rand::Rng;

use crate::policy::MixedOptions;
use crate::Result;

pub mod gaussian;
pub use gaussian::{GaussianTask, GaussianTaskConfig};
pub mod reach;
pub use reach::{ReachTask, ReachTaskConfig, ReachWorker, Rollout, ViaPoint};

/// One named part of a reward (e.g. `via_point_reward_50`), so that results can report them apart.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct RewardTerm {
    /// What the term measures.
    pub name: &'static str,
    /// Its contribution to the reward (already signed: costs are negative).
    pub value: f64,
}

/// The outcome of one episode.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Evaluation {
    /// The scalar return the learners maximise: the sum of `terms`.
    pub reward: f64,
    /// The reward's parts, with names.
    pub terms: Vec<RewardTerm>,
    /// What the episode did, as numbers a learner may compare between samples (the reaching
    /// task: the tip at each via-point step), or `None` (the default) when the task gives no
    /// such descriptor. A task gives one for every episode or for none, always of one length.
    /// The run loop carries it into [`crate::learner::Batch::behaviours`]; the task never learns
    /// what a learner does with it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub behaviour: Option<Vec<f64>>,
}

impl Evaluation {
    /// An evaluation whose reward is the sum of its terms, without a behaviour descriptor.
    #[must_use]
    pub fn from_terms(terms: Vec<RewardTerm>) -> Self {
        let reward = terms.iter().map(|t| t.value).sum();
        Self {
            reward,
            terms,
            behaviour: None,
        }
    }

    /// The same evaluation with the behaviour descriptor `behaviour`.
    #[must_use]
    pub fn with_behaviour(mut self, behaviour: Vec<f64>) -> Self {
        self.behaviour = Some(behaviour);
        self
    }
}

/// An episodic contextual task: a context s ~ μ(s), an action a, a reward R(s, a).
pub trait Task: Sync {
    /// Per-thread mutable state (a simulator, buffers). `()` for pure tasks.
    type Worker: Send;

    /// Short name used in results (`"gaussian"`, `"reach"`).
    fn name(&self) -> &'static str;
    /// Dimension of the context s.
    fn context_dim(&self) -> usize;
    /// Dimension of the action a.
    fn action_dim(&self) -> usize;
    /// A fresh worker for one thread.
    fn worker(&self) -> Result<Self::Worker>;
    /// Draws a context from the task's context distribution.
    fn sample_context<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64>;
    /// Runs one episode.
    fn evaluate(
        &self,
        worker: &mut Self::Worker,
        context: &DVector<f64>,
        action: &DVector<f64>,
    ) -> Result<Evaluation>;

    /// Runs the episodes `(contexts[i], actions[i])`: one result each, in order, the same as
    /// [`Task::evaluate`] on each in turn (which is the default). A task that simulates many
    /// episodes at once overrides it (the reaching task, on an [`crate::robot::ArmBatch`]); the
    /// run loop and [`crate::experiment::evaluate_options`] call it on each worker's share.
    fn evaluate_batch(
        &self,
        worker: &mut Self::Worker,
        contexts: &[DVector<f64>],
        actions: &[DVector<f64>],
    ) -> Vec<Result<Evaluation>> {
        contexts
            .iter()
            .zip(actions)
            .map(|(s, a)| self.evaluate(worker, s, a))
            .collect()
    }

    /// What the policy sees of a context: its own features of it. Default: the context itself.
    ///
    /// The run loop draws a context s, gives the policy `policy_context(s)` to sample an action
    /// from (and the learner the same values as the batch's contexts), and evaluates the
    /// episode on s. So a task can give a policy with, say, [`crate::policy::Features::Linear`]
    /// features of its own (radial basis functions, |s|, a normalisation) while the policy
    /// stays serialisable: `policy.json` holds the policy of these values, and whoever uses it
    /// applies the task's `policy_context` first. [`Task::initial_policy`] must build the
    /// policy for the dimension of these values; every call must return the same dimension.
    fn policy_context(&self, context: &DVector<f64>) -> DVector<f64> {
        context.clone()
    }

    /// The policy learning starts from (the task's initial options, docs/defaults.md).
    fn initial_policy<R: Rng + ?Sized>(&self, options: usize, rng: &mut R) -> Result<MixedOptions>;

    /// Whether an episode achieved what the task asks, for tasks that define it (the reaching
    /// task: every via-point within [`reach::SUCCESS_DISTANCE`]); `None` when the task has no
    /// such notion or cannot tell from `evaluation`. Default: `None`. Evaluations report the
    /// share of successful episodes ([`crate::experiment::evaluate_options`]).
    fn success(&self, _evaluation: &Evaluation) -> Option<bool> {
        None
    }

    /// Divides rewards for reporting (the task's maximum reward), when the task knows it.
    fn reward_normaliser(&self) -> Option<f64> {
        None
    }

    /// Cheap per-iteration metrics of a policy; `live[o]` says whether option o has non-zero
    /// probability. Default: none.
    ///
    /// Each metric is a column of `metrics.csv`, after the run loop's own, in this order; the
    /// names must be the same every iteration and differ from the loop's columns
    /// ([`crate::experiment::LOOP_COLUMNS`]). The same metrics of the trained policy are also
    /// final metrics (`summary.json`).
    fn policy_metrics(&self, _policy: &MixedOptions, _live: &[bool]) -> Vec<Metric> {
        Vec::new()
    }

    /// Metrics computed once on the trained policy (may run episodes). Default: none.
    fn final_metrics(
        &self,
        _worker: &mut Self::Worker,
        _policy: &MixedOptions,
        _live: &[bool],
        _rng: &mut dyn rand::Rng,
    ) -> Result<Vec<Metric>> {
        Ok(Vec::new())
    }
}

/// A named scalar a task computes about a policy (diversity, reward on an altered task …).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Metric {
    /// Column name in results.
    pub name: std::borrow::Cow<'static, str>,
    /// Value (NaN is written as `null` in JSON and read back as NaN).
    #[serde(serialize_with = "nan_as_null", deserialize_with = "null_as_nan")]
    pub value: f64,
    /// What kind of number it is: a quantity (averaged over trials in `summary.json`) or an
    /// index (listed per trial, never averaged).
    #[serde(default, skip_serializing_if = "MetricKind::is_quantity")]
    pub kind: MetricKind,
}

/// Whether a [`Metric`] may be averaged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MetricKind {
    /// A quantity: a mean and a standard deviation over trials mean something.
    #[default]
    Quantity,
    /// An index such as an option number: the mean of option 1 and option 2 is no option.
    Index,
}

impl MetricKind {
    fn is_quantity(&self) -> bool {
        *self == Self::Quantity
    }
}

impl Metric {
    /// A quantity.
    #[must_use]
    pub fn new(name: impl Into<std::borrow::Cow<'static, str>>, value: f64) -> Self {
        Self {
            name: name.into(),
            value,
            kind: MetricKind::Quantity,
        }
    }

    /// An index (e.g. the best option's number).
    #[must_use]
    pub fn index(name: impl Into<std::borrow::Cow<'static, str>>, index: usize) -> Self {
        Self {
            name: name.into(),
            value: index as f64,
            kind: MetricKind::Index,
        }
    }
}

fn nan_as_null<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else {
        s.serialize_none()
    }
}

fn null_as_nan<'de, D: serde::Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    let v: Option<f64> = serde::Deserialize::deserialize(d)?;
    Ok(v.unwrap_or(f64::NAN))
}
