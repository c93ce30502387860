//! The linear-Gaussian option policy N(a | b + A φ₁(s), Σ).

use nalgebra::{Cholesky, DMatrix, DVector};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// A Gaussian policy whose mean is linear in features: N(a | b + A φ₁(s), Σ), full covariance.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(try_from = "LinearGaussianData", into = "LinearGaussianData")]
pub struct LinearGaussian {
    bias: DVector<f64>,
    gain: DMatrix<f64>,
    covariance: DMatrix<f64>,
    cholesky: DMatrix<f64>,
    log_det: f64,
}

#[derive(Serialize, Deserialize)]
struct LinearGaussianData {
    bias: DVector<f64>,
    gain: DMatrix<f64>,
    covariance: DMatrix<f64>,
}

impl TryFrom<LinearGaussianData> for LinearGaussian {
    type Error = Error;
    fn try_from(d: LinearGaussianData) -> Result<Self> {
        Self::new(d.bias, d.gain, d.covariance)
    }
}

impl From<LinearGaussian> for LinearGaussianData {
    fn from(p: LinearGaussian) -> Self {
        Self {
            bias: p.bias,
            gain: p.gain,
            covariance: p.covariance,
        }
    }
}

/// KL(p(·|s) ‖ q(·|s)) between two linear-Gaussian options, with the parts that do not depend
/// on s precomputed ([`LinearGaussian::kl_terms`]).
#[derive(Debug, Clone)]
pub struct KlTerms {
    constant: f64,
    /// GᵀG for the whitened mean gap G = L_q⁻¹ [b_q − b_p, A_q − A_p], so that the Mahalanobis
    /// term at z = [1, φ₁(s)] is zᵀ GᵀG z: (1 + d₁)² operations per context instead of d(1 + d₁).
    gap_gram: DMatrix<f64>,
}

impl KlTerms {
    /// The KL at features φ₁(s).
    #[must_use]
    pub fn at(&self, features: &[f64]) -> f64 {
        let m = &self.gap_gram;
        let z = |i: usize| if i == 0 { 1.0 } else { features[i - 1] };
        let size = m.nrows().min(features.len() + 1);
        let mut maha = 0.0;
        for a in 0..size {
            let za = z(a);
            maha += m[(a, a)] * za * za;
            for b in a + 1..size {
                maha += 2.0 * m[(a, b)] * za * z(b);
            }
        }
        // Rounding can push a zero gap a hair below 0.
        self.constant + 0.5 * maha.max(0.0)
    }

    /// The KL at every row of `features` (N × d₁), column by column.
    #[must_use]
    pub fn at_batch(&self, features: &DMatrix<f64>) -> Vec<f64> {
        let n = features.nrows();
        let m = &self.gap_gram;
        let size = m.nrows().min(features.ncols() + 1);
        let column = |a: usize| &features.as_slice()[(a - 1) * n..a * n];
        let mut maha = vec![m[(0, 0)]; n];
        for a in 1..size {
            let za = column(a);
            for (v, x) in maha.iter_mut().zip(za) {
                *v += 2.0 * m[(0, a)] * x;
            }
            for b in a..size {
                let coefficient = if a == b { m[(a, b)] } else { 2.0 * m[(a, b)] };
                for ((v, x), y) in maha.iter_mut().zip(za).zip(column(b)) {
                    *v += coefficient * x * y;
                }
            }
        }
        maha.iter_mut()
            .for_each(|v| *v = self.constant + 0.5 * v.max(0.0));
        maha
    }
}

const LN_2PI: f64 = 1.837_877_066_409_345_5;

impl LinearGaussian {
    /// A policy from its parameters. Errors when shapes disagree, a value is not finite or Σ is
    /// not positive definite.
    pub fn new(bias: DVector<f64>, gain: DMatrix<f64>, covariance: DMatrix<f64>) -> Result<Self> {
        let d = bias.len();
        if gain.nrows() != d || covariance.shape() != (d, d) {
            return Err(Error::ShapeMismatch {
                what: "linear-Gaussian option",
                expected: format!("bias {d}, gain {d}×k, covariance {d}×{d}"),
                found: format!(
                    "gain {}×{}, covariance {}×{}",
                    gain.nrows(),
                    gain.ncols(),
                    covariance.nrows(),
                    covariance.ncols()
                ),
            });
        }
        if bias
            .iter()
            .chain(gain.iter())
            .chain(covariance.iter())
            .any(|v| !v.is_finite())
        {
            return Err(Error::NonFinite {
                what: "linear-Gaussian option parameters",
            });
        }
        let symmetric = (&covariance + covariance.transpose()) * 0.5;
        let chol = Cholesky::new(symmetric.clone()).ok_or(Error::NotPositiveDefinite {
            what: "option covariance",
        })?;
        let l = chol.l();
        let log_det = 2.0 * l.diagonal().iter().map(|v| v.ln()).sum::<f64>();
        if !log_det.is_finite() {
            return Err(Error::NotPositiveDefinite {
                what: "option covariance",
            });
        }
        Ok(Self {
            bias,
            gain,
            covariance: symmetric,
            cholesky: l,
            log_det,
        })
    }

