//! Episodic contextual REPS (thesis §2.2).
//!
//! Dual (derived again from the Lagrangian of §2.2, with the sample average for the integral):
//! `g(η, θ) = η ε + θᵀφ̂ + η log( (1/N) Σᵢ exp((Rᵢ − θᵀφ(sᵢ))/η) )`, minimised for η > 0.
//! The thesis's §2.3 HiREPS dual writes `θᵀφ(s)` where `θᵀφ̂` is meant; here φ̂ is the batch's
//! mean baseline feature. Weights `pᵢ ∝ exp((Rᵢ − θᵀφᵢ)/η)`, then a weighted ML refit.

use serde::{Deserialize, Serialize};

use super::solve::solve_dual;
use super::{
    check_positive, policy_kl, Batch, FitConfig, Learner, OptionReport, PreparedBatch, Update,
    UpdateReport,
};
use crate::math::DualProblem;
use crate::policy::MixedOptions;
use crate::{Error, Result};

/// REPS hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RepsConfig {
    /// KL bound ε. Default 0.5 (thesis §5.1).
    pub epsilon: f64,
    /// Ridge on the baseline multipliers θ (standardised rewards). Default 1e-9: conditioning only.
    pub baseline_ridge: f64,
    /// Covariance regularisation of the refit.
    pub fit: FitConfig,
}

impl Default for RepsConfig {
    fn default() -> Self {
        Self {
            epsilon: 0.5,
            baseline_ridge: 1e-9,
            fit: FitConfig::default(),
        }
    }
}

impl RepsConfig {
    /// Checks the hyperparameters.
    pub fn validate(&self) -> Result<()> {
        check_positive("epsilon", self.epsilon)?;
        super::check_non_negative("baseline_ridge", self.baseline_ridge)?;
        self.fit.validate()
    }
}

/// The REPS learner.
#[derive(Debug, Clone, Copy)]
pub struct Reps {
    config: RepsConfig,
}

/// Errors when a KL bound cannot be met on N samples: the weights' KL to uniform is < log N.
pub(crate) fn check_epsilon_feasible(epsilon: f64, n: usize) -> Result<()> {
    let limit = (n as f64).ln();
    if epsilon >= limit {
        return Err(Error::InfeasibleBound {
            name: "epsilon",
            value: epsilon,
            reason: format!("a KL bound must be below log N = {limit:.4} for N = {n} samples"),
        });
    }
    Ok(())
}

impl Reps {
    /// REPS with `config` (validate it first with [`RepsConfig::validate`]).
    #[must_use]
    pub fn new(config: RepsConfig) -> Self {
        Self { config }
    }

    /// The sample weights (summing to one), the multipliers (η, θ…) and whether η is at a bound.
    pub fn weights(&self, prepared: &PreparedBatch) -> Result<(Vec<f64>, Vec<f64>, bool)> {
        let solution = self.solve(prepared)?;
        Ok((solution.weights, solution.x, solution.eta_at_bound))
    }

    fn solve(&self, prepared: &PreparedBatch) -> Result<Solution> {
        let n = prepared.n;
        check_epsilon_feasible(self.config.epsilon, n)?;
        let db = prepared.baseline_features.ncols();
        if prepared.rewards_equal() {
            // Nothing to prefer: the old distribution (η = ∞) is the solution.
            let mut x = vec![0.0; 1 + db];
            x[0] = f64::INFINITY;
            return Ok(Solution {
                weights: vec![1.0 / n as f64; n],
                x,
                eta_at_bound: false,
                kl: 0.0,
            });
        }
        let columns: Vec<f64> = prepared
            .baseline_features
            .as_slice()
            .iter()
            .map(|f| -f)
            .collect();
        let mean_features = prepared.weighted_baseline_mean(&vec![1.0; n]);
        let problem = DualProblem::single_group_columns(
            self.config.epsilon,
            mean_features,
            vec![0.0; n],
            prepared.rewards.clone(),
            columns,
        )?
        .with_ridge(vec![self.config.baseline_ridge; db])?;
        let mut start = vec![0.0; 1 + db];
        start[0] = 1.0;
        let mut positive = vec![false; 1 + db];
        positive[0] = true;
        let solved = solve_dual(&problem, &start, &vec![true; 1 + db], &positive, "reps")?;
        let (x, outcome) = (solved.x, solved.outcome);
        super::solve::check_converged(&outcome, "reps")?;
        // KL(w ‖ uniform) = Σ w (log w + log N), from the log-weights (no logarithm per sample).
        let log_weights = problem.log_weights(x[0], &x[1..]);
        let mut weights = log_weights.clone();
        crate::math::simd::dispatch(
            #[inline(always)]
            || crate::math::exp_in_place(&mut weights),
        );
        let ln_n = (n as f64).ln();
        let kl = weights
            .iter()
            .zip(&log_weights)
            .filter(|(w, _)| **w > 0.0)
            .map(|(w, l)| w * (l + ln_n))
            .sum();
        Ok(Solution {
            weights,
            x,
            eta_at_bound: outcome.at_bound[0],
            kl,
        })
    }
}

struct Solution {
    weights: Vec<f64>,
    x: Vec<f64>,
    eta_at_bound: bool,
    kl: f64,
}

impl Learner for Reps {
    fn name(&self) -> &'static str {
        "reps"
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        // Construction does not check the settings: no invalid one may reach a dual.
        self.config.validate()?;
        if policy.len() != 1 {
            return Err(Error::UnsupportedPolicy {
                learner: "reps",
                reason: format!(
                    "REPS learns a single option, the policy has {}",
                    policy.len()
                ),
            });
        }
        let prepared = PreparedBatch::new(policy, batch)?;
        let Solution {
            weights: w,
            x,
            eta_at_bound,
            kl: problem_kl,
        } = self.solve(&prepared)?;
        let old = &policy.options()[0];
        let refit = old.refit(
            &prepared.option_features,
            &batch.actions,
            &w,
            self.config.fit.covariance_prior_weight,
            self.config.fit.covariance_floor,
        );
        let dead = refit.is_none();
        let mut new = policy.clone();
        if let Some(option) = refit {
            new.set_option(0, option)?;
        }
        let mut report = UpdateReport {
            kl_weights: problem_kl,
            kappa: f64::NAN,
            dead_options: usize::from(dead),
            ..UpdateReport::default()
        };
        report.options.push(OptionReport {
            eta: x[0] * prepared.reward_scale,
            xi: 0.0,
            kappa: f64::NAN,
            kl_weights: problem_kl,
            effective_samples: prepared.n,
            dead,
            ..OptionReport::default()
        });
        if eta_at_bound {
            report.at_bound.push("eta".into());
        }
        report.kl_policy = policy_kl(&new, policy, &prepared);
        Ok(Update {
            policy: new,
            report,
        })
    }
}
