//! One arm in a rapier world: the parts [`super::RapierArm`] (one arm per world) and
//! [`super::RapierBatch`] (many arms per world) share. The world is passed in, so the same code
//! builds, actuates, starts and reads an arm whichever world holds it; see [`super::sim`] for how
//! the chain becomes a multibody.

use rapier2d::prelude::{
    CCDSolver, ColliderSet, DefaultBroadPhase, GenericJointBuilder, ImpulseJointSet, IslandManager,
    JointAxesMask, JointAxis, MassProperties, MotorModel, MultibodyJointHandle, MultibodyJointSet,
    NarrowPhase, PhysicsPipeline, Pose, RigidBodyBuilder, RigidBodyHandle, RigidBodySet,
    SoftBodySet, Vector,
};

use super::controller::TrackingGains;
use super::model::{PlanarChain, PlanarJoint, PlanarPose};
use super::simulator::SimConfig;
use crate::{Error, Result};

/// Everything rapier mutates during a step: cloned as a whole to reset an episode.
#[derive(Clone)]
pub(super) struct World {
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    pub(super) bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    pub(super) multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd_solver: CCDSolver,
}

impl World {
    /// An empty world.
    pub(super) fn new() -> Self {
        Self {
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd_solver: CCDSolver::new(),
        }
    }

    /// One step of every body in the world under `gravity` (plane coordinates).
    pub(super) fn step(
        &mut self,
        pipeline: &mut PhysicsPipeline,
        params: &rapier2d::prelude::IntegrationParameters,
        gravity: [f64; 2],
    ) {
        let g = Vector::new(gravity[0] as f32, gravity[1] as f32);
        pipeline.step(
            g,
            params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd_solver,
            &(),
            &(),
        );
    }
}