    /// A context-free option N(mean, Σ) with `features` zero-initialised gain columns.
    pub fn isotropic(mean: DVector<f64>, variance: f64, features: usize) -> Result<Self> {
        let d = mean.len();
        Self::new(
            mean,
            DMatrix::zeros(d, features),
            DMatrix::from_diagonal_element(d, d, variance),
        )
    }

    /// Action dimension.
    #[must_use]
    pub fn action_dim(&self) -> usize {
        self.bias.len()
    }

    /// Number of option features φ₁.
    #[must_use]
    pub fn feature_dim(&self) -> usize {
        self.gain.ncols()
    }

    /// b.
    #[must_use]
    pub fn bias(&self) -> &DVector<f64> {
        &self.bias
    }

    /// A.
    #[must_use]
    pub fn gain(&self) -> &DMatrix<f64> {
        &self.gain
    }

    /// Σ.
    #[must_use]
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.covariance
    }

    /// log det Σ.
    #[must_use]
    pub fn log_det(&self) -> f64 {
        self.log_det
    }

    /// The mean b + A φ₁(s).
    #[must_use]
    pub fn mean(&self, features: &[f64]) -> DVector<f64> {
        let mut m = self.bias.clone();
        for (j, f) in features.iter().enumerate() {
            m.axpy(*f, &self.gain.column(j), 1.0);
        }
        m
    }

    /// Draws an action: b + A φ₁(s) + L z for standard normals z (drawn first, in order).
    ///
    /// Each entry sums its terms in the order of `mean(features) + &L * z` (the mean's axpys;
    /// L's columns left to right, as nalgebra's product takes them), so the action is that
    /// expression's, bit for bit; the terms skipped are the exact zeros above L's diagonal. One
    /// allocation (the action) where that expression made three.
    pub fn sample<R: Rng + ?Sized>(&self, features: &[f64], rng: &mut R) -> DVector<f64> {
        const STACK: usize = 32;
        let d = self.action_dim();
        let (mut stack, mut heap) = ([0.0; STACK], Vec::new());
        let z: &mut [f64] = if d <= STACK {
            &mut stack[..d]
        } else {
            heap.resize(d, 0.0);
            &mut heap
        };
        z.iter_mut()
            .for_each(|v| *v = StandardNormal.sample(&mut *rng));
        // Column-major storage: column j of L is l[j * d..(j + 1) * d].
        let l = self.cholesky.as_slice();
        let mut out = DVector::from_iterator(d, l[..d].iter().map(|v| v * z[0]));
        let noise = out.as_mut_slice();
        for j in 1..d {
            let zj = z[j];
            for (t, v) in noise[j..].iter_mut().zip(&l[j * d + j..(j + 1) * d]) {
                *t += v * zj;
            }
        }
        let gain = self.gain.as_slice();
        for (i, t) in noise.iter_mut().enumerate() {
            let mut mean = self.bias[i];
            for (j, f) in features.iter().enumerate() {
                mean += f * gain[j * d + i];
            }
            *t += mean;
        }
        out
    }

    /// log N(a | b + A φ₁(s), Σ).
    #[must_use]
    pub fn log_density(&self, features: &[f64], action: &[f64]) -> f64 {
        let mean = self.mean(features);
        let mut r = DVector::from_iterator(
            action.len(),
            action.iter().zip(mean.iter()).map(|(a, m)| a - m),
        );
        // Forward substitution with the lower Cholesky factor: ‖L⁻¹(a − μ)‖².
        let l = &self.cholesky;
        let d = r.len();
        for i in 0..d {
            let mut v = r[i];
            for k in 0..i {
                v -= l[(i, k)] * r[k];
            }
            r[i] = v / l[(i, i)];
        }
        -0.5 * (d as f64 * LN_2PI + self.log_det + r.norm_squared())
    }

    /// log N(aᵢ | b + A φ₁(sᵢ), Σ) for every row of `features` (N × d₁) and `actions` (N × d).
    ///
    /// Works on whole columns (one action dimension over all samples): the residual columns,
    /// then forward substitution L z = r as column updates z_j ← (r_j − Σ_{k<j} L_jk z_k)/L_jj,
    /// then the squared norms. Every pass is contiguous, so it vectorises.
    #[must_use]
    pub fn log_densities(&self, features: &DMatrix<f64>, actions: &DMatrix<f64>) -> Vec<f64> {
        let d = self.action_dim();
        let n = actions.nrows();
        let constant = d as f64 * LN_2PI + self.log_det;
        crate::math::simd::dispatch(
            #[inline(always)]
            || {
                let mut z = actions.clone();
                let data = z.as_mut_slice();
                for j in 0..d {
                    let (done, rest) = data.split_at_mut(j * n);
                    let column = &mut rest[..n];
                    let bias = self.bias[j];
                    column.iter_mut().for_each(|v| *v -= bias);
                    for c in 0..self.feature_dim() {
                        let feature = &features.as_slice()[c * n..(c + 1) * n];
                        crate::math::simd::axpy(-self.gain[(j, c)], feature, column);
                    }
                    for k in 0..j {
                        let solved = &done[k * n..(k + 1) * n];
                        crate::math::simd::axpy(-self.cholesky[(j, k)], solved, column);
                    }
                    let inverse = 1.0 / self.cholesky[(j, j)];
                    column.iter_mut().for_each(|v| *v *= inverse);
                }
                let mut out = vec![0.0; n];
                for column in data.chunks_exact(n.max(1)).take(d) {
                    for (o, v) in out.iter_mut().zip(column) {
                        *o += v * v;
                    }
                }
                out.iter_mut().for_each(|o| *o = -0.5 * (constant + *o));
                out
            },
        )
    }

    /// KL(self(·|s) ‖ other(·|s)) at the features φ₁(s).
    #[must_use]
    pub fn kl_to(&self, other: &Self, features: &[f64]) -> f64 {
        self.kl_terms(other).at(features)
    }

    /// The context-independent parts of KL(self(·|s) ‖ other(·|s)), so that evaluating it over a
    /// batch costs one small triangular product per context instead of a factorisation.
    #[must_use]
    pub fn kl_terms(&self, other: &Self) -> KlTerms {
        let d = self.action_dim();
        let l = &other.cholesky;
        let solve = |m: &DMatrix<f64>| {
            l.solve_lower_triangular(m)
                .unwrap_or_else(|| DMatrix::from_element(m.nrows(), m.ncols(), f64::INFINITY))
        };
        // tr(Σ₀⁻¹Σ₁) = ‖L₀⁻¹ L₁‖²_F.
        let trace = solve(&self.cholesky).norm_squared();
        let mut mean_gap = DMatrix::zeros(d, 1 + self.feature_dim());
        mean_gap
            .column_mut(0)
            .copy_from(&(&other.bias - &self.bias));
        mean_gap
            .columns_mut(1, self.feature_dim())
            .copy_from(&(&other.gain - &self.gain));
        let gap = solve(&mean_gap);
        KlTerms {
            constant: 0.5 * (trace - d as f64 + other.log_det - self.log_det),
            gap_gram: gap.tr_mul(&gap),
        }
    }

    /// Refits the option by weighted maximum likelihood on rows `φ₁(sᵢ)` / `aᵢ` with weights `wᵢ`.
    ///
    /// The covariance is symmetrised, shrunk towards the old one with `prior_weight` pseudo-samples
    /// (0 = pure ML) plus, when the weights' Kish effective sample size is below d + 1, as many as
    /// are missing to d + 1, and floored by `floor` on the diagonal, with the floor raised until
    /// the Cholesky factor exists. `None` when the weights carry no mass (the caller keeps `self`).
    #[must_use]
    pub fn refit(
        &self,
        features: &DMatrix<f64>,
        actions: &DMatrix<f64>,
        weights: &[f64],
        prior_weight: f64,
        floor: f64,
    ) -> Option<Self> {
        let n = weights.len();
        let k = self.feature_dim();
        let mut inputs = DMatrix::zeros(n, k + 1);
        debug_assert_eq!(features.nrows(), n, "one feature row per weight");
        // [1, φ₁] as whole columns (slices: nalgebra's element iterators are slow here).
        let data = inputs.as_mut_slice();
        data[..n].fill(1.0);
        if k > 0 {
            data[n..].copy_from_slice(&features.as_slice()[..n * k]);
        }
        let fit = crate::math::weighted_gaussian_fit(&inputs, actions, weights, 1e-12)?;
        let bias = fit.weights.row(0).transpose();
        let gain = fit.weights.rows(1, k).transpose();
        let ess = fit.effective_samples;
        // With fewer than d + 1 effective samples the ML covariance is rank-deficient (one
        // dominating sample collapses it to the floor): the old covariance makes up the missing
        // samples. Above d + 1 this adds nothing, so well-supported fits stay pure ML.
        let prior_weight = prior_weight + ((self.action_dim() + 1) as f64 - ess).max(0.0);
        let mut covariance = if prior_weight > 0.0 {
            (fit.covariance * ess + &self.covariance * prior_weight) / (ess + prior_weight)
        } else {
            fit.covariance
        };
        let scale = covariance
            .diagonal()
            .iter()
            .copied()
            .fold(0.0, f64::max)
            .max(1.0);
        let mut jitter = floor;
        for _ in 0..40 {
            let mut c = covariance.clone();
            for i in 0..c.nrows() {
                c[(i, i)] += jitter;
            }
            if let Ok(p) = Self::new(bias.clone(), gain.clone(), c) {
                return Some(p);
            }
            jitter = (jitter * 10.0).max(1e-14 * scale);
        }
        covariance.fill(0.0);
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// The in-place draw is `mean(features) + &L * z` for the same normals, bit for bit.
    #[test]
    fn sample_is_the_dense_expression() {
        let d = 7;
        let a = DMatrix::from_fn(d, d, |i, j| ((i * 3 + j * 5) % 7) as f64 * 0.1 - 0.3);
        let covariance = &a * a.transpose() + DMatrix::identity(d, d) * 0.2;
        let p = LinearGaussian::new(
            DVector::from_fn(d, |i, _| i as f64 * 0.7 - 2.0),
            DMatrix::from_fn(d, 2, |i, j| (i as f64 - j as f64) * 0.3),
            covariance,
        )
        .unwrap();
        let features = [0.25, -1.5];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut reference = rng.clone();
        for _ in 0..200 {
            let drawn = p.sample(&features, &mut rng);
            let z =
                DVector::from_iterator(d, (0..d).map(|_| StandardNormal.sample(&mut reference)));
            let expected = p.mean(&features) + &p.cholesky * z;
            let bits = |x: &DVector<f64>| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&drawn), bits(&expected));
        }
    }

    #[test]
    fn log_density_matches_the_closed_form_in_one_dimension() {
        let p = LinearGaussian::new(
            DVector::from_vec(vec![1.0]),
            DMatrix::from_row_slice(1, 1, &[2.0]),
            DMatrix::from_row_slice(1, 1, &[4.0]),
        )
        .unwrap();
        // mean = 1 + 2·0.5 = 2, σ = 2: log N(3 | 2, 4)
        let expected = -0.5 * (LN_2PI + 4f64.ln() + 0.25);
        assert!((p.log_density(&[0.5], &[3.0]) - expected).abs() < 1e-12);
    }

    #[test]
    fn batched_log_densities_match_the_single_ones() {
        let p = LinearGaussian::new(
            DVector::from_vec(vec![1.0, -2.0, 0.5]),
            DMatrix::from_row_slice(3, 2, &[0.5, 3.0, -1.0, 0.2, 0.0, 1.5]),
            DMatrix::from_row_slice(3, 3, &[1.0, 0.3, 0.1, 0.3, 0.5, -0.2, 0.1, -0.2, 2.0]),
        )
        .unwrap();
        let n = 7;
        let feats = DMatrix::from_fn(n, 2, |i, j| (i as f64 - 3.0) * 0.4 + j as f64);
        let acts = DMatrix::from_fn(n, 3, |i, j| (i * 3 + j) as f64 * 0.3 - 2.0);
        let batch = p.log_densities(&feats, &acts);
        for (i, log_density) in batch.iter().enumerate() {
            let f: Vec<f64> = feats.row(i).iter().copied().collect();
            let a: Vec<f64> = acts.row(i).iter().copied().collect();
            assert!((log_density - p.log_density(&f, &a)).abs() < 1e-12);
        }
    }

    #[test]
    fn refit_recovers_the_sampling_distribution() {
        let truth = LinearGaussian::new(
            DVector::from_vec(vec![1.0, -2.0]),
            DMatrix::from_row_slice(2, 1, &[0.5, 3.0]),
            DMatrix::from_row_slice(2, 2, &[1.0, 0.3, 0.3, 0.5]),
        )
        .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let mut feats = DMatrix::zeros(n, 1);
        let mut acts = DMatrix::zeros(n, 2);
        for i in 0..n {
            let s: f64 = rand::RngExt::random_range(&mut rng, -1.0..1.0);
            feats[(i, 0)] = s;
            let a = truth.sample(&[s], &mut rng);
            acts.row_mut(i).copy_from(&a.transpose());
        }
        let fit = truth.refit(&feats, &acts, &vec![1.0; n], 0.0, 0.0).unwrap();
        assert!((fit.bias() - truth.bias()).amax() < 0.05);
        assert!((fit.gain() - truth.gain()).amax() < 0.05);
        assert!((fit.covariance() - truth.covariance()).amax() < 0.05);
        assert!(fit.kl_to(&truth, &[0.3]) < 1e-3);
        assert_eq!(truth.kl_to(&truth, &[0.3]), 0.0);
    }

    #[test]
    fn a_dominating_sample_does_not_collapse_the_covariance() {
        let old = LinearGaussian::isotropic(DVector::from_vec(vec![0.0, 0.0]), 4.0, 0).unwrap();
        let feats = DMatrix::zeros(3, 0);
        let acts = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, -1.0, 2.0, 0.5, -0.5]);
        // One sample carries all the weight: ESS = 1 < d + 1 = 3, so 2 pseudo-samples of Σ_old.
        let fit = old
            .refit(&feats, &acts, &[1.0, 0.0, 0.0], 0.0, 0.0)
            .unwrap();
        assert!((fit.covariance()[(0, 0)] - 4.0 * 2.0 / 3.0).abs() < 1e-9);
        // Plenty of effective samples: pure ML.
        let fit = old
            .refit(&feats, &acts, &[1.0, 1.0, 1.0], 0.0, 0.0)
            .unwrap();
        let mean0 = (1.0 - 1.0 + 0.5) / 3.0;
        let var0 = ((1.0 - mean0) * (1.0 - mean0)
            + (-1.0 - mean0) * (-1.0 - mean0)
            + (0.5 - mean0) * (0.5 - mean0))
            / 3.0;
        assert!((fit.covariance()[(0, 0)] - var0).abs() < 1e-9);
    }

    #[test]
    fn kl_matches_the_closed_form() {
        let p = LinearGaussian::new(
            DVector::from_vec(vec![1.0, -2.0]),
            DMatrix::from_row_slice(2, 2, &[0.5, 3.0, -1.0, 0.2]),
            DMatrix::from_row_slice(2, 2, &[1.0, 0.3, 0.3, 0.5]),
        )
        .unwrap();
        let q = LinearGaussian::new(
            DVector::from_vec(vec![0.2, -1.0]),
            DMatrix::from_row_slice(2, 2, &[0.1, 2.0, 0.4, -0.3]),
            DMatrix::from_row_slice(2, 2, &[2.0, -0.4, -0.4, 0.8]),
        )
        .unwrap();
        let phi = [0.7, -1.3];
        let q_inv = q.covariance().clone().try_inverse().unwrap();
        let gap = q.mean(&phi) - p.mean(&phi);
        let expected = 0.5
            * ((&q_inv * p.covariance()).trace() + (gap.transpose() * &q_inv * &gap)[(0, 0)] - 2.0
                + q.covariance().determinant().ln()
                - p.covariance().determinant().ln());
        assert!(
            (p.kl_to(&q, &phi) - expected).abs() < 1e-12,
            "{} vs {expected}",
            p.kl_to(&q, &phi)
        );
        let feats = DMatrix::from_row_slice(2, 2, &[0.7, -1.3, 0.0, 2.0]);
        let batch = p.kl_terms(&q).at_batch(&feats);
        assert!((batch[0] - expected).abs() < 1e-12);
        assert!((batch[1] - p.kl_to(&q, &[0.0, 2.0])).abs() < 1e-12);
    }

    #[test]
    fn rejects_bad_parameters() {
        let bad = LinearGaussian::new(
            DVector::from_vec(vec![0.0]),
            DMatrix::zeros(1, 0),
            DMatrix::from_row_slice(1, 1, &[-1.0]),
        );
        assert!(matches!(bad, Err(Error::NotPositiveDefinite { .. })));
        let nan = LinearGaussian::isotropic(DVector::from_vec(vec![f64::NAN]), 1.0, 0);
        assert!(matches!(nan, Err(Error::NonFinite { .. })));
    }
}
