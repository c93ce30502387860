//! The analytic backend: [`ChainDynamics`] integrated by semi-implicit Euler, with the tracking
//! law of [`super::controller`] solved implicitly.
//!
//! One step with feedforward `τ_ff`, PD target `q* = q_r + dt q̇_r` and bias `h = C q̇ + g`:
//! `(M + dt (Kd + D) + dt² Kp) q̈ = τ_ff + Kp (q* − q − dt q̇) + Kd (q̇_r − q̇) − D q̇ − h`,
//! then `q̇' = q̇ + dt q̈`, `q' = q + dt q̇'`. This is the PD `Kp (q* − q') + Kd (q̇_r − q̇')`
//! and the damping `D q̇'` on the end-of-step state: stable for any gains, like rapier's motor.
//! A joint whose PD torque would exceed its bound is re-solved with the bound as a fixed torque.
//! Position limits are an inelastic stop: the position is clamped and the velocity into the
//! limit removed by a joint-space impulse through M⁻¹ (the other joints react). Rapier uses a
//! soft velocity constraint solved with the motors instead, so the backends differ at a limit.
//! After construction, steps do not allocate.

use super::controller::{feedforward, pd_torque, JointReference, TrackingGains};
use super::dynamics::ChainDynamics;
use super::model::PlanarChain;
use super::simulator::{ArmSimulator, Backend, SimConfig};
use crate::{Error, Result};

/// The most a joint may turn in one step (rad), whatever its URDF velocity limit: the analytic
/// backend bounds |q̇| by `MAX_TURN_PER_STEP / dt`. Our choice, because semi-implicit Euler treats
/// the velocity-product (Coriolis) terms explicitly and diverges once a joint turns by about a
/// radian per step (DMP weights of ~1e4 drive a limitless arm there); one radian per step is the
/// shipped arms' URDF limit of 100 rad/s at the reaching task's dt = 10 ms, so their runs do not
/// change, and an arm without `<limit velocity>` (ROS `continuous` joints) gets the same bound.
pub const MAX_TURN_PER_STEP: f64 = 1.0;

/// The fast analytic simulator.
#[derive(Debug, Clone)]
pub struct AnalyticArm {
    chain: PlanarChain,
    dynamics: ChainDynamics,
    config: SimConfig,
    gravity: [f64; 2],
    effort: Vec<f64>,
    lower: Vec<f64>,
    /// |q̇| bound per joint: the URDF velocity limit or [`MAX_TURN_PER_STEP`] / dt, whichever is
    /// smaller, a numerical safeguard (see `integrate`).
    speed: Vec<f64>,
    upper: Vec<f64>,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    ff: Vec<f64>,
    pd_max: Vec<f64>,
    bias: Vec<f64>,
    system: Vec<f64>,
    acc: Vec<f64>,
    clamp: Vec<Option<f64>>,
    time: f64,
}

impl AnalyticArm {
    /// An analytic simulator of `chain`, at rest at q = 0.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad config.
    pub fn new(chain: &PlanarChain, config: &SimConfig) -> Result<Self> {
        config.validate()?;
        let n = chain.dof();
        let joints = chain.joints();
        let pick = |on: bool, f: &dyn Fn(&super::model::JointLimits) -> f64, off: f64| {
            joints
                .iter()
                .map(|j| if on { f(&j.limits) } else { off })
                .collect::<Vec<f64>>()
        };
        Ok(Self {
            chain: chain.clone(),
            dynamics: ChainDynamics::new(chain),
            config: *config,
            gravity: chain.gravity_in_plane(config.gravity_world),
            effort: pick(config.enforce_effort_limits, &|l| l.effort, f64::INFINITY),
            lower: pick(
                config.enforce_position_limits,
                &|l| l.lower,
                f64::NEG_INFINITY,
            ),
            upper: pick(config.enforce_position_limits, &|l| l.upper, f64::INFINITY),
            speed: pick(
                true,
                &|l| l.velocity.abs().min(MAX_TURN_PER_STEP / config.dt),
                f64::INFINITY,
            ),
            q: vec![0.0; n],
            qd: vec![0.0; n],
            tau: vec![0.0; n],
            ff: vec![0.0; n],
            pd_max: vec![0.0; n],
            bias: vec![0.0; n],
            system: vec![0.0; n * n],
            acc: vec![0.0; n],
            clamp: vec![None; n],
            time: 0.0,
        })
    }

    fn check(&self, what: &'static str, x: &[f64]) -> Result<()> {
        if x.len() == self.q.len() {
            Ok(())
        } else {
            Err(Error::length(what, self.q.len(), x.len()))
        }
    }

