//! The pure parts of LHiREPS-plus's birth–death step ([`super::LHiRepsPlus`]): covariances
//! floored at the initial one, the symmetric KL that tests two options for redundancy, the
//! Mahalanobis test of whether an option explains a sample, and the gating row that gives a
//! re-initialised option the share 1/K.

use nalgebra::{DMatrix, DVector};

use crate::math::{log_sum_exp_rows_except, weighted_least_squares};
use crate::policy::LinearGaussian;
use crate::Result;

/// Σ floored at Σ₀ in the Loewner order: Σ̃ = L₀ V max(Λ, 1) Vᵀ L₀ᵀ, where L₀L₀ᵀ = Σ₀ and
/// VΛVᵀ = L₀⁻¹ Σ L₀⁻ᵀ. Σ̃ ⪰ Σ and Σ̃ ⪰ Σ₀; Σ̃ = Σ₀ when Σ ⪯ Σ₀ (an option narrower than at the
/// start in every direction), Σ̃ = Σ when Σ ⪰ Σ₀. `None` when Σ₀ is not positive definite.
#[must_use]
pub(crate) fn floored_covariance(
    covariance: &DMatrix<f64>,
    floor: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let l0 = nalgebra::Cholesky::new(floor.clone())?.l();
    let half = l0.solve_lower_triangular(covariance)?; // L₀⁻¹ Σ
    let whitened = l0.solve_lower_triangular(&half.transpose())?; // L₀⁻¹ Σ L₀⁻ᵀ (symmetric)
    let whitened = (&whitened + whitened.transpose()) * 0.5;
    let eigen = whitened.symmetric_eigen();
    let lifted = DVector::from_iterator(
        eigen.eigenvalues.len(),
        eigen.eigenvalues.iter().map(|l| l.max(1.0)),
    );
    let inner =
        &eigen.eigenvectors * DMatrix::from_diagonal(&lifted) * eigen.eigenvectors.transpose();
    let out = &l0 * inner * l0.transpose();
    Some((&out + out.transpose()) * 0.5)
}

/// The option with its covariance floored at `floor` ([`floored_covariance`]); mean unchanged.
pub(crate) fn floored(option: &LinearGaussian, floor: &DMatrix<f64>) -> Result<LinearGaussian> {
    let covariance = floored_covariance(option.covariance(), floor).ok_or(
        crate::Error::NotPositiveDefinite {
            what: "respawn covariance",
        },
    )?;
    LinearGaussian::new(option.bias().clone(), option.gain().clone(), covariance)
}

/// E_s [KL(a‖b) + KL(b‖a)] over the rows φ₁(sᵢ) of `features` (N × d₁).
#[must_use]
pub(crate) fn symmetric_kl(a: &LinearGaussian, b: &LinearGaussian, features: &DMatrix<f64>) -> f64 {
    let n = features.nrows().max(1) as f64;
    let forward: f64 = a.kl_terms(b).at_batch(features).iter().sum();
    let backward: f64 = b.kl_terms(a).at_batch(features).iter().sum();
    (forward + backward) / n
}

/// (aᵢ − μ(sᵢ))ᵀ Σ⁻¹ (aᵢ − μ(sᵢ)) for every row, from the option's log-densities.
#[must_use]
pub(crate) fn mahalanobis_sq(
    option: &LinearGaussian,
    features: &DMatrix<f64>,
    actions: &DMatrix<f64>,
) -> Vec<f64> {
    let constant = option.action_dim() as f64 * LN_2PI + option.log_det();
    option
        .log_densities(features, actions)
        .iter()
        .map(|l| (-2.0 * l - constant).max(0.0))
        .collect()
}

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// The gating row of option `o` that gives it π(o|s) = 1/K at every row of `features` (N × d₂)
/// while the other rows keep their scores: the least-squares fit over the rows of the score
/// t(s) = log(1/(K−1)) + log Σ_{k≠o} exp(θ_kᵀφ₂(s)) (exact when t lies in the span of φ₂, as
/// for a gating on a constant feature alone). `None` when the fit fails.
#[must_use]
pub(crate) fn uniform_share_row(
    parameters: &DMatrix<f64>,
    features: &DMatrix<f64>,
    o: usize,
) -> Option<DVector<f64>> {
    let k = parameters.nrows();
    if k < 2 || features.ncols() == 0 {
        return None;
    }
    let scores = features * parameters.transpose(); // N × K
    let offset = (1.0 / (k as f64 - 1.0)).ln();
    let others = log_sum_exp_rows_except(&scores, Some(o));
    let targets =
        DMatrix::from_iterator(features.nrows(), 1, others.iter().map(|lse| offset + lse));
    let weights = vec![1.0; features.nrows()];
    let fit = weighted_least_squares(features, &targets, &weights, 1e-12)?;
    let row = fit.column(0).into_owned();
    row.iter().all(|v| v.is_finite()).then_some(row)
}

