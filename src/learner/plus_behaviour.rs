//! LHiREPS-plus's tests on what options *do* ([`super::LHiRepsPlus`], docs/lhireps-plus.md,
//! "Behaviour"): a Gaussian fit of each option's responsibility-weighted behaviour descriptors
//! ([`crate::learner::Batch::behaviours`]) with its covariance floored, the symmetric KL between
//! two fits (redundancy) and the Mahalanobis distance of a sample's behaviour to a fit
//! (explained).

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use super::plus_rule::floored_covariance;

/// The floor of every behaviour fit: diag(`fraction`² · v_j), v_j the variance of behaviour
/// coordinate j over `behaviours` (the trial's first batch). A coordinate that did not vary
/// takes 10⁻¹² of the largest variance (or 1 when nothing varied), so that the floor is always
/// positive definite.
#[must_use]
pub(crate) fn behaviour_floor(behaviours: &DMatrix<f64>, fraction: f64) -> DMatrix<f64> {
    let n = behaviours.nrows().max(1) as f64;
    let variances: Vec<f64> = behaviours
        .column_iter()
        .map(|c| {
            let mean = c.sum() / n;
            c.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n
        })
        .collect();
    let largest = variances.iter().copied().fold(0.0, f64::max);
    let smallest_allowed = if largest > 0.0 { largest * 1e-12 } else { 1.0 };
    let diagonal = DVector::from_iterator(
        variances.len(),
        variances
            .iter()
            .map(|v| fraction * fraction * v.max(smallest_allowed)),
    );
    DMatrix::from_diagonal(&diagonal)
}

/// A Gaussian fit of behaviours: mean, covariance (floored) and its inverse.
#[derive(Debug, Clone)]
pub(crate) struct BehaviourFit {
    mean: DVector<f64>,
    covariance: DMatrix<f64>,
    inverse: DMatrix<f64>,
}

impl BehaviourFit {
    /// The fit of the rows of `behaviours` (N × d_b) weighted by `weights`, its covariance
    /// floored at `floor` in the Loewner order. `None` when the weights sum to (almost) nothing
    /// (an option no sample is attributed to does nothing the batch saw) or the floor is not
    /// positive definite.
    #[must_use]
    pub(crate) fn weighted(
        behaviours: &DMatrix<f64>,
        weights: &[f64],
        floor: &DMatrix<f64>,
    ) -> Option<Self> {
        let total: f64 = weights.iter().sum();
        if total.is_nan() || total <= 1e-12 {
            return None;
        }
        let (n, d) = behaviours.shape();
        // Entry by entry, the arithmetic of `mean += row · w/T` and
        // `Σ += (gap gapᵀ) · w/T` without a vector or matrix allocated per row (that was a sixth
        // of an LHiREPS-plus update with behaviours).
        let column = |j: usize| &behaviours.as_slice()[j * n..(j + 1) * n];
        let mut mean = DVector::zeros(d);
        for (j, m) in mean.iter_mut().enumerate() {
            for (b, w) in column(j).iter().zip(weights) {
                *m += b * (*w / total);
            }
        }
        let mut covariance = DMatrix::zeros(d, d);
        let mut gap = vec![0.0; d];
        for (i, w) in weights.iter().enumerate() {
            let share = *w / total;
            for (j, g) in gap.iter_mut().enumerate() {
                *g = behaviours[(i, j)] - mean[j];
            }
            for b in 0..d {
                for a in 0..d {
                    covariance[(a, b)] += gap[a] * gap[b] * share;
                }
            }
        }
        Self::with_covariance(mean, &covariance, floor)
    }

    /// A fit at one behaviour with the floor as its covariance (a re-initialised option, before
    /// it has samples of its own).
    #[must_use]
    pub(crate) fn at(behaviour: &[f64], floor: &DMatrix<f64>) -> Option<Self> {
        let d = behaviour.len();
        Self::with_covariance(
            DVector::from_column_slice(behaviour),
            &DMatrix::zeros(d, d),
            floor,
        )
    }