    /// Solves one step for the torques `self.ff` plus, on joints where `pd` is given, the implicit
    /// PD towards `(q_r, q̇_r)`; writes the accelerations into `self.acc`.
    fn solve(&mut self, pd: Option<(&[f64], &[f64])>) -> Result<()> {
        let n = self.q.len();
        let dt = self.config.dt;
        let TrackingGains { kp, kd, .. } = self.config.gains;
        self.dynamics
            .bias_raw(&self.q, &self.qd, self.gravity, &mut self.bias);
        // Same q as the bias pass: reuse its kinematics.
        self.dynamics.mass_matrix_from_kinematics();
        self.clamp.iter_mut().for_each(|c| *c = None);
        // Each pass clamps at least one more joint or stops, so n + 1 passes suffice.
        for _ in 0..=n {
            self.system.copy_from_slice(self.dynamics.matrix());
            let damping = self.dynamics.damping();
            for i in 0..n {
                self.system[i * n + i] += dt * damping[i];
                self.acc[i] = self.ff[i] - self.bias[i] - damping[i] * self.qd[i];
                match (pd, self.clamp[i]) {
                    (Some((q_r, qd_r)), None) => {
                        self.system[i * n + i] += dt * kd + dt * dt * kp;
                        self.acc[i] += kp * (q_r[i] + dt * qd_r[i] - self.q[i] - dt * self.qd[i])
                            + kd * (qd_r[i] - self.qd[i]);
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
                let qd_new = self.qd[i] + dt * self.acc[i];
                let q_new = self.q[i] + dt * qd_new;
                let tau = pd_torque(&self.config.gains, dt, q_r[i], qd_r[i], q_new, qd_new);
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

    /// Integrates the accelerations in `self.acc` and applies the position limits.
    fn integrate(&mut self) -> Result<()> {
        let dt = self.config.dt;
        let n = self.q.len();
        for i in 0..n {
            // Semi-implicit Euler treats the velocity-product (Coriolis) terms explicitly, which
            // is unstable once a joint turns by about a radian per step; the bound (URDF velocity
            // limit, at most MAX_TURN_PER_STEP / dt) keeps absurd actions (DMP weights of ~1e4)
            // finite. Ordinary motions never reach it (at most ~0.5 rad per step measured on the
            // reaching task's first iterations).
            self.qd[i] = (self.qd[i] + dt * self.acc[i]).clamp(-self.speed[i], self.speed[i]);
            self.q[i] += dt * self.qd[i];
        }
        for i in 0..n {
            let (below, above) = (self.q[i] < self.lower[i], self.q[i] > self.upper[i]);
            if !(below || above) {
                continue;
            }
            self.q[i] = self.q[i].clamp(self.lower[i], self.upper[i]);
            if (below && self.qd[i] < 0.0) || (above && self.qd[i] > 0.0) {
                // Inelastic stop: the joint-space impulse e_i λ that zeroes q̇_i, applied
                // through M⁻¹ so that the other joints react as a rigid contact makes them.
                self.dynamics.mass_matrix_raw(&self.q);
                self.system.copy_from_slice(self.dynamics.matrix());
                self.acc.iter_mut().for_each(|a| *a = 0.0);
                self.acc[i] = 1.0;
                if ChainDynamics::solve_spd(n, &mut self.system, &mut self.acc) && self.acc[i] > 0.0
                {
                    let lambda = -self.qd[i] / self.acc[i];
                    for k in 0..n {
                        self.qd[k] += lambda * self.acc[k];
                    }
                }
                self.qd[i] = 0.0;
            }
        }
        self.time += dt;
        super::simulator::check_finite_state(&self.q, &self.qd, self.time)
    }
}

impl ArmSimulator for AnalyticArm {
    fn backend(&self) -> Backend {
        Backend::Analytic
    }

    fn chain(&self) -> &PlanarChain {
        &self.chain
    }

    fn dt(&self) -> f64 {
        self.config.dt
    }

    fn gains(&self) -> TrackingGains {
        self.config.gains
    }

    fn set_gains(&mut self, gains: TrackingGains) -> Result<()> {
        gains.validate()?;
        self.config.gains = gains;
        Ok(())
    }

    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()> {
        self.check("q0", q0)?;
        self.check("qd0", qd0)?;
        self.q.copy_from_slice(q0);
        self.qd.copy_from_slice(qd0);
        self.tau.iter_mut().for_each(|t| *t = 0.0);
        self.time = 0.0;
        Ok(())
    }

    fn step_tracking(&mut self, reference: &JointReference<'_>) -> Result<()> {
        reference.check(self.q.len())?;
        feedforward(
            &mut self.dynamics,
            &self.config.gains,
            reference,
            self.gravity,
            &self.effort,
            &mut self.ff,
            &mut self.pd_max,
        );
        self.solve(Some((reference.q, reference.qd)))?;
        self.integrate()?;
        for i in 0..self.q.len() {
            let pd = self.clamp[i].unwrap_or_else(|| {
                pd_torque(
                    &self.config.gains,
                    self.config.dt,
                    reference.q[i],
                    reference.qd[i],
                    self.q[i],
                    self.qd[i],
                )
            });
            self.tau[i] = self.ff[i] + pd;
        }
        Ok(())
    }

    fn step_torque(&mut self, tau: &[f64]) -> Result<()> {
        self.check("tau", tau)?;
        for ((f, &t), &e) in self.ff.iter_mut().zip(tau).zip(&self.effort) {
            *f = t.clamp(-e, e);
        }
        self.solve(None)?;
        self.tau.copy_from_slice(&self.ff);
        self.integrate()
    }

    fn step_passive(&mut self) -> Result<()> {
        self.ff.iter_mut().for_each(|f| *f = 0.0);
        self.solve(None)?;
        self.tau.iter_mut().for_each(|t| *t = 0.0);
        self.integrate()
    }

    fn q(&self) -> &[f64] {
        &self.q
    }

    fn qd(&self) -> &[f64] {
        &self.qd
    }

    fn applied_torque(&self) -> &[f64] {
        &self.tau
    }

    fn time(&self) -> f64 {
        self.time
    }
}
