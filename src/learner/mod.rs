//! Learners: episodic contextual REPS, HiREPS and LHiREPS (EM and non-EM).
//!
//! Each learner is a pure update `fit(old policy, batch) -> new policy` with a report of what
//! the duals did; hyperparameters are validated by [`Algorithm::validate`], against the run's
//! shape by [`Learner::check`], and again by each learner's `update`, so that an invalid
//! configuration never reaches a dual.

mod batch;
mod gating_step;
mod hireps;
mod independent;
mod lhireps;
mod non_em;
mod option_step;
mod plus;
mod plus_behaviour;
mod plus_config;
mod plus_rule;
mod reps;
mod solve;

pub use batch::{Batch, PreparedBatch};
pub use gating_step::{gating_update, GatingDual, GatingProblem, GatingReport};
pub use hireps::{HiReps, HiRepsConfig, HiRepsWeights};
pub use independent::IndependentReps;
pub use lhireps::{LHiReps, LHiRepsConfig, LHiRepsVariant, ZetaStep};
pub use option_step::OptionReport;
pub use plus::LHiRepsPlus;
pub use plus_config::LHiRepsPlusConfig;
pub use reps::{Reps, RepsConfig};

use serde::{Deserialize, Serialize};

use crate::policy::{LinearGaussian, MixedOptions};
use crate::Result;

/// How a refitted option's covariance is regularised (our choice, docs/defaults.md: symmetrised, floored,
/// regularised so that its Cholesky factor always exists).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitConfig {
    /// Pseudo-samples of the old covariance mixed into the ML estimate. Default 0: the published
    /// pure weighted-ML update.
    pub covariance_prior_weight: f64,
    /// Added to the covariance's diagonal (raised automatically until Cholesky succeeds).
    /// Default 1e-12.
    pub covariance_floor: f64,
}

impl Default for FitConfig {
    fn default() -> Self {
        Self {
            covariance_prior_weight: 0.0,
            covariance_floor: 1e-12,
        }
    }
}

impl FitConfig {
    fn validate(&self) -> Result<()> {
        check_non_negative("covariance_prior_weight", self.covariance_prior_weight)?;
        check_non_negative("covariance_floor", self.covariance_floor)
    }
}

/// A policy update and what it did.
#[derive(Debug, Clone)]
pub struct Update {
    /// The new policy.
    pub policy: MixedOptions,
    /// Diagnostics.
    pub report: UpdateReport,
}

/// What an update did: multipliers, realised KLs, dead options.
#[derive(Debug, Clone, Default, Serialize)]
pub struct UpdateReport {
    /// KL realised by the sample weights (mean over live options for LHiREPS).
    pub kl_weights: f64,
    /// E_s KL(π_new(o, a|s) ‖ π_old(o, a|s)) over the batch's contexts, from the parametric policies.
    pub kl_policy: f64,
    /// The κ used (entropy bound on the responsibilities); NaN for REPS.
    pub kappa: f64,
    /// One report per option (REPS: the single option).
    pub options: Vec<OptionReport>,
    /// The gating step (LHiREPS only).
    pub gating: Option<GatingReport>,
    /// Options whose weights vanished and that kept their parameters.
    pub dead_options: usize,
    /// Multipliers that ended at a bound, by name (`eta[3]`, `xi[0]`, `beta`…).
    pub at_bound: Vec<String>,
    /// Anything the user should know (a dual that needed κ raised, a gating kept unchanged…).
    pub warnings: Vec<String>,
}

/// What a run asks of a learner, for [`Learner::check`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub struct RunShape {
    /// Options K of the policy.
    pub options: usize,
    /// New samples per iteration: the size of the smallest batch an update sees (the first
    /// iteration's, before any samples are reused).
    pub samples: usize,
}

impl RunShape {
    /// A run of `options` options with `samples` new samples per iteration.
    #[must_use]
    pub fn new(options: usize, samples: usize) -> Self {
        Self { options, samples }
    }
}

