//! The canonical system: the phase variable x(t) that drives every joint's forcing term.

/// Decay rate of the phase in units of 1/τ: x(t) = exp(−`PHASE_DECAY`·t/τ) (docs/defaults.md).
///
/// With 2, the phase falls from 1 at t = 0 to e⁻² ≈ 0.135 at t = τ, so the forcing term
/// (which is scaled by x) is still active at the end of the movement.
pub const PHASE_DECAY: f64 = 2.0;

/// The canonical system τẋ = −2x, x(0) = 1, solved in closed form.
///
/// The closed form is used instead of integrating the ODE so that the phase at a step time is
/// exact and does not depend on dt (x(t) = exp(−2t/τ)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CanonicalSystem {
    tau: f64,
}

impl CanonicalSystem {
    /// A canonical system with time constant `tau` (the movement duration T).
    ///
    /// `tau` is expected to be positive and finite; [`crate::dmp::DmpConfig::validate`] checks
    /// that before a DMP builds one.
    #[must_use]
    pub fn new(tau: f64) -> Self {
        Self { tau }
    }

    /// The time constant τ.
    #[must_use]
    pub fn tau(&self) -> f64 {
        self.tau
    }

    /// The phase x(t) = exp(−2t/τ) at time `t` (seconds since the start of the movement).
    #[must_use]
    pub fn phase(&self, t: f64) -> f64 {
        (-PHASE_DECAY * t / self.tau).exp()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_starts_at_one_and_ends_at_e_to_minus_two() {
        let cs = CanonicalSystem::new(1.5);
        assert_eq!(cs.phase(0.0), 1.0);
        assert!((cs.phase(1.5) - (-2.0f64).exp()).abs() < 1e-15);
    }

    #[test]
    fn phase_solves_the_canonical_ode() {
        // τẋ = −2x: check with a central difference.
        let cs = CanonicalSystem::new(0.8);
        let (t, h) = (0.3, 1e-6);
        let derivative = (cs.phase(t + h) - cs.phase(t - h)) / (2.0 * h);
        assert!((cs.tau() * derivative + 2.0 * cs.phase(t)).abs() < 1e-8);
    }
}
