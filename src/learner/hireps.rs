//! HiREPS (thesis §2.3): one dual over the joint p(a, s, o) with fixed responsibilities p̃.
//!
//! Derived again: with the KL bound `KL(p(a,s,o) ‖ q(a,s) p̃(o|s,a)) ≤ ε` and the entropy bound
//! `κ ≥ −Σ_o ∫ p(a,s,o) log p̃(o|s,a)` (the thesis drops the minus sign), the solution is
//! `p(a,s,o) ∝ q(a,s) p̃^(1+ξ/η) exp((R − θᵀφ)/η)` and the dual, with samples,
//! `g(η, θ, ξ) = ηε + κξ + θᵀφ̂ + η log( (1/N) Σᵢ Σ_o exp((1+ξ/η) log p̃ᵢₒ + (Rᵢ − θᵀφᵢ)/η) )`
//! (the thesis writes `θᵀφ(s)` for `θᵀφ̂`). p̃^(1+ξ/η) is evaluated as exp((1+ξ/η)·log p̃).

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::reps::check_epsilon_feasible;
use super::solve::{solve_dual, FreedStart};
use super::{
    check_positive, policy_kl, Batch, FitConfig, Learner, OptionReport, PreparedBatch, Update,
    UpdateReport,
};
use crate::math::{DualProblem, Group};
use crate::policy::MixedOptions;
use crate::Result;
use nalgebra::DMatrix;

/// Joint weights (N × K), multipliers (η, θ…, ξ), κ, and whether η and ξ ended at a bound.
pub type HiRepsWeights = (DMatrix<f64>, Vec<f64>, f64, [bool; 2]);

/// HiREPS hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HiRepsConfig {
    /// KL bound ε. Default 0.5.
    pub epsilon: f64,
    /// Entropy bound κ on the responsibilities; `None` (default) = the batch's observed
    /// expected entropy of q(o|s,a) (thesis §5.1).
    pub kappa: Option<f64>,
    /// Ridge on θ (standardised rewards). Default 1e-9.
    pub baseline_ridge: f64,
    /// Covariance regularisation of the refits.
    pub fit: FitConfig,
}

impl Default for HiRepsConfig {
    fn default() -> Self {
        Self {
            epsilon: 0.5,
            kappa: None,
            baseline_ridge: 1e-9,
            fit: FitConfig::default(),
        }
    }
}

impl HiRepsConfig {
    /// Checks the hyperparameters.
    pub fn validate(&self) -> Result<()> {
        check_positive("epsilon", self.epsilon)?;
        if let Some(k) = self.kappa {
            super::check_non_negative("kappa", k)?;
        }
        super::check_non_negative("baseline_ridge", self.baseline_ridge)?;
        self.fit.validate()
    }
}

/// The HiREPS learner.
#[derive(Debug, Clone, Copy)]
pub struct HiReps {
    config: HiRepsConfig,
}

impl HiReps {
    /// HiREPS with `config`.
    #[must_use]
    pub fn new(config: HiRepsConfig) -> Self {
        Self { config }
    }

    /// The dual of this batch in (η, θ…, ξ), κ given.
    pub(crate) fn dual(&self, prepared: &PreparedBatch, kappa: f64) -> Result<DualProblem> {
        let (n, k) = (prepared.n, prepared.k);
        let m = prepared.baseline_features.ncols() + 1;
        let mut base = Vec::with_capacity(n * k);
        let mut reward = Vec::with_capacity(n * k);
        let mut design = Vec::with_capacity(n * k * m);
        for i in 0..n {
            for o in 0..k {
                let l = prepared.log_responsibilities[(i, o)];
                base.push(l);
                reward.push(prepared.rewards[i]);
                design.extend(prepared.baseline_features.row(i).iter().map(|f| -f));
                design.push(l);
            }
        }
        let mut linear = prepared.weighted_baseline_mean(&vec![1.0; n]);
        linear.push(kappa);
        let atoms = base.len();
        let mut ridge = vec![self.config.baseline_ridge; m];
        ridge[m - 1] = 0.0;
        DualProblem::single_group(self.config.epsilon, linear, base, reward, design)?
            .with_ridge(ridge)?
            // Σ_o p̃ᵢₒ = 1: the base masses sum to N.
            .with_groups(vec![Group {
                start: 0,
                end: atoms,
                weight: 1.0,
                log_norm: (n as f64).ln(),
            }])
    }

