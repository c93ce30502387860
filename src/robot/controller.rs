//! The tracking controller: PD on the reference plus feedforward torque, written once for every
//! backend ([`Tracker`] drives any [`ArmPhysics`]; the built-in backends fuse the same law into
//! their step, see [`super::simulator`]).
//!
//! Per step, with the reference `(q_r, q̇_r, q̈_r)` taken at the **start** of the step:
//! - feedforward `τ_ff = ID(q_r, q̇_r, q̈_r) + D q̇_r` (inverse dynamics of the reference,
//!   including the URDF damping, so that a perfect model needs no PD correction);
//! - PD `τ_pd = Kp (q_r + dt q̇_r − q') + Kd (q̇_r − q̇')`, evaluated **implicitly** on the
//!   end-of-step state `(q', q̇')`. This is what rapier's force-based motor does (its position
//!   target is pushed ahead by one (sub)step times the target velocity); the analytic backend
//!   solves the same implicit law in its integrator. An explicit PD at dt = 10 ms with these gains
//!   diverges on the 3-link arm, the implicit one is unconditionally stable for any Kp, Kd ≥ 0.
//!   [`Tracker`] gets `(q', q̇')` for a simulator it cannot look into by predicting them with the
//!   chain's own dynamics (the "stable PD" of Tan, Liu & Turk 2011) and applies the resulting
//!   torque as a constant over the step: on a simulator of the URDF dynamics that is the same law.
//! - Effort limits: `τ_ff` is clamped to ±effort and the PD part to ±(effort − |τ_ff|), so the
//!   total never exceeds the limit (rapier's motor clamp is symmetric, so this split is the
//!   closest one both backends can implement; it can be stricter than clamping the sum).

use serde::{Deserialize, Serialize};

use super::dynamics::ChainDynamics;
use super::model::PlanarChain;
use super::simulator::{ArmPhysics, SimConfig};
use crate::{Error, Result};

