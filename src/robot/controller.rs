//! The tracking controller shared by both backends: PD on the reference plus feedforward torque.
//!
//! Per step, with the reference `(q_r, q̇_r, q̈_r)` taken at the **start** of the step:
//! - feedforward `τ_ff = ID(q_r, q̇_r, q̈_r) + D q̇_r` (inverse dynamics of the reference,
//!   including the URDF damping, so that a perfect model needs no PD correction);
//! - PD `τ_pd = Kp (q_r + dt q̇_r − q') + Kd (q̇_r − q̇')`, evaluated **implicitly** on the
//!   end-of-step state `(q', q̇')`. This is what rapier's force-based motor does (its position
//!   target is pushed ahead by one (sub)step times the target velocity); the analytic backend
//!   solves the same implicit law in its integrator. An explicit PD at dt = 10 ms with these gains
//!   diverges on the 3-link arm, the implicit one is unconditionally stable for any Kp, Kd ≥ 0.
//! - Effort limits: `τ_ff` is clamped to ±effort and the PD part to ±(effort − |τ_ff|), so the
//!   total never exceeds the limit (rapier's motor clamp is symmetric, so this split is the
//!   closest one both backends can implement; it can be stricter than clamping the sum).

use serde::{Deserialize, Serialize};

use super::dynamics::ChainDynamics;
use crate::{Error, Result};

/// PD gains and whether to add the inverse-dynamics feedforward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackingGains {
    /// Proportional gain (N·m/rad), the same for every joint.
    pub kp: f64,
    /// Derivative gain (N·m·s/rad), the same for every joint.
    pub kd: f64,
    /// Add `τ_ff = ID(reference) + D q̇_ref`.
    pub feedforward: bool,
}

impl Default for TrackingGains {
    /// Default gains (our choice, docs/defaults.md): Kp = 200 N·m/rad, Kd = 20 N·m·s/rad, with feedforward.
    fn default() -> Self {
        Self {
            kp: 200.0,
            kd: 20.0,
            feedforward: true,
        }
    }
}

impl TrackingGains {
    /// With another proportional gain.
    #[must_use]
    pub fn with_kp(mut self, kp: f64) -> Self {
        self.kp = kp;
        self
    }

    /// With another derivative gain.
    #[must_use]
    pub fn with_kd(mut self, kd: f64) -> Self {
        self.kd = kd;
        self
    }

    /// With or without feedforward.
    #[must_use]
    pub fn with_feedforward(mut self, feedforward: bool) -> Self {
        self.feedforward = feedforward;
        self
    }

    /// Checks that both gains are finite and non-negative.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the bad gain.
    pub fn validate(&self) -> Result<()> {
        for (name, value) in [("kp", self.kp), ("kd", self.kd)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(Error::InvalidParameter {
                    name,
                    value: value.to_string(),
                    reason: "a gain must be finite and non-negative".into(),
                });
            }
        }
        Ok(())
    }
}

/// The reference of one control step, taken at the start of the step, in URDF joint coordinates.
#[derive(Debug, Clone, Copy)]
pub struct JointReference<'a> {
    /// Reference positions (rad).
    pub q: &'a [f64],
    /// Reference velocities (rad/s).
    pub qd: &'a [f64],
    /// Reference accelerations (rad/s²), used by the feedforward only.
    pub qdd: &'a [f64],
}

impl<'a> JointReference<'a> {
    /// A reference from its three parts.
    #[must_use]
    pub fn new(q: &'a [f64], qd: &'a [f64], qdd: &'a [f64]) -> Self {
        Self { q, qd, qdd }
    }

    /// Fails unless every part has `dof` entries.
    pub(crate) fn check(&self, dof: usize) -> Result<()> {
        for (what, x) in [
            ("reference q", self.q),
            ("reference qd", self.qd),
            ("reference qdd", self.qdd),
        ] {
            if x.len() != dof {
                return Err(Error::length(what, dof, x.len()));
            }
        }
        Ok(())
    }
}

/// Feedforward torques of `reference` into `ff`, and the PD torque bound left under each effort
/// limit into `pd_max`. Lengths must match the chain (checked by the callers).
pub(crate) fn feedforward(
    dynamics: &mut ChainDynamics,
    gains: &TrackingGains,
    reference: &JointReference<'_>,
    gravity: [f64; 2],
    effort: &[f64],
    ff: &mut [f64],
    pd_max: &mut [f64],
) {
    if gains.feedforward {
        dynamics.rnea_raw(reference.q, reference.qd, reference.qdd, gravity, ff);
        for (i, f) in ff.iter_mut().enumerate() {
            *f += dynamics.damping()[i] * reference.qd[i];
        }
    } else {
        ff.iter_mut().for_each(|f| *f = 0.0);
    }
    for i in 0..ff.len() {
        ff[i] = ff[i].clamp(-effort[i], effort[i]);
        pd_max[i] = (effort[i] - ff[i].abs()).max(0.0);
    }
}

/// The implicit PD law evaluated on the end-of-step state, for reporting applied torques.
#[must_use]
pub fn pd_torque(
    gains: &TrackingGains,
    dt: f64,
    q_ref: f64,
    qd_ref: f64,
    q_new: f64,
    qd_new: f64,
) -> f64 {
    gains.kp * (q_ref + dt * qd_ref - q_new) + gains.kd * (qd_ref - qd_new)
}
