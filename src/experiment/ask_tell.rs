//! The run loop's iteration as two calls, for callers that evaluate episodes themselves
//! (a Python script, a real robot, another simulator): [`AskTell::ask`] draws actions from the
//! policy, [`AskTell::tell`] takes their rewards and updates the policy (the convention of
//! pycma, nevergrad and pyribs; **higher reward is better** here, while pycma and nevergrad
//! minimise).
//!
//! It keeps what the run loop keeps between iterations: the policy, the random stream, and the
//! previous iteration's samples, which join the next batch when `reuse_previous` is set (thesis
//! §5.1: 500 new + 500 reused). [`AskTell::for_trial`] starts exactly where
//! [`super::run_trial`] starts, so asking with [`AskTell::ask_task`] and telling the task's
//! rewards gives the run loop's policies bit for bit (tested in `tests/ask_tell.rs`).

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::sampling::{iteration_batch, Samples};
use super::RunConfig;
use crate::learner::{Algorithm, Learner, LearnerMemory, RunShape, UpdateReport};
use crate::policy::{MixedOptions, Sampler};
use crate::task::Task;
use crate::{Error, Result};

/// What [`AskTell::ask`] drew: the policy's contexts, and an option and an action for each.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Asked {
    /// The contexts the policy saw (its own view of them, [`Task::policy_context`]).
    pub contexts: Vec<DVector<f64>>,
    /// One action per context.
    pub actions: Vec<DVector<f64>>,
    /// The option that drew each action.
    pub options: Vec<usize>,
}

/// A learner, its policy and its random stream, driven one batch at a time.
#[derive(Debug)]
pub struct AskTell<L = Algorithm> {
    learner: L,
    policy: MixedOptions,
    rng: ChaCha8Rng,
    reuse_previous: bool,
    strict: bool,
    previous: Option<Samples>,
    asked: Option<Asked>,
    updates: usize,
    /// What the learner keeps between updates (one memory per driver, as per trial in the run
    /// loop).
    memory: LearnerMemory,
    /// The size of the policy's contexts: given, or fixed by the first ask or tell.
    context_dim: Option<usize>,
}

impl<L: Learner> AskTell<L> {
    /// `learner` starting from `policy`, drawing from ChaCha8 stream 0 of `seed`. Reuses the
    /// previous batch (as the run loop does by default) and keeps the old policy when an
    /// update fails on its batch (see [`AskTell::with_strict`]).
    ///
    /// # Errors
    /// An invalid policy ([`MixedOptions::check`]).
    pub fn new(learner: L, policy: MixedOptions, seed: u64) -> Result<Self> {
        policy.check()?;
        Ok(Self {
            learner,
            policy,
            rng: ChaCha8Rng::seed_from_u64(seed),
            reuse_previous: true,
            strict: false,
            previous: None,
            asked: None,
            updates: 0,
            memory: LearnerMemory::default(),
            context_dim: None,
        })
    }

    /// Where [`super::run_trial`] starts trial `trial` of `config` on `task`: the same random
    /// stream and the task's initial policy drawn from it, with the run's `reuse_previous` and
    /// `strict`.
    ///
    /// # Errors
    /// An invalid `config` ([`RunConfig::validate`]) or a task that cannot build its policy.
    pub fn for_trial<T: Task>(task: &T, config: &RunConfig<L>, trial: usize) -> Result<Self>
    where
        L: Clone,
    {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(trial as u64);
        let policy = task.initial_policy(config.options, &mut rng)?;
        // Any context shows the size of the policy's view; this draw touches no other stream.
        let probe = task.policy_context(&task.sample_context(&mut ChaCha8Rng::seed_from_u64(0)));
        Ok(Self {
            learner: config.algorithm.clone(),
            policy,
            rng,
            reuse_previous: config.reuse_previous,
            strict: config.strict,
            previous: None,
            asked: None,
            updates: 0,
            memory: LearnerMemory::default(),
            context_dim: Some(probe.len()),
        })
    }

    /// Whether the previous `tell`'s samples join the next batch (default true).
    #[must_use]
    pub fn with_reuse_previous(mut self, reuse_previous: bool) -> Self {
        self.reuse_previous = reuse_previous;
        self
    }

    /// Whether an update that fails on its batch is an error (`true`) or keeps the old policy
    /// with a warning in the report (`false`, the default, as in the run loop).
    #[must_use]
    pub fn with_strict(mut self, strict: bool) -> Self {
        self.strict = strict;
        self
    }

    /// Every context must have `context_dim` values (without it, the first ask or tell fixes
    /// the size). A policy whose features ignore the context (the Gaussian Task's) would
    /// otherwise take contexts of any size.
    #[must_use]
    pub fn with_context_dim(mut self, context_dim: usize) -> Self {
        self.context_dim = Some(context_dim);
        self
    }

