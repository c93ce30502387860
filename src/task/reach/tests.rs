use super::*;
use std::path::PathBuf;

use crate::dmp::DmpConfig;
use crate::policy::Features;
use crate::robot::{Backend, SimConfig};

fn task(backend: Backend) -> ReachTask {
    ReachTask::new(ReachTaskConfig {
        sim: SimConfig::default().with_backend(backend),
        ..ReachTaskConfig::default()
    })
    .unwrap()
}

fn name_of(config: ReachTaskConfig) -> &'static str {
    match config.validate() {
        Err(Error::InvalidParameter { name, .. }) => name,
        other => panic!("expected an invalid parameter, got {other:?}"),
    }
}

#[test]
fn zero_weights_give_a_finite_reward_that_sums_its_terms() {
    let t = task(Backend::Analytic);
    let mut w = t.worker().unwrap();
    let s = DVector::from_element(1, 0.1);
    let a = DVector::zeros(t.action_dim());
    let e = t.evaluate(&mut w, &s, &a).unwrap();
    assert!(e.reward.is_finite() && e.reward < 0.0, "{e:?}");
    let names: Vec<_> = e.terms.iter().map(|t| t.name).collect();
    assert_eq!(
        names,
        [
            "via_point_reward_50",
            "via_point_reward_100",
            "acceleration_penalty"
        ]
    );
    assert!(e.terms.iter().all(|t| t.value <= 0.0));
    let sum: f64 = e.terms.iter().map(|t| t.value).sum();
    assert!((sum - e.reward).abs() <= 1e-9 * e.reward.abs());
    // Without forcing the DMP goes straight to the goal through the joint space: at the end
    // the arm points right, (3, 0), 1 m from both P100 points at most.
    let r = t.rollout(&mut w, &s, &a).unwrap();
    let end = r.tip.last().unwrap();
    assert!((end[0] - 3.0).abs() < 0.2 && end[1].abs() < 0.2, "{end:?}");
    assert_eq!(r.evaluation, e);
}

#[test]
fn rollout_starts_at_fk_of_q0() {
    let t = task(Backend::Rapier);
    let mut w = t.worker().unwrap();
    let s = 0.3;
    let a = DVector::from_fn(t.action_dim(), |i, _| (i as f64 - 7.0) * 20.0);
    let r = t.rollout(&mut w, &DVector::from_element(1, s), &a).unwrap();
    assert_eq!(r.tip.len(), 101);
    assert_eq!(r.joints.len(), 101);
    let fk = t.chain().tip_position(&t.start_pose(s)).unwrap();
    // rapier keeps its state in f32.
    assert!(
        (r.tip[0][0] - fk[0]).abs() < 1e-5 && (r.tip[0][1] - fk[1]).abs() < 1e-5,
        "{:?} vs {fk:?}",
        r.tip[0]
    );
    // q0 = (π + s, 0, 0): the arm points left, 3 m long.
    assert!((fk[0] - 3.0 * (std::f64::consts::PI + s).cos()).abs() < 1e-9);
    assert!((r.joints[0][0] - (std::f64::consts::PI + s)).abs() < 1e-5);
}

#[test]
fn backends_agree_on_the_reward() {
    let (ta, tr) = (task(Backend::Analytic), task(Backend::Rapier));
    let (mut wa, mut wr) = (ta.worker().unwrap(), tr.worker().unwrap());
    let s = DVector::from_element(1, -0.2);
    let a = DVector::from_fn(15, |i, _| ((i * 7 % 11) as f64 - 5.0) * 40.0);
    let ra = ta.rollout(&mut wa, &s, &a).unwrap();
    let rr = tr.rollout(&mut wr, &s, &a).unwrap();
    let (ea, er) = (&ra.evaluation, &rr.evaluation);
    let gap = ra
        .tip
        .iter()
        .zip(&rr.tip)
        .map(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]))
        .fold(0.0, f64::max);
    eprintln!(
        "analytic {} rapier {} max tip gap {gap:.4} m",
        ea.reward, er.reward
    );
    // Same reference, so the acceleration terms are identical; the via-point terms differ by
    // the backends' integration error (rapier: first order, f32).
    assert_eq!(ea.terms[2], er.terms[2]);
    assert!(
        (ea.reward - er.reward).abs() < 0.03 * ea.reward.abs(),
        "analytic {ea:?} rapier {er:?}"
    );
    // Measured: 1.6 % apart in reward, 5.9 cm at most between the tips (fast swing, 1 substep).
    assert!(gap < 0.1, "{gap}");
}