/// A policy-search learner: anything the run loop can ask for an update.
///
/// To run your own learner through [`crate::experiment::run_experiment`] (results directory,
/// resume, progress), make it `Serialize + Deserialize` too: its settings are written to
/// `run.json` and compared on resume.
pub trait Learner: Send + Sync {
    /// Short name used in results (the `algo` column of `metrics.csv`, `summary.json`).
    fn name(&self) -> &'static str;
    /// Refuses settings that cannot work in a run of this shape (e.g. a KL bound no batch of
    /// `shape.samples` samples can meet), before any trial runs. Default: everything is fine.
    ///
    /// # Errors
    /// An [`crate::Error::InvalidParameter`] naming the setting.
    fn check(&self, _shape: &RunShape) -> Result<()> {
        Ok(())
    }
    /// One update from a batch drawn from `policy`.
    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update>;
    /// One update that may read and write what the learner keeps between the updates of one
    /// trial (`memory`: empty at the trial's first update). The run loop calls this one.
    /// Default: [`Learner::update`], the memory untouched (every learner of the thesis is a
    /// function of the old policy and the batch alone).
    fn update_with_memory(
        &self,
        policy: &MixedOptions,
        batch: &Batch,
        _memory: &mut LearnerMemory,
    ) -> Result<Update> {
        self.update(policy, batch)
    }
}

/// What a learner keeps from one update of a trial to the next ([`Learner::update_with_memory`]),
/// of a type only that learner knows. The run loop makes one empty memory per trial.
#[derive(Default)]
pub struct LearnerMemory(Option<Box<dyn std::any::Any + Send + Sync>>);

impl std::fmt::Debug for LearnerMemory {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(if self.0.is_some() {
            "LearnerMemory(..)"
        } else {
            "LearnerMemory(empty)"
        })
    }
}

impl LearnerMemory {
    /// The memory as a `T`, made by `make` when it is empty or holds another type.
    pub fn get_or_insert_with<T: std::any::Any + Send + Sync>(
        &mut self,
        make: impl FnOnce() -> T,
    ) -> &mut T {
        if !self.0.as_ref().is_some_and(|b| b.is::<T>()) {
            self.0 = Some(Box::new(make()));
        }
        self.0
            .as_mut()
            .and_then(|b| b.downcast_mut::<T>())
            .expect("the memory was just made a T")
    }

    /// Empties the memory.
    pub fn clear(&mut self) {
        self.0 = None;
    }
}

/// The learners, as a serialisable choice.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "algo", rename_all = "kebab-case")]
pub enum Algorithm {
    /// Episodic contextual REPS (one option).
    Reps(RepsConfig),
    /// HiREPS.
    Hireps(HiRepsConfig),
    /// LHiREPS, EM or non-EM.
    Lhireps(LHiRepsConfig),
    /// K independent REPS runs, one per option, sharing the episode budget ([`IndependentReps`]).
    RepsIndependent(RepsConfig),
    /// LHiREPS with a birth–death step that re-initialises redundant options ([`LHiRepsPlus`]).
    LhirepsPlus(LHiRepsPlusConfig),
}

impl Algorithm {
    /// Checks every hyperparameter once.
    pub fn validate(&self) -> Result<()> {
        match self {
            Self::Reps(c) => c.validate(),
            Self::Hireps(c) => c.validate(),
            Self::Lhireps(c) => c.validate(),
            Self::RepsIndependent(c) => c.validate(),
            Self::LhirepsPlus(c) => c.validate(),
        }
    }

    /// Every KL bound of the learner, by its configuration name.
    #[must_use]
    pub fn kl_bounds(&self) -> Vec<(&'static str, f64)> {
        match self {
            Self::Reps(c) | Self::RepsIndependent(c) => vec![("epsilon", c.epsilon)],
            Self::Hireps(c) => vec![("epsilon", c.epsilon)],
            Self::Lhireps(c) | Self::LhirepsPlus(LHiRepsPlusConfig { lhireps: c, .. }) => vec![
                ("option_epsilon", c.option_epsilon),
                ("gating_epsilon", c.gating_epsilon),
            ],
        }
    }

