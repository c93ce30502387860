//! The softmax gating π(o|s) ∝ exp(θ̄_oᵀ φ₂(s)).

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};

use crate::math::log_sum_exp;
use crate::{Error, Result};

/// Log-probabilities are floored here so that a dead option stays finite in every sum
/// (exp(−1e4) is 0 in f64 anyway).
pub const LOG_PROBABILITY_FLOOR: f64 = -1.0e4;

/// A softmax gating over K options with linear scores θ̄_oᵀ φ₂(s).
///
/// Its parameters are finite, with at least one option: [`SoftmaxGating::from_parameters`]
/// and deserialisation check it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "SoftmaxGatingData")]
pub struct SoftmaxGating {
    /// θ̄: one row per option, one column per gating feature.
    parameters: DMatrix<f64>,
}

/// The serialised form, checked by [`SoftmaxGating::from_parameters`] on the way in.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SoftmaxGatingData {
    parameters: DMatrix<f64>,
}

impl TryFrom<SoftmaxGatingData> for SoftmaxGating {
    type Error = Error;

    fn try_from(d: SoftmaxGatingData) -> Result<Self> {
        Self::from_parameters(d.parameters)
    }
}

impl SoftmaxGating {
    /// The gating with scores θ̄ (one row per option, one column per gating feature).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] without a row (no option); [`Error::NonFinite`] for a NaN or
    /// infinite score.
    pub fn from_parameters(parameters: DMatrix<f64>) -> Result<Self> {
        if parameters.nrows() == 0 {
            return Err(Error::invalid(
                "options",
                0,
                "a gating needs at least one option",
            ));
        }
        if !crate::math::simd::all_finite(parameters.as_slice()) {
            return Err(Error::NonFinite {
                what: "gating parameters",
            });
        }
        Ok(Self { parameters })
    }

    /// A gating from scores the caller has computed, unchecked: [`MixedOptions::set_gating`]
    /// (the only way into a policy) checks them.
    ///
    /// [`MixedOptions::set_gating`]: super::MixedOptions::set_gating
    pub(crate) fn from_parameters_unchecked(parameters: DMatrix<f64>) -> Self {
        Self { parameters }
    }

    /// θ̄: one row per option, one column per gating feature.
    #[must_use]
    pub fn parameters(&self) -> &DMatrix<f64> {
        &self.parameters
    }

    /// The uniform gating (θ̄ = 0).
    #[must_use]
    pub fn uniform(options: usize, features: usize) -> Self {
        Self {
            parameters: DMatrix::zeros(options, features),
        }
    }

    /// Number of options K.
    #[must_use]
    pub fn options(&self) -> usize {
        self.parameters.nrows()
    }

    /// log π(o|s) for every option, floored at [`LOG_PROBABILITY_FLOOR`].
    pub fn log_probabilities_into(&self, features: &[f64], out: &mut Vec<f64>) {
        out.clear();
        out.extend((0..self.options()).map(|o| {
            self.parameters
                .row(o)
                .iter()
                .zip(features)
                .map(|(t, f)| t * f)
                .sum::<f64>()
        }));
        let lse = log_sum_exp(out);
        out.iter_mut()
            .for_each(|v| *v = (*v - lse).max(LOG_PROBABILITY_FLOOR));
    }

    /// log π(o|sᵢ) for every row of `features` (N × d₂): an N × K matrix.
    #[must_use]
    pub fn log_probabilities_batch(&self, features: &DMatrix<f64>) -> DMatrix<f64> {
        if self.options() == 1 {
            // π(o|s) = 1: no scores to compute.
            return DMatrix::zeros(features.nrows(), 1);
        }
        let mut scores = features * self.parameters.transpose();
        crate::math::log_normalise_rows(&mut scores, LOG_PROBABILITY_FLOOR);
        scores
    }