/// A seed from the bits of the batch's rewards and a counter (FNV-1a): the fallback respawn's
/// randomness, so that a run is deterministic for its seed without an RNG in the learner.
#[must_use]
pub(crate) fn batch_seed(rewards: &[f64], counter: u64) -> u64 {
    let mut hash: u64 = 0xcbf2_9ce4_8422_2325;
    for word in rewards
        .iter()
        .map(|r| r.to_bits())
        .chain(std::iter::once(counter))
    {
        for byte in word.to_le_bytes() {
            hash ^= u64::from(byte);
            hash = hash.wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    hash
}

/// Whether an option's score is dominated by the best option's on a batch of costs: every reward
/// ≤ 0 (0 the ideal), the best option's score `best` < 0, and `score` < `ratio` · `best`, i.e. the
/// option's mean cost more than `ratio` times the best option's. On rewards of either sign a
/// ratio of scores has no meaning (a shift changes it), so the test never fires there.
#[must_use]
pub(crate) fn dominated_cost(score: f64, best: f64, ratio: f64, all_costs: bool) -> bool {
    all_costs && best < 0.0 && score < ratio * best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::log_sum_exp;

    fn option(mean: &[f64], variances: &[f64]) -> LinearGaussian {
        LinearGaussian::new(
            DVector::from_column_slice(mean),
            DMatrix::zeros(mean.len(), 0),
            DMatrix::from_diagonal(&DVector::from_column_slice(variances)),
        )
        .unwrap()
    }

    #[test]
    fn the_floor_lifts_only_the_narrow_directions() {
        let sigma = DMatrix::from_diagonal(&DVector::from_vec(vec![0.01, 4.0]));
        let floor = DMatrix::from_diagonal_element(2, 2, 0.25);
        let f = floored_covariance(&sigma, &floor).unwrap();
        let expected = DMatrix::from_diagonal(&DVector::from_vec(vec![0.25, 4.0]));
        assert!((f - expected).abs().max() < 1e-12);
        // A correlated Σ: Σ̃ − Σ and Σ̃ − Σ₀ are positive semi-definite.
        let sigma = DMatrix::from_row_slice(2, 2, &[1.0, 0.9, 0.9, 1.0]);
        let f = floored_covariance(&sigma, &floor).unwrap();
        for lower in [&sigma, &floor] {
            let gap = (&f - lower).symmetric_eigen();
            assert!(gap.eigenvalues.min() > -1e-12, "{}", gap.eigenvalues);
        }
    }

    #[test]
    fn symmetric_kl_of_equal_covariances_is_the_squared_mean_gap() {
        let a = option(&[0.0], &[0.25]);
        let b = option(&[1.0], &[0.25]);
        let features = DMatrix::zeros(3, 0);
        assert!((symmetric_kl(&a, &b, &features) - 4.0).abs() < 1e-12);
        assert!(symmetric_kl(&a, &a, &features).abs() < 1e-12);
    }

    #[test]
    fn mahalanobis_matches_the_definition() {
        let a = option(&[1.0, -1.0], &[0.25, 4.0]);
        let actions = DMatrix::from_row_slice(2, 2, &[1.5, -1.0, 1.0, 3.0]);
        let m = mahalanobis_sq(&a, &DMatrix::zeros(2, 0), &actions);
        assert!(
            (m[0] - 1.0).abs() < 1e-12 && (m[1] - 4.0).abs() < 1e-12,
            "{m:?}"
        );
    }

    #[test]
    fn the_share_row_gives_one_over_k() {
        let parameters = DMatrix::from_row_slice(3, 1, &[2.0, -1.0, 0.5]);
        let features = DMatrix::from_element(4, 1, 1.0);
        let row = uniform_share_row(&parameters, &features, 1).unwrap();
        let mut p = parameters.clone();
        p.row_mut(1).copy_from(&row.transpose());
        let scores: Vec<f64> = p.column(0).iter().copied().collect();
        let share = (scores[1] - log_sum_exp(&scores)).exp();
        assert!((share - 1.0 / 3.0).abs() < 1e-12, "{share}");
    }

    #[test]
    fn the_seed_depends_on_every_bit() {
        let a = batch_seed(&[1.0, 2.0], 0);
        assert_eq!(a, batch_seed(&[1.0, 2.0], 0));
        assert_ne!(a, batch_seed(&[1.0, 2.000_000_000_000_001], 0));
        assert_ne!(a, batch_seed(&[1.0, 2.0], 1));
    }

    #[test]
    fn dominated_compares_costs_only_on_batches_of_costs() {
        // Mean cost 600 against the best option's 100: six times, dominated at ratio 5.
        assert!(dominated_cost(-600.0, -100.0, 5.0, true));
        assert!(!dominated_cost(-400.0, -100.0, 5.0, true));
        // Exactly the ratio is not more than it.
        assert!(!dominated_cost(-500.0, -100.0, 5.0, true));
        // A perfect best option (cost 0) gives no ratio, and rewards above 0 no costs.
        assert!(!dominated_cost(-600.0, 0.0, 5.0, true));
        assert!(!dominated_cost(-600.0, -100.0, 5.0, false));
    }
}
