//! Arms written the ROS way — `continuous` joints without `<limit>`, so without a velocity
//! limit — on the analytic backend: extreme actions must stay finite, as on rapier.

use std::path::PathBuf;

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use versatile::robot::analytic::MAX_TURN_PER_STEP;
use versatile::robot::{make_simulator, Backend, JointReference, PlanarChain, SimConfig};
use versatile::task::{ReachTask, ReachTaskConfig, Task};

fn data(file: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(file)
}

fn reach_task(file: &str, backend: Backend) -> ReachTask {
    let mut config = ReachTaskConfig {
        urdf: data(file),
        ..ReachTaskConfig::default()
    };
    config.sim.backend = backend;
    ReachTask::new(config).unwrap()
}

#[test]
fn ros_arm_has_no_velocity_limit() {
    let chain = PlanarChain::from_urdf_file(data("ros_3link_continuous.urdf")).unwrap();
    assert!(chain
        .joints()
        .iter()
        .all(|j| j.limits.velocity == f64::INFINITY && j.limits.effort == f64::INFINITY));
}

/// DMP weights of the size the first iterations of `reach` draw (σ up to ~1e4) made the
/// analytic integrator diverge ("state is not finite") on an arm without velocity limits.
#[test]
fn analytic_backend_stays_finite_on_an_arm_without_velocity_limits() {
    let task = reach_task("ros_3link_continuous.urdf", Backend::Analytic);
    let mut worker = task.worker().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let weights = Normal::new(0.0, 8000.0).unwrap();
    for trial in 0..40 {
        let context = DVector::from_element(1, -0.5 + trial as f64 / 40.0);
        let action = DVector::from_fn(task.action_dim(), |_, _| weights.sample(&mut rng));
        let evaluation = task
            .evaluate(&mut worker, &context, &action)
            .unwrap_or_else(|e| panic!("trial {trial}: {e}"));
        assert!(evaluation.reward.is_finite(), "trial {trial}");
    }
}

/// The bound is |q̇| ≤ MAX_TURN_PER_STEP / dt when the URDF gives none: a reference that spins
/// far faster is followed at that speed, not beyond it.
#[test]
fn limitless_joint_speed_is_bounded_by_one_turn_step() {
    let chain = PlanarChain::from_urdf_file(data("ros_3link_continuous.urdf")).unwrap();
    let dt = 0.01;
    let config = SimConfig::default()
        .with_backend(Backend::Analytic)
        .with_dt(dt);
    let mut sim = make_simulator(&chain, &config).unwrap();
    sim.reset(&[0.0; 3], &[0.0; 3]).unwrap();
    let bound = MAX_TURN_PER_STEP / dt;
    for k in 0..200 {
        let t = k as f64 * dt;
        // 1e4 rad/s² on every joint: the reference reaches 100 × the bound within the run.
        let acc = 1e4;
        let q = [0.5 * acc * t * t; 3];
        let qd = [acc * t; 3];
        sim.step_tracking(&JointReference::new(&q, &qd, &[acc; 3]))
            .unwrap_or_else(|e| panic!("step {k}: {e}"));
        assert!(sim.qd().iter().all(|v| v.abs() <= bound), "{:?}", sim.qd());
    }
    assert!(sim.qd().iter().any(|v| v.abs() > 0.9 * bound));
}

#[test]
fn rapier_backend_also_handles_the_ros_arm() {
    let task = reach_task("ros_3link_continuous.urdf", Backend::Rapier);
    let mut worker = task.worker().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let weights = Normal::new(0.0, 8000.0).unwrap();
    for trial in 0..4 {
        let context = DVector::from_element(1, 0.1 * trial as f64);
        let action = DVector::from_fn(task.action_dim(), |_, _| weights.sample(&mut rng));
        let evaluation = task.evaluate(&mut worker, &context, &action).unwrap();
        assert!(evaluation.reward.is_finite());
    }
}