    fn with_covariance(
        mean: DVector<f64>,
        covariance: &DMatrix<f64>,
        floor: &DMatrix<f64>,
    ) -> Option<Self> {
        let covariance = floored_covariance(covariance, floor)?;
        let inverse = nalgebra::Cholesky::new(covariance.clone())?.inverse();
        mean.iter()
            .chain(inverse.iter())
            .all(|v| v.is_finite())
            .then_some(Self {
                mean,
                covariance,
                inverse,
            })
    }

    /// (b − m)ᵀ Σ⁻¹ (b − m).
    #[must_use]
    pub(crate) fn mahalanobis_sq(&self, behaviour: &[f64]) -> f64 {
        let gap = DVector::from_column_slice(behaviour) - &self.mean;
        (gap.transpose() * &self.inverse * &gap)[0]
    }

    /// The behaviour's dimension d_b.
    #[must_use]
    pub(crate) fn dim(&self) -> usize {
        self.mean.len()
    }
}

/// KL(a‖b) + KL(b‖a) = ½[tr(Σ_b⁻¹Σ_a) + tr(Σ_a⁻¹Σ_b) − 2d] + ½ Δᵀ(Σ_a⁻¹ + Σ_b⁻¹)Δ, Δ = m_a − m_b.
#[must_use]
pub(crate) fn symmetric_kl(a: &BehaviourFit, b: &BehaviourFit) -> f64 {
    let d = a.dim() as f64;
    let trace = ((&b.inverse * &a.covariance).trace() + (&a.inverse * &b.covariance).trace()
        - 2.0 * d)
        / 2.0;
    let gap = &a.mean - &b.mean;
    let spread = &a.inverse + &b.inverse;
    (trace + 0.5 * (gap.transpose() * spread * &gap)[0]).max(0.0)
}

/// The behaviour tests of one update: every option's fit, and the thresholds.
#[derive(Debug, Clone)]
pub(crate) struct BehaviourJudge {
    /// Per option: the fit of its responsibility-weighted behaviours (`None`: no sample is
    /// attributed to it).
    fits: Vec<Option<BehaviourFit>>,
    floor: DMatrix<f64>,
    /// Symmetric KL below which two fits are redundant: `behaviour_redundancy` · d_b.
    redundancy: f64,
    /// Mahalanobis² within which a fit explains a behaviour: `behaviour_radius`² · d_b.
    limit: f64,
}

impl BehaviourJudge {
    /// The fits of every option o to `behaviours` (N × d_b) weighted by column o of
    /// `responsibilities` (N × K, the old q(o|s,a)), floored at `floor`.
    #[must_use]
    pub(crate) fn new(
        behaviours: &DMatrix<f64>,
        responsibilities: &DMatrix<f64>,
        floor: DMatrix<f64>,
        redundancy: f64,
        radius: f64,
    ) -> Self {
        let d = behaviours.ncols() as f64;
        // One task per option: each fit reads only its own column.
        let fits = (0..responsibilities.ncols())
            .into_par_iter()
            .map(|o| {
                BehaviourFit::weighted(behaviours, responsibilities.column(o).as_slice(), &floor)
            })
            .collect();
        Self {
            fits,
            floor,
            redundancy: redundancy * d,
            limit: radius * radius * d,
        }
    }

    /// The first of `kept` whose fit is redundant with option o's, and their symmetric KL.
    #[must_use]
    pub(crate) fn twin(&self, o: usize, kept: &[usize]) -> Option<(usize, f64)> {
        let mine = self.fits.get(o)?.as_ref()?;
        kept.iter()
            .filter_map(|&j| Some((j, symmetric_kl(mine, self.fits.get(j)?.as_ref()?))))
            .find(|(_, kl)| *kl < self.redundancy)
    }

    /// The fits of the options `kept`.
    #[must_use]
    pub(crate) fn fits_of(&self, kept: &[usize]) -> Vec<BehaviourFit> {
        kept.iter()
            .filter_map(|&o| self.fits.get(o).cloned().flatten())
            .collect()
    }

