//! Gaussian basis functions in phase space: centres, widths and (normalised) activations.

use super::canonical::CanonicalSystem;
use crate::{Error, Result};

/// Width factor (our choice, docs/defaults.md): hᵢ = `WIDTH_FACTOR` / (cᵢ₊₁ − cᵢ)².
///
/// 1.5 makes neighbouring Gaussians cross at exp(−1.5/4) ≈ 0.69 of their peak, so the
/// normalised mixture is smooth without the basis functions being indistinguishable.
pub const WIDTH_FACTOR: f64 = 1.5;

/// Width of the single basis function of a one-function DMP, which has no neighbour to
/// measure a spacing against. Any positive value gives the same forcing term, because the
/// normalised activation of a lone basis function is 1 everywhere.
const LONE_WIDTH: f64 = 1.0;

/// The n Gaussian basis functions ψᵢ(x) = exp(−hᵢ(x − cᵢ)²) of one DMP joint (shared by all joints).
///
/// Centres sit at the phase of equally spaced times, cᵢ = x(tᵢ) with tᵢ = linspace(t₀, τ, n),
/// so they are equally spaced in time, not in phase. Widths are hᵢ = 1.5/(cᵢ₊₁ − cᵢ)², the
/// last copying the one before it (docs/defaults.md).
#[derive(Debug, Clone, PartialEq)]
pub struct BasisFunctions {
    centres: Vec<f64>,
    widths: Vec<f64>,
}

impl BasisFunctions {
    /// `count` basis functions whose centres are the phases at times linspace(`first_time`, τ, `count`).
    ///
    /// The reaching task uses `first_time` = dt. Fails with [`Error::InvalidParameter`] when `count` is 0,
    /// when `first_time` is not in (0, τ], or when several centres would coincide
    /// (`first_time` = τ with `count` > 1), which would make the widths infinite.
    pub fn new(count: usize, first_time: f64, canonical: &CanonicalSystem) -> Result<Self> {
        let tau = canonical.tau();
        if count == 0 {
            return Err(Error::InvalidParameter {
                name: "basis_functions",
                value: count.to_string(),
                reason: "a DMP needs at least one basis function".into(),
            });
        }
        if !(tau.is_finite() && tau > 0.0) {
            return Err(Error::InvalidParameter {
                name: "tau",
                value: tau.to_string(),
                reason: "the movement duration must be positive and finite".into(),
            });
        }
        let in_range = first_time.is_finite() && first_time > 0.0 && first_time <= tau;
        if !in_range || (count > 1 && first_time >= tau) {
            return Err(Error::InvalidParameter {
                name: "first_time",
                value: first_time.to_string(),
                reason: format!(
                    "the first basis centre time must lie in (0, τ = {tau}), or (0, τ] for one basis function"
                ),
            });
        }

        let centres: Vec<f64> = (0..count)
            .map(|i| canonical.phase(linspace_point(first_time, tau, count, i)))
            .collect();
        let mut widths: Vec<f64> = centres
            .windows(2)
            .map(|pair| WIDTH_FACTOR / (pair[1] - pair[0]).powi(2))
            .collect();
        widths.push(widths.last().copied().unwrap_or(LONE_WIDTH));
        Ok(Self { centres, widths })
    }

    /// Number of basis functions n.
    #[must_use]
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    /// Always false: construction rejects zero basis functions.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// Centres cᵢ in phase space, decreasing (the phase decays with time).
    #[must_use]
    pub fn centres(&self) -> &[f64] {
        &self.centres
    }

    /// Widths hᵢ.
    #[must_use]
    pub fn widths(&self) -> &[f64] {
        &self.widths
    }

    /// The raw activation ψᵢ(x) = exp(−hᵢ(x − cᵢ)²); `None` if `i` is out of range.
    #[must_use]
    pub fn activation(&self, i: usize, x: f64) -> Option<f64> {
        Some((-self.widths.get(i)? * (x - self.centres[i]).powi(2)).exp())
    }

    /// The normalised activations ψᵢ(x) / Σⱼ ψⱼ(x), which sum to 1.
    ///
    /// Computed with the largest exponent subtracted, so that narrow basis functions (many of
    /// them) far from `x` do not underflow to 0/0.
    #[must_use]
    pub fn normalized_activations(&self, x: f64) -> Vec<f64> {
        let exponents: Vec<f64> = self
            .centres
            .iter()
            .zip(&self.widths)
            .map(|(c, h)| -h * (x - c).powi(2))
            .collect();
        let max = exponents.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut activations: Vec<f64> = exponents.iter().map(|e| (e - max).exp()).collect();
        let sum: f64 = activations.iter().sum();
        for a in &mut activations {
            *a /= sum;
        }
        activations
    }

