//! The reaching task's start pose (`start_pose`, locked joints) and its feasibility checks
//! (via-points beyond the arm's reach, locked joints), which `versatile reach` asks before
//! training while `ReachTask::new` accepts both (a damaged arm evaluated with a trained policy).

use std::f64::consts::PI;
use std::path::PathBuf;

use nalgebra::DVector;
use versatile::robot::{Backend, SimConfig};
use versatile::task::reach::arm_reach;
use versatile::task::{ReachTask, ReachTaskConfig, Task, ViaPoint};
use versatile::{Error, Infeasibility};

fn on_arm(urdf: &str) -> ReachTaskConfig {
    ReachTaskConfig {
        urdf: PathBuf::from(urdf),
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    }
}

fn invalid_name(result: versatile::Result<ReachTask>) -> &'static str {
    match result {
        Err(Error::InvalidParameter { name, .. }) => name,
        other => panic!("expected an invalid parameter, got {other:?}"),
    }
}

#[test]
fn the_start_pose_is_used_with_the_context_on_joint_1() {
    let config = ReachTaskConfig {
        start_pose: vec![2.5, 0.3, -0.2],
        ..on_arm("robots/planar_3link.urdf")
    };
    let task = ReachTask::new(config).unwrap();
    assert_eq!(task.start_pose(0.1), vec![2.5 + 0.1, 0.3, -0.2]);
    let mut worker = task.worker().unwrap();
    let action = DVector::zeros(task.action_dim());
    let rollout = task
        .rollout(&mut worker, &DVector::from_element(1, 0.1), &action)
        .unwrap();
    assert_eq!(rollout.joints[0], vec![2.6, 0.3, -0.2]);
    // Without a start pose: (start_angle + s, 0, 0), as before.
    let task = ReachTask::new(on_arm("robots/planar_3link.urdf")).unwrap();
    assert_eq!(task.start_pose(-0.25), vec![PI - 0.25, 0.0, 0.0]);
}

#[test]
fn a_bad_start_pose_is_named() {
    let wrong_length = ReachTaskConfig {
        start_pose: vec![PI, 0.0],
        ..on_arm("robots/planar_3link.urdf")
    };
    assert_eq!(invalid_name(ReachTask::new(wrong_length)), "start_pose");
    let not_finite = ReachTaskConfig {
        start_pose: vec![PI, f64::NAN, 0.0],
        ..on_arm("robots/planar_3link.urdf")
    };
    assert_eq!(invalid_name(ReachTask::new(not_finite)), "start_pose");
    // Both given: start_angle would be ignored silently.
    let both = ReachTaskConfig {
        start_pose: vec![PI, 0.0, 0.0],
        start_angle: 2.0,
        ..on_arm("robots/planar_3link.urdf")
    };
    assert_eq!(invalid_name(ReachTask::new(both)), "start_angle");
    // A start pose outside a joint's limits is still refused, naming the joint.
    let outside = ReachTaskConfig {
        start_pose: vec![PI, 3.2, 0.0],
        ..on_arm("robots/planar_3link.urdf")
    };
    match ReachTask::new(outside) {
        Err(Error::StartOutsideLimits { joint, start, .. }) => {
            assert_eq!(joint, "joint2");
            assert_eq!(start, [3.2, 3.2]);
        }
        other => panic!("{other:?}"),
    }
}

