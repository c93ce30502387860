//! The rapier2d backend. This is the only module that touches rapier2d; its glam/f32 types never
//! leave this file (state crosses the seam as f64 joint coordinates).
//!
//! The chain becomes one multibody: a fixed base body and one dynamic body per moving link, with
//! the URDF mass properties as `additional_mass_properties`, no colliders (so no contacts) and
//! sleeping disabled (a changed motor target would not wake a sleeping arm). Each joint is a
//! generic joint with locked translations whose `local_frame1` is the joint origin (x, y, yaw).
//! Rapier's default multibody damping (0.1 N·m·s/rad per DoF) is replaced by the URDF's.
//! Joint coordinates are read back from the multibody after every step at the offsets given by
//! `assembly_id()` of each link, looked up after `forward_kinematics` (the fixed root collapses
//! from 3 DoFs to 0 then). An episode starts from a clone of a snapshot taken at q = 0.
//!
//! A joint with lower = upper (a locked joint, e.g. `versatile damage --lock`) is rigid when
//! position limits are enforced: a joint with all axes locked whose `local_frame1` is the origin
//! turned by the lock angle, so it has no multibody DoF (rapier's soft limit would give way under
//! a large torque). The chain keeps the DoF: [`ArmPhysics::q`] reports the lock angle, q̇ 0,
//! `reset` ignores the start angle and speed given for it, and no motor or torque acts on it.
//!
//! Control: force-based motors (`MotorModel::ForceBased`, true N·m gains) on `(q_r, q̇_r)` at the
//! start of the step, clamped by `set_motor_max_force`, plus the feedforward torque applied as
//! equal and opposite body torques on the joint's child and parent (not on the fixed base).

use std::time::{Duration, Instant};

use rapier2d::prelude::{IntegrationParameters, PhysicsPipeline};

use super::controller::{pd_torque, JointReference, Tracker, TrackingGains};
use super::model::{PlanarChain, PlanarPose};
use super::sim_arm::{integration_parameters, ArmHandles, World};
use super::simulator::{ArmPhysics, ArmSimulator, SimConfig};
use crate::{Error, Result};

/// The rapier2d multibody simulator.
pub struct RapierArm {
    chain: PlanarChain,
    /// The shared law's feedforward and effort split; the PD runs in rapier's motors.
    tracker: Tracker,
    dt: f64,
    gravity: [f64; 2],
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    world: World,
    snapshot: World,
    arm: ArmHandles,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    time: f64,
    profile: bool,
    pipeline_time: Duration,
}

impl RapierArm {
    /// A rapier simulator of `chain`, at rest at q = 0.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad config; [`Error::Simulation`] if rapier rejects a joint.
    pub fn new(chain: &PlanarChain, config: &SimConfig) -> Result<Self> {
        config.validate()?;
        let n = chain.dof();
        let mut world = World::new();
        let arm = ArmHandles::insert(&mut world, chain, config)?;
        Ok(Self {
            chain: chain.clone(),
            tracker: Tracker::new(chain, config)?,
            dt: config.dt,
            gravity: chain.gravity_in_plane(config.gravity_world),
            pipeline: PhysicsPipeline::new(),
            params: integration_parameters(config),
            snapshot: world.clone(),
            world,
            arm,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            tau: vec![0.0; n],
            time: 0.0,
            profile: false,
            pipeline_time: Duration::ZERO,
        })
    }

    /// Measure the wall time spent inside `PhysicsPipeline::step` (off by default).
    pub fn set_profiling(&mut self, on: bool) {
        self.profile = on;
        self.pipeline_time = Duration::ZERO;
    }

    /// Wall time spent inside `PhysicsPipeline::step` since profiling was switched on.
    #[must_use]
    pub fn pipeline_time(&self) -> Duration {
        self.pipeline_time
    }

    /// The rapier bodies' poses (base first) in plane coordinates, as rapier holds them.
    ///
    /// # Errors
    /// [`Error::Simulation`] if a body has vanished from the set.
    pub fn body_poses(&self) -> Result<Vec<PlanarPose>> {
        self.arm.body_poses(&self.world)
    }