/// PD gains and whether to add the inverse-dynamics feedforward.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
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
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] naming the part of the wrong length.
    #[inline]
    pub fn check(&self, dof: usize) -> Result<()> {
        // The common case without building the named list (this runs every step of every arm).
        if self.q.len() == dof && self.qd.len() == dof && self.qdd.len() == dof {
            return Ok(());
        }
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

/// PD + feedforward tracking for any [`ArmPhysics`]: computes the torques of the law in the
/// module documentation from the simulator's state and applies them with
/// [`ArmPhysics::step_torque`], held constant over the step.
///
/// The implicit PD needs the end-of-step state, which a black-box simulator cannot give before it
/// steps; the tracker predicts it with the chain's [`ChainDynamics`] (semi-implicit Euler, the
/// URDF damping implicit). On a simulator of the URDF dynamics the applied torque is therefore
/// the implicit law's, stable for any gains; on one that differs from the URDF (contacts, other
/// friction) the PD is still the stable one, the feedforward only as good as the URDF. Position
/// limits and the analytic backend's speed bound are the simulator's business, not the tracker's.
/// After construction, steps do not allocate.
#[derive(Debug, Clone)]
pub struct Tracker {
    pub(crate) dynamics: ChainDynamics,
    gains: TrackingGains,
    dt: f64,
    gravity: [f64; 2],
    pub(crate) effort: Vec<f64>,
    pub(crate) ff: Vec<f64>,
    pub(crate) pd_max: Vec<f64>,
    bias: Vec<f64>,
    /// Row-major n × n system of the implicit solve (scratch the analytic backend reuses).
    pub(crate) system: Vec<f64>,
    /// Accelerations of the last solve (scratch the analytic backend reuses).
    pub(crate) acc: Vec<f64>,
    /// The PD torque of each joint fixed at its bound in the last solve, if it hit it.
    pub(crate) clamp: Vec<Option<f64>>,
    tau: Vec<f64>,
}

impl Tracker {
    /// A tracker of `chain` with the gains, step, gravity and effort limits of `config`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad config.
    pub fn new(chain: &PlanarChain, config: &SimConfig) -> Result<Self> {
        config.validate()?;
        let n = chain.dof();
        Ok(Self {
            dynamics: ChainDynamics::new(chain),
            gains: config.gains,
            dt: config.dt,
            gravity: chain.gravity_in_plane(config.gravity_world),
            effort: chain
                .joints()
                .iter()
                .map(|j| {
                    if config.enforce_effort_limits {
                        j.limits.effort
                    } else {
                        f64::INFINITY
                    }
                })
                .collect(),
            ff: vec![0.0; n],
            pd_max: vec![0.0; n],
            bias: vec![0.0; n],
            system: vec![0.0; n * n],
            acc: vec![0.0; n],
            clamp: vec![None; n],
            tau: vec![0.0; n],
        })
    }

    /// The gains in use.
    #[must_use]
    pub fn gains(&self) -> TrackingGains {
        self.gains
    }

    /// Changes the gains (takes effect at the next step).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for negative or non-finite gains.
    pub fn set_gains(&mut self, gains: TrackingGains) -> Result<()> {
        gains.validate()?;
        self.gains = gains;
        Ok(())
    }

    /// The control step (s) the tracker predicts over.
    #[must_use]
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// The torques of the last [`Self::torque`] or [`Self::step`] (zero after [`Self::clear`]).
    #[must_use]
    pub fn applied_torque(&self) -> &[f64] {
        &self.tau
    }

    /// Zeroes the reported torques (at the start of an episode).
    pub fn clear(&mut self) {
        self.tau.iter_mut().for_each(|t| *t = 0.0);
    }

    /// The joint torques that track `reference` from the state `(q, q̇)` over one step.
    ///
    /// # Errors
    /// [`Error::ShapeMismatch`] for a state or reference of the wrong size;
    /// [`Error::Simulation`] if the chain's mass matrix is not positive definite at `q`.
    pub fn torque(
        &mut self,
        q: &[f64],
        qd: &[f64],
        reference: &JointReference<'_>,
    ) -> Result<&[f64]> {
        let n = self.tau.len();
        for (what, x) in [("simulator q", q), ("simulator qd", qd)] {
            if x.len() != n {
                return Err(Error::length(what, n, x.len()));
            }
        }
        reference.check(n)?;
        self.feedforward(reference);
        self.solve(q, qd, Some((reference.q, reference.qd)))?;
        for i in 0..n {
            let pd = self.clamp[i].unwrap_or_else(|| {
                let qd_new = qd[i] + self.dt * self.acc[i];
                let q_new = q[i] + self.dt * qd_new;
                pd_torque(
                    &self.gains,
                    self.dt,
                    reference.q[i],
                    reference.qd[i],
                    q_new,
                    qd_new,
                )
            });
            self.tau[i] = self.ff[i] + pd;
        }
        Ok(&self.tau)
    }

    /// One step of `physics` tracking `reference`: [`Self::torque`] at its current state, then
    /// [`ArmPhysics::step_torque`].
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] if the simulator's step is not the tracker's; as
    /// [`Self::torque`]; whatever the simulator's step reports.
    pub fn step<P: ArmPhysics + ?Sized>(
        &mut self,
        physics: &mut P,
        reference: &JointReference<'_>,
    ) -> Result<()> {
        check_same_dt(physics.dt(), self.dt)?;
        self.torque(physics.q(), physics.qd(), reference)?;
        physics.step_torque(&self.tau)
    }

    /// `self.ff` and `self.pd_max` for `reference` (lengths checked by the callers).
    pub(crate) fn feedforward(&mut self, reference: &JointReference<'_>) {
        feedforward(
            &mut self.dynamics,
            &self.gains,
            reference,
            self.gravity,
            &self.effort,
            &mut self.ff,
            &mut self.pd_max,
        );
    }

    /// Solves one step from `(q, q̇)` for the torques `self.ff` plus, on joints where `pd` is
    /// given, the implicit PD towards `(q_r, q̇_r)`; writes the accelerations into `self.acc`
    /// (see the analytic backend's documentation for the system).
    pub(crate) fn solve(
        &mut self,
        q: &[f64],
        qd: &[f64],
        pd: Option<(&[f64], &[f64])>,
    ) -> Result<()> {
        let n = q.len();
        let dt = self.dt;
        let TrackingGains { kp, kd, .. } = self.gains;
        self.dynamics.bias_raw(q, qd, self.gravity, &mut self.bias);
        // Same q as the bias pass: reuse its kinematics.
        self.dynamics.mass_matrix_from_kinematics();
        self.clamp.iter_mut().for_each(|c| *c = None);
        // Each pass clamps at least one more joint or stops, so n + 1 passes suffice.
        for _ in 0..=n {
            self.system.copy_from_slice(self.dynamics.matrix());
            let damping = self.dynamics.damping();
            for i in 0..n {
                self.system[i * n + i] += dt * damping[i];
                self.acc[i] = self.ff[i] - self.bias[i] - damping[i] * qd[i];
                match (pd, self.clamp[i]) {
                    (Some((q_r, qd_r)), None) => {
                        self.system[i * n + i] += dt * kd + dt * dt * kp;
                        self.acc[i] += kp * (q_r[i] + dt * qd_r[i] - q[i] - dt * qd[i])
                            + kd * (qd_r[i] - qd[i]);
                    }
                    (Some(_), Some(bound)) => self.acc[i] += bound,
                    (None, _) => {}
                }
            }
            if !ChainDynamics::solve_spd(n, &mut self.system, &mut self.acc) {
                return Err(Error::Simulation {
                    reason: "mass matrix not positive definite".into(),
                });
            }
            let Some((q_r, qd_r)) = pd else {
                return Ok(());
            };
            let mut changed = false;
            for i in 0..n {
                if self.clamp[i].is_some() {
                    continue;
                }
                let qd_new = qd[i] + dt * self.acc[i];
                let q_new = q[i] + dt * qd_new;
                let tau = pd_torque(&self.gains, dt, q_r[i], qd_r[i], q_new, qd_new);
                if tau.abs() > self.pd_max[i] {
                    self.clamp[i] = Some(self.pd_max[i].copysign(tau));
                    changed = true;
                }
            }
            if !changed {
                break;
            }
        }
        Ok(())
    }
}

/// `Ok` when a simulator steps by the tracker's dt, else the error naming both.
pub(crate) fn check_same_dt(simulator: f64, tracker: f64) -> Result<()> {
    if simulator == tracker {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: "dt",
            value: simulator.to_string(),
            reason: format!(
                "the simulator steps {simulator} s but the tracker was built for {tracker} s"
            ),
        })
    }
}
