//! The parameters of a DMP rollout and their validation.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// Largest value of 2c + k (c = α_z/steps, k = α_zβ_z/steps², the damping and stiffness times dt
/// and dt²) for which semi-implicit Euler on τ²ÿ = α_z(β_z(g − y) − τẏ) is stable.
///
/// The Euler step is the linear map M with det M = 1 − c and trace M = 2 − c − k; by the Jury
/// criterion its eigenvalues lie inside the unit circle iff k > 0 and 1 + trace + det > 0, i.e.
/// 2c + k < 4. Since τ = steps·dt, the condition does not depend on dt.
const EULER_STABILITY_LIMIT: f64 = 4.0;

/// Parameters of a DMP rollout. Default: the reaching task of thesis §5.2 (docs/defaults.md).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DmpConfig {
    /// Number of control steps; the movement lasts T = τ = steps · dt. Default 100.
    pub steps: usize,
    /// Control and integration period in seconds. Default 0.01.
    pub dt: f64,
    /// Basis functions per joint. Default 5 (thesis §5.2).
    pub basis_functions: usize,
    /// Damping gain α_z. Default 25 (with β_z = α_z/4 the system is critically damped).
    pub alpha_z: f64,
    /// Stiffness gain β_z. Default 6.25.
    pub beta_z: f64,
}

impl Default for DmpConfig {
    fn default() -> Self {
        Self {
            steps: 100,
            dt: 0.01,
            basis_functions: 5,
            alpha_z: 25.0,
            beta_z: 6.25,
        }
    }
}

impl DmpConfig {
    /// Movement duration T = steps · dt, which is also the DMP time constant τ.
    #[must_use]
    pub fn duration(&self) -> f64 {
        self.steps as f64 * self.dt
    }

