//! LHiREPS (thesis §4): per-option REPS-like steps with the responsibility-entropy bound, option
//! reward estimation R_so = θ_oᵀφ₂(s), and the gating step under a KL and an entropy bound.

use nalgebra::DMatrix;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::gating_step::{check_alpha, gating_update, GatingDual, GatingProblem, GatingReport};
use super::option_step::{option_step, OptionStep};
use super::reps::check_epsilon_feasible;
use super::{
    check_positive, policy_kl, Batch, FitConfig, Learner, PreparedBatch, Update, UpdateReport,
};
use crate::math::weighted_least_squares;
use crate::policy::{MixedOptions, SoftmaxGating};
use crate::{Error, Result};

/// The option step's treatment of the responsibilities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum LHiRepsVariant {
    /// Responsibilities fixed at the old policy's (EM, appendix A.4).
    Em,
    /// p̂ as a variable with the equality constraint and the ζ line search (§4.2). Default.
    NonEm,
    /// The non-EM step solved to its KKT point: REPS under the entropy bound on the new
    /// responsibilities, by alternating the EM-type solve with p̂ ← the new responsibilities
    /// until p̂ stops moving (docs/non-em.md; ζ = −ξ there, so its terms cancel).
    NonEmExact,
}

/// How the (truncated) non-EM procedure moves ζ between alternations.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ZetaStep {
    /// ζ ← ζ + t(ζ* − ζ) with the exact line search of the dual over t ∈ [0, 1]. Default.
    #[default]
    LineSearch,
    /// ζ ← ζ* = −ξ p/p̂ (t = 1, no line search).
    Full,
    /// ζ stays 0; only p̂ is updated (run to convergence this is the exact variant).
    Frozen,
}

/// LHiREPS hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LHiRepsConfig {
    /// EM or non-EM. Default non-EM.
    pub variant: LHiRepsVariant,
    /// KL bound ε_o of every option step. Default 0.5.
    pub option_epsilon: f64,
    /// KL bound ε of the gating step. Default 0.5.
    pub gating_epsilon: f64,
    /// Entropy bound κ on the responsibilities; `None` (default) = the observed expected entropy.
    pub kappa: Option<f64>,
    /// Gating entropy lower bound α; `None` (default) = midway between log(K−1) and log K.
    pub alpha: Option<f64>,
    /// Which gating dual. Default exact (see [`GatingDual`]).
    pub gating_dual: GatingDual,
    /// Non-EM alternations of (dual, ζ line search, p̂ update) per option. Default 10.
    pub non_em_iterations: usize,
    /// The non-EM alternations stop when no responsibility p̂(o|s,a) moved by more than this.
    /// Default 1e-4.
    pub non_em_tolerance: f64,
    /// Non-EM: how ζ moves between alternations. Default the line search (§4.2).
    pub non_em_zeta: ZetaStep,
    /// Exact non-EM: most alternations per option. Default 500 (our choice: the alternation
    /// converges linearly; on the Gaussian Task it needs tens).
    pub exact_iterations: usize,
    /// Exact non-EM: stop when no p̂(o|s,a) moved by more than this. Default 1e-9.
    pub exact_tolerance: f64,
    /// How often κ may be raised when the entropy bound cannot be met. Default 20.
    pub kappa_retries: usize,
    /// Ridge on θ (standardised rewards). Default 1e-9.
    pub baseline_ridge: f64,
    /// Covariance regularisation of the refits.
    pub fit: FitConfig,
}

impl Default for LHiRepsConfig {
    fn default() -> Self {
        Self {
            variant: LHiRepsVariant::NonEm,
            option_epsilon: 0.5,
            gating_epsilon: 0.5,
            kappa: None,
            alpha: None,
            gating_dual: GatingDual::Exact,
            non_em_iterations: 10,
            non_em_tolerance: 1e-4,
            non_em_zeta: ZetaStep::LineSearch,
            exact_iterations: 500,
            exact_tolerance: 1e-9,
            kappa_retries: 20,
            baseline_ridge: 1e-9,
            fit: FitConfig::default(),
        }
    }
}

impl LHiRepsConfig {
    /// Checks the hyperparameters that do not depend on K (α is checked against K at update).
    pub fn validate(&self) -> Result<()> {
        check_positive("option_epsilon", self.option_epsilon)?;
        check_positive("gating_epsilon", self.gating_epsilon)?;
        if let Some(k) = self.kappa {
            super::check_non_negative("kappa", k)?;
        }
        if let Some(a) = self.alpha {
            super::check_non_negative("alpha", a)?;
        }
        if self.variant == LHiRepsVariant::NonEm && self.non_em_iterations == 0 {
            return Err(Error::invalid(
                "non_em_iterations",
                0,
                "the non-EM variant needs at least 1 alternation",
            ));
        }
        check_positive("non_em_tolerance", self.non_em_tolerance)?;
        if self.variant == LHiRepsVariant::NonEmExact && self.exact_iterations == 0 {
            return Err(Error::invalid(
                "exact_iterations",
                0,
                "the exact non-EM variant needs at least 1 alternation",
            ));
        }
        check_positive("exact_tolerance", self.exact_tolerance)?;
        super::check_non_negative("baseline_ridge", self.baseline_ridge)?;
        self.fit.validate()
    }