#[test]
fn non_finite_and_misshaped_actions_are_typed_errors() {
    let t = task(Backend::Analytic);
    let mut w = t.worker().unwrap();
    let s = DVector::from_element(1, 0.0);
    let mut a = DVector::zeros(15);
    a[4] = f64::NAN;
    assert!(matches!(
        t.evaluate(&mut w, &s, &a),
        Err(Error::DmpNonFinite { .. })
    ));
    assert!(matches!(
        t.evaluate(&mut w, &s, &DVector::zeros(14)),
        Err(Error::ShapeMismatch {
            what: "DMP weights",
            ..
        })
    ));
    assert!(matches!(
        t.evaluate(&mut w, &DVector::zeros(2), &DVector::zeros(15)),
        Err(Error::ShapeMismatch { .. })
    ));
}

#[test]
fn initial_policy_follows_the_spec() {
    let t = task(Backend::Analytic);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let p = t.initial_policy(10, &mut rng).unwrap();
    assert_eq!(p.len(), 10);
    assert_eq!(p.option_features(), Features::Linear);
    assert_eq!(p.gating_features(), Features::Quadratic);
    let o = &p.options()[0];
    assert_eq!((o.gain().nrows(), o.gain().ncols()), (15, 1));
    assert!(o.gain().iter().all(|g| *g == 0.0));
    assert!((o.covariance()[(3, 3)] - 62_500.0).abs() < 1e-9);
    let all: Vec<f64> = p
        .options()
        .iter()
        .flat_map(|o| o.bias().iter().copied())
        .collect();
    let var = all.iter().map(|b| b * b).sum::<f64>() / all.len() as f64;
    assert!(var.sqrt() > 180.0 && var.sqrt() < 320.0, "{}", var.sqrt());
}

use rand::SeedableRng;

#[test]
fn leave_one_out_diversity_sums_three_removals() {
    let t = task(Backend::Analytic);
    let mut w = t.worker().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let p = t.initial_policy(2, &mut rng).unwrap();
    let m = t
        .final_metrics(&mut w, &p, &[true, true], &mut rng)
        .unwrap();
    let get = |n: &str| m.iter().find(|x| x.name == n).unwrap().value;
    let total = get("leave_one_out_diversity");
    let parts: f64 = (0..3)
        .map(|i| get(&format!("leave_one_out_without_p50_{i}")))
        .sum();
    assert!(total.is_finite() && total < 0.0);
    assert!((total - parts).abs() < 1e-9 * total.abs());
    assert!(get("best_option_via_point_reward_50") <= 0.0);
    assert!(get("best_option_via_point_reward_100") <= 0.0);
}

#[test]
fn without_point_removes_one_point() {
    let c = ReachTaskConfig::default().without_point(0, 1).unwrap();
    assert_eq!(c.via_points[0].points, vec![[-1.0, 2.0], [1.0, 2.0]]);
    assert!(ReachTaskConfig::default().without_point(2, 0).is_err());
    assert!(ReachTaskConfig::default().without_point(1, 2).is_err());
    let one = c.without_point(0, 0).unwrap();
    assert!(one.without_point(0, 0).is_err());
}

#[test]
fn default_config_is_valid() {
    ReachTaskConfig::default().validate().unwrap();
}

#[test]
fn rejects_bad_context_range() {
    let c = ReachTaskConfig {
        context_range: (0.5, -0.5),
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "context_range");
}

