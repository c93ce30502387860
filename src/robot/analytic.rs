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
//! A locked joint (lower = upper, e.g. `versatile damage --lock`) is clamped the same way, and its
//! velocity is then held at zero against the other joints' stops too: the impulses of later
//! joints would otherwise give it speed again (Gauss–Seidel over the locked joints, see
//! `hold_locked`), so its q̇ is 0 after every step.
//! After construction, steps do not allocate.

use super::controller::{pd_torque, JointReference, Tracker, TrackingGains};
use super::dynamics::ChainDynamics;
use super::model::PlanarChain;
use super::simulator::{ArmPhysics, ArmSimulator, SimConfig};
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
    pub(super) chain: PlanarChain,
    /// The shared tracking law; its implicit solve is this backend's step (see the module doc).
    pub(super) tracker: Tracker,
    pub(super) dt: f64,
    pub(super) lower: Vec<f64>,
    /// |q̇| bound per joint: the URDF velocity limit or [`MAX_TURN_PER_STEP`] / dt, whichever is
    /// smaller, a numerical safeguard (see `integrate`).
    pub(super) speed: Vec<f64>,
    pub(super) upper: Vec<f64>,
    /// Joints with lower = upper (position limits enforced): held at q̇ = 0 after every step.
    pub(super) locked: Vec<bool>,
    pub(super) q: Vec<f64>,
    pub(super) qd: Vec<f64>,
    pub(super) tau: Vec<f64>,
    pub(super) time: f64,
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
        let locked = joints
            .iter()
            .map(|j| {
                let l = &j.limits;
                config.enforce_position_limits && l.lower == l.upper && l.lower.is_finite()
            })
            .collect();
        Ok(Self {
            chain: chain.clone(),
            locked,
            tracker: Tracker::new(chain, config)?,
            dt: config.dt,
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
            time: 0.0,
        })
    }

    /// Puts the arm at `(q, q̇)` at time `time` without a reset (a lane of
    /// [`super::AnalyticLanes`] handed to the one-arm step); lengths are the chain's.
    pub(super) fn set_state(&mut self, q: &[f64], qd: &[f64], time: f64) {
        self.q.copy_from_slice(q);
        self.qd.copy_from_slice(qd);
        self.time = time;
    }

    fn check(&self, what: &'static str, x: &[f64]) -> Result<()> {
        if x.len() == self.q.len() {
            Ok(())
        } else {
            Err(Error::length(what, self.q.len(), x.len()))
        }
    }

    /// Solves the step from the current state (see [`Tracker`]); accelerations in `tracker.acc`.
    fn solve(&mut self, pd: Option<(&[f64], &[f64])>) -> Result<()> {
        self.tracker.solve(&self.q, &self.qd, pd)
    }

    /// Integrates the accelerations in `tracker.acc` and applies the position limits.
    fn integrate(&mut self) -> Result<()> {
        let dt = self.dt;
        let n = self.q.len();
        for i in 0..n {
            // Semi-implicit Euler treats the velocity-product (Coriolis) terms explicitly, which
            // is unstable once a joint turns by about a radian per step; the bound (URDF velocity
            // limit, at most MAX_TURN_PER_STEP / dt) keeps absurd actions (DMP weights of ~1e4)
            // finite. Ordinary motions never reach it (at most ~0.5 rad per step measured on the
            // reaching task's first iterations).
            self.qd[i] =
                (self.qd[i] + dt * self.tracker.acc[i]).clamp(-self.speed[i], self.speed[i]);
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
                let t = &mut self.tracker;
                t.dynamics.mass_matrix_raw(&self.q);
                t.system.copy_from_slice(t.dynamics.matrix());
                t.acc.iter_mut().for_each(|a| *a = 0.0);
                t.acc[i] = 1.0;
                if ChainDynamics::solve_spd(n, &mut t.system, &mut t.acc) && t.acc[i] > 0.0 {
                    let lambda = -self.qd[i] / t.acc[i];
                    for k in 0..n {
                        self.qd[k] += lambda * t.acc[k];
                    }
                }
                self.qd[i] = 0.0;
            }
        }
        if self.locked.contains(&true) {
            self.hold_locked();
        }
        self.time += dt;
        super::simulator::check_finite_state(&self.q, &self.qd, self.time)
    }
}