    /// α for K options: the configured value, or midway between log(K−1) and log K.
    #[must_use]
    pub fn alpha_for(&self, options: usize) -> f64 {
        self.alpha.unwrap_or_else(|| {
            let k = options as f64;
            if options <= 1 {
                0.0
            } else {
                0.5 * ((k - 1.0).ln() + k.ln())
            }
        })
    }
}

/// The LHiREPS learner.
#[derive(Debug, Clone, Copy)]
pub struct LHiReps {
    config: LHiRepsConfig,
}

impl LHiReps {
    /// LHiREPS with `config`.
    #[must_use]
    pub fn new(config: LHiRepsConfig) -> Self {
        Self { config }
    }

    /// The κ of every option step on `prepared`, once its ε is known to be feasible there.
    fn option_kappa(&self, prepared: &PreparedBatch) -> Result<f64> {
        check_epsilon_feasible(self.config.option_epsilon, prepared.n)?;
        Ok(self.config.kappa.unwrap_or(prepared.observed_entropy))
    }

    /// The option steps alone: per option the weights p(aᵢ, sᵢ|o) (N × K, columns summing to one
    /// or zero for a dead option) and the reports.
    pub fn option_weights(
        &self,
        prepared: &PreparedBatch,
    ) -> Result<(DMatrix<f64>, Vec<super::OptionReport>, f64)> {
        let kappa = self.option_kappa(prepared)?;
        let steps: Vec<_> = (0..prepared.k)
            .into_par_iter()
            .map(|j| option_step(prepared, j, &self.config, kappa))
            .collect::<Result<_>>()?;
        let mut weights = DMatrix::zeros(prepared.n, prepared.k);
        let mut reports = Vec::with_capacity(prepared.k);
        for (j, step) in steps.into_iter().enumerate() {
            weights.column_mut(j).copy_from_slice(&step.weights);
            reports.push(step.report);
        }
        Ok((weights, reports, kappa))
    }
}

impl Learner for LHiReps {
    fn name(&self) -> &'static str {
        match self.config.variant {
            LHiRepsVariant::Em => "lhireps-em",
            LHiRepsVariant::NonEm => "lhireps",
            LHiRepsVariant::NonEmExact => "lhireps-exact",
        }
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        // Construction does not check the settings: no invalid one may reach a dual.
        self.config.validate()?;
        check_alpha(self.config.alpha_for(policy.len()), policy.len())?; // fail fast
        super::on_pool(|| {
            let prepared = PreparedBatch::new(policy, batch)?;
            self.update_prepared(policy, batch, &prepared)
        })
    }
}