pub(super) fn lost() -> Error {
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

/// The rapier handles of one arm and how its joints map to the chain's.
#[derive(Clone)]
pub(super) struct ArmHandles {
    links: Vec<RigidBodyHandle>,
    joints: Vec<MultibodyJointHandle>,
    sign: Vec<f64>,
    /// The angle of each rigidly locked joint (lower = upper, limits enforced), in joint coordinates.
    pub(super) locked: Vec<Option<f64>>,
    /// Displacement buffer in rapier's assembly order.
    disp: Vec<f32>,
}

impl ArmHandles {
    /// Inserts `chain` into `world` at q = 0 with its own fixed base at the origin: the base,
    /// one dynamic body per link, one multibody joint per chain joint, the URDF damping.
    pub(super) fn insert(
        world: &mut World,
        chain: &PlanarChain,
        config: &SimConfig,
    ) -> Result<Self> {
        let n = chain.dof();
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
                None => hinge(joint, config),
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
        let mut arm = Self {
            links,
            joints,
            sign: chain.joints().iter().map(|j| j.axis_sign).collect(),
            locked,
            disp: Vec::new(),
        };
        // Collapse the fixed root's DoFs, then set the URDF damping at the final offsets.
        let damping = chain.damping();
        let (mb, _) = world
            .multibody_joints
            .get_mut(arm.joints[0])
            .ok_or_else(lost)?;
        mb.forward_kinematics(&world.bodies, true);
        mb.update_rigid_bodies(&mut world.bodies, true);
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
            let (mb, link_id) = world.multibody_joints.get_mut(jh).ok_or_else(lost)?;
            let offset = mb.link(link_id).ok_or_else(lost)?.assembly_id();
            mb.damping_mut()[offset] = damping[i] as f32;
        }
        Ok(arm)
    }

    /// Puts the arm (freshly restored from its q = 0 snapshot) at `(q0, q̇0)`; lengths checked
    /// by the callers.
    pub(super) fn set_start(&mut self, world: &mut World, q0: &[f64], qd0: &[f64]) -> Result<()> {
        let first = self.joints[0];
        for (i, &jh) in self.joints.iter().enumerate() {
            if self.locked[i].is_some() {
                continue;
            }
            let (mb, link_id) = world.multibody_joints.get(jh).ok_or_else(lost)?;
            let offset = mb.link(link_id).ok_or_else(lost)?.assembly_id();
            self.disp[offset] = (self.sign[i] * q0[i]) as f32;
        }
        let (mb, _) = world.multibody_joints.get_mut(first).ok_or_else(lost)?;
        mb.apply_displacements(&self.disp);
        for (i, &jh) in self.joints.iter().enumerate() {
            if self.locked[i].is_some() {
                continue;
            }
            let (mb, link_id) = world.multibody_joints.get_mut(jh).ok_or_else(lost)?;
            let offset = mb.link(link_id).ok_or_else(lost)?.assembly_id();
            mb.generalized_velocity_mut()[offset] = (self.sign[i] * qd0[i]) as f32;
        }
        let (mb, _) = world.multibody_joints.get_mut(first).ok_or_else(lost)?;
        mb.forward_kinematics(&world.bodies, false);
        mb.update_rigid_bodies(&mut world.bodies, true);
        Ok(())
    }

    /// Sets motors and body torques for the feedforward `ff` (plane torques on child and parent
    /// bodies) and PD towards `target` with bounds `pd_max`, or no motor at all.
    pub(super) fn actuate(
        &self,
        world: &mut World,
        gains: &TrackingGains,
        ff: &[f64],
        pd_max: &[f64],
        target: Option<(&[f64], &[f64])>,
    ) -> Result<()> {
        for &h in &self.links {
            if let Some(rb) = world.bodies.get_mut(h) {
                rb.reset_torques(false);
            }
        }
        for i in 0..self.links.len() {
            if self.locked[i].is_some() {
                // Rigid: a motor or a torque pair across it would move nothing.
                continue;
            }
            let torque = (self.sign[i] * ff[i]) as f32;
            if let Some(rb) = world.bodies.get_mut(self.links[i]) {
                rb.add_torque(torque, false);
            }
            if i > 0 {
                if let Some(rb) = world.bodies.get_mut(self.links[i - 1]) {
                    rb.add_torque(-torque, false);
                }
            }
            let (mb, link_id) = world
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
                    data.set_motor_max_force(JointAxis::AngX, finite_f32(pd_max[i]));
                }
                None => {
                    data.set_motor(JointAxis::AngX, 0.0, 0.0, 0.0, 0.0);
                    data.set_motor_max_force(JointAxis::AngX, 0.0);
                }
            }
        }
        Ok(())
    }

    /// The joint state in chain coordinates into `q` and `qd` (a locked joint at its angle, at rest).
    pub(super) fn read_state(&self, world: &World, q: &mut [f64], qd: &mut [f64]) -> Result<()> {
        for (i, &jh) in self.joints.iter().enumerate() {
            if let Some(angle) = self.locked[i] {
                q[i] = angle;
                qd[i] = 0.0;
                continue;
            }
            let (mb, link_id) = world.multibody_joints.get(jh).ok_or_else(lost)?;
            let link = mb.link(link_id).ok_or_else(lost)?;
            q[i] = self.sign[i] * f64::from(link.joint().coords()[2]);
            qd[i] = self.sign[i] * f64::from(mb.joint_velocity(link)[0]);
        }
        Ok(())
    }

    /// Restores the arm's link bodies and multibody in `world` from `snapshot` (a clone of the
    /// world taken before any step), leaving every other body alone.
    pub(super) fn restore(&self, world: &mut World, snapshot: &World) -> Result<()> {
        for &h in &self.links {
            let saved = snapshot.bodies.get(h).ok_or_else(lost)?;
            *world.bodies.get_mut(h).ok_or_else(lost)? = saved.clone();
        }
        let (saved, _) = snapshot
            .multibody_joints
            .get(self.joints[0])
            .ok_or_else(lost)?;
        let saved = saved.clone();
        let (mb, _) = world
            .multibody_joints
            .get_mut(self.joints[0])
            .ok_or_else(lost)?;
        *mb = saved;
        Ok(())
    }

    /// The link bodies' poses (base first) in plane coordinates, as rapier holds them.
    pub(super) fn body_poses(&self, world: &World) -> Result<Vec<PlanarPose>> {
        let mut out = vec![PlanarPose::IDENTITY];
        for &h in &self.links {
            let rb = world.bodies.get(h).ok_or_else(lost)?;
            let t = rb.translation();
            out.push(PlanarPose::new(
                f64::from(t.x),
                f64::from(t.y),
                f64::from(rb.rotation().angle()),
            ));
        }
        Ok(out)
    }
}

/// A hinge: translations locked, `local_frame1` the joint origin, a force-based motor, and the
/// position limits when they are enforced.
fn hinge(joint: &PlanarJoint, config: &SimConfig) -> GenericJointBuilder {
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

/// Rapier's integration parameters for `config`.
pub(super) fn integration_parameters(
    config: &SimConfig,
) -> rapier2d::prelude::IntegrationParameters {
    let mut params = rapier2d::prelude::IntegrationParameters {
        dt: config.dt as f32,
        ..rapier2d::prelude::IntegrationParameters::default()
    };
    params.num_solver_iterations = config.substeps;
    params
}
