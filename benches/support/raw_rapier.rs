//! The raw rapier2d loop of one arm with the crate's settings, written against rapier directly:
//! 3 dynamic links without colliders, generic joints with locked translations and the URDF
//! limits, force-based motors (Kp 200, Kd 20) towards the reference, the reference's
//! feedforward torques (precomputed) as body torques, dt 10 ms, one solver iteration, no
//! gravity, a reset by cloning a snapshot. What a one-arm rapier episode costs at best; with
//! [`RawArm::with_arms`], N such arms in one world (every base at the origin, no colliders),
//! stepped by one `PhysicsPipeline::step`: what batching alone gains, without the crate.

use rapier2d::prelude::*;
use versatile::robot::{ChainDynamics, PlanarChain};

#[derive(Clone)]
struct Sets {
    islands: IslandManager,
    broad_phase: DefaultBroadPhase,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
}

pub struct RawArm {
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    sets: Sets,
    snapshot: Sets,
    /// Per arm: its links and joints.
    arms: Vec<(Vec<RigidBodyHandle>, Vec<MultibodyJointHandle>)>,
    /// The feedforward torques of each step of the reference.
    ff: Vec<[f64; 3]>,
}

impl RawArm {
    /// `count` arms of `chain` in one world (1: the one-arm loop), each driven along
    /// `reference`.
    pub fn with_arms(chain: &PlanarChain, reference: &[[[f64; 3]; 3]], count: usize) -> Self {
        let mut dynamics = ChainDynamics::new(chain);
        let ff = reference
            .iter()
            .map(|r| {
                let mut tau = [0.0; 3];
                dynamics
                    .inverse_dynamics(&r[0], &r[1], &r[2], [0.0; 2], &mut tau)
                    .expect("inverse dynamics");
                tau
            })
            .collect();
        let mut sets = Sets {
            islands: IslandManager::new(),
            broad_phase: DefaultBroadPhase::default(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
        };
        let arms = (0..count).map(|_| insert_arm(&mut sets, chain)).collect();
        // One solver iteration, as `SimConfig::default()` (rapier's default is four: a loop
        // four times as expensive as the crate's, not its ceiling).
        let params = IntegrationParameters {
            dt: 0.01,
            num_solver_iterations: 1,
            ..IntegrationParameters::default()
        };
        Self {
            ff,
            pipeline: PhysicsPipeline::new(),
            params,
            snapshot: sets.clone(),
            sets,
            arms,
        }
    }

    /// One episode of every arm on `reference` (the one given to [`Self::with_arms`]), from its first
    /// position; the sum over arms of the last joint's final angle.
    pub fn episode(&mut self, reference: &[[[f64; 3]; 3]]) -> f64 {
        self.sets.clone_from(&self.snapshot);
        let s = &mut self.sets;
        let disp: Vec<f32> = reference[0][0].iter().map(|&q| q as f32).collect();
        for (_, joints) in &self.arms {
            let (mb, _) = s.multibody_joints.get_mut(joints[0]).expect("mb");
            mb.apply_displacements(&disp);
            mb.forward_kinematics(&s.bodies, false);
            mb.update_rigid_bodies(&mut s.bodies, true);
        }
        for (r, tau) in reference.iter().zip(&self.ff) {
            for (links, joints) in &self.arms {
                for i in 0..links.len() {
                    let t = tau[i] as f32;
                    if let Some(rb) = s.bodies.get_mut(links[i]) {
                        rb.reset_torques(false);
                        rb.add_torque(t, false);
                    }
                    if i > 0 {
                        if let Some(rb) = s.bodies.get_mut(links[i - 1]) {
                            rb.add_torque(-t, false);
                        }
                    }
                    let (mb, id) = s.multibody_joints.get_mut_internal(joints[i]).expect("j");
                    let data = &mut mb.link_mut(id).expect("link").joint.data;
                    data.set_motor(JointAxis::AngX, r[0][i] as f32, r[1][i] as f32, 200.0, 20.0);
                    data.set_motor_max_force(JointAxis::AngX, 1e4);
                }
            }
            self.pipeline.step(
                Vector::ZERO,
                &self.params,
                &mut s.islands,
                &mut s.broad_phase,
                &mut s.narrow_phase,
                &mut s.bodies,
                &mut s.colliders,
                &mut s.impulse_joints,
                &mut s.multibody_joints,
                &mut s.soft_bodies,
                &mut s.ccd,
                &(),
                &(),
            );
        }
        self.arms
            .iter()
            .map(|(_, joints)| {
                let j = joints[joints.len() - 1];
                let (mb, id) = s.multibody_joints.get(j).expect("j");
                f64::from(mb.link(id).expect("link").joint().coords()[2])
            })
            .sum()
    }
}

/// One arm of `chain` at the origin: a fixed base, its links and joints; the fixed root's DoFs
/// collapsed and the URDF damping taken, as the crate does.
fn insert_arm(
    sets: &mut Sets,
    chain: &PlanarChain,
) -> (Vec<RigidBodyHandle>, Vec<MultibodyJointHandle>) {
    let mut parent = sets.bodies.insert(RigidBodyBuilder::fixed());
    let poses = chain.body_poses(&vec![0.0; chain.dof()]).expect("poses");
    let (mut links, mut joints) = (Vec::new(), Vec::new());
    for (i, joint) in chain.joints().iter().enumerate() {
        let m = &chain.bodies()[i + 1].inertia;
        let p = poses[i + 1];
        let body = sets.bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(Pose::new(
                    Vector::new(p.x as f32, p.y as f32),
                    p.theta as f32,
                ))
                .additional_mass_properties(MassProperties::new(
                    Vector::new(m.com[0] as f32, m.com[1] as f32),
                    m.mass as f32,
                    m.inertia as f32,
                ))
                .can_sleep(false),
        );
        let o = joint.origin;
        let (a, b) = (joint.limits.lower as f32, joint.limits.upper as f32);
        let j = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(Pose::new(
                Vector::new(o.x as f32, o.y as f32),
                o.theta as f32,
            ))
            .local_frame2(Pose::IDENTITY)
            .motor_model(JointAxis::AngX, MotorModel::ForceBased)
            .limits(JointAxis::AngX, [a.min(b), a.max(b)]);
        joints.push(
            sets.multibody_joints
                .insert(parent, body, j.build(), true)
                .expect("joint"),
        );
        links.push(body);
        parent = body;
    }
    let (mb, _) = sets.multibody_joints.get_mut(joints[0]).expect("multibody");
    mb.forward_kinematics(&sets.bodies, true);
    mb.update_rigid_bodies(&mut sets.bodies, true);
    for (d, &urdf) in mb.damping_mut().iter_mut().zip(&chain.damping()) {
        *d = urdf as f32;
    }
    (links, joints)
}