    /// The forcing term f(x) = x · Σψᵢwᵢ / Σψᵢ of one joint (no (g − y₀) factor: joints that start at their goal would freeze).
    ///
    /// Fails with [`Error::ShapeMismatch`] unless `weights` has one entry per basis function.
    pub fn forcing(&self, x: f64, weights: &[f64]) -> Result<f64> {
        if weights.len() != self.len() {
            return Err(Error::ShapeMismatch {
                what: "DMP weights",
                expected: format!("{} (one per basis function)", self.len()),
                found: weights.len().to_string(),
            });
        }
        let mixture: f64 = self
            .normalized_activations(x)
            .iter()
            .zip(weights)
            .map(|(a, w)| a * w)
            .sum();
        Ok(x * mixture)
    }
}

/// Point `i` of numpy's linspace(start, end, count) (start itself when count is 1).
fn linspace_point(start: f64, end: f64, count: usize, i: usize) -> f64 {
    if count < 2 {
        return start;
    }
    start + (end - start) * i as f64 / (count - 1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec_basis() -> BasisFunctions {
        // The reaching task: 5 basis functions, dt = 0.01, τ = T = 1.
        BasisFunctions::new(5, 0.01, &CanonicalSystem::new(1.0)).unwrap()
    }

    #[test]
    fn centres_are_phases_of_equally_spaced_times() {
        let basis = spec_basis();
        // tᵢ = linspace(0.01, 1, 5) = 0.01, 0.2575, 0.505, 0.7525, 1.0.
        let times: [f64; 5] = [0.01, 0.2575, 0.505, 0.7525, 1.0];
        for (c, t) in basis.centres().iter().zip(times) {
            assert!((c - (-2.0 * t).exp()).abs() < 1e-15, "{c} vs exp(-2·{t})");
        }
        // Hand-checked values: exp(−0.02) and exp(−2).
        assert!((basis.centres()[0] - 0.980_198_673_306_755_3).abs() < 1e-15);
        assert!((basis.centres()[4] - 0.135_335_283_236_612_7).abs() < 1e-15);
    }

    #[test]
    fn widths_follow_the_spacing_and_the_last_copies_the_previous() {
        let basis = spec_basis();
        let c = basis.centres();
        for i in 0..4 {
            let expected = 1.5 / (c[i + 1] - c[i]).powi(2);
            assert!((basis.widths()[i] - expected).abs() <= 1e-12 * expected);
        }
        assert_eq!(basis.widths()[4], basis.widths()[3]);
        // c₀ − c₁ = exp(−0.02) − exp(−0.515) ≈ 0.38269, so h₀ ≈ 10.2419.
        assert!(
            (basis.widths()[0] - 10.241_856_7).abs() < 1e-6,
            "{}",
            basis.widths()[0]
        );
    }

    #[test]
    fn activation_peaks_at_its_centre() {
        let basis = spec_basis();
        for i in 0..basis.len() {
            let c = basis.centres()[i];
            assert_eq!(basis.activation(i, c), Some(1.0));
            assert!(basis.activation(i, c + 0.05).unwrap() < 1.0);
        }
        assert_eq!(basis.activation(5, 0.5), None);
    }

    #[test]
    fn normalised_activations_sum_to_one_even_far_from_all_centres() {
        let narrow = BasisFunctions::new(2000, 0.0005, &CanonicalSystem::new(1.0)).unwrap();
        for x in [1.0, 0.5, 0.135, 0.0, 10.0] {
            let sum: f64 = narrow.normalized_activations(x).iter().sum();
            assert!((sum - 1.0).abs() < 1e-12, "x = {x}: sum {sum}");
        }
    }

    #[test]
    fn forcing_is_phase_times_weighted_mean() {
        let basis = spec_basis();
        // Equal weights: the normalised mixture is that weight, so f = x·w.
        let f = basis.forcing(0.6, &[3.0; 5]).unwrap();
        assert!((f - 0.6 * 3.0).abs() < 1e-12);
        assert!(matches!(
            basis.forcing(0.6, &[1.0; 4]),
            Err(Error::ShapeMismatch { what: "DMP weights", expected, found })
                if expected.starts_with("5 ") && found == "4"
        ));
    }

    #[test]
    fn one_basis_function_and_bad_arguments() {
        let cs = CanonicalSystem::new(1.0);
        let lone = BasisFunctions::new(1, 1.0, &cs).unwrap();
        assert_eq!(lone.widths(), &[LONE_WIDTH]);
        assert!((lone.forcing(0.3, &[2.0]).unwrap() - 0.6).abs() < 1e-15);
        assert!(BasisFunctions::new(0, 0.01, &cs).is_err());
        assert!(BasisFunctions::new(3, 1.0, &cs).is_err());
        assert!(BasisFunctions::new(3, 0.0, &cs).is_err());
        assert!(BasisFunctions::new(3, f64::NAN, &cs).is_err());
        assert!(BasisFunctions::new(3, 0.01, &CanonicalSystem::new(0.0)).is_err());
    }
}