    /// Sets motors and body torques for `tracker.ff` and PD towards `target` with bounds
    /// `tracker.pd_max`, or no motor at all.
    fn actuate(&mut self, target: Option<(&[f64], &[f64])>) -> Result<()> {
        let t = &self.tracker;
        self.arm
            .actuate(&mut self.world, &t.gains(), &t.ff, &t.pd_max, target)
    }

    /// Runs the pipeline once and reads the joint state back.
    fn advance(&mut self) -> Result<()> {
        let start = self.profile.then(Instant::now);
        self.world
            .step(&mut self.pipeline, &self.params, self.gravity);
        if let Some(start) = start {
            self.pipeline_time += start.elapsed();
        }
        self.time += self.dt;
        self.read_state()
    }

    fn read_state(&mut self) -> Result<()> {
        self.arm
            .read_state(&self.world, &mut self.q, &mut self.qd)?;
        super::simulator::check_finite_state(&self.q, &self.qd, self.time)
    }
}

impl ArmPhysics for RapierArm {
    fn name(&self) -> &str {
        "rapier"
    }

    fn chain(&self) -> &PlanarChain {
        &self.chain
    }

    fn dt(&self) -> f64 {
        self.dt
    }

    fn reset(&mut self, q0: &[f64], qd0: &[f64]) -> Result<()> {
        let n = self.q.len();
        for (what, x) in [("q0", q0), ("qd0", qd0)] {
            if x.len() != n {
                return Err(Error::length(what, n, x.len()));
            }
        }
        self.world.clone_from(&self.snapshot);
        self.arm.set_start(&mut self.world, q0, qd0)?;
        self.tau.iter_mut().for_each(|t| *t = 0.0);
        self.time = 0.0;
        self.read_state()
    }

    fn step_torque(&mut self, tau: &[f64]) -> Result<()> {
        if tau.len() != self.q.len() {
            return Err(Error::length("tau", self.q.len(), tau.len()));
        }
        let t = &mut self.tracker;
        for ((f, &x), &e) in t.ff.iter_mut().zip(tau).zip(&t.effort) {
            *f = x.clamp(-e, e);
        }
        self.actuate(None)?;
        self.advance()?;
        self.tau.copy_from_slice(&self.tracker.ff);
        Ok(())
    }

    fn step_passive(&mut self) -> Result<()> {
        self.tracker.ff.iter_mut().for_each(|f| *f = 0.0);
        self.actuate(None)?;
        self.advance()?;
        self.tau.iter_mut().for_each(|t| *t = 0.0);
        Ok(())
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

/// Tracking overrides [`Tracker::step`] with rapier's native servo: the PD runs inside the
/// force-based joint motors, which rapier's solver integrates implicitly together with the
/// multibody (the law of [`super::controller`] on the end-of-step state, without a model
/// prediction), and only the feedforward is applied as body torques. Driving this backend through
/// [`Tracker::step`] instead would turn the PD into a constant torque predicted by the f64 model
/// and change every published Rapier trajectory.
impl ArmSimulator for RapierArm {
    fn gains(&self) -> TrackingGains {
        self.tracker.gains()
    }

    fn set_gains(&mut self, gains: TrackingGains) -> Result<()> {
        self.tracker.set_gains(gains)
    }

    fn step_tracking(&mut self, reference: &JointReference<'_>) -> Result<()> {
        reference.check(self.q.len())?;
        self.tracker.feedforward(reference);
        self.actuate(Some((reference.q, reference.qd)))?;
        self.advance()?;
        let gains = self.tracker.gains();
        for i in 0..self.q.len() {
            let pd = pd_torque(
                &gains,
                self.dt,
                reference.q[i],
                reference.qd[i],
                self.q[i],
                self.qd[i],
            );
            let bound = self.tracker.pd_max[i];
            self.tau[i] = self.tracker.ff[i] + pd.clamp(-bound, bound);
        }
        Ok(())
    }

    fn applied_torque(&self) -> &[f64] {
        &self.tau
    }
}