#[test]
fn rejects_non_finite_start_angle() {
    let c = ReachTaskConfig {
        start_angle: f64::NAN,
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "start_angle");
}

#[test]
fn rejects_non_finite_goal() {
    let c = ReachTaskConfig {
        goal: vec![0.0, f64::INFINITY, 0.0],
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "goal");
}

#[test]
fn rejects_goal_of_wrong_length() {
    let c = ReachTaskConfig {
        goal: vec![0.0, 0.0],
        ..ReachTaskConfig::default()
    };
    assert!(matches!(
        ReachTask::new(c),
        Err(Error::InvalidParameter { name: "goal", .. })
    ));
}

#[test]
fn rejects_bad_dmp() {
    let c = ReachTaskConfig {
        dmp: DmpConfig {
            basis_functions: 0,
            ..DmpConfig::default()
        },
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "basis_functions");
}

#[test]
fn rejects_mismatched_dt() {
    let c = ReachTaskConfig {
        sim: SimConfig::default().with_dt(0.005),
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "sim.dt");
}

#[test]
fn rejects_bad_sim() {
    let c = ReachTaskConfig {
        sim: SimConfig::default().with_substeps(0),
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "substeps");
}

#[test]
fn rejects_no_via_points() {
    let c = ReachTaskConfig {
        via_points: Vec::new(),
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "via_points");
}

#[test]
fn rejects_via_point_step_out_of_range() {
    for step in [0, 101] {
        let mut c = ReachTaskConfig::default();
        c.via_points[1].step = step;
        assert_eq!(name_of(c), "via_points.step");
    }
}

#[test]
fn rejects_empty_or_non_finite_points() {
    let mut c = ReachTaskConfig::default();
    c.via_points[0].points.clear();
    assert_eq!(name_of(c), "via_points.points");
    let mut c = ReachTaskConfig::default();
    c.via_points[0].points[0][1] = f64::NAN;
    assert_eq!(name_of(c), "via_points.points");
}

#[test]
fn rejects_negative_via_point_weight() {
    let c = ReachTaskConfig {
        via_point_weight: -1.0,
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "via_point_weight");
}

#[test]
fn rejects_non_finite_acceleration_weight() {
    let c = ReachTaskConfig {
        acceleration_weight: f64::NAN,
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "acceleration_weight");
}

#[test]
fn rejects_non_positive_initial_std() {
    let c = ReachTaskConfig {
        initial_std: 0.0,
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "initial_std");
}

#[test]
fn rejects_zero_diversity_samples() {
    let c = ReachTaskConfig {
        diversity_samples: 0,
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "diversity_samples");
}

#[test]
fn rejects_diversity_set_out_of_range() {
    let c = ReachTaskConfig {
        diversity_via_point: 2,
        ..ReachTaskConfig::default()
    };
    assert_eq!(name_of(c), "diversity_via_point");
}

#[test]
fn missing_urdf_names_the_path() {
    let c = ReachTaskConfig {
        urdf: PathBuf::from("/nonexistent/arm.urdf"),
        ..ReachTaskConfig::default()
    };
    match ReachTask::new(c) {
        Err(Error::Urdf { path, .. }) => assert!(path.contains("/nonexistent/arm.urdf")),
        other => panic!("{other:?}"),
    }
}

#[test]
fn five_link_arm_has_25_weights() {
    let t = ReachTask::new(ReachTaskConfig {
        urdf: PathBuf::from("robots/planar_5link.urdf"),
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    })
    .unwrap();
    assert_eq!(t.action_dim(), 25);
    let mut w = t.worker().unwrap();
    let e = t
        .evaluate(&mut w, &DVector::from_element(1, 0.0), &DVector::zeros(25))
        .unwrap();
    assert!(e.reward.is_finite());
}

fn test_arm(file: &str) -> ReachTaskConfig {
    ReachTaskConfig {
        urdf: PathBuf::from("tests/data").join(file),
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    }
}

