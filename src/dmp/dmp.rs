//! The multi-joint Dynamic Movement Primitive of SPEC.md §3 and its configuration.

use serde::{Deserialize, Serialize};

use super::basis::BasisFunctions;
use super::canonical::CanonicalSystem;
use super::trajectory::Trajectory;
use crate::{Error, Result};

/// Largest value of 2c + k (c = α_z/steps, k = α_zβ_z/steps², the damping and stiffness times dt
/// and dt²) for which semi-implicit Euler on τ²ÿ = α_z(β_z(g − y) − τẏ) is stable.
///
/// The Euler step is the linear map M with det M = 1 − c and trace M = 2 − c − k; by the Jury
/// criterion its eigenvalues lie inside the unit circle iff k > 0 and 1 + trace + det > 0, i.e.
/// 2c + k < 4. Since τ = steps·dt, the condition does not depend on dt.
const EULER_STABILITY_LIMIT: f64 = 4.0;

/// Parameters of a DMP rollout. Default = SPEC.md §3 (the reaching task of thesis §5.2).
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
            return invalid("alpha_z", self.alpha_z.to_string(), "must be positive and finite");
        }
        if !(self.beta_z.is_finite() && self.beta_z > 0.0) {
            return invalid("beta_z", self.beta_z.to_string(), "must be positive and finite");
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

/// A Dynamic Movement Primitive with one transformation system per joint (SPEC.md §3):
///
/// τ²ÿ = α_z(β_z(g − y) − τẏ) + f(x),  f(x) = x · Σψᵢ(x)wᵢ / Σψᵢ(x),  x(t) = exp(−2t/τ),  τ = T,
///
/// integrated with semi-implicit Euler (ẏ += dt·ÿ; then y += dt·ẏ) from y(0) = y₀, ẏ(0) = 0.
/// All joints share the phase and the basis functions; each has its own weights. The action
/// vector is the weights, joint-major: joint 0's n weights, then joint 1's, and so on.
///
/// The phase is evaluated in closed form at each step time and the normalised basis activations
/// of every step are tabulated at construction, so a rollout costs one n-term dot product per
/// joint and step.
#[derive(Debug, Clone, PartialEq)]
pub struct Dmp {
    config: DmpConfig,
    joints: usize,
    canonical: CanonicalSystem,
    basis: BasisFunctions,
    /// x(tₖ) · ψᵢ(x(tₖ)) / Σⱼψⱼ(x(tₖ)) for k = 0..=steps (row-major, n per row), so that
    /// f at step k for weights w is the dot product of row k with w.
    forcing_table: Vec<f64>,
}

impl Dmp {
    /// A DMP for `joints` joints. Fails if `joints` is 0 or the configuration is invalid.
    pub fn new(joints: usize, config: DmpConfig) -> Result<Self> {
        if joints == 0 {
            return Err(Error::InvalidParameter {
                name: "joints",
                value: joints.to_string(),
                reason: "a DMP needs at least one joint".into(),
            });
        }
        config.validate()?;
        let canonical = CanonicalSystem::new(config.duration());
        let basis = BasisFunctions::new(config.basis_functions, config.dt, &canonical)?;
        let mut forcing_table = Vec::with_capacity((config.steps + 1) * basis.len());
        for step in 0..=config.steps {
            let x = canonical.phase(step as f64 * config.dt);
            forcing_table.extend(basis.normalized_activations(x).iter().map(|a| x * a));
        }
        Ok(Self {
            config,
            joints,
            canonical,
            basis,
            forcing_table,
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &DmpConfig {
        &self.config
    }

    /// Number of joints.
    #[must_use]
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// Length of the weight (action) vector: joints × basis functions.
    #[must_use]
    pub fn weight_count(&self) -> usize {
        self.joints * self.basis.len()
    }

    /// The phase x(t).
    #[must_use]
    pub fn canonical(&self) -> &CanonicalSystem {
        &self.canonical
    }

    /// The basis functions shared by all joints.
    #[must_use]
    pub fn basis(&self) -> &BasisFunctions {
        &self.basis
    }

    /// Rolls the DMP out from `y0` (at rest) towards `goal` with the joint-major `weights`.
    ///
    /// See [`Trajectory`] for which time each row refers to.
    pub fn rollout(&self, y0: &[f64], goal: &[f64], weights: &[f64]) -> Result<Trajectory> {
        let mut trajectory = Trajectory::new();
        self.rollout_into(y0, goal, weights, &mut trajectory)?;
        Ok(trajectory)
    }

    /// [`Dmp::rollout`] into an existing trajectory, reusing its buffers (no allocation once
    /// they have grown to size). On error `out` is left unchanged.
    pub fn rollout_into(
        &self,
        y0: &[f64],
        goal: &[f64],
        weights: &[f64],
        out: &mut Trajectory,
    ) -> Result<()> {
        self.check_inputs(y0, goal, weights)?;
        let DmpConfig {
            steps,
            dt,
            alpha_z,
            beta_z,
            ..
        } = self.config;
        let n = self.basis.len();
        let tau = self.canonical.tau();
        let inv_tau2 = 1.0 / (tau * tau);
        out.reshape(self.joints, steps, dt);
        // The final-state buffers double as the running state (y, ẏ) of the integration.
        out.final_positions.copy_from_slice(y0);
        out.final_velocities.fill(0.0);

        for step in 0..=steps {
            let table_row = &self.forcing_table[step * n..(step + 1) * n];
            for joint in 0..self.joints {
                let joint_weights = &weights[joint * n..(joint + 1) * n];
                let forcing: f64 = table_row.iter().zip(joint_weights).map(|(a, w)| a * w).sum();
                let y = out.final_positions[joint];
                let v = out.final_velocities[joint];
                let acceleration =
                    (alpha_z * (beta_z * (goal[joint] - y) - tau * v) + forcing) * inv_tau2;
                if step == steps {
                    out.final_accelerations[joint] = acceleration;
                    continue;
                }
                let index = step * self.joints + joint;
                out.positions[index] = y;
                out.velocities[index] = v;
                out.accelerations[index] = acceleration;
                // Semi-implicit (symplectic) Euler: the new velocity moves the position.
                let v_next = v + dt * acceleration;
                out.final_velocities[joint] = v_next;
                out.final_positions[joint] = y + dt * v_next;
            }
        }
        Ok(())
    }

    fn check_inputs(&self, y0: &[f64], goal: &[f64], weights: &[f64]) -> Result<()> {
        for (what, values) in [("y0", y0), ("goal", goal)] {
            if values.len() != self.joints {
                return Err(Error::DmpJointCount {
                    what,
                    expected: self.joints,
                    got: values.len(),
                });
            }
        }
        if weights.len() != self.weight_count() {
            return Err(Error::DmpWeightCount {
                expected: self.weight_count(),
                got: weights.len(),
                joints: self.joints,
                basis_functions: self.basis.len(),
            });
        }
        for (what, values) in [("y0", y0), ("goal", goal), ("weights", weights)] {
            if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(Error::DmpNonFinite { what, index, value });
            }
        }
        Ok(())
    }
}