    /// log π(o|s) as a new vector.
    #[must_use]
    pub fn log_probabilities(&self, features: &[f64]) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.options());
        self.log_probabilities_into(features, &mut out);
        out
    }

    /// Weighted maximum likelihood (HiREPS's gating M-step):
    /// `max_θ̄ Σᵢ Σ_o wᵢₒ log π(o|sᵢ)`, rows of `features` are φ₂(sᵢ), `weights` is N × K.
    ///
    /// With a constant feature only, the optimum is closed form (θ̄_o = log Σᵢ wᵢₒ), which lets
    /// an option whose weights vanish reach probability 0, as in the thesis. Otherwise a few
    /// Newton steps of multinomial logistic regression with a tiny ridge, warm-started at `self`.
    #[must_use]
    pub fn refit(&self, features: &DMatrix<f64>, weights: &DMatrix<f64>) -> Self {
        let k = self.options();
        let d = features.ncols();
        let totals: Vec<f64> = (0..k).map(|o| weights.column(o).sum()).collect();
        let constant = d == 1 && features.column(0).iter().all(|v| *v == 1.0);
        if constant {
            let logs: Vec<f64> = totals
                .iter()
                .map(|t| t.ln().max(LOG_PROBABILITY_FLOOR))
                .collect();
            let lse = log_sum_exp(&logs);
            return Self {
                parameters: DMatrix::from_iterator(k, 1, logs.iter().map(|l| l - lse)),
            };
        }
        let n = features.nrows();
        let dim = k * d;
        // A ridge only for conditioning: a larger one (1e-8 was tried) holds an option whose
        // weights vanish at p ≈ ridge·|θ| ≈ 1e-7, so HiREPS options could never die.
        let ridge = 1e-12;
        let mut theta = self.parameters.clone();
        // Per-sample total weight; a sample without weight contributes nothing below.
        let sample_weight: Vec<f64> = (0..n).map(|i| weights.row(i).sum()).collect();
        let columns: Vec<&[f64]> = features.as_slice().chunks_exact(n.max(1)).take(d).collect();
        for _ in 0..50 {
            let mut p = Self {
                parameters: theta.clone(),
            }
            .log_probabilities_batch(features);
            crate::math::simd::dispatch(
                #[inline(always)]
                || crate::math::exp_in_place(p.as_mut_slice()),
            );
            let mut grad = DVector::<f64>::zeros(dim);
            let mut hess = DMatrix::<f64>::zeros(dim, dim);
            let rows = NewtonRows {
                p: p.as_slice(),
                weights: weights.as_slice(),
                sample_weight: &sample_weight,
                columns: &columns,
                n,
                k,
            };
            // One task per option row of ∇ and ∇² inside an update (on the pool), where the
            // other core is free once the option refits beside this one are done; every entry
            // is the same sum either way.
            let blocks: Vec<RowBlock> = if k > 1 && rayon::current_thread_index().is_some() {
                use rayon::prelude::*;
                (0..k).into_par_iter().map(|o| rows.row(o)).collect()
            } else {
                (0..k).map(|o| rows.row(o)).collect()
            };
            for (o, block) in blocks.iter().enumerate() {
                for a in 0..d {
                    grad[o * d + a] = block.gradient[a];
                }
                for (i, o2) in (o..k).enumerate() {
                    for a in 0..d {
                        for b in 0..d {
                            if o == o2 && b < a {
                                continue;
                            }
                            let v = block.hessian[(i * d + a) * d + b];
                            hess[(o * d + a, o2 * d + b)] = v;
                            hess[(o2 * d + b, o * d + a)] = v;
                        }
                    }
                }
            }
            for j in 0..dim {
                grad[j] -= ridge * theta[(j / d, j % d)];
                hess[(j, j)] += ridge;
            }
            if grad.amax() < 1e-10 {
                break;
            }
            let Some(chol) = hess.clone().cholesky() else {
                break;
            };
            let step = chol.solve(&grad);
            for j in 0..dim {
                theta[(j / d, j % d)] += step[j];
            }
        }
        // An option without weight has its ML score at −∞: give it the floor, as the closed form does.
        let total: f64 = totals.iter().sum();
        let has_bias = features.column(0).iter().all(|v| *v == 1.0);
        for (o, t) in totals.iter().enumerate() {
            if has_bias && *t <= 1e-300 * total.max(f64::MIN_POSITIVE) {
                theta.row_mut(o).fill(0.0);
                theta[(o, 0)] = LOG_PROBABILITY_FLOOR;
            }
        }
        // Scores are defined up to a shared offset per feature: centre them for readability.
        for a in 0..d {
            let mean = theta.column(a).mean();
            theta.column_mut(a).add_scalar_mut(-mean);
        }
        Self { parameters: theta }
    }
}

/// The data of one Newton step of [`SoftmaxGating::refit`]: p (N × K, by columns), the weights
/// (N × K), each sample's total weight and the feature columns.
struct NewtonRows<'a> {
    p: &'a [f64],
    weights: &'a [f64],
    sample_weight: &'a [f64],
    columns: &'a [&'a [f64]],
    n: usize,
    k: usize,
}

/// Option o's row of the gradient (d entries) and of the Hessian, the blocks (o, o2) for
/// o2 = o … K − 1, entry (a, b) of block i at `(i·d + a)·d + b` (below the diagonal of the
/// (o, o) block unset).
struct RowBlock {
    gradient: Vec<f64>,
    hessian: Vec<f64>,
}