    /// The joint weights p(aᵢ, sᵢ, o) as an N × K matrix summing to one, (η, θ…, ξ), κ and
    /// which of η, ξ ended at a bound.
    pub fn weights(&self, prepared: &PreparedBatch) -> Result<HiRepsWeights> {
        self.weights_from(prepared, FreedStart::Newton)
    }

    /// [`HiReps::weights`] with the ξ solve started by `freed_start`.
    pub(crate) fn weights_from(
        &self,
        prepared: &PreparedBatch,
        freed_start: FreedStart,
    ) -> Result<HiRepsWeights> {
        let (n, k) = (prepared.n, prepared.k);
        check_epsilon_feasible(self.config.epsilon, n)?;
        let kappa = self.config.kappa.unwrap_or(prepared.observed_entropy);
        let db = prepared.baseline_features.ncols();
        let m = db + 1; // θ…, ξ
        if prepared.rewards_equal() {
            let mut x = vec![0.0; m + 1];
            x[0] = f64::INFINITY;
            return Ok((
                prepared.responsibilities.map(|q| q / n as f64),
                x,
                kappa,
                [false, false],
            ));
        }
        let problem = self.dual(prepared, kappa)?;
        let mut positive = vec![false; m + 1];
        positive[0] = true;
        positive[m] = true;
        let mut start = vec![0.0; m + 1];
        start[0] = 1.0;
        // Active set: first with ξ = 0; keep it if the entropy bound already holds.
        let mut free = vec![true; m + 1];
        free[m] = false;
        let held = solve_dual(&problem, &start, &free, &positive, "hireps")?;
        let grad_xi = held.gradient(m);
        let mut xi_at_bound = false;
        let (mut x, mut outcome) = (held.x.clone(), held.outcome.clone());
        if grad_xi < -1e-9 {
            let start = freed_start.point(&held, m);
            let freed = solve_dual(&problem, &start, &vec![true; m + 1], &positive, "hireps")?;
            xi_at_bound = freed.outcome.at_bound[m];
            x = freed.x;
            outcome = freed.outcome;
        }
        super::solve::check_converged(&outcome, "hireps")?;
        let w = problem.weights(x[0], &x[1..]);
        Ok((
            DMatrix::from_row_slice(n, k, &w),
            x,
            kappa,
            [outcome.at_bound[0], xi_at_bound],
        ))
    }
}

impl Learner for HiReps {
    fn name(&self) -> &'static str {
        "hireps"
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        // Construction does not check the settings: no invalid one may reach a dual.
        self.config.validate()?;
        super::on_pool(|| self.update_on_pool(policy, batch))
    }
}

