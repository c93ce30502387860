//! Numerical building blocks: log-sum-exp, softmax, the REPS-family dual and its solver,
//! weighted regression and Gaussian fits.

mod dual;
mod exp;
pub(crate) mod lanes;
mod newton;
mod regression;
pub mod simd;

pub(crate) use dual::DualValue;
pub use dual::{DualEvaluation, DualProblem, Group};
pub use exp::{exp, exp_in_place, EXP_OVERFLOW, EXP_UNDERFLOW};
pub use newton::{
    minimize, minimize_staged, NewtonOptions, NewtonOutcome, NotFiniteAtStart, Staged, StopReason,
};
pub use regression::{weighted_gaussian_fit, weighted_least_squares, GaussianFit};

/// `log Σ exp(xᵢ)`, computed with the maximum subtracted. `-inf` for an empty slice or all `-inf`.
#[must_use]
#[inline]
pub fn log_sum_exp(values: &[f64]) -> f64 {
    simd::dispatch(
        #[inline(always)]
        || {
            let max = simd::max(values);
            if !max.is_finite() {
                return max;
            }
            // Sixteen partial sums of the branch-free exp, so that the loop vectorises.
            let mut acc = [0.0; 16];
            let chunks = values.chunks_exact(16);
            let rest: f64 = chunks.remainder().iter().map(|v| exp(v - max)).sum();
            for x in chunks {
                for l in 0..16 {
                    acc[l] += exp(x[l] - max);
                }
            }
            let total = acc.iter().sum::<f64>() + rest;
            max + total.ln()
        },
    )
}

/// The log-sum-exp of every row of an N × K matrix over its columns except `skip`: for row i,
/// exactly [`log_sum_exp`] of `(values[(i, j)])_{j ≠ skip}` in column order, to the bit. Works
/// down the columns, so that the exponentials of all rows run in SIMD lanes where a call per
/// row would take them one at a time (the rows of a gating are a few entries long).
#[must_use]
pub fn log_sum_exp_rows_except(values: &nalgebra::DMatrix<f64>, skip: Option<usize>) -> Vec<f64> {
    const CHUNK: usize = 16; // log_sum_exp's partial sums
    let (n, k) = values.shape();
    let columns: Vec<usize> = (0..k).filter(|&j| Some(j) != skip).collect();
    let full = columns.len() - columns.len() % CHUNK;
    let column = |j: usize| &values.as_slice()[j * n..(j + 1) * n];
    let mut max = vec![f64::NEG_INFINITY; n];
    for &j in &columns {
        for (m, v) in max.iter_mut().zip(column(j)) {
            *m = m.max(*v);
        }
    }
    simd::dispatch(
        #[inline(always)]
        || {
            // acc[l] sums the entries at positions l, l + 16, … of the full chunks; rest the
            // remainder in order, as log_sum_exp does.
            let mut acc = vec![[0.0; CHUNK]; if full > 0 { n } else { 0 }];
            let mut rest = vec![0.0; n];
            let mut shifted = vec![0.0; n];
            for (position, &j) in columns.iter().enumerate() {
                for ((s, v), m) in shifted.iter_mut().zip(column(j)).zip(&max) {
                    *s = v - m;
                }
                exp_in_place(&mut shifted);
                if position < full {
                    let l = position % CHUNK;
                    for (a, s) in acc.iter_mut().zip(&shifted) {
                        a[l] += s;
                    }
                } else {
                    for (r, s) in rest.iter_mut().zip(&shifted) {
                        *r += s;
                    }
                }
            }
            (0..n)
                .map(|i| {
                    if !max[i].is_finite() {
                        return max[i];
                    }
                    let partial = acc.get(i).map_or(0.0, |a| a.iter().sum::<f64>());
                    max[i] + (partial + rest[i]).ln()
                })
                .collect()
        },
    )
}

/// Normalises every row of an N × K matrix of log-masses in log space (`v − LSE(row)`), floored
/// at `floor`. Works down the columns, so that every pass is contiguous and vectorises.
pub fn log_normalise_rows(values: &mut nalgebra::DMatrix<f64>, floor: f64) {
    let (n, k) = values.shape();
    if k == 1 {
        // A row of one entry normalises to log 1 (what the general path gives, without N logs).
        values.as_mut_slice().fill(0.0_f64.max(floor));
        return;
    }
    let data = values.as_mut_slice();
    let mut max = vec![f64::NEG_INFINITY; n];
    for column in data.chunks_exact(n.max(1)).take(k) {
        for (m, v) in max.iter_mut().zip(column) {
            *m = m.max(*v);
        }
    }
    simd::dispatch(
        #[inline(always)]
        || {
            let mut total = vec![0.0; n];
            let mut shifted = vec![0.0; n];
            for column in data.chunks_exact(n.max(1)).take(k) {
                for ((s, v), m) in shifted.iter_mut().zip(column).zip(&max) {
                    *s = v - m;
                }
                exp_in_place(&mut shifted);
                for (t, s) in total.iter_mut().zip(&shifted) {
                    *t += s;
                }
            }
            // The log-sum-exp of each row; a row of one entry gives exactly that entry.
            for (m, t) in max.iter_mut().zip(&total) {
                *m += t.ln();
            }
            for column in data.chunks_exact_mut(n.max(1)).take(k) {
                for (v, lse) in column.iter_mut().zip(&max) {
                    *v = (*v - lse).max(floor);
                }
            }
        },
    );
}