    /// The same learner with every KL bound set to `epsilon`.
    #[must_use]
    pub fn with_epsilon(self, epsilon: f64) -> Self {
        match self {
            Self::Reps(c) => Self::Reps(RepsConfig { epsilon, ..c }),
            Self::RepsIndependent(c) => Self::RepsIndependent(RepsConfig { epsilon, ..c }),
            Self::Hireps(c) => Self::Hireps(HiRepsConfig { epsilon, ..c }),
            Self::Lhireps(c) => Self::Lhireps(LHiRepsConfig {
                option_epsilon: epsilon,
                gating_epsilon: epsilon,
                ..c
            }),
            Self::LhirepsPlus(c) => Self::LhirepsPlus(LHiRepsPlusConfig {
                lhireps: LHiRepsConfig {
                    option_epsilon: epsilon,
                    gating_epsilon: epsilon,
                    ..c.lhireps
                },
                ..c
            }),
        }
    }

    /// The name used on the command line and in results (`reps`, `hireps`, `lhireps-em`, `lhireps`,
    /// `lhireps-exact`, `reps-independent`, `lhireps-plus`).
    #[must_use]
    pub fn label(&self) -> &'static str {
        match self {
            Self::Reps(_) => "reps",
            Self::Hireps(_) => "hireps",
            Self::Lhireps(c) => match c.variant {
                LHiRepsVariant::Em => "lhireps-em",
                LHiRepsVariant::NonEm => "lhireps",
                LHiRepsVariant::NonEmExact => "lhireps-exact",
            },
            Self::RepsIndependent(_) => "reps-independent",
            Self::LhirepsPlus(_) => "lhireps-plus",
        }
    }

    /// The learner with its default hyperparameters (docs/defaults.md) for a command-line name.
    pub fn from_label(label: &str) -> Result<Self> {
        Ok(match label {
            "reps" => Self::Reps(RepsConfig::default()),
            "hireps" => Self::Hireps(HiRepsConfig::default()),
            "lhireps-em" => Self::Lhireps(LHiRepsConfig {
                variant: LHiRepsVariant::Em,
                ..LHiRepsConfig::default()
            }),
            "lhireps" => Self::Lhireps(LHiRepsConfig::default()),
            "lhireps-exact" => Self::Lhireps(LHiRepsConfig {
                variant: LHiRepsVariant::NonEmExact,
                ..LHiRepsConfig::default()
            }),
            "reps-independent" => Self::RepsIndependent(RepsConfig::default()),
            "lhireps-plus" => Self::LhirepsPlus(LHiRepsPlusConfig::default()),
            other => {
                return Err(crate::Error::invalid(
                    "algo",
                    other,
                    "one of reps, hireps, lhireps-em, lhireps, lhireps-exact, reps-independent, \
                     lhireps-plus",
                ))
            }
        })
    }
}