#[test]
fn start_pose_outside_a_joint_limit_is_a_typed_error() {
    match ReachTask::new(test_arm("narrow_shoulder_3link.urdf")) {
        Err(Error::StartOutsideLimits {
            joint,
            start,
            limits,
        }) => {
            assert_eq!(joint, "joint1");
            let pi = std::f64::consts::PI;
            assert_eq!(start, [pi - 0.5, pi + 0.5]);
            assert_eq!(limits, [-3.0, 3.0]);
        }
        other => panic!("{other:?}"),
    }
    let message = ReachTask::new(test_arm("narrow_shoulder_3link.urdf"))
        .unwrap_err()
        .to_string();
    assert!(
        message.contains("joint1") && message.contains("[-3, 3]"),
        "{message}"
    );
    // A context range that stays inside the limits is fine.
    let inside = ReachTaskConfig {
        start_angle: 2.0,
        ..test_arm("narrow_shoulder_3link.urdf")
    };
    assert!(ReachTask::new(inside).is_ok());
    // Without enforced position limits the start pose is not constrained.
    let mut unenforced = test_arm("narrow_shoulder_3link.urdf");
    unenforced.sim.enforce_position_limits = false;
    assert!(ReachTask::new(unenforced).is_ok());
}

#[test]
fn locked_joints_and_unreachable_goals_are_warned_about() {
    let task = ReachTask::new(test_arm("locked_wrist_3link.urdf")).unwrap();
    assert_eq!(task.warnings().len(), 1, "{:?}", task.warnings());
    assert!(task.warnings()[0].contains("joint3") && task.warnings()[0].contains("locked"));
    let beyond = ReachTaskConfig {
        goal: vec![0.0, 3.5, 0.0],
        ..test_arm("narrow_shoulder_3link.urdf")
    };
    let beyond = ReachTaskConfig {
        start_angle: 2.0,
        ..beyond
    };
    let task = ReachTask::new(beyond).unwrap();
    assert!(
        task.warnings()
            .iter()
            .any(|w| w.contains("joint2") && w.contains("outside")),
        "{:?}",
        task.warnings()
    );
    // The shipped arms need no warning.
    for file in [
        "planar_2link.urdf",
        "planar_3link.urdf",
        "planar_5link.urdf",
    ] {
        let task = ReachTask::new(ReachTaskConfig {
            urdf: PathBuf::from("robots").join(file),
            sim: SimConfig::default().with_backend(Backend::Analytic),
            ..ReachTaskConfig::default()
        })
        .unwrap();
        assert!(task.warnings().is_empty(), "{file}: {:?}", task.warnings());
    }
}

/// Found by `tests/fuzz_reach_config.rs`: `u64::MAX` steps or basis functions panicked with
/// "capacity overflow" in `ReachTask::new`; huge sample or substep counts would hang; an
/// initial σ whose square underflows was accepted and failed only when training began.
#[test]
fn absurd_sizes_are_typed_errors_not_panics() {
    let huge = usize::MAX;
    let dmp = DmpConfig::default();
    for (config, name) in [
        (
            ReachTaskConfig {
                dmp: DmpConfig { steps: huge, ..dmp },
                ..ReachTaskConfig::default()
            },
            "dmp.steps",
        ),
        (
            ReachTaskConfig {
                dmp: DmpConfig {
                    basis_functions: huge,
                    ..dmp
                },
                ..ReachTaskConfig::default()
            },
            "dmp.basis_functions",
        ),
        (
            ReachTaskConfig {
                initial_std: 3.8e-283,
                ..ReachTaskConfig::default()
            },
            "initial_std",
        ),
        (
            ReachTaskConfig {
                initial_std: 1e200,
                ..ReachTaskConfig::default()
            },
            "initial_std",
        ),
        (
            ReachTaskConfig {
                diversity_samples: huge,
                ..ReachTaskConfig::default()
            },
            "diversity_samples",
        ),
        (
            ReachTaskConfig {
                sim: SimConfig::default().with_substeps(huge),
                ..ReachTaskConfig::default()
            },
            "substeps",
        ),
    ] {
        assert_eq!(name_of(config), name);
    }
}
