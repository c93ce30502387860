//! The shared PD + feedforward [`Tracker`] against the analytic backend's fused step: driving
//! [`AnalyticArm`] as plain physics through [`TrackedArm`] must give the same motion (to
//! rounding: the tracker predicts with one solve, the physics solves again), inside the effort
//! limits.

use std::path::PathBuf;

use versatile::robot::{
    AnalyticArm, ArmPhysics, ArmSimulator, JointLimits, JointReference, PlanarChain, SimConfig,
    TrackedArm, Tracker, TrackingGains,
};
use versatile::Error;

fn robot(file: &str) -> PlanarChain {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("robots")
        .join(file);
    PlanarChain::from_urdf_file(path).unwrap()
}

/// A minimum-jerk reference from `a` to `b` over 1 s, at `t`.
fn min_jerk(a: &[f64], b: &[f64], t: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let s = t.clamp(0.0, 1.0);
    let p = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
    let v = 30.0 * s.powi(2) - 60.0 * s.powi(3) + 30.0 * s.powi(4);
    let acc = 60.0 * s - 180.0 * s.powi(2) + 120.0 * s.powi(3);
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| y - x).collect();
    (
        a.iter().zip(&d).map(|(x, d)| x + d * p).collect(),
        d.iter().map(|d| d * v).collect(),
        d.iter().map(|d| d * acc).collect(),
    )
}

/// Steps both simulators along the same reference; the largest joint gap and the largest
/// |torque| of joint 2 under the tracker.
fn track_both(chain: &PlanarChain, config: &SimConfig, to: &[f64]) -> (f64, f64) {
    let mut native = AnalyticArm::new(chain, config).unwrap();
    let mut shared = TrackedArm::new(AnalyticArm::new(chain, config).unwrap(), config).unwrap();
    let start = [0.2, -0.1, 0.3];
    native.reset(&start, &[0.0; 3]).unwrap();
    shared.reset(&start, &[0.0; 3]).unwrap();
    let (mut gap, mut torque) = (0.0_f64, 0.0_f64);
    for k in 0..120 {
        let (q, qd, qdd) = min_jerk(&start, to, k as f64 * config.dt);
        let reference = JointReference::new(&q, &qd, &qdd);
        native.step_tracking(&reference).unwrap();
        shared.step_tracking(&reference).unwrap();
        for (a, b) in native.q().iter().zip(shared.q()) {
            gap = gap.max((a - b).abs());
        }
        torque = torque.max(shared.applied_torque()[1].abs());
    }
    (gap, torque)
}

/// Measured: the joints agree to 2.3e-16 rad (one rounding) with gravity, with and without
/// feedforward.
#[test]
fn the_tracker_on_analytic_physics_moves_like_the_native_step() {
    let chain = robot("planar_3link.urdf");
    for feedforward in [true, false] {
        let config = SimConfig::default()
            .with_gravity([0.0, -9.81, 0.0])
            .with_gains(TrackingGains::default().with_feedforward(feedforward));
        let (gap, _) = track_both(&chain, &config, &[1.2, -0.8, 0.9]);
        assert!(
            gap < 1e-12,
            "feedforward {feedforward}: joints {gap:e} rad apart"
        );
    }
}

/// A 5 N·m joint 2 saturates: the tracker fixes its PD at the bound and re-solves the others
/// (as the analytic step does), so the total stays within the limit and the motion is the same
/// (measured: 3e-16 rad apart).
#[test]
fn the_tracker_keeps_a_saturated_joint_within_its_effort_limit() {
    let mut chain = robot("planar_3link.urdf");
    let weak = JointLimits {
        lower: -3.0,
        upper: 3.0,
        effort: 5.0,
        velocity: 100.0,
    };
    chain.set_joint_limits("joint2", weak).unwrap();
    let config = SimConfig::default().with_position_limits(false);
    let (gap, torque) = track_both(&chain, &config, &[0.5, 1.5, 0.5]);
    assert!(torque <= 5.0 + 1e-9, "joint 2 torque {torque}");
    assert!(torque > 4.9, "the limit was never reached ({torque} N·m)");
    assert!(gap < 1e-9, "joints {gap:e} rad apart");
}

#[test]
fn the_tracker_names_what_does_not_fit() {
    let chain = robot("planar_3link.urdf");
    let mut tracker = Tracker::new(&chain, &SimConfig::default()).unwrap();
    let three = [0.0; 3];
    let reference = JointReference::new(&three, &three, &three);
    match tracker.torque(&[0.0; 2], &three, &reference) {
        Err(Error::ShapeMismatch {
            what: "simulator q",
            expected,
            found,
        }) if expected == "3 entries" && found == "2 entries" => {}
        other => panic!("expected a q size error, got {other:?}"),
    }
    let short = JointReference::new(&three, &three, &[0.0; 2]);
    match tracker.torque(&three, &three, &short) {
        Err(Error::ShapeMismatch {
            what: "reference qdd",
            ..
        }) => {}
        other => panic!("expected a reference size error, got {other:?}"),
    }
    assert!(tracker
        .set_gains(TrackingGains::default().with_kd(f64::NAN))
        .is_err());
    let mut slow = AnalyticArm::new(&chain, &SimConfig::default().with_dt(0.02)).unwrap();
    match tracker.step(&mut slow, &reference) {
        Err(Error::InvalidParameter { name: "dt", .. }) => {}
        other => panic!("expected a dt error, got {other:?}"),
    }
    // Nothing stepped.
    assert_eq!(slow.time(), 0.0);
}