impl Learner for Algorithm {
    fn name(&self) -> &'static str {
        self.label()
    }

    /// The hyperparameters ([`Algorithm::validate`]); REPS learns one option; every KL bound
    /// below log N on the smallest batch (weights on N samples are at most log N away, in KL,
    /// from the uniform ones); LHiREPS's α below log K (the gating's largest entropy).
    fn check(&self, shape: &RunShape) -> Result<()> {
        self.validate()?;
        if let Self::RepsIndependent(c) = self {
            return IndependentReps::new(*c).check(shape);
        }
        if matches!(self, Self::Reps(_)) && shape.options != 1 {
            return Err(crate::Error::invalid(
                "options",
                shape.options,
                "REPS learns exactly one option",
            ));
        }
        let limit = (shape.samples as f64).ln();
        for (name, epsilon) in self.kl_bounds() {
            if epsilon >= limit {
                return Err(crate::Error::invalid(
                    name,
                    epsilon,
                    format!(
                        "a KL bound must be below log N = {limit:.4} for N = {} samples",
                        shape.samples
                    ),
                ));
            }
        }
        if let Self::Lhireps(c) | Self::LhirepsPlus(LHiRepsPlusConfig { lhireps: c, .. }) = self {
            let alpha = c.alpha_for(shape.options);
            let log_k = (shape.options as f64).ln();
            if shape.options > 1 && alpha >= log_k {
                return Err(crate::Error::invalid(
                    "alpha",
                    alpha,
                    format!("must be below log K = {log_k:.4}"),
                ));
            }
        }
        Ok(())
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        match self {
            Self::Reps(c) => Reps::new(*c).update(policy, batch),
            Self::Hireps(c) => HiReps::new(*c).update(policy, batch),
            Self::Lhireps(c) => LHiReps::new(*c).update(policy, batch),
            Self::RepsIndependent(c) => IndependentReps::new(*c).update(policy, batch),
            Self::LhirepsPlus(c) => LHiRepsPlus::new(*c).update(policy, batch),
        }
    }

    fn update_with_memory(
        &self,
        policy: &MixedOptions,
        batch: &Batch,
        memory: &mut LearnerMemory,
    ) -> Result<Update> {
        match self {
            Self::LhirepsPlus(c) => LHiRepsPlus::new(*c).update_with_memory(policy, batch, memory),
            other => other.update(policy, batch),
        }
    }
}

pub(crate) fn check_non_negative(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(crate::Error::invalid(name, value, "must be finite and ≥ 0"))
    }
}

pub(crate) fn check_positive(name: &'static str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(crate::Error::invalid(name, value, "must be finite and > 0"))
    }
}

/// Runs `f` on a thread of rayon's pool (at once when already on one), so that the parallel
/// sections inside it start there. Entered from outside the pool, each section hands all its
/// work to the pool and blocks until it is back (two thread wake-ups per section); entered
/// from a pool thread, a section starts its first half at once and leaves the rest to an idle
/// thread, or runs it itself when none takes it.
pub(crate) fn on_pool<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| f())
}

/// E_s KL(new(o, a|s) ‖ old(o, a|s)) = E_s [KL(π_new(o|s) ‖ π_old(o|s)) + Σ_o π_new(o|s) KL(π_new(a|s,o) ‖ π_old(a|s,o))].
#[must_use]
pub fn policy_kl(new: &MixedOptions, old: &MixedOptions, prepared: &PreparedBatch) -> f64 {
    use rayon::prelude::*;
    let option_kl = |(n, old): (&LinearGaussian, &LinearGaussian)| {
        n.kl_terms(old).at_batch(&prepared.option_features)
    };
    let gating = || {
        let new_log = new
            .gating()
            .log_probabilities_batch(&prepared.gating_features);
        let mut probability = new_log.clone();
        crate::math::simd::dispatch(
            #[inline(always)]
            || crate::math::exp_in_place(probability.as_mut_slice()),
        );
        (new_log, probability)
    };
    // With several options and on the pool already (inside an update), the options' terms and
    // the gating's probabilities run on the pool's threads; from outside it a hand-off would
    // cost more than REPS's whole KL (measured: its update went from 0.09 to 0.17 ms). The sum
    // below runs in the same order either way.
    let (option_kl, (new_log, probability)): (Vec<Vec<f64>>, _) =
        if new.len() > 1 && rayon::current_thread_index().is_some() {
            rayon::join(
                || {
                    new.options()
                        .par_iter()
                        .zip(old.options())
                        .map(option_kl)
                        .collect()
                },
                gating,
            )
        } else {
            let terms = new.options().iter().zip(old.options()).map(option_kl);
            (terms.collect(), gating())
        };
    let mut total = 0.0;
    for (o, option_kl) in option_kl.iter().enumerate() {
        // A floored log-probability has p = 0, so the term vanishes without a special case.
        let rows = o * prepared.n..(o + 1) * prepared.n;
        for (((kl, p), log_new), log_old) in option_kl
            .iter()
            .zip(&probability.as_slice()[rows.clone()])
            .zip(&new_log.as_slice()[rows.clone()])
            .zip(&prepared.log_gating.as_slice()[rows])
        {
            total += p * (log_new - log_old + kl);
        }
    }
    total / prepared.n as f64
}