    /// Starts the stream again from stream `stream` of `seed` (e.g. trial t of a run).
    #[must_use]
    pub fn with_stream(mut self, seed: u64, stream: u64) -> Self {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
        self.rng.set_stream(stream);
        self
    }

    /// Continues from `rng` instead (e.g. the stream a caller drew the starting policy from,
    /// as [`AskTell::for_trial`] does with the task's initial policy).
    #[must_use]
    pub fn with_generator(mut self, rng: ChaCha8Rng) -> Self {
        self.rng = rng;
        self
    }

    /// The policy's contexts of the samples the last `tell` learned from (empty before it).
    #[must_use]
    pub fn last_contexts(&self) -> &[DVector<f64>] {
        self.previous.as_ref().map_or(&[], |p| &p.contexts)
    }

    /// The current policy.
    #[must_use]
    pub fn policy(&self) -> &MixedOptions {
        &self.policy
    }

    /// The learner.
    #[must_use]
    pub fn learner(&self) -> &L {
        &self.learner
    }

    /// How many updates `tell` has made.
    #[must_use]
    pub fn updates(&self) -> usize {
        self.updates
    }

    /// Whether the previous batch joins the next one.
    #[must_use]
    pub fn reuse_previous(&self) -> bool {
        self.reuse_previous
    }

    /// The last `ask`'s draws, until the next `tell`.
    #[must_use]
    pub fn asked(&self) -> Option<&Asked> {
        self.asked.as_ref()
    }

