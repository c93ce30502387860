//! The reaching task's behaviour descriptor (`Evaluation::behaviour`): the tip (x, y) at each
//! via-point step, in the via-point sets' order, the same on every backend and on the one-arm
//! and batched paths; the Gaussian Task gives none.

use nalgebra::DVector;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::robot::{Backend, SimConfig};
use versatile::task::{
    GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig, Task, ViaPoint,
};

fn task(backend: Backend, lanes: Option<usize>) -> ReachTask {
    let mut sim = SimConfig::default().with_backend(backend);
    sim.lanes = lanes;
    ReachTask::new(ReachTaskConfig {
        sim,
        ..ReachTaskConfig::default()
    })
    .unwrap()
}

/// Episodes with weights large enough that the tips at the via-point steps differ.
fn episodes(task: &ReachTask, n: usize, seed: u64) -> (Vec<DVector<f64>>, Vec<DVector<f64>>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let contexts = (0..n).map(|_| task.sample_context(&mut rng)).collect();
    let actions = (0..n)
        .map(|_| DVector::from_fn(task.action_dim(), |_, _| rng.random_range(-300.0..300.0)))
        .collect();
    (contexts, actions)
}

/// The descriptor forward kinematics gives from the rollout's joint positions at the via-point
/// steps (row k of the rollout is the state after k steps).
fn from_kinematics(task: &ReachTask, context: &DVector<f64>, action: &DVector<f64>) -> Vec<f64> {
    let mut worker = task.worker().unwrap();
    let rollout = task.rollout(&mut worker, context, action).unwrap();
    task.config()
        .via_points
        .iter()
        .flat_map(|via| {
            task.chain()
                .tip_position(&rollout.joints[via.step])
                .unwrap()
        })
        .collect()
}

fn assert_close(found: &[f64], expected: &[f64], what: &str) {
    assert_eq!(found.len(), expected.len(), "{what}");
    for (f, e) in found.iter().zip(expected) {
        assert!(
            (f - e).abs() < 1e-9,
            "{what}: {found:?} against {expected:?}"
        );
    }
}

#[test]
fn the_descriptor_is_the_tip_at_each_via_point_step_on_every_path() {
    for (backend, lanes) in [
        (Backend::Analytic, None),
        (Backend::Analytic, Some(3)),
        (Backend::Rapier, None),
    ] {
        let t = task(backend, lanes);
        let (contexts, actions) = episodes(&t, 5, 1);
        let mut worker = t.worker().unwrap();
        let batched = t.evaluate_batch(&mut worker, &contexts, &actions);
        let mut spread = 0.0_f64;
        for (i, (s, a)) in contexts.iter().zip(&actions).enumerate() {
            let expected = from_kinematics(&t, s, a);
            assert_eq!(expected.len(), 2 * t.config().via_points.len());
            let alone = t.evaluate(&mut worker, s, a).unwrap();
            let what = format!("{backend:?} lanes {lanes:?} episode {i}");
            assert_close(alone.behaviour.as_deref().unwrap(), &expected, &what);
            let together = batched[i].as_ref().unwrap();
            assert_close(together.behaviour.as_deref().unwrap(), &expected, &what);
            spread =
                spread.max((expected[0] - from_kinematics(&t, &contexts[0], &actions[0])[0]).abs());
        }
        // The episodes are not all alike, so the comparison could have failed.
        assert!(spread > 0.1, "{backend:?}: tips hardly differ ({spread})");
    }
}

#[test]
fn the_descriptor_follows_the_via_point_sets() {
    let t = task(Backend::Analytic, None)
        .with_via_points(vec![
            ViaPoint {
                step: 30,
                points: vec![[0.0, 2.0]],
            },
            ViaPoint {
                step: 60,
                points: vec![[1.0, 2.0]],
            },
            ViaPoint {
                step: 90,
                points: vec![[2.5, 0.0]],
            },
        ])
        .unwrap();
    let (contexts, actions) = episodes(&t, 2, 2);
    let mut worker = t.worker().unwrap();
    for (s, a) in contexts.iter().zip(&actions) {
        let e = t.evaluate(&mut worker, s, a).unwrap();
        let expected = from_kinematics(&t, s, a);
        assert_eq!(expected.len(), 6);
        assert_close(e.behaviour.as_deref().unwrap(), &expected, "three sets");
    }
}

#[test]
fn the_gaussian_task_gives_no_descriptor() {
    let t = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    let e = t
        .evaluate(
            &mut t.worker().unwrap(),
            &DVector::zeros(0),
            &DVector::from_element(1, 1.0),
        )
        .unwrap();
    assert!(e.behaviour.is_none());
}