impl AnalyticArm {
    /// Zeroes the velocity of every locked joint by joint-space impulses through M⁻¹ (as the
    /// stops of `integrate` do), repeated until none is left: an impulse on one locked joint
    /// moves the others, and a stop of a later joint moves them all. Gauss–Seidel on the SPD
    /// system `Eᵀ M⁻¹ E λ = −q̇_L` converges; after at most `MAX_PASSES` passes the remainder
    /// (below `RESIDUAL` rad/s) is set to zero.
    fn hold_locked(&mut self) {
        /// Passes over the locked joints (our choice, because one pass is exact for a single
        /// locked joint and a few reach 1e-12 for the chains we simulate).
        const MAX_PASSES: usize = 100;
        /// A locked joint's speed below this (rad/s) counts as zero.
        const RESIDUAL: f64 = 1e-12;
        let n = self.q.len();
        let t = &mut self.tracker;
        t.dynamics.mass_matrix_raw(&self.q);
        for _ in 0..MAX_PASSES {
            let mut moved = false;
            for i in 0..n {
                if !self.locked[i] || self.qd[i].abs() <= RESIDUAL {
                    continue;
                }
                t.system.copy_from_slice(t.dynamics.matrix());
                t.acc.iter_mut().for_each(|a| *a = 0.0);
                t.acc[i] = 1.0;
                if ChainDynamics::solve_spd(n, &mut t.system, &mut t.acc) && t.acc[i] > 0.0 {
                    let lambda = -self.qd[i] / t.acc[i];
                    for k in 0..n {
                        self.qd[k] += lambda * t.acc[k];
                    }
                }
                self.qd[i] = 0.0;
                moved = true;
            }
            if !moved {
                break;
            }
        }
        for (qd, &locked) in self.qd.iter_mut().zip(&self.locked) {
            if locked {
                *qd = 0.0;
            }
        }
    }
}

impl ArmPhysics for AnalyticArm {
    fn name(&self) -> &str {
        "analytic"
    }

    fn chain(&self) -> &PlanarChain {
        &self.chain
    }

    fn dt(&self) -> f64 {
        self.dt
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

    fn step_torque(&mut self, tau: &[f64]) -> Result<()> {
        self.check("tau", tau)?;
        let t = &mut self.tracker;
        for ((f, &x), &e) in t.ff.iter_mut().zip(tau).zip(&t.effort) {
            *f = x.clamp(-e, e);
        }
        self.solve(None)?;
        self.tau.copy_from_slice(&self.tracker.ff);
        self.integrate()
    }

    fn step_passive(&mut self) -> Result<()> {
        self.tracker.ff.iter_mut().for_each(|f| *f = 0.0);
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

    fn time(&self) -> f64 {
        self.time
    }
}

/// Tracking is [`Tracker`]'s law with the solved accelerations integrated directly: the shared
/// [`Tracker::step`] would hand the torques to [`ArmPhysics::step_torque`], which solves the
/// dynamics a second time (one more factorisation per step, and results that differ in the last
/// bits from the published runs).
impl ArmSimulator for AnalyticArm {
    fn gains(&self) -> TrackingGains {
        self.tracker.gains()
    }

    fn set_gains(&mut self, gains: TrackingGains) -> Result<()> {
        self.tracker.set_gains(gains)
    }

    fn step_tracking(&mut self, reference: &JointReference<'_>) -> Result<()> {
        reference.check(self.q.len())?;
        self.tracker.feedforward(reference);
        self.solve(Some((reference.q, reference.qd)))?;
        self.integrate()?;
        let gains = self.tracker.gains();
        for i in 0..self.q.len() {
            let pd = self.tracker.clamp[i].unwrap_or_else(|| {
                pd_torque(
                    &gains,
                    self.dt,
                    reference.q[i],
                    reference.qd[i],
                    self.q[i],
                    self.qd[i],
                )
            });
            self.tau[i] = self.tracker.ff[i] + pd;
        }
        Ok(())
    }

    fn applied_torque(&self) -> &[f64] {
        &self.tau
    }
}
