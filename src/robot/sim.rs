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

use rapier2d::prelude::ColliderSet;
use rapier2d::prelude::{
    CCDSolver, DefaultBroadPhase, GenericJointBuilder, ImpulseJointSet, IntegrationParameters,
    IslandManager, JointAxesMask, JointAxis, MassProperties, MotorModel, MultibodyJointHandle,
    MultibodyJointSet, NarrowPhase, PhysicsPipeline, Pose, RigidBodyBuilder, RigidBodyHandle,
    RigidBodySet, SoftBodySet, Vector,
};

use super::controller::{pd_torque, JointReference, Tracker, TrackingGains};
use super::model::{PlanarChain, PlanarPose};
use super::simulator::{ArmPhysics, ArmSimulator, SimConfig};
use crate::{Error, Result};

/// Everything rapier mutates during a step: cloned as a whole to reset an episode.
#[derive(Clone)]
struct World {
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd_solver: CCDSolver,
}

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
    links: Vec<RigidBodyHandle>,
    joints: Vec<MultibodyJointHandle>,
    sign: Vec<f64>,
    /// The angle of each rigidly locked joint (lower = upper, limits enforced), in joint coordinates.
    locked: Vec<Option<f64>>,
    q: Vec<f64>,
    qd: Vec<f64>,
    tau: Vec<f64>,
    /// Displacement buffer in rapier's assembly order.
    disp: Vec<f32>,
    time: f64,
    profile: bool,
    pipeline_time: Duration,
}

fn lost() -> Error {
    Error::Simulation {
        reason: "a rapier multibody link disappeared".into(),
    }
}

fn finite_f32(x: f64) -> f32 {
    if x.is_finite() {
        x as f32
    } else if x > 0.0 {
        f32::MAX
    } else {
        f32::MIN
    }
}