/// A stuck elbow at 0.4 rad: before, every start pose was "outside its limits" (joint 2 started
/// at 0); now it starts, and its DMP starts and ends, at the lock angle, on both backends.
#[test]
fn a_locked_joint_starts_at_its_lock_angle() {
    for backend in [Backend::Analytic, Backend::Rapier] {
        let mut config = on_arm("tests/data/stuck_elbow_3link.urdf");
        config.sim.backend = backend;
        let task = ReachTask::new(config.clone()).unwrap();
        assert_eq!(task.start_pose(0.2), vec![PI + 0.2, 0.4, 0.0]);
        assert_eq!(task.goal(), [0.0, 0.4, 0.0]);
        assert!(
            task.warnings()
                .iter()
                .any(|w| w.contains("joint2") && w.contains("locked")),
            "{:?}",
            task.warnings()
        );
        let mut worker = task.worker().unwrap();
        let action = DVector::from_fn(task.action_dim(), |i, _| 30.0 * (i as f64).sin());
        let rollout = task
            .rollout(&mut worker, &DVector::from_element(1, 0.2), &action)
            .unwrap();
        assert!(rollout.evaluation.reward.is_finite());
        let trajectory = &worker.trajectory;
        let first = trajectory.positions_at(0).unwrap();
        assert!((first[1] - 0.4).abs() < 1e-2, "{backend}: {first:?}");
        // The analytic backend holds the lock exactly; rapier's joint limit is a soft
        // constraint that gives way a little under the other joints' swing.
        let drift = rollout
            .joints
            .iter()
            .map(|q| (q[1] - 0.4).abs())
            .fold(0.0, f64::max);
        eprintln!("{backend}: a locked joint drifts by up to {drift:.2e} rad");
        let bound = if backend == Backend::Analytic {
            1e-9
        } else {
            5e-2
        };
        assert!(drift < bound, "{backend}: {drift}");
        // An explicit start pose does not move a locked joint either.
        let explicit = ReachTaskConfig {
            start_pose: vec![PI, 0.0, 0.1],
            ..config
        };
        let task = ReachTask::new(explicit).unwrap();
        assert_eq!(task.start_pose(0.0), vec![PI, 0.4, 0.1]);
    }
    // A stuck shoulder: the context cannot move it.
    let task = ReachTask::new(on_arm("tests/data/stuck_shoulder_3link.urdf")).unwrap();
    assert_eq!(task.start_pose(-0.3), vec![2.0, 0.0, 0.0]);
    assert_eq!(task.start_pose(0.4), vec![2.0, 0.0, 0.0]);
    // Without enforced limits nothing is locked: the start pose is the configured one.
    let mut free = on_arm("tests/data/stuck_elbow_3link.urdf");
    free.sim.enforce_position_limits = false;
    let task = ReachTask::new(free).unwrap();
    assert_eq!(task.start_pose(0.0), vec![PI, 0.0, 0.0]);
    assert!(task.feasibility().is_empty());
}

#[test]
fn the_reach_sums_the_links_up_to_the_tip_frame() {
    for (urdf, reach) in [
        ("robots/planar_3link.urdf", 3.0),
        ("robots/planar_2link.urdf", 1.4),
        ("robots/planar_5link.urdf", 1.8),
    ] {
        let task = ReachTask::new(on_arm(urdf)).unwrap();
        assert!(
            (task.reach() - reach).abs() < 1e-12,
            "{urdf}: {}",
            task.reach()
        );
    }
    // The tip moved to the elbow's link: one link of reach.
    let elbow = ReachTaskConfig {
        tip: Some("link2".into()),
        ..on_arm("robots/planar_3link.urdf")
    };
    let task = ReachTask::new(elbow).unwrap();
    assert!((arm_reach(task.chain()) - 1.0).abs() < 1e-12);
}

#[test]
fn via_points_beyond_the_reach_are_named() {
    // The default via-points are 2.2 to 2.7 m from the shoulder: the 2-link arm (1.4 m) reaches
    // none of them, and ReachTask::new accepts the task anyway.
    let task = ReachTask::new(on_arm("robots/planar_2link.urdf")).unwrap();
    let problems = task.feasibility();
    assert_eq!(problems.len(), 5, "{problems:?}");
    match &problems[1] {
        Infeasibility::UnreachablePoint {
            set,
            step,
            index,
            point,
            joint,
            distance,
            reach,
        } => {
            assert_eq!((*set, *step, *index), (0, 50, 1));
            assert_eq!(*point, [0.0, 2.5]);
            assert_eq!(joint, "joint1");
            assert!((distance - 2.5).abs() < 1e-12 && (reach - 1.4).abs() < 1e-12);
        }
        other => panic!("{other:?}"),
    }
    let err = task.check_feasible().unwrap_err();
    let message = err.to_string();
    for part in [
        "set 0", "step 50", "(-1, 2)", "2.2361 m", "joint1", "1.4000 m",
    ] {
        assert!(message.contains(part), "{part}: {message}");
    }
    assert!(matches!(err, Error::Infeasible { .. }));
    // The default task on its own arm is feasible; a point at full stretch is reachable, one
    // just beyond is not.
    let task = ReachTask::new(on_arm("robots/planar_3link.urdf")).unwrap();
    task.check_feasible().unwrap();
    let stretch = |x: f64| {
        task.with_via_points(vec![ViaPoint {
            step: 100,
            points: vec![[x, 0.0]],
        }])
        .unwrap()
    };
    assert!(stretch(3.0).feasibility().is_empty());
    assert_eq!(stretch(3.001).feasibility().len(), 1);
}

#[test]
fn locked_joints_are_infeasible_for_training() {
    let task = ReachTask::new(on_arm("tests/data/stuck_elbow_3link.urdf")).unwrap();
    assert_eq!(
        task.feasibility(),
        vec![Infeasibility::LockedJoint {
            joint: "joint2".into(),
            angle: 0.4
        }]
    );
    let message = task.check_feasible().unwrap_err().to_string();
    assert!(
        message.contains("joint `joint2` is locked at 0.4 rad"),
        "{message}"
    );
}
