//! A batch of samples, and the quantities every learner derives from it once.

use nalgebra::DMatrix;
use rayon::prelude::*;

use crate::math::{log_sum_exp, mean_std};
use crate::policy::MixedOptions;
use crate::{Error, Result};

/// N samples (s, o, a, R) drawn from the policy before the update. Reused samples of the
/// previous iteration enter unweighted (thesis §5.1): the learner treats the batch as drawn from
/// the current policy q.
#[derive(Debug, Clone, Default)]
pub struct Batch {
    /// N × dim(s).
    pub contexts: DMatrix<f64>,
    /// N × dim(a).
    pub actions: DMatrix<f64>,
    /// N rewards.
    pub rewards: Vec<f64>,
    /// The option that generated each sample.
    pub options: Vec<usize>,
    /// N × d_b: each sample's behaviour descriptor ([`crate::task::Evaluation::behaviour`]),
    /// when the task gives one; `None` (the default) otherwise. Only LHiREPS-plus reads it
    /// (docs/lhireps-plus.md); every other learner ignores it.
    pub behaviours: Option<DMatrix<f64>>,
}

impl Batch {
    /// Number of samples.
    #[must_use]
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// Whether the batch holds no sample.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// Context of sample `i` as a slice-friendly vector.
    #[must_use]
    pub fn context(&self, i: usize) -> Vec<f64> {
        self.contexts.row(i).iter().copied().collect()
    }

    /// Checks shapes and that every reward is finite.
    pub fn validate(&self, policy: &MixedOptions) -> Result<()> {
        let n = self.len();
        if n < 2 {
            return Err(Error::invalid(
                "batch size",
                n,
                "a batch needs at least 2 samples",
            ));
        }
        if self.contexts.nrows() != n || self.actions.nrows() != n || self.options.len() != n {
            return Err(Error::ShapeMismatch {
                what: "batch",
                expected: format!("{n} rows everywhere"),
                found: format!(
                    "contexts {}, actions {}, options {}",
                    self.contexts.nrows(),
                    self.actions.nrows(),
                    self.options.len()
                ),
            });
        }
        if self.actions.ncols() != policy.action_dim() {
            return Err(Error::ShapeMismatch {
                what: "batch actions",
                expected: format!(
                    "{} columns (the policy's action dimension)",
                    policy.action_dim()
                ),
                found: format!("{}", self.actions.ncols()),
            });
        }
        let width = self.contexts.ncols();
        let option_features = policy.option_features().dim(width);
        if let Some(o) = policy
            .options()
            .first()
            .filter(|o| o.feature_dim() != option_features)
        {
            return Err(Error::ShapeMismatch {
                what: "batch contexts",
                expected: format!(
                    "a context width for which the options' features ({:?}) have {} entries",
                    policy.option_features(),
                    o.feature_dim()
                ),
                found: format!("{width} columns, which give {option_features}"),
            });
        }
        let gating_features = policy.gating_features().dim(width);
        if gating_features != policy.gating().parameters().ncols() {
            return Err(Error::ShapeMismatch {
                what: "batch contexts",
                expected: format!(
                    "a context width for which the gating's features ({:?}) have {} entries",
                    policy.gating_features(),
                    policy.gating().parameters().ncols()
                ),
                found: format!("{width} columns, which give {gating_features}"),
            });
        }
        let k = policy.len();
        if let Some((index, &option)) = self.options.iter().enumerate().find(|(_, o)| **o >= k) {
            return Err(Error::ShapeMismatch {
                what: "batch options",
                expected: format!("option indices below K = {k}"),
                found: format!("option {option} at sample {index}"),
            });
        }
        if let Some((index, &value)) = self
            .rewards
            .iter()
            .enumerate()
            .find(|(_, r)| !r.is_finite())
        {
            return Err(Error::NonFiniteReward { index, value });
        }
        if !crate::math::simd::all_finite(self.contexts.as_slice())
            || !crate::math::simd::all_finite(self.actions.as_slice())
        {
            return Err(Error::NonFinite {
                what: "batch contexts or actions",
            });
        }
        if let Some(b) = &self.behaviours {
            if b.nrows() != n || b.ncols() == 0 {
                return Err(Error::ShapeMismatch {
                    what: "batch behaviours",
                    expected: format!("{n} rows (one per sample) of at least one value"),
                    found: format!("{} × {}", b.nrows(), b.ncols()),
                });
            }
            if !crate::math::simd::all_finite(b.as_slice()) {
                return Err(Error::NonFinite {
                    what: "batch behaviours",
                });
            }
        }
        Ok(())
    }
}