#[cfg(test)]
pub(crate) mod test_support {
    //! Shared fixtures for the learners' unit tests.
    use nalgebra::{DMatrix, DVector};
    use rand::{RngExt, SeedableRng};

    use super::{Batch, PreparedBatch};
    use crate::math::DualProblem;
    use crate::policy::{Features, LinearGaussian, MixedOptions, SoftmaxGating};

    /// A prepared batch of `n` samples from a random K-option policy on a 1-D context.
    pub(crate) fn prepared(k: usize, n: usize, seed: u64) -> PreparedBatch {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let options = (0..k)
            .map(|o| {
                let bias = DVector::from_vec(vec![o as f64 - 1.0, rng.random_range(-1.0..1.0)]);
                LinearGaussian::new(
                    bias,
                    DMatrix::from_element(2, 1, 0.3),
                    DMatrix::from_diagonal_element(2, 2, 0.7),
                )
                .unwrap()
            })
            .collect();
        let mut policy =
            MixedOptions::new(Features::Linear, Features::Quadratic, options, 1).unwrap();
        let mut gating = policy.gating().parameters().clone();
        for o in 0..k {
            gating[(o, 1)] = o as f64 - 1.0;
        }
        policy
            .set_gating(SoftmaxGating::from_parameters(gating).unwrap())
            .unwrap();
        let mut batch = Batch {
            contexts: DMatrix::zeros(n, 1),
            actions: DMatrix::zeros(n, 2),
            ..Batch::default()
        };
        for i in 0..n {
            let s: f64 = rng.random_range(-0.5..0.5);
            let (o, a) = policy.sample(&[s], &mut rng);
            batch.contexts[(i, 0)] = s;
            batch.actions.row_mut(i).copy_from(&a.transpose());
            batch.rewards.push(-(a[0] - s).powi(2) - a[1].powi(2));
            batch.options.push(o);
        }
        PreparedBatch::new(&policy, &batch).unwrap()
    }

    /// Central differences of the value against the gradient, and of the gradient against the Hessian.
    pub(crate) fn check_derivatives(problem: &DualProblem, x: &[f64]) {
        let eval = |x: &[f64]| problem.evaluate(x[0], &x[1..]).unwrap();
        let e = eval(x);
        let h = 1e-6;
        for i in 0..x.len() {
            let (mut xp, mut xm) = (x.to_vec(), x.to_vec());
            xp[i] += h;
            xm[i] -= h;
            let (fp, fm) = (eval(&xp), eval(&xm));
            let fd = (fp.value - fm.value) / (2.0 * h);
            let scale = e.gradient[i].abs().max(1.0);
            assert!(
                (fd - e.gradient[i]).abs() < 1e-6 * scale,
                "∂g/∂x{i}: fd {fd} vs {}",
                e.gradient[i]
            );
            for j in 0..x.len() {
                let fd = (fp.gradient[j] - fm.gradient[j]) / (2.0 * h);
                let scale = e.hessian[(i, j)].abs().max(1.0);
                assert!(
                    (fd - e.hessian[(i, j)]).abs() < 1e-5 * scale,
                    "∂²g/∂x{i}∂x{j}: fd {fd} vs {}",
                    e.hessian[(i, j)]
                );
            }
        }
    }
}
