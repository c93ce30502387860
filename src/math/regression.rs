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
                // A constant column of ones (the bias) needs plain dot products.
                let ones = xa.iter().all(|v| *v == 1.0);
                let product = |y: &[f64]| {
                    if ones {
                        simd::dot(weights, y)
                    } else {
                        simd::weighted_dot(weights, xa, y)
                    }
                };
                for b in a..d {
                    let v = product(inputs.column(b).as_slice());
                    xtwx[(a, b)] = v;
                    xtwx[(b, a)] = v;
                }
                for j in 0..targets.ncols() {
                    xtwy[(a, j)] = product(targets.column(j).as_slice());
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
    let n = targets.nrows();
    let covariance = simd::dispatch(
        #[inline(always)]
        || {
            // Residual columns scaled by √w, then Σ_jl = ⟨√w r_j, √w r_l⟩, a block of rows at a
            // time: a reused 256-row buffer instead of an N × d copy per fit.
            const BLOCK: usize = 256;
            let root: Vec<f64> = w.iter().map(|w| w.sqrt()).collect();
            let constant: Vec<bool> = (0..inputs.ncols())
                .map(|a| inputs.column(a).iter().all(|v| *v == 1.0))
                .collect();
            let mut buffer = vec![0.0; BLOCK * dy];
            let mut covariance = DMatrix::zeros(dy, dy);
            for start in (0..n).step_by(BLOCK) {
                let len = BLOCK.min(n - start);
                for j in 0..dy {
                    let column = &mut buffer[j * BLOCK..j * BLOCK + len];
                    column.copy_from_slice(&targets.as_slice()[j * n + start..j * n + start + len]);
                    for a in 0..inputs.ncols() {
                        let b = coefficients[(a, j)];
                        if constant[a] {
                            column.iter_mut().for_each(|r| *r -= b);
                        } else {
                            let x = &inputs.as_slice()[a * n + start..a * n + start + len];
                            simd::axpy(-b, x, column);
                        }
                    }
                    column
                        .iter_mut()
                        .zip(&root[start..start + len])
                        .for_each(|(r, s)| *r *= s);
                }
                for j in 0..dy {
                    let rj = &buffer[j * BLOCK..j * BLOCK + len];
                    for l in j..dy {
                        covariance[(j, l)] += simd::dot(rj, &buffer[l * BLOCK..l * BLOCK + len]);
                    }
                }
            }
            for j in 0..dy {
                for l in 0..j {
                    covariance[(j, l)] = covariance[(l, j)];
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
