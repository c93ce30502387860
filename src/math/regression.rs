//! Weighted least squares and weighted Gaussian fits (the M-step of every learner).

use nalgebra::DMatrix;

use super::simd;

/// `argmin_W Σᵢ wᵢ ‖yᵢ − Wᵀxᵢ‖² + ridge ‖W‖²`, rows of `inputs` are xᵢ, rows of `targets` yᵢ.
/// Returns `W` (inputs × outputs) or `None` when the normal equations are singular.
#[must_use]
pub fn weighted_least_squares(
    inputs: &DMatrix<f64>,
    targets: &DMatrix<f64>,
    weights: &[f64],
    ridge: f64,
) -> Option<DMatrix<f64>> {
    let d = inputs.ncols();
    // Every entry of XᵀWX and XᵀWY is a weighted dot product of two contiguous columns.
    let (xtwx, xtwy) = simd::dispatch(
        #[inline(always)]
        || {
            let mut xtwx = DMatrix::zeros(d, d);
            let mut xtwy = DMatrix::zeros(d, targets.ncols());
            for a in 0..d {
                let xa = inputs.column(a);
                let xa = xa.as_slice();
                for b in a..d {
                    let v = simd::weighted_dot(weights, xa, inputs.column(b).as_slice());
                    xtwx[(a, b)] = v;
                    xtwx[(b, a)] = v;
                }
                for j in 0..targets.ncols() {
                    xtwy[(a, j)] = simd::weighted_dot(weights, xa, targets.column(j).as_slice());
                }
            }
            (xtwx, xtwy)
        },
    );
    let mut xtwx = xtwx;
    for i in 0..d {
        xtwx[(i, i)] += ridge;
    }
    xtwx.cholesky().map(|c| c.solve(&xtwy))
}

/// A weighted linear-Gaussian fit y ~ N(Wᵀx, Σ).
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianFit {
    /// Regression matrix (inputs × outputs).
    pub weights: DMatrix<f64>,
    /// Weighted ML covariance of the residuals (symmetrised, not yet floored).
    pub covariance: DMatrix<f64>,
    /// Kish effective sample size `(Σw)²/Σw²`.
    pub effective_samples: f64,
}

/// Weighted maximum-likelihood fit of a linear-Gaussian model. `weights` need not be normalised.
/// `None` when the weights have no mass or the regression is singular.
#[must_use]
pub fn weighted_gaussian_fit(
    inputs: &DMatrix<f64>,
    targets: &DMatrix<f64>,
    weights: &[f64],
    ridge: f64,
) -> Option<GaussianFit> {
    let total: f64 = weights.iter().sum();
    if total.is_nan() || total <= 0.0 || !total.is_finite() {
        return None;
    }
    let w: Vec<f64> = weights.iter().map(|w| w / total).collect();
    let coefficients = weighted_least_squares(inputs, targets, &w, ridge)?;
    let dy = targets.ncols();
    let covariance = simd::dispatch(
        #[inline(always)]
        || {
            // Residual columns scaled by √w, then Σ_jl = ⟨√w r_j, √w r_l⟩.
            let root: Vec<f64> = w.iter().map(|w| w.sqrt()).collect();
            let mut residual = targets.clone();
            let n = targets.nrows();
            let data = residual.as_mut_slice();
            for (j, column) in data.chunks_exact_mut(n.max(1)).take(dy).enumerate() {
                for a in 0..inputs.ncols() {
                    simd::axpy(-coefficients[(a, j)], inputs.column(a).as_slice(), column);
                }
                column.iter_mut().zip(&root).for_each(|(r, s)| *r *= s);
            }
            let mut covariance = DMatrix::zeros(dy, dy);
            for j in 0..dy {
                for l in j..dy {
                    let v = simd::dot(&data[j * n..(j + 1) * n], &data[l * n..(l + 1) * n]);
                    covariance[(j, l)] = v;
                    covariance[(l, j)] = v;
                }
            }
            covariance
        },
    );
    let sum_sq: f64 = w.iter().map(|w| w * w).sum();
    Some(GaussianFit {
        weights: coefficients,
        covariance,
        effective_samples: 1.0 / sum_sq,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_an_exact_linear_map() {
        let x = DMatrix::from_row_slice(4, 2, &[1.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0, 3.0]);
        let y = DMatrix::from_row_slice(4, 1, &[1.0, 3.0, 5.0, 7.0]);
        let fit = weighted_gaussian_fit(&x, &y, &[1.0, 2.0, 3.0, 4.0], 0.0).unwrap();
        assert!((fit.weights[(0, 0)] - 1.0).abs() < 1e-12);
        assert!((fit.weights[(1, 0)] - 2.0).abs() < 1e-12);
        assert!(fit.covariance[(0, 0)].abs() < 1e-20);
    }

    #[test]
    fn weighted_variance_of_a_constant_model() {
        let x = DMatrix::from_element(3, 1, 1.0);
        let y = DMatrix::from_row_slice(3, 1, &[0.0, 1.0, 2.0]);
        let fit = weighted_gaussian_fit(&x, &y, &[1.0, 0.0, 1.0], 0.0).unwrap();
        assert!((fit.weights[(0, 0)] - 1.0).abs() < 1e-12);
        assert!((fit.covariance[(0, 0)] - 1.0).abs() < 1e-12);
        assert!((fit.effective_samples - 2.0).abs() < 1e-12);
        assert!(weighted_gaussian_fit(&x, &y, &[0.0; 3], 0.0).is_none());
    }
}