    /// Draws an option and an action for each of `contexts` (the policy's view of them; empty
    /// vectors for a policy without contexts).
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] when a context has another size than the policy's.
    pub fn ask(&mut self, contexts: &[DVector<f64>]) -> Result<&Asked> {
        for (i, x) in contexts.iter().enumerate() {
            self.check_context(i, x)?;
            if i == 0 {
                self.context_dim.get_or_insert(x.len());
            }
        }
        let mut asked = Asked {
            contexts: Vec::with_capacity(contexts.len()),
            actions: Vec::with_capacity(contexts.len()),
            options: Vec::with_capacity(contexts.len()),
        };
        let mut sampler = Sampler::new(&self.policy);
        for x in contexts {
            let (o, a) = sampler.sample(x.as_slice(), &mut self.rng);
            asked.contexts.push(x.clone());
            asked.actions.push(a);
            asked.options.push(o);
        }
        Ok(self.asked.insert(asked))
    }

    /// Draws `n` contexts from `task` and an action for each, from one stream in the run
    /// loop's order (context, then option and action, sample by sample). Returns the task's
    /// contexts, which are what [`Task::evaluate`] takes; the policy's view of them is in the
    /// returned [`Asked`].
    ///
    /// # Errors
    /// A task whose policy contexts change size, or that do not fit the policy.
    pub fn ask_task<T: Task>(&mut self, task: &T, n: usize) -> Result<(Vec<DVector<f64>>, &Asked)> {
        let drawn = super::sampling::draw_actions(task, &self.policy, n, &mut self.rng)?;
        for (i, x) in drawn.contexts.iter().enumerate() {
            self.check_context(i, x)?;
        }
        if let Some(x) = drawn.contexts.first() {
            self.context_dim.get_or_insert(x.len());
        }
        let asked = Asked {
            contexts: drawn.contexts,
            actions: drawn.actions,
            options: drawn.options,
        };
        Ok((drawn.raw, self.asked.insert(asked)))
    }

    /// Updates the policy from the rewards of the last `ask`'s actions, in order.
    ///
    /// # Errors
    /// No `ask` before, a reward count that differs from it, a non-finite reward, or (when
    /// strict) an update that fails. On an error nothing changes: the same `tell` may be
    /// repeated with corrected rewards.
    pub fn tell(&mut self, rewards: &[f64]) -> Result<UpdateReport> {
        self.tell_with(rewards, None)
    }

    /// [`AskTell::tell`] with each episode's behaviour descriptor
    /// ([`crate::task::Evaluation::behaviour`]), one per asked action in order, all of one
    /// non-zero length: what the run loop passes to the learner when the task describes its
    /// episodes. Only LHiREPS-plus reads them (docs/lhireps-plus.md); the other learners give
    /// [`AskTell::tell`]'s result. With [`AskTell::reuse_previous`], the batch carries
    /// descriptors only when the previous tell gave them too (as the run loop's batches always
    /// do).
    ///
    /// # Errors
    /// As [`AskTell::tell`], and [`Error::ShapeMismatch`] for another number of descriptors or
    /// descriptors of different or zero lengths (or of another length than the reused previous
    /// tell's), [`Error::InvalidParameter`] for a non-finite value. On an error nothing changes.
    pub fn tell_with_behaviours(
        &mut self,
        rewards: &[f64],
        behaviours: Vec<Vec<f64>>,
    ) -> Result<UpdateReport> {
        self.tell_with(rewards, Some(behaviours))
    }

    fn tell_with(
        &mut self,
        rewards: &[f64],
        behaviours: Option<Vec<Vec<f64>>>,
    ) -> Result<UpdateReport> {
        let Some(asked) = self.asked.take() else {
            return Err(Error::invalid(
                "tell",
                "before ask",
                "ask for samples before telling rewards",
            ));
        };
        if rewards.len() != asked.actions.len() {
            let error = Error::ShapeMismatch {
                what: "rewards",
                expected: format!("{} rewards, one per asked action", asked.actions.len()),
                found: format!("{} rewards", rewards.len()),
            };
            self.asked = Some(asked);
            return Err(error);
        }
        // The asked samples move into the update; a failed update hands them back, so that the
        // same tell may be repeated.
        let samples = Samples {
            contexts: asked.contexts,
            actions: asked.actions,
            options: asked.options,
            rewards: rewards.to_vec(),
            behaviours,
        };
        self.update_from(samples).map_err(|failed| {
            let (error, samples) = *failed;
            self.asked = Some(Asked {
                contexts: samples.contexts,
                actions: samples.actions,
                options: samples.options,
            });
            error
        })
    }

    /// Updates the policy from samples the caller made: the policy's contexts, the actions,
    /// the options that drew them and the rewards (e.g. the last ask's actions after the
    /// caller changed some of them). The learner treats them as drawn from the current policy.
    ///
    /// # Errors
    /// As [`AskTell::tell`], and [`Error::ShapeMismatch`] for rows of other sizes than the
    /// policy's or an option index it does not have.
    pub fn tell_samples(
        &mut self,
        contexts: Vec<DVector<f64>>,
        actions: Vec<DVector<f64>>,
        options: Vec<usize>,
        rewards: Vec<f64>,
    ) -> Result<UpdateReport> {
        self.tell_samples_with(contexts, actions, options, rewards, None)
    }

    /// [`AskTell::tell_samples`] with each sample's behaviour descriptor, as
    /// [`AskTell::tell_with_behaviours`] takes them.
    ///
    /// # Errors
    /// As [`AskTell::tell_samples`] and [`AskTell::tell_with_behaviours`].
    pub fn tell_samples_with_behaviours(
        &mut self,
        contexts: Vec<DVector<f64>>,
        actions: Vec<DVector<f64>>,
        options: Vec<usize>,
        rewards: Vec<f64>,
        behaviours: Vec<Vec<f64>>,
    ) -> Result<UpdateReport> {
        self.tell_samples_with(contexts, actions, options, rewards, Some(behaviours))
    }

    fn tell_samples_with(
        &mut self,
        contexts: Vec<DVector<f64>>,
        actions: Vec<DVector<f64>>,
        options: Vec<usize>,
        rewards: Vec<f64>,
        behaviours: Option<Vec<Vec<f64>>>,
    ) -> Result<UpdateReport> {
        self.update_from(Samples {
            contexts,
            actions,
            options,
            rewards,
            behaviours,
        })
        .map_err(|failed| failed.0)
    }

    fn check_context(&self, i: usize, x: &DVector<f64>) -> Result<()> {
        let first = self.context_dim.or_else(|| {
            self.asked
                .as_ref()
                .and_then(|a| a.contexts.first())
                .map(DVector::len)
        });
        if let Some(dim) = first.filter(|d| *d != x.len()) {
            return Err(Error::ShapeMismatch {
                what: "context",
                expected: format!("{dim} values per context"),
                found: format!("context {i} with {} values", x.len()),
            });
        }
        let expected = self.policy.options()[0].feature_dim();
        let found = self.policy.option_features().dim(x.len());
        if found == expected {
            return Ok(());
        }
        Err(Error::ShapeMismatch {
            what: "context",
            expected: format!(
                "a context the policy's {expected} option features ({:?}) are made from",
                self.policy.option_features()
            ),
            found: format!("context {i} with {} values", x.len()),
        })
    }

    fn check_samples(&self, samples: &Samples) -> Result<()> {
        let n = samples.rewards.len();
        let rows = |what: &'static str, len: usize| -> Result<()> {
            if len == n {
                return Ok(());
            }
            Err(Error::ShapeMismatch {
                what,
                expected: format!("{n} rows, one per reward"),
                found: format!("{len} rows"),
            })
        };
        rows("contexts", samples.contexts.len())?;
        rows("actions", samples.actions.len())?;
        rows("options", samples.options.len())?;
        for (i, x) in samples.contexts.iter().enumerate() {
            self.check_context(i, x)?;
        }
        let dim = self.policy.action_dim();
        if let Some((i, a)) = samples
            .actions
            .iter()
            .enumerate()
            .find(|(_, a)| a.len() != dim)
        {
            return Err(Error::ShapeMismatch {
                what: "action",
                expected: format!("{dim} entries (the policy's action size)"),
                found: format!("action {i} with {} entries", a.len()),
            });
        }
        if let Some((i, a)) = samples
            .actions
            .iter()
            .enumerate()
            .find(|(_, a)| a.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::invalid(
                "action",
                format!("{:?}", a.as_slice()),
                format!("action {i} is not finite"),
            ));
        }
        let k = self.policy.len();
        if let Some((i, o)) = samples.options.iter().enumerate().find(|(_, o)| **o >= k) {
            return Err(Error::ShapeMismatch {
                what: "option",
                expected: format!("an option index below {k}"),
                found: format!("option {o} for sample {i}"),
            });
        }
        if let Some(behaviours) = &samples.behaviours {
            check_behaviours(behaviours, n)?;
            // The reused samples' descriptors join the batch too: they must be alike.
            let reused = self.previous.as_ref().filter(|_| self.reuse_previous);
            let reused_width = reused
                .and_then(|p| p.behaviours.as_ref())
                .and_then(|b| b.first())
                .map(Vec::len);
            let width = behaviours.first().map(Vec::len);
            if let (Some(old), Some(new)) = (reused_width, width) {
                if old != new {
                    return Err(Error::ShapeMismatch {
                        what: "behaviours",
                        expected: format!(
                            "descriptors of {old} values, as the previous tell's (its samples \
                             join this batch)"
                        ),
                        found: format!("{new} values"),
                    });
                }
            }
        }
        if let Some((i, r)) = samples
            .rewards
            .iter()
            .enumerate()
            .find(|(_, r)| !r.is_finite())
        {
            return Err(Error::invalid(
                "reward",
                r,
                format!("reward {i} is not finite: every reward must be a finite number"),
            ));
        }
        Ok(())
    }

    /// The update from `fresh`; on an error, nothing changed and `fresh` comes back.
    fn update_from(
        &mut self,
        fresh: Samples,
    ) -> std::result::Result<UpdateReport, Box<(Error, Samples)>> {
        let checked = self.check_samples(&fresh).and_then(|()| {
            self.learner
                .check(&RunShape::new(self.policy.len(), fresh.rewards.len()))
        });
        if let Err(error) = checked {
            return Err(Box::new((error, fresh)));
        }
        if let Some(x) = fresh.contexts.first() {
            self.context_dim.get_or_insert(x.len());
        }
        let action_dim = self.policy.action_dim();
        let reused = self.previous.as_ref().filter(|_| self.reuse_previous);
        let batch = iteration_batch(reused, &fresh, action_dim);
        let update = match super::runner::update_or_keep_with(
            &self.learner,
            self.strict,
            &self.policy,
            &batch,
            &mut self.memory,
        ) {
            Ok(update) => update,
            Err(error) => return Err(Box::new((error, fresh))),
        };
        self.policy = update.policy;
        self.previous = Some(fresh);
        self.asked = None;
        self.updates += 1;
        Ok(update.report)
    }
}

/// One descriptor per reward, all of the first one's non-zero length, every value finite.
fn check_behaviours(behaviours: &[Vec<f64>], n: usize) -> Result<()> {
    if behaviours.len() != n {
        return Err(Error::ShapeMismatch {
            what: "behaviours",
            expected: format!("{n} behaviour descriptors, one per reward"),
            found: format!("{}", behaviours.len()),
        });
    }
    let width = behaviours.first().map_or(0, Vec::len);
    if let Some((i, b)) = behaviours
        .iter()
        .enumerate()
        .find(|(_, b)| b.len() != width || b.is_empty())
    {
        return Err(Error::ShapeMismatch {
            what: "behaviour",
            expected: format!("descriptors of one non-zero length ({width} values for the first)"),
            found: format!("descriptor {i} with {} values", b.len()),
        });
    }
    if let Some((i, b)) = behaviours
        .iter()
        .enumerate()
        .find(|(_, b)| b.iter().any(|v| !v.is_finite()))
    {
        return Err(Error::invalid(
            "behaviour",
            format!("{b:?}"),
            format!("behaviour descriptor {i} is not finite"),
        ));
    }
    Ok(())
}