impl RapierArm {
    /// A rapier simulator of `chain`, at rest at q = 0.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for a bad config; [`Error::Simulation`] if rapier rejects a joint.
    pub fn new(chain: &PlanarChain, config: &SimConfig) -> Result<Self> {
        config.validate()?;
        let n = chain.dof();
        let mut world = World {
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd_solver: CCDSolver::new(),
        };
        let base = world.bodies.insert(RigidBodyBuilder::fixed());
        let zero_q = vec![0.0; n];
        let poses = chain.body_poses(&zero_q)?;
        let mut links = Vec::with_capacity(n);
        let mut joints = Vec::with_capacity(n);
        let locked: Vec<Option<f64>> = chain
            .joints()
            .iter()
            .map(|j| {
                let l = &j.limits;
                (config.enforce_position_limits && l.lower == l.upper && l.lower.is_finite())
                    .then_some(l.lower)
            })
            .collect();
        let mut parent = base;
        for (i, joint) in chain.joints().iter().enumerate() {
            let body = &chain.bodies()[i + 1];
            let m = &body.inertia;
            let pose = poses[i + 1];
            let handle = world.bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(Pose::new(
                        Vector::new(pose.x as f32, pose.y as f32),
                        pose.theta as f32,
                    ))
                    .additional_mass_properties(MassProperties::new(
                        Vector::new(m.com[0] as f32, m.com[1] as f32),
                        m.mass as f32,
                        m.inertia as f32,
                    ))
                    .can_sleep(false),
            );
            let o = joint.origin;
            let builder = match locked[i] {
                Some(angle) => GenericJointBuilder::new(JointAxesMask::LOCKED_FIXED_AXES)
                    .local_frame1(Pose::new(
                        Vector::new(o.x as f32, o.y as f32),
                        (o.theta + joint.axis_sign * angle) as f32,
                    ))
                    .local_frame2(Pose::IDENTITY),
                None => Self::hinge(joint, config),
            };
            let jh = world
                .multibody_joints
                .insert(parent, handle, builder.build(), true)
                .ok_or_else(|| Error::Simulation {
                    reason: format!(
                        "rapier refused joint `{}` (loop or second parent)",
                        joint.name
                    ),
                })?;
            links.push(handle);
            joints.push(jh);
            parent = handle;
        }
        let mut params = IntegrationParameters {
            dt: config.dt as f32,
            ..IntegrationParameters::default()
        };
        params.num_solver_iterations = config.substeps;
        let mut arm = Self {
            chain: chain.clone(),
            tracker: Tracker::new(chain, config)?,
            dt: config.dt,
            gravity: chain.gravity_in_plane(config.gravity_world),
            pipeline: PhysicsPipeline::new(),
            params,
            snapshot: world.clone(),
            world,
            links,
            joints,
            sign: chain.joints().iter().map(|j| j.axis_sign).collect(),
            locked,
            q: vec![0.0; n],
            qd: vec![0.0; n],
            tau: vec![0.0; n],
            disp: Vec::new(),
            time: 0.0,
            profile: false,
            pipeline_time: Duration::ZERO,
        };
        // Collapse the fixed root's DoFs, then set the URDF damping at the final offsets.
        let damping = chain.damping();
        let first = arm.joints[0];
        let (mb, _) = arm.world.multibody_joints.get_mut(first).ok_or_else(lost)?;
        mb.forward_kinematics(&arm.world.bodies, true);
        mb.update_rigid_bodies(&mut arm.world.bodies, true);
        let free = arm.locked.iter().filter(|l| l.is_none()).count();
        if mb.ndofs() != free {
            return Err(Error::Simulation {
                reason: format!(
                    "rapier multibody has {} DoFs, expected {free} ({n} joints, {} locked)",
                    mb.ndofs(),
                    n - free
                ),
            });
        }
        arm.disp = vec![0.0; free];
        for (i, &jh) in arm.joints.iter().enumerate() {
            if arm.locked[i].is_some() {
                continue;
            }
            let (mb, link_id) = arm.world.multibody_joints.get_mut(jh).ok_or_else(lost)?;
            let offset = mb.link(link_id).ok_or_else(lost)?.assembly_id();
            mb.damping_mut()[offset] = damping[i] as f32;
        }
        arm.snapshot = arm.world.clone();
        Ok(arm)
    }

    /// A hinge: translations locked, `local_frame1` the joint origin, a force-based motor, and
    /// the position limits when they are enforced.
    fn hinge(joint: &super::model::PlanarJoint, config: &SimConfig) -> GenericJointBuilder {
        let o = joint.origin;
        let mut builder = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(Pose::new(
                Vector::new(o.x as f32, o.y as f32),
                o.theta as f32,
            ))
            .local_frame2(Pose::IDENTITY)
            .motor_model(JointAxis::AngX, MotorModel::ForceBased);
        if config.enforce_position_limits && joint.limits.has_position_limits() {
            let (a, b) = (
                joint.axis_sign * joint.limits.lower,
                joint.axis_sign * joint.limits.upper,
            );
            builder = builder.limits(
                JointAxis::AngX,
                [finite_f32(a.min(b)), finite_f32(a.max(b))],
            );
        }
        builder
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
        let mut out = vec![PlanarPose::IDENTITY];
        for &h in &self.links {
            let rb = self.world.bodies.get(h).ok_or_else(lost)?;
            let t = rb.translation();
            out.push(PlanarPose::new(
                f64::from(t.x),
                f64::from(t.y),
                f64::from(rb.rotation().angle()),
            ));
        }
        Ok(out)
    }

    /// Sets motors and body torques for `tracker.ff` (plane torques on child and parent bodies)
    /// and PD towards `target` with bounds `tracker.pd_max`, or no motor at all.
    fn actuate(&mut self, target: Option<(&[f64], &[f64])>) -> Result<()> {
        let gains = self.tracker.gains();
        for &h in &self.links {
            if let Some(rb) = self.world.bodies.get_mut(h) {
                rb.reset_torques(false);
            }
        }
        for i in 0..self.links.len() {
            if self.locked[i].is_some() {
                // Rigid: a motor or a torque pair across it would move nothing.
                continue;
            }
            let torque = (self.sign[i] * self.tracker.ff[i]) as f32;
            if let Some(rb) = self.world.bodies.get_mut(self.links[i]) {
                rb.add_torque(torque, false);
            }
            if i > 0 {
                if let Some(rb) = self.world.bodies.get_mut(self.links[i - 1]) {
                    rb.add_torque(-torque, false);
                }
            }
            let (mb, link_id) = self
                .world
                .multibody_joints
                .get_mut_internal(self.joints[i])
                .ok_or_else(lost)?;
            let link = mb.link_mut(link_id).ok_or_else(lost)?;
            let data = &mut link.joint.data;
            match target {
                Some((q_r, qd_r)) => {
                    data.set_motor(
                        JointAxis::AngX,
                        (self.sign[i] * q_r[i]) as f32,
                        (self.sign[i] * qd_r[i]) as f32,
                        gains.kp as f32,
                        gains.kd as f32,
                    );
                    data.set_motor_max_force(JointAxis::AngX, finite_f32(self.tracker.pd_max[i]));
                }
                None => {
                    data.set_motor(JointAxis::AngX, 0.0, 0.0, 0.0, 0.0);
                    data.set_motor_max_force(JointAxis::AngX, 0.0);
                }
            }
        }
        Ok(())
    }

    /// Runs the pipeline once and reads the joint state back.
    fn advance(&mut self) -> Result<()> {
        let g = Vector::new(self.gravity[0] as f32, self.gravity[1] as f32);
        let start = self.profile.then(Instant::now);
        let w = &mut self.world;
        self.pipeline.step(
            g,
            &self.params,
            &mut w.islands,
            &mut w.broad_phase,
            &mut w.narrow_phase,
            &mut w.bodies,
            &mut w.colliders,
            &mut w.impulse_joints,
            &mut w.multibody_joints,
            &mut w.soft_bodies,
            &mut w.ccd_solver,
            &(),
            &(),
        );
        if let Some(start) = start {
            self.pipeline_time += start.elapsed();
        }
        self.time += self.dt;
        self.read_state()
    }

    fn read_state(&mut self) -> Result<()> {
        for (i, &jh) in self.joints.iter().enumerate() {
            if let Some(angle) = self.locked[i] {
                self.q[i] = angle;
                self.qd[i] = 0.0;
                continue;
            }
            let (mb, link_id) = self.world.multibody_joints.get(jh).ok_or_else(lost)?;
            let link = mb.link(link_id).ok_or_else(lost)?;
            self.q[i] = self.sign[i] * f64::from(link.joint().coords()[2]);
            self.qd[i] = self.sign[i] * f64::from(mb.joint_velocity(link)[0]);
        }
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
        let first = self.joints[0];
        for (i, &jh) in self.joints.iter().enumerate() {
            if self.locked[i].is_some() {
                continue;
            }
            let (mb, link_id) = self.world.multibody_joints.get(jh).ok_or_else(lost)?;
            let offset = mb.link(link_id).ok_or_else(lost)?.assembly_id();
            self.disp[offset] = (self.sign[i] * q0[i]) as f32;
        }
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(first)
            .ok_or_else(lost)?;
        mb.apply_displacements(&self.disp);
        for (i, &jh) in self.joints.iter().enumerate() {
            if self.locked[i].is_some() {
                continue;
            }
            let (mb, link_id) = self.world.multibody_joints.get_mut(jh).ok_or_else(lost)?;
            let offset = mb.link(link_id).ok_or_else(lost)?.assembly_id();
            mb.generalized_velocity_mut()[offset] = (self.sign[i] * qd0[i]) as f32;
        }
        let (mb, _) = self
            .world
            .multibody_joints
            .get_mut(first)
            .ok_or_else(lost)?;
        mb.forward_kinematics(&self.world.bodies, false);
        mb.update_rigid_bodies(&mut self.world.bodies, true);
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