impl NewtonRows<'_> {
    /// ∇ₒ = Σᵢ (wᵢₒ − wᵢ pᵢₒ) φᵢ and ∇²ₒₒ₂ = Σᵢ wᵢ pᵢₒ (δₒₒ₂ − pᵢₒ₂) φᵢφᵢᵀ, one weighted dot
    /// product over the batch per entry.
    fn row(&self, o: usize) -> RowBlock {
        crate::math::simd::dispatch(
            #[inline(always)]
            || {
                let (n, k, d) = (self.n, self.k, self.columns.len());
                let po = &self.p[o * n..(o + 1) * n];
                let mut c: Vec<f64> = self.weights[o * n..(o + 1) * n]
                    .iter()
                    .zip(self.sample_weight.iter().zip(po))
                    .map(|(w, (wi, p))| w - wi * p)
                    .collect();
                let gradient = (0..d)
                    .map(|a| crate::math::simd::dot(&c, self.columns[a]))
                    .collect();
                let mut hessian = vec![0.0; (k - o) * d * d];
                for (i, o2) in (o..k).enumerate() {
                    let p2 = &self.p[o2 * n..(o2 + 1) * n];
                    for ((x, wi), (p, q)) in
                        c.iter_mut().zip(self.sample_weight).zip(po.iter().zip(p2))
                    {
                        let delta = if o == o2 { 1.0 } else { 0.0 };
                        *x = wi * p * (delta - q);
                    }
                    for a in 0..d {
                        for b in 0..d {
                            if o == o2 && b < a {
                                continue;
                            }
                            hessian[(i * d + a) * d + b] = crate::math::simd::weighted_dot(
                                &c,
                                self.columns[a],
                                self.columns[b],
                            );
                        }
                    }
                }
                RowBlock { gradient, hessian }
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_gating_has_equal_probabilities() {
        let g = SoftmaxGating::uniform(4, 3);
        let lp = g.log_probabilities(&[1.0, 0.2, 0.04]);
        assert!(lp.iter().all(|l| (l - (0.25f64).ln()).abs() < 1e-15));
    }

    #[test]
    fn constant_feature_refit_is_the_weight_share() {
        let g = SoftmaxGating::uniform(3, 1);
        let f = DMatrix::from_element(2, 1, 1.0);
        let w = DMatrix::from_row_slice(2, 3, &[0.1, 0.3, 0.0, 0.1, 0.5, 0.0]);
        let lp = g.refit(&f, &w).log_probabilities(&[1.0]);
        assert!((lp[0].exp() - 0.2).abs() < 1e-12);
        assert!((lp[1].exp() - 0.8).abs() < 1e-12);
        assert_eq!(lp[2], LOG_PROBABILITY_FLOOR);
    }

    #[test]
    fn an_option_without_weight_dies_under_state_features_too() {
        let n = 50;
        let f = DMatrix::from_fn(n, 3, |i, c| {
            let s = -0.5 + i as f64 / n as f64;
            [1.0, s, s * s][c]
        });
        let mut w = DMatrix::from_element(n, 3, 1.0 / (2 * n) as f64);
        w.column_mut(2).fill(0.0);
        let g = SoftmaxGating::uniform(3, 3).refit(&f, &w);
        for i in 0..n {
            let phi: Vec<f64> = f.row(i).iter().copied().collect();
            let p = g.log_probabilities(&phi);
            assert!(p[2].exp() < 1e-10, "state {i}: p = {}", p[2].exp());
            assert!((p[0].exp() - 0.5).abs() < 1e-6);
        }
    }

    #[test]
    fn refit_gives_the_same_bits_with_its_rows_as_tasks_or_not() {
        let (n, k) = (300, 5);
        let f = DMatrix::from_fn(n, 3, |i, c| {
            let s = -0.5 + i as f64 / n as f64;
            [1.0, s, (3.0 * s).sin()][c]
        });
        let w = DMatrix::from_fn(n, k, |i, o| {
            (((i * 7 + o * 13) as f64 * 0.37).sin() * 1e3).fract().abs() / n as f64
        });
        let old = SoftmaxGating::uniform(k, 3);
        assert!(rayon::current_thread_index().is_none());
        let alone = old.refit(&f, &w);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let tasks = pool.install(|| {
            assert!(rayon::current_thread_index().is_some());
            old.refit(&f, &w)
        });
        for (a, b) in alone.parameters.iter().zip(tasks.parameters.iter()) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn logistic_refit_matches_state_dependent_targets() {
        // Option 0 where s < 0, option 1 where s > 0, soft targets.
        let n = 200;
        let mut f = DMatrix::zeros(n, 2);
        let mut w = DMatrix::zeros(n, 2);
        for i in 0..n {
            let s = -1.0 + 2.0 * i as f64 / (n - 1) as f64;
            f[(i, 0)] = 1.0;
            f[(i, 1)] = s;
            let p1 = 1.0 / (1.0 + (-3.0 * s).exp());
            w[(i, 0)] = 1.0 - p1;
            w[(i, 1)] = p1;
        }
        let g = SoftmaxGating::uniform(2, 2).refit(&f, &w);
        let diff = g.parameters[(1, 1)] - g.parameters[(0, 1)];
        assert!((diff - 3.0).abs() < 1e-4, "{diff}");
    }
}