impl LHiReps {
    /// [`Learner::update`] on a batch already prepared from `policy` and `batch`, for learners
    /// that build on the LHiREPS step (LHiREPS-plus) and need the prepared batch afterwards.
    pub fn update_prepared(
        &self,
        policy: &MixedOptions,
        batch: &Batch,
        prepared: &PreparedBatch,
    ) -> Result<Update> {
        self.config.validate()?;
        let k = policy.len();
        let alpha = self.config.alpha_for(k);
        check_alpha(alpha, k)?;
        let kappa = self.option_kappa(prepared)?;
        // Each option's step and reward fit depend on that option alone: one task each.
        let targets = DMatrix::from_column_slice(prepared.n, 1, &prepared.rewards);
        let steps: Vec<_> = (0..k)
            .into_par_iter()
            .map(|j| {
                let step = option_step(prepared, j, &self.config, kappa)?;
                // Option reward estimation (§4.3): weighted least squares of R on φ₂ with
                // p(a,s|o). It counts only for an option whose refit succeeds (below).
                let theta = if step.report.dead {
                    None
                } else {
                    weighted_least_squares(
                        &prepared.gating_features,
                        &targets,
                        &step.weights,
                        1e-10,
                    )
                };
                Ok((step, theta))
            })
            .collect::<Result<_>>()?;
        let refit = |j: usize, step: &OptionStep| {
            if step.report.dead {
                return None;
            }
            policy.options()[j].refit(
                &prepared.option_features,
                &batch.actions,
                &step.weights,
                self.config.fit.covariance_prior_weight,
                self.config.fit.covariance_floor,
            )
        };
        let thetas: Vec<Option<&DMatrix<f64>>> = steps.iter().map(|(_, t)| t.as_ref()).collect();
        // The gating step needs only the option rewards, so it runs beside the refits (on a
        // 2-core machine one thread takes the gating's dual, the other the ten refits),
        // assuming every refit succeeds; when one fails (a singular fit) its option reward is
        // dropped and the gating step is redone without it, as if run after the refits.
        let (refits, gating) = rayon::join(
            || {
                steps
                    .par_iter()
                    .enumerate()
                    .map(|(j, (step, _))| refit(j, step))
                    .collect::<Vec<_>>()
            },
            || self.gating_step(policy, batch, prepared, &thetas),
        );
        let succeeded: Vec<bool> = refits.iter().map(Option::is_some).collect();
        let gating = match kept_option_rewards(&succeeded, &thetas) {
            Some(kept) => self.gating_step(policy, batch, prepared, &kept),
            None => gating,
        };
        let mut new = policy.clone();
        let mut report = UpdateReport {
            kappa,
            ..UpdateReport::default()
        };
        let mut kl_sum = 0.0;
        let mut live = 0usize;
        for (j, ((step, _), refit)) in steps.into_iter().zip(refits).enumerate() {
            let mut r = step.report;
            match refit {
                Some(option) => new.set_option(j, option)?,
                None => r.dead = true,
            }
            if r.eta_at_bound {
                report.at_bound.push(format!("eta[{j}]"));
            }
            if r.kappa_raises > 0 {
                report.warnings.push(format!(
                    "option {j}: κ raised {} times to {:.4}",
                    r.kappa_raises, r.kappa
                ));
            }
            if r.non_em_failed {
                report.warnings.push(format!(
                    "option {j}: a non-EM alternation failed; kept the step after {} solves",
                    r.inner_iterations
                ));
            }
            if r.dead {
                report.dead_options += 1;
            } else {
                kl_sum += r.kl_weights;
                live += 1;
            }
            report.options.push(r);
        }
        report.kl_weights = if live > 0 { kl_sum / live as f64 } else { 0.0 };
        if let Some((gating, g)) = gating? {
            if g.kept_old_gating {
                report.warnings.push(
                    "gating dual unsolvable (runaway β or no reward spread): gating kept".into(),
                );
            }
            if g.eta_at_bound {
                report.at_bound.push("gating eta".into());
            }
            new.set_gating(gating)?;
            report.gating = Some(g);
        }
        report.kl_policy = policy_kl(&new, policy, prepared);
        Ok(Update {
            policy: new,
            report,
        })
    }

    /// The gating step (§4.4) on the option rewards `thetas` (`None` for an option without
    /// one: it is scored as the worst reward seen, so the gating does not favour it, and the
    /// entropy bound still keeps it alive). `None` for a single option.
    fn gating_step(
        &self,
        policy: &MixedOptions,
        batch: &Batch,
        prepared: &PreparedBatch,
        thetas: &[Option<&DMatrix<f64>>],
    ) -> Result<Option<(SoftmaxGating, GatingReport)>> {
        let k = policy.len();
        if k < 2 {
            return Ok(None);
        }
        let d2 = prepared.gating_features.ncols();
        let min_reward = prepared
            .rewards
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        let mut option_reward = DMatrix::zeros(k, d2);
        for (j, theta) in thetas.iter().enumerate() {
            match theta {
                Some(t) => option_reward.row_mut(j).copy_from(&t.transpose()),
                None => {
                    if d2 > 0 && policy.gating_features().has_bias() {
                        option_reward[(j, 0)] = min_reward;
                    }
                }
            }
        }
        let step = GatingProblem {
            option_reward: &option_reward,
            features: &prepared.gating_features,
            log_gating: &prepared.log_gating,
            sampled_options: &batch.options,
            epsilon: self.config.gating_epsilon,
            alpha: self.config.alpha_for(k),
            dual: self.config.gating_dual,
        };
        gating_update(policy.gating(), &step, prepared.reward_scale).map(Some)
    }
}

/// The option rewards of the options whose refit succeeded (`None` for the others), or `None`
/// when that drops none of `thetas`, so that the gating step run on `thetas` stands.
fn kept_option_rewards<'t>(
    succeeded: &[bool],
    thetas: &[Option<&'t DMatrix<f64>>],
) -> Option<Vec<Option<&'t DMatrix<f64>>>> {
    let drops = succeeded
        .iter()
        .zip(thetas)
        .any(|(ok, theta)| !ok && theta.is_some());
    drops.then(|| {
        succeeded
            .iter()
            .zip(thetas)
            .map(|(ok, theta)| theta.filter(|_| *ok))
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_refit_drops_its_option_reward_and_only_then_asks_for_a_new_gating_step() {
        let (a, b) = (
            DMatrix::from_element(1, 1, 1.0),
            DMatrix::from_element(1, 1, 2.0),
        );
        let thetas = [Some(&a), None, Some(&b)];
        assert!(kept_option_rewards(&[true, true, true], &thetas).is_none());
        // A dead option (no θ) whose refit is also missing changes nothing.
        assert!(kept_option_rewards(&[true, false, true], &thetas).is_none());
        let kept = kept_option_rewards(&[true, true, false], &thetas).unwrap();
        assert_eq!(kept, vec![Some(&a), None, None]);
    }
}