/// What the learners compute from a batch and the old policy before any dual.
#[derive(Debug, Clone)]
pub struct PreparedBatch {
    /// N.
    pub n: usize,
    /// K.
    pub k: usize,
    /// Rewards standardised to mean 0 and standard deviation 1 (all 0 when they are equal).
    /// REPS-family weights are invariant to this affine map, and it makes η's scale and its
    /// bounds meaningful for rewards of any size.
    pub rewards: Vec<f64>,
    /// The standard deviation the rewards were divided by (0 when they were all equal).
    pub reward_scale: f64,
    /// φ₁(sᵢ), N × d₁.
    pub option_features: DMatrix<f64>,
    /// φ₂(sᵢ), N × d₂ (with the bias when φ₂ has one).
    pub gating_features: DMatrix<f64>,
    /// The baseline features: φ₂ without its constant, N × d_b. The constant is dropped because
    /// the normalisation constraint already fixes it (its multiplier would be free).
    pub baseline_features: DMatrix<f64>,
    /// log q(o|sᵢ), N × K.
    pub log_gating: DMatrix<f64>,
    /// log q(o|sᵢ,aᵢ), N × K.
    pub log_responsibilities: DMatrix<f64>,
    /// q(o|sᵢ,aᵢ), N × K.
    pub responsibilities: DMatrix<f64>,
    /// The observed expected entropy of q(o|s,a) over the batch (the default κ).
    pub observed_entropy: f64,
    /// log q(o) = log mean_i q(o|sᵢ,aᵢ) per option.
    log_priors: Vec<f64>,
}

impl PreparedBatch {
    /// Validates the batch and derives everything from it.
    pub fn new(policy: &MixedOptions, batch: &Batch) -> Result<Self> {
        batch.validate(policy)?;
        let n = batch.len();
        let k = policy.len();
        let (mean, std) = mean_std(&batch.rewards);
        let equal = std.is_nan() || std <= 1e-14 * mean.abs().max(f64::MIN_POSITIVE);
        let rewards = if equal {
            vec![0.0; n]
        } else {
            let scale = 1.0 / std;
            batch.rewards.iter().map(|r| (r - mean) * scale).collect()
        };
        let option_features = policy.option_features().batch(&batch.contexts);
        let gating_features = policy.gating_features().batch(&batch.contexts);
        let d2 = gating_features.ncols();
        let bias = usize::from(policy.gating_features().has_bias());
        let log_gating = policy.gating().log_probabilities_batch(&gating_features);
        // log q(o|s,a) ∝ log q(o|s) + log q(a|s,o), normalised per sample in log space, and
        // log q(o) = log mean_i q(o|sᵢ,aᵢ). With one option q(o|s,a) = q(o) = 1 whatever the
        // densities, so none of them is computed.
        let (log_responsibilities, responsibilities, log_priors) = if k > 1 {
            let mut log_responsibilities = log_gating.clone();
            // One task per option: each density is independent of the others.
            let densities: Vec<Vec<f64>> = policy
                .options()
                .par_iter()
                .map(|option| option.log_densities(&option_features, &batch.actions))
                .collect();
            for (o, dens) in densities.into_iter().enumerate() {
                for (v, d) in log_responsibilities.as_mut_slice()[o * n..(o + 1) * n]
                    .iter_mut()
                    .zip(dens)
                {
                    *v += d;
                }
            }
            crate::math::log_normalise_rows(
                &mut log_responsibilities,
                crate::policy::LOG_PROBABILITY_FLOOR,
            );
            let mut responsibilities = log_responsibilities.clone();
            crate::math::simd::dispatch(
                #[inline(always)]
                || crate::math::exp_in_place(responsibilities.as_mut_slice()),
            );
            let log_priors = log_responsibilities
                .column_iter()
                .map(|c| log_sum_exp(c.as_slice()) - (n as f64).ln())
                .collect();
            (log_responsibilities, responsibilities, log_priors)
        } else {
            (
                DMatrix::zeros(n, 1),
                DMatrix::from_element(n, 1, 1.0),
                vec![0.0],
            )
        };
        let observed_entropy =
            -crate::math::simd::dot(responsibilities.as_slice(), log_responsibilities.as_slice())
                / n as f64;
        let baseline_features =
            DMatrix::from_column_slice(n, d2 - bias, &gating_features.as_slice()[bias * n..d2 * n]);
        Ok(Self {
            n,
            k,
            rewards,
            reward_scale: if equal { 0.0 } else { std },
            option_features,
            gating_features,
            baseline_features,
            log_gating,
            log_responsibilities,
            responsibilities,
            observed_entropy,
            log_priors,
        })
    }

    /// Whether every reward of the batch was equal (then every learner keeps the old distribution).
    #[must_use]
    pub fn rewards_equal(&self) -> bool {
        self.reward_scale == 0.0
    }

    /// log q(o) = log mean_i q(o|sᵢ,aᵢ): the option's prior under the sampling distribution.
    #[must_use]
    pub fn log_prior(&self, option: usize) -> f64 {
        self.log_priors[option]
    }

    /// Samples with q(o|s,a) > 1e-10 (the thesis's "effective samples", figs 5.16/5.17).
    #[must_use]
    pub fn effective_samples(&self, option: usize) -> usize {
        self.responsibilities
            .column(option)
            .iter()
            .filter(|q| **q > 1e-10)
            .count()
    }

    /// Mean of the baseline features weighted by `weights` (normalised inside).
    #[must_use]
    pub fn weighted_baseline_mean(&self, weights: &[f64]) -> Vec<f64> {
        let total = crate::math::simd::sum(weights);
        (0..self.baseline_features.ncols())
            .map(|c| {
                crate::math::simd::dot(self.baseline_features.column(c).as_slice(), weights) / total
            })
            .collect()
    }
}