impl HiReps {
    /// [`Learner::update`] after the settings check, on a thread of rayon's pool.
    fn update_on_pool(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        let prepared = PreparedBatch::new(policy, batch)?;
        let (n, k) = (prepared.n, prepared.k);
        let (weights, x, kappa, bounds) = self.weights(&prepared)?;
        let xi = *x.last().expect("ξ is the last multiplier");
        // Realised KL(p(a,s,o) ‖ q(a,s) p̃(o|s,a)).
        let realised_kl = || {
            let mut kl = 0.0;
            for i in 0..n {
                for o in 0..k {
                    let w = weights[(i, o)];
                    if w > 0.0 {
                        kl +=
                            w * (w.ln() + (n as f64).ln() - prepared.log_responsibilities[(i, o)]);
                    }
                }
            }
            kl
        };
        // The option refits, the gating refit and the realised KL are independent: the gating
        // refit, the longest, on one side, the rest on the other.
        let ((refits, kl), gating): ((Vec<_>, f64), _) = rayon::join(
            || {
                let refits = (0..k)
                    .into_par_iter()
                    .map(|o| {
                        let column: Vec<f64> = weights.column(o).iter().copied().collect();
                        let mass: f64 = column.iter().sum();
                        let effective = prepared.effective_samples(o);
                        let refit = if mass > 1e-12 && effective > 0 {
                            policy.options()[o].refit(
                                &prepared.option_features,
                                &batch.actions,
                                &column,
                                self.config.fit.covariance_prior_weight,
                                self.config.fit.covariance_floor,
                            )
                        } else {
                            None
                        };
                        (refit, effective)
                    })
                    .collect();
                (refits, realised_kl())
            },
            || policy.gating().refit(&prepared.gating_features, &weights),
        );
        let mut new = policy.clone();
        let mut report = UpdateReport {
            kl_weights: kl,
            kappa,
            ..UpdateReport::default()
        };
        for (o, (refit, effective)) in refits.into_iter().enumerate() {
            let dead = refit.is_none();
            if let Some(option) = refit {
                new.set_option(o, option)?;
            }
            report.dead_options += usize::from(dead);
            report.options.push(OptionReport {
                eta: x[0] * prepared.reward_scale,
                xi: xi * prepared.reward_scale,
                kappa,
                kl_weights: kl,
                effective_samples: effective,
                dead,
                ..OptionReport::default()
            });
        }
        new.set_gating(gating)?;
        if bounds[0] {
            report.at_bound.push("eta".into());
        }
        if bounds[1] {
            report.at_bound.push("xi".into());
        }
        report.kl_policy = policy_kl(&new, policy, &prepared);
        Ok(Update {
            policy: new,
            report,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learner::test_support::prepared;

    /// The dual written straight from the thesis (§2.3, with θᵀφ̂ and the sample mean).
    fn thesis_dual(p: &PreparedBatch, kappa: f64, eta: f64, theta: &[f64], xi: f64) -> f64 {
        let phi_hat = p.weighted_baseline_mean(&vec![1.0; p.n]);
        let mut sum = 0.0;
        for i in 0..p.n {
            let baseline: f64 = p
                .baseline_features
                .row(i)
                .iter()
                .zip(theta)
                .map(|(f, t)| f * t)
                .sum();
            for o in 0..p.k {
                let pt = p.responsibilities[(i, o)];
                sum += pt.powf(1.0 + xi / eta) * ((p.rewards[i] - baseline) / eta).exp();
            }
        }
        let linear: f64 = theta.iter().zip(&phi_hat).map(|(t, f)| t * f).sum();
        0.5 * eta + kappa * xi + linear + eta * (sum / p.n as f64).ln()
    }

    /// The Newton start of the ξ solve reaches the optimum of the old start (ξ = η/10):
    /// 1e-8 relative on the dual value, 1e-6 on the multipliers, 1e-6 of the largest weight on
    /// the joint weights.
    #[test]
    fn the_newton_start_of_the_xi_solve_reaches_the_old_optimum() {
        let learner = HiReps::new(HiRepsConfig::default());
        let mut active = 0;
        for (k, n, seed) in [
            (3, 200, 1),
            (3, 400, 7),
            (5, 300, 11),
            (8, 500, 3),
            (2, 150, 5),
        ] {
            let p = prepared(k, n, seed);
            let (new, x, kappa, _) = learner.weights_from(&p, FreedStart::Newton).unwrap();
            let (old, y, _, _) = learner.weights_from(&p, FreedStart::Tenth).unwrap();
            if *x.last().unwrap() == 0.0 {
                assert_eq!(*y.last().unwrap(), 0.0);
                continue;
            }
            active += 1;
            let problem = learner.dual(&p, kappa).unwrap();
            let value = |x: &[f64]| problem.evaluate(x[0], &x[1..]).unwrap().value;
            let (a, b) = (value(&x), value(&y));
            assert!((a - b).abs() <= 1e-8 * a.abs().max(1.0), "dual {a} vs {b}");
            for (u, v) in x.iter().zip(&y) {
                assert!((u - v).abs() <= 1e-6 * u.abs().max(1.0), "{x:?} vs {y:?}");
            }
            let top = new.iter().copied().fold(0.0, f64::max);
            for (u, v) in new.iter().zip(old.iter()) {
                assert!((u - v).abs() <= 1e-6 * top, "weights {u} vs {v}");
            }
        }
        assert!(active >= 2, "ξ active in {active} batches only");
    }

    #[test]
    fn dual_matches_the_thesis_formula_and_finite_differences() {
        let p = prepared(3, 200, 1);
        let learner = HiReps::new(HiRepsConfig {
            baseline_ridge: 0.0,
            ..HiRepsConfig::default()
        });
        let kappa = 0.7;
        let problem = learner.dual(&p, kappa).unwrap();
        let x = [0.9, 0.2, -0.4, 0.3];
        let e = problem.evaluate(x[0], &x[1..]).unwrap();
        let direct = thesis_dual(&p, kappa, x[0], &x[1..3], x[3]);
        assert!(
            (e.value - direct).abs() < 1e-10 * direct.abs().max(1.0),
            "{} vs {direct}",
            e.value
        );
        crate::learner::test_support::check_derivatives(&problem, &x);
    }
}
