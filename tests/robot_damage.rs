//! Damaged arms: a locked joint held rigidly by both backends, the tip of an arm without a tip
//! link placed at the end of its geometry, and the damages of `versatile::robot::damage`
//! against closed forms.

use std::path::PathBuf;

use versatile::robot::{
    AnalyticArm, ArmPhysics, ArmSimulator, JointReference, PlanarChain, RapierArm, SimConfig,
};

fn manifest(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(rel)
}

fn shipped_3link() -> String {
    std::fs::read_to_string(manifest("robots/planar_3link.urdf")).unwrap()
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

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

// --- the tip from geometry ---

/// The far end of `wrist_link`'s visual cylinder in `tests/data/ros_3link_no_tip.urdf`, in the
/// link frame: centre (0.5, 0, 0) plus half the length along the cylinder's z axis turned by
/// rpy = (1.57, 0, 1.57), i.e. Rz(ψ) Rx(φ) z = (sin ψ sin φ, −cos ψ sin φ, cos φ).
fn ros_wrist_end(half_length: f64, centre: f64) -> [f64; 2] {
    let (phi, psi) = (1.57_f64, 1.57_f64);
    [
        centre + half_length * psi.sin() * phi.sin(),
        -half_length * psi.cos() * phi.sin(),
    ]
}

/// Closed-form FK of the ROS-style arm: 1 m links, the tip `end` (link frame) on the third.
fn ros_tip(q: &[f64], end: [f64; 2]) -> [f64; 2] {
    let (a1, a2, a3) = (q[0], q[0] + q[1], q[0] + q[1] + q[2]);
    [
        a1.cos() + a2.cos() + a3.cos() * end[0] - a3.sin() * end[1],
        a1.sin() + a2.sin() + a3.sin() * end[0] + a3.cos() * end[1],
    ]
}

#[test]
fn an_arm_without_a_tip_link_gets_its_tip_at_the_end_of_the_last_links_geometry() {
    let chain = PlanarChain::from_urdf_file(manifest("tests/data/ros_3link_no_tip.urdf")).unwrap();
    assert_eq!(chain.tip_frame().name, "wrist_link_end");
    assert!(
        chain
            .notes()
            .iter()
            .any(|n| n.contains("wrist_link_end") && n.contains("visual")),
        "{:?}",
        chain.notes()
    );
    // The visual (1 m) is used, not the longer collision (1.2 m).
    let end = ros_wrist_end(0.5, 0.5);
    assert!(
        (end[0] - 1.0).abs() < 1e-6 && end[1].abs() < 1e-3,
        "{end:?}"
    );
    let mut state = 12345_u64;
    let mut uniform = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 8.0 - 4.0
    };
    for trial in 0..20 {
        let q = if trial == 0 {
            [0.0; 3]
        } else {
            [uniform(), uniform(), uniform()]
        };
        let tip = chain.tip_position(&q).unwrap();
        let expected = ros_tip(&q, end);
        assert!(
            (tip[0] - expected[0]).abs() < 1e-12 && (tip[1] - expected[1]).abs() < 1e-12,
            "q {q:?}: tip {tip:?}, closed form {expected:?}"
        );
    }
    // Without the visual, the collision cylinder (1.2 m, centred at 0.6) marks the end.
    let text = std::fs::read_to_string(manifest("tests/data/ros_3link_no_tip.urdf")).unwrap();
    let last_visual = text.rfind("<visual>").unwrap();
    let end_visual = text.rfind("</visual>").unwrap() + "</visual>".len();
    let collision_only = format!("{}{}", &text[..last_visual], &text[end_visual..]);
    let chain = PlanarChain::from_urdf_str(&collision_only).unwrap();
    assert_eq!(chain.tip_frame().name, "wrist_link_end");
    let tip = chain.tip_position(&[0.0; 3]).unwrap();
    let end = ros_wrist_end(0.6, 0.6);
    assert!((tip[0] - 2.0 - end[0]).abs() < 1e-12 && (tip[1] - end[1]).abs() < 1e-12);
    assert!(chain.notes().iter().any(|n| n.contains("collision")));
}

#[test]
fn arms_with_a_tip_link_or_no_geometry_keep_their_tip() {
    for file in [
        "robots/planar_2link.urdf",
        "robots/planar_3link.urdf",
        "robots/planar_5link.urdf",
    ] {
        let chain = PlanarChain::from_urdf_file(manifest(file)).unwrap();
        assert_eq!(chain.tip_frame().name, "tip", "{file}");
        assert!(chain.frames().iter().all(|f| !f.name.ends_with("_end")));
    }
    // `hand` has no geometry: its frame stays the tip.
    let chain =
        PlanarChain::from_urdf_file(manifest("tests/data/ros_3link_continuous.urdf")).unwrap();
    assert_eq!(chain.tip_frame().name, "hand");
}