    /// Checks every field, and that semi-implicit Euler is stable for these gains and steps
    /// (an unstable integrator would return exploding references without any other symptom).
    ///
    /// Fails with [`Error::InvalidParameter`] naming the first offending field.
    pub fn validate(&self) -> Result<()> {
        let invalid = |name: &'static str, value: String, reason: &str| {
            Err(Error::InvalidParameter {
                name,
                value,
                reason: reason.into(),
            })
        };
        if self.steps == 0 {
            return invalid("steps", self.steps.to_string(), "needs at least one step");
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return invalid("dt", self.dt.to_string(), "must be positive and finite");
        }
        if self.basis_functions == 0 {
            return invalid(
                "basis_functions",
                self.basis_functions.to_string(),
                "needs at least one basis function",
            );
        }
        if self.basis_functions > 1 && self.steps < 2 {
            return invalid(
                "steps",
                self.steps.to_string(),
                "with several basis functions the centre times linspace(dt, T, n) need T > dt",
            );
        }
        if !(self.alpha_z.is_finite() && self.alpha_z > 0.0) {
            return invalid(
                "alpha_z",
                self.alpha_z.to_string(),
                "must be positive and finite",
            );
        }
        if !(self.beta_z.is_finite() && self.beta_z > 0.0) {
            return invalid(
                "beta_z",
                self.beta_z.to_string(),
                "must be positive and finite",
            );
        }
        if !self.duration().is_finite() {
            return invalid("dt", self.dt.to_string(), "steps · dt overflows");
        }
        let steps = self.steps as f64;
        let damping_dt = self.alpha_z / steps;
        let stiffness_dt2 = self.alpha_z * self.beta_z / (steps * steps);
        if 2.0 * damping_dt + stiffness_dt2 >= EULER_STABILITY_LIMIT {
            return invalid(
                "steps",
                self.steps.to_string(),
                &format!(
                    "semi-implicit Euler is unstable: 2·α_z/steps + α_z·β_z/steps² = {} must be < 4 \
                     (use more steps or smaller gains)",
                    2.0 * damping_dt + stiffness_dt2
                ),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_the_spec() {
        let c = DmpConfig::default();
        assert_eq!((c.steps, c.dt, c.basis_functions), (100, 0.01, 5));
        assert_eq!((c.alpha_z, c.beta_z), (25.0, 6.25));
        assert!((c.duration() - 1.0).abs() < 1e-12);
        assert!(c.validate().is_ok());
    }

    #[test]
    fn invalid_configs_name_the_parameter() {
        let name_of = |config: DmpConfig| match config.validate() {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("{config:?}: {other:?}"),
        };
        let base = DmpConfig::default();
        assert_eq!(name_of(DmpConfig { steps: 0, ..base }), "steps");
        assert_eq!(name_of(DmpConfig { dt: 0.0, ..base }), "dt");
        assert_eq!(
            name_of(DmpConfig {
                dt: f64::NAN,
                ..base
            }),
            "dt"
        );
        assert_eq!(
            name_of(DmpConfig {
                basis_functions: 0,
                ..base
            }),
            "basis_functions"
        );
        assert_eq!(
            name_of(DmpConfig {
                alpha_z: -1.0,
                ..base
            }),
            "alpha_z"
        );
        assert_eq!(
            name_of(DmpConfig {
                beta_z: f64::INFINITY,
                ..base
            }),
            "beta_z"
        );
        assert_eq!(name_of(DmpConfig { steps: 1, ..base }), "steps");
        // Too few steps for the gains: 2·25/15 + 156.25/225 ≈ 4.03 ≥ 4 would explode.
        assert_eq!(name_of(DmpConfig { steps: 15, ..base }), "steps");
        let gentle = DmpConfig {
            steps: 1,
            basis_functions: 1,
            alpha_z: 1.0,
            beta_z: 0.25,
            ..base
        };
        assert!(gentle.validate().is_ok());
    }

    /// Spectral radius of the unforced semi-implicit Euler map for `steps` steps (τ = steps·dt,
    /// so dt drops out): M = [[1 − k, 1 − c], [−k, 1 − c]] on (y − g, dt·ẏ) with c = α_z/steps
    /// and k = α_zβ_z/steps².
    fn euler_spectral_radius(config: &DmpConfig) -> f64 {
        let n = config.steps as f64;
        let c = config.alpha_z / n;
        let k = config.alpha_z * config.beta_z / (n * n);
        let (trace, det) = (2.0 - c - k, 1.0 - c);
        let discriminant = trace * trace / 4.0 - det;
        if discriminant < 0.0 {
            det.sqrt()
        } else {
            (trace / 2.0).abs() + discriminant.sqrt()
        }
    }

    #[test]
    fn stability_check_matches_the_spectral_radius() {
        // 2·25/N + 156.25/N² < 4 holds from N = 16 on (the root is N ≈ 15.09).
        for steps in [2, 10, 15, 16, 17, 100, 1000] {
            let config = DmpConfig {
                steps,
                ..DmpConfig::default()
            };
            let stable = euler_spectral_radius(&config) < 1.0;
            assert_eq!(config.validate().is_ok(), stable, "steps = {steps}");
        }
        assert!(DmpConfig {
            steps: 16,
            ..DmpConfig::default()
        }
        .validate()
        .is_ok());
    }

    #[test]
    fn config_round_trips_through_json_and_fills_defaults() {
        let config = DmpConfig {
            basis_functions: 8,
            alpha_z: 30.0,
            ..DmpConfig::default()
        };
        let json = serde_json::to_string(&config).unwrap();
        assert_eq!(serde_json::from_str::<DmpConfig>(&json).unwrap(), config);
        let partial: DmpConfig = serde_json::from_str(r#"{"steps": 200}"#).unwrap();
        assert_eq!(
            partial,
            DmpConfig {
                steps: 200,
                ..DmpConfig::default()
            }
        );
        assert!(serde_json::from_str::<DmpConfig>(r#"{"stepz": 200}"#).is_err());
    }
}
