//! Damaged arms in the simulators: a locked joint (lower = upper) held rigidly by both backends
//! under full effort and against a reference that drives it away, and a weakened motor whose
//! torque, reported and physical, never exceeds its effort.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::robot::{
    AnalyticArm, ArmPhysics, ArmSimulator, ChainDynamics, JointReference, PlanarChain, RapierArm,
    SimConfig,
};

#[path = "support/damaged_arms.rs"]
mod damaged_arms;

use damaged_arms::*;

/// The shipped 3-link arm with `joint2`'s limits collapsed to `angle` (written by hand, so that
/// the simulators are tested independently of the damage code).
fn locked_joint2(angle: f64) -> PlanarChain {
    let text = shipped_3link().replacen(
        r#"<limit lower="-3.1" upper="3.1""#,
        &format!(r#"<limit lower="{angle}" upper="{angle}""#),
        1,
    );
    let chain = PlanarChain::from_urdf_str(&text).unwrap();
    assert_eq!(chain.joints()[1].limits.lower, angle);
    assert_eq!(chain.joints()[1].limits.upper, angle);
    chain
}

/// The physical angle of joint `i` as the rapier bodies hold it (not the reported q).
fn rapier_joint_angle(arm: &RapierArm, i: usize) -> f64 {
    let poses = arm.body_poses().unwrap();
    let joint = &arm.chain().joints()[i];
    joint.axis_sign * wrap(poses[i + 1].theta - poses[i].theta - joint.origin.theta)
}

/// The physical angle of joint `i` on a simulator: the rapier bodies' relative angle (not the
/// reported q), or the analytic state.
trait PhysicalAngle: ArmSimulator {
    fn physical_angle(&self, i: usize) -> f64;
}

impl PhysicalAngle for RapierArm {
    fn physical_angle(&self, i: usize) -> f64 {
        rapier_joint_angle(self, i)
    }
}

impl PhysicalAngle for AnalyticArm {
    fn physical_angle(&self, i: usize) -> f64 {
        self.q()[i]
    }
}

/// The largest distance of joint `joint` from `angle` over `steps` steps of `step`, reported
/// and physical.
fn lock_drift<S: PhysicalAngle>(
    sim: &mut S,
    joint: usize,
    angle: f64,
    steps: usize,
    mut step: impl FnMut(&mut S, usize),
) -> f64 {
    let mut worst: f64 = 0.0;
    for k in 0..steps {
        step(sim, k);
        assert_eq!(
            sim.qd()[joint],
            0.0,
            "{}: a locked joint does not move",
            sim.name()
        );
        worst = worst
            .max((sim.q()[joint] - angle).abs())
            .max(wrap(sim.physical_angle(joint) - angle).abs());
    }
    worst
}

fn full_effort<S: PhysicalAngle>(mut sim: S, angle: f64) {
    let effort = sim.chain().joints()[1].limits.effort;
    assert_eq!(effort, 10_000.0);
    for sign in [1.0, -1.0] {
        sim.reset(&[0.0, angle, 0.0], &[0.0; 3]).unwrap();
        let tau = [sign * effort; 3];
        let worst = lock_drift(&mut sim, 1, angle, 200, |s, _| s.step_torque(&tau).unwrap());
        // The free joints did move (the torque was applied).
        assert!(sim.q()[0].abs() > 1.0, "{}: {:?}", sim.name(), sim.q());
        assert!(
            worst < 1e-3,
            "{} ±effort: joint2 left its lock by {worst} rad",
            sim.name()
        );
    }
}

#[test]
fn a_locked_joint_holds_under_full_effort_on_both_backends() {
    let angle = 0.7;
    let chain = locked_joint2(angle);
    let config = SimConfig::default().with_gravity([0.0, -9.81, 0.0]);
    full_effort(RapierArm::new(&chain, &config).unwrap(), angle);
    full_effort(AnalyticArm::new(&chain, &config).unwrap(), angle);
}

fn driven_away<S: PhysicalAngle>(mut sim: S, angle: f64) {
    sim.reset(&[0.0, angle, 0.0], &[0.0; 3]).unwrap();
    let dt = sim.dt();
    let mut tracked: f64 = 0.0;
    let worst = lock_drift(&mut sim, 1, angle, 300, |s, k| {
        let t = k as f64 * dt;
        // Joint 2's reference swings 2 rad away from the lock.
        let q = [0.5 * t.sin(), angle + 2.0 * (3.0 * t).sin(), 0.3 * t];
        let qd = [0.5 * t.cos(), 6.0 * (3.0 * t).cos(), 0.3];
        let qdd = [-0.5 * t.sin(), -18.0 * (3.0 * t).sin(), 0.0];
        s.step_tracking(&JointReference::new(&q, &qd, &qdd))
            .unwrap();
        tracked = tracked.max((s.q()[2] - 0.3 * (t + dt)).abs());
    });
    assert!(
        worst < 1e-3,
        "{}: joint2 left its lock by {worst} rad",
        sim.name()
    );
    // The other joints still track (the lock does not stop the arm).
    // (Loosely: the feedforward is computed for the swinging reference, not the locked arm.)
    assert!(
        tracked < 0.3,
        "{}: joint3 tracking error {tracked}",
        sim.name()
    );
}

#[test]
fn a_locked_joint_holds_while_the_reference_drives_it_away() {
    let angle = -0.4;
    let chain = locked_joint2(angle);
    let config = SimConfig::default().with_gravity([0.0, -9.81, 0.0]);
    driven_away(RapierArm::new(&chain, &config).unwrap(), angle);
    driven_away(AnalyticArm::new(&chain, &config).unwrap(), angle);
}

/// With every joint locked rapier's multibody has no DoF at all; both backends still build,
/// step and report the lock angles.
#[test]
fn an_arm_with_every_joint_locked_still_simulates() {
    let text = shipped_3link()
        .replace(
            r#"<limit lower="-3.1" upper="3.1""#,
            r#"<limit lower="0.25" upper="0.25""#,
        )
        .replace(
            r#"<limit lower="-6.283185307179586" upper="6.283185307179586""#,
            r#"<limit lower="-1" upper="-1""#,
        );
    let chain = PlanarChain::from_urdf_str(&text).unwrap();
    let config = SimConfig::default().with_gravity([0.0, -9.81, 0.0]);
    let mut rapier = RapierArm::new(&chain, &config).unwrap();
    let mut analytic = AnalyticArm::new(&chain, &config).unwrap();
    let expected = [-1.0, 0.25, 0.25];
    rapier.reset(&expected, &[0.0; 3]).unwrap();
    analytic.reset(&expected, &[0.0; 3]).unwrap();
    for _ in 0..50 {
        rapier.step_torque(&[1e4, -1e4, 1e4]).unwrap();
        analytic.step_torque(&[1e4, -1e4, 1e4]).unwrap();
    }
    assert_eq!(rapier.q(), expected);
    assert_eq!(analytic.q(), expected);
    for (i, angle) in expected.iter().enumerate() {
        assert!(wrap(rapier_joint_angle(&rapier, i) - angle).abs() < 1e-5);
    }
}

#[test]
fn a_lock_written_by_damage_holds_on_both_backends() {
    let chain = damaged(ARM, &[lock("joint2", 0.5)]).chain;
    let config = SimConfig::default().with_gravity([0.0, -G, 0.0]);
    full_effort(RapierArm::new(&chain, &config).unwrap(), 0.5);
    full_effort(AnalyticArm::new(&chain, &config).unwrap(), 0.5);
}

/// The largest |torque| each joint reported over a demanding episode: a reference that starts
/// 1.5 rad away and swings fast, under gravity.
fn demanding_episode<S: ArmSimulator>(mut sim: S) -> Vec<f64> {
    let n = sim.dof();
    let dt = sim.dt();
    sim.reset(&vec![0.0; n], &vec![0.0; n]).unwrap();
    let mut reported = vec![0.0_f64; n];
    for k in 0..200 {
        let t = k as f64 * dt;
        let q: Vec<f64> = (0..n).map(|i| 1.5 + (4.0 * t + i as f64).sin()).collect();
        let qd: Vec<f64> = (0..n).map(|i| 4.0 * (4.0 * t + i as f64).cos()).collect();
        let qdd: Vec<f64> = (0..n).map(|i| -16.0 * (4.0 * t + i as f64).sin()).collect();
        sim.step_tracking(&JointReference::new(&q, &qd, &qdd))
            .unwrap();
        for (r, tau) in reported.iter_mut().zip(sim.applied_torque()) {
            *r = r.max(tau.abs());
        }
    }
    reported
}

/// The largest |torque| each joint's physics applied in one tracking step from rest, over random
/// poses and far references: from rest the velocity terms vanish, so the motion gives the torque
/// exactly, τ = M(q) q̇′/dt + g(q) (both backends integrate the velocity first).
fn physical_torque_from_rest<S: ArmSimulator>(mut sim: S) -> Vec<f64> {
    let chain = sim.chain().clone();
    let mut dynamics = ChainDynamics::new(&chain);
    let dt = sim.dt();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut physical = vec![0.0_f64; 3];
    for _ in 0..50 {
        let q0 = random_q(&mut rng);
        sim.reset(&q0, &[0.0; 3]).unwrap();
        let q: Vec<f64> = q0.iter().map(|x| x + rng.random_range(-2.0..2.0)).collect();
        let qd: Vec<f64> = (0..3).map(|_| rng.random_range(-5.0..5.0)).collect();
        let qdd: Vec<f64> = (0..3).map(|_| rng.random_range(-50.0..50.0)).collect();
        sim.step_tracking(&JointReference::new(&q, &qd, &qdd))
            .unwrap();
        let qdd_seen: Vec<f64> = sim.qd().iter().map(|v| v / dt).collect();
        let mut tau = [0.0; 3];
        dynamics
            .inverse_dynamics(&q0, &[0.0; 3], &qdd_seen, [0.0, -G], &mut tau)
            .unwrap();
        for (p, t) in physical.iter_mut().zip(tau) {
            *p = p.max(t.abs());
        }
    }
    physical
}

#[test]
fn a_weakened_motor_never_exceeds_its_effort_on_either_backend() {
    let factor = 0.002;
    let out = damaged(
        ARM,
        &[
            weaken("joint1", factor),
            weaken("joint2", factor),
            weaken("joint3", factor),
        ],
    );
    let effort = 10_000.0 * factor;
    for joint in out.chain.joints() {
        assert_eq!(joint.limits.effort, effort);
    }
    let config = SimConfig::default().with_gravity([0.0, -G, 0.0]);
    // The intact arm's motors do exceed it in these episodes: the bound is what binds.
    let intact_arm = intact(ARM);
    let unbounded = demanding_episode(AnalyticArm::new(&intact_arm, &config).unwrap());
    assert!(unbounded.iter().all(|&t| t > 2.0 * effort), "{unbounded:?}");
    let unbounded = physical_torque_from_rest(RapierArm::new(&intact_arm, &config).unwrap());
    assert!(unbounded.iter().all(|&t| t > 2.0 * effort), "{unbounded:?}");
    let chain = &out.chain;
    for (name, reported, physical) in [
        (
            "rapier",
            demanding_episode(RapierArm::new(chain, &config).unwrap()),
            physical_torque_from_rest(RapierArm::new(chain, &config).unwrap()),
        ),
        (
            "analytic",
            demanding_episode(AnalyticArm::new(chain, &config).unwrap()),
            physical_torque_from_rest(AnalyticArm::new(chain, &config).unwrap()),
        ),
    ] {
        for i in 0..3 {
            assert!(
                reported[i] <= effort * (1.0 + 1e-12),
                "{name} joint {i}: reported {} > {effort}",
                reported[i]
            );
            // Saturated: the motor gives all it has.
            assert!(
                reported[i] > 0.99 * effort,
                "{name} joint {i}: {}",
                reported[i]
            );
            // Rapier's f32 state leaves ~6e-5 N·m of noise in the finite difference (measured).
            assert!(
                physical[i] <= effort * (1.0 + 1e-4),
                "{name} joint {i}: the physics applied {} > {effort}",
                physical[i]
            );
            assert!(
                physical[i] > 0.99 * effort,
                "{name} joint {i}: {}",
                physical[i]
            );
        }
    }
}