    /// The fit of a re-initialised option at `behaviour` (the floor around it).
    #[must_use]
    pub(crate) fn fit_at(&self, behaviour: &[f64]) -> Option<BehaviourFit> {
        BehaviourFit::at(behaviour, &self.floor)
    }

    /// Whether one of `fits` explains `behaviour`.
    #[must_use]
    pub(crate) fn explains(&self, fits: &[BehaviourFit], behaviour: &[f64]) -> bool {
        fits.iter()
            .any(|f| f.dim() == behaviour.len() && f.mahalanobis_sq(behaviour) <= self.limit)
    }

    /// The items, in the caller's order (best first), that a diverse archive of at most `size`
    /// keeps: each one unless an earlier kept one, as a fit at the floor around its behaviour,
    /// explains it (the floor and radius of [`Self::explains`]).
    #[must_use]
    pub(crate) fn spaced<T>(
        &self,
        items: impl IntoIterator<Item = T>,
        behaviour: impl Fn(&T) -> &[f64],
        size: usize,
    ) -> Vec<T> {
        let mut kept = Vec::new();
        let mut fits: Vec<BehaviourFit> = Vec::new();
        for item in items {
            if kept.len() >= size {
                break;
            }
            let b = behaviour(&item);
            if !self.explains(&fits, b) {
                fits.extend(self.fit_at(b));
                kept.push(item);
            }
        }
        kept
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_floor_is_a_fraction_of_each_coordinates_spread() {
        let b = DMatrix::from_row_slice(4, 2, &[0.0, 5.0, 2.0, 5.0, 0.0, 5.0, 2.0, 5.0]);
        let f = behaviour_floor(&b, 0.5);
        assert!((f[(0, 0)] - 0.25).abs() < 1e-12, "{f}");
        assert!(f[(1, 1)] > 0.0 && f[(1, 1)] < 1e-12, "{f}");
        let constant = behaviour_floor(&DMatrix::from_element(3, 1, 7.0), 0.5);
        assert!((constant[(0, 0)] - 0.25).abs() < 1e-12);
    }

    #[test]
    fn the_weighted_fit_has_the_bits_of_the_matrix_expressions() {
        let (n, d) = (57, 4);
        let value = |i: usize| ((i as f64 + 0.3) * 0.618_033_988_75).fract() * 4.0 - 2.0;
        let b = DMatrix::from_fn(n, d, |i, j| value(i * d + j));
        let weights: Vec<f64> = (0..n).map(|i| value(1000 + i).abs()).collect();
        let total: f64 = weights.iter().sum();
        let mut mean = DVector::zeros(d);
        for (row, w) in b.row_iter().zip(&weights) {
            mean += row.transpose() * (*w / total);
        }
        let mut covariance = DMatrix::zeros(d, d);
        for (row, w) in b.row_iter().zip(&weights) {
            let gap = row.transpose() - &mean;
            covariance += &gap * gap.transpose() * (*w / total);
        }
        let floor = DMatrix::from_diagonal_element(d, d, 1e-3);
        let expected = BehaviourFit::with_covariance(mean, &covariance, &floor).unwrap();
        let fit = BehaviourFit::weighted(&b, &weights, &floor).unwrap();
        let bits = |m: &DMatrix<f64>| m.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fit.covariance), bits(&expected.covariance));
        assert_eq!(bits(&fit.inverse), bits(&expected.inverse));
        let mean_bits = |f: &BehaviourFit| f.mean.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(mean_bits(&fit), mean_bits(&expected));
    }

    #[test]
    fn a_weighted_fit_follows_the_weights_and_keeps_the_floor() {
        let b = DMatrix::from_row_slice(3, 1, &[0.0, 10.0, 20.0]);
        let floor = DMatrix::from_element(1, 1, 1.0);
        let fit = BehaviourFit::weighted(&b, &[0.0, 1.0, 0.0], &floor).unwrap();
        assert!((fit.mahalanobis_sq(&[10.0])).abs() < 1e-12);
        assert!((fit.mahalanobis_sq(&[12.0]) - 4.0).abs() < 1e-12);
        let wide = BehaviourFit::weighted(&b, &[1.0, 0.0, 1.0], &floor).unwrap();
        assert!((wide.mahalanobis_sq(&[20.0]) - 1.0).abs() < 1e-12);
        assert!(BehaviourFit::weighted(&b, &[0.0; 3], &floor).is_none());
    }

    /// Three options on 1-D behaviours: 0 and 1 do the same (around 0), 2 does something
    /// else (around 10); no sample is attributed to a fourth.
    fn judge() -> BehaviourJudge {
        let behaviours = DMatrix::from_row_slice(6, 1, &[0.0, 0.1, -0.1, 0.05, 10.0, 10.1]);
        let responsibilities = DMatrix::from_row_slice(
            6,
            4,
            &[
                1.0, 0.0, 0.0, 0.0, //
                1.0, 0.0, 0.0, 0.0, //
                0.0, 1.0, 0.0, 0.0, //
                0.0, 1.0, 0.0, 0.0, //
                0.0, 0.0, 1.0, 0.0, //
                0.0, 0.0, 1.0, 0.0,
            ],
        );
        let floor = DMatrix::from_element(1, 1, 0.25);
        BehaviourJudge::new(&behaviours, &responsibilities, floor, 1.0, 3.0)
    }

    #[test]
    fn the_judge_finds_the_twin_among_the_kept_and_nothing_for_an_empty_option() {
        let j = judge();
        let (twin, kl) = j.twin(1, &[2, 0]).unwrap();
        assert_eq!(twin, 0);
        assert!(kl < 1.0, "{kl}");
        assert!(j.twin(2, &[0, 1]).is_none());
        assert!(j.twin(3, &[0, 1, 2]).is_none());
        assert_eq!(j.fits_of(&[0, 3, 2]).len(), 2);
    }

    #[test]
    fn a_behaviour_is_explained_within_the_radius_of_a_kept_fit() {
        let j = judge();
        let kept = j.fits_of(&[0]);
        // At the floor (σ = 0.5) the radius 3 reaches 1.5 from the fit's mean 0.05.
        assert!(j.explains(&kept, &[1.5]));
        assert!(!j.explains(&kept, &[1.6]));
        assert!(!j.explains(&kept, &[10.0]));
        assert!(
            !j.explains(&kept, &[0.0, 0.0]),
            "another dimension explains nothing"
        );
        let mut with_born = kept.clone();
        with_born.extend(j.fit_at(&[10.0]));
        assert!(j.explains(&with_born, &[10.0]));
    }

    #[test]
    fn a_diverse_archive_keeps_one_sample_per_neighbourhood_best_first() {
        let j = judge();
        // At the floor (σ = 0.5) a kept sample explains everything within 1.5 of it.
        let behaviours: [&[f64]; 6] = [&[0.0], &[1.4], &[5.0], &[1.6], &[-0.2], &[10.0]];
        let spaced = |size| j.spaced(behaviours.iter().enumerate(), |(_, b)| b, size);
        let kept = |size| spaced(size).into_iter().map(|(i, _)| i).collect::<Vec<_>>();
        assert_eq!(kept(64), vec![0, 2, 3, 5]);
        assert_eq!(kept(2), vec![0, 2]);
        assert!(kept(0).is_empty());
    }

    #[test]
    fn symmetric_kl_of_floored_points_is_the_squared_gap() {
        let floor = DMatrix::from_diagonal_element(2, 2, 0.25);
        let a = BehaviourFit::at(&[0.0, 0.0], &floor).unwrap();
        let b = BehaviourFit::at(&[1.0, 0.0], &floor).unwrap();
        assert!((symmetric_kl(&a, &b) - 4.0).abs() < 1e-12);
        assert!(symmetric_kl(&a, &a).abs() < 1e-12);
    }
}