/// Replaces log-weights by normalised weights `exp(xᵢ − LSE(x))`; returns the log-sum-exp.
/// All `-inf` input gives all-zero weights and returns `-inf`.
pub fn softmax_in_place(values: &mut [f64]) -> f64 {
    let lse = log_sum_exp(values);
    if !lse.is_finite() {
        values.iter_mut().for_each(|v| *v = 0.0);
        return lse;
    }
    values.iter_mut().for_each(|v| *v = (*v - lse).exp());
    lse
}

/// `Σ pᵢ log(pᵢ/qᵢ)` for two discrete distributions given as probabilities (terms with pᵢ = 0 vanish).
#[must_use]
pub fn kl_divergence(p: &[f64], q: &[f64]) -> f64 {
    p.iter()
        .zip(q)
        .filter(|(p, _)| **p > 0.0)
        .map(|(p, q)| p * (p.ln() - q.ln()))
        .sum()
}

/// Shannon entropy `−Σ pᵢ log pᵢ` in nats.
#[must_use]
pub fn entropy(p: &[f64]) -> f64 {
    -p.iter()
        .filter(|p| **p > 0.0)
        .map(|p| p * p.ln())
        .sum::<f64>()
}

/// Mean and population standard deviation; `(NaN, NaN)` for an empty slice.
#[must_use]
pub fn mean_std(values: &[f64]) -> (f64, f64) {
    if values.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_log_sum_exp_is_log_sum_exp_of_each_row_to_the_bit() {
        for k in [1, 2, 10, 16, 17, 18, 40] {
            let values = nalgebra::DMatrix::from_fn(7, k, |i, j| {
                ((i * 31 + j * 17) as f64 * 0.37).sin() * 30.0 - if j == 3 { 1e3 } else { 0.0 }
            });
            for skip in [None, Some(0), Some(k / 2)] {
                let rows = log_sum_exp_rows_except(&values, skip);
                for (i, lse) in rows.iter().enumerate() {
                    let row: Vec<f64> = (0..k)
                        .filter(|&j| Some(j) != skip)
                        .map(|j| values[(i, j)])
                        .collect();
                    assert_eq!(lse.to_bits(), log_sum_exp(&row).to_bits(), "k {k} {skip:?}");
                }
            }
        }
    }

    #[test]
    fn log_sum_exp_is_stable_for_large_values() {
        let v = [1000.0, 1000.0];
        assert!((log_sum_exp(&v) - (1000.0 + 2f64.ln())).abs() < 1e-12);
        let v = [-1000.0, -1000.0];
        assert!((log_sum_exp(&v) - (-1000.0 + 2f64.ln())).abs() < 1e-12);
        assert_eq!(log_sum_exp(&[]), f64::NEG_INFINITY);
        assert_eq!(log_sum_exp(&[f64::NEG_INFINITY]), f64::NEG_INFINITY);
    }

    #[test]
    fn rows_are_normalised_in_log_space() {
        let mut m =
            nalgebra::DMatrix::from_row_slice(3, 2, &[0.0, 0.0, 1000.0, 1001.0, -3.0, -1e5]);
        log_normalise_rows(&mut m, -1e4);
        assert!((m[(0, 0)] - 0.5f64.ln()).abs() < 1e-15);
        let lse = 1001.0 + (1.0 + (-1.0f64).exp()).ln();
        assert!((m[(1, 0)] - (1000.0 - lse)).abs() < 1e-12);
        assert_eq!(m[(2, 0)], 0.0);
        assert_eq!(m[(2, 1)], -1e4);
        let mut one = nalgebra::DMatrix::from_row_slice(2, 1, &[-7.25, 3.5]);
        log_normalise_rows(&mut one, -1e4);
        assert!(one.iter().all(|v| *v == 0.0));
    }

    #[test]
    fn softmax_sums_to_one() {
        let mut v = [1.0, 2.0, 3.0, -1e300];
        softmax_in_place(&mut v);
        assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!(v[2] > v[1] && v[1] > v[0] && v[3] == 0.0);
    }

    #[test]
    fn kl_and_entropy_of_known_distributions() {
        let u = [0.25; 4];
        assert!((entropy(&u) - 4f64.ln()).abs() < 1e-15);
        assert_eq!(kl_divergence(&u, &u), 0.0);
        let p = [1.0, 0.0, 0.0, 0.0];
        assert!((kl_divergence(&p, &u) - 4f64.ln()).abs() < 1e-15);
        assert_eq!(entropy(&p), 0.0);
    }
}
