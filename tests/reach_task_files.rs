//! Task files: the shipped ones per arm (load, feasible, trainable), and the TOML spelling of
//! the keys a user needs to point the task at an arm (gravity, weights, via-points, context
//! range, tip, start pose).

use std::path::Path;

use versatile::experiment::{run_trial, NoObserver, RunConfig};
use versatile::learner::Algorithm;
use versatile::robot::Backend;
use versatile::task::reach::TaskFileFormat;
use versatile::task::{ReachTask, ReachTaskConfig};

const SHIPPED: [&str; 3] = [
    "robots/planar_3link.task.toml",
    "robots/planar_2link.task.toml",
    "robots/planar_5link.task.toml",
];

fn toml(text: &str) -> Result<ReachTaskConfig, String> {
    ReachTaskConfig::from_str_as(text, TaskFileFormat::Toml)
}

#[test]
fn the_3_link_task_file_is_the_default_task() {
    let config = ReachTaskConfig::from_file("robots/planar_3link.task.toml").unwrap();
    assert_eq!(config, ReachTaskConfig::default());
    // And it writes the same run.json record: no new key appears.
    assert_eq!(
        serde_json::to_value(&config).unwrap(),
        serde_json::to_value(ReachTaskConfig::default()).unwrap()
    );
}

#[test]
fn each_shipped_task_file_loads_and_is_feasible() {
    for file in SHIPPED {
        let config = ReachTaskConfig::from_file(file).unwrap();
        let task = ReachTask::new(config).unwrap();
        task.check_feasible()
            .unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(task.warnings().is_empty(), "{file}: {:?}", task.warnings());
        let vias = &task.config().via_points;
        assert_eq!(vias.len(), 2, "{file}");
        assert_eq!((vias[0].step, vias[1].step), (50, 100), "{file}");
        assert!(
            vias[0].points.len() >= 3 && vias[1].points.len() == 2,
            "{file}"
        );
    }
    // The 2- and 5-link arms cannot reach the default via-points: that is why they have files.
    for urdf in ["robots/planar_2link.urdf", "robots/planar_5link.urdf"] {
        let task = ReachTask::new(ReachTaskConfig {
            urdf: urdf.into(),
            ..ReachTaskConfig::default()
        })
        .unwrap();
        assert!(task.check_feasible().is_err(), "{urdf}");
    }
}

/// A short REPS run (one option, analytic backend) on each shipped task raises the batch's mean
/// reward. Measured: see the printed lines (about 1 s per arm in the dev profile).
#[test]
fn a_short_training_on_each_arm_improves_the_reward() {
    for file in SHIPPED {
        let mut config = ReachTaskConfig::from_file(file).unwrap();
        config.sim.backend = Backend::Analytic;
        let task = ReachTask::new(config).unwrap();
        let run = RunConfig {
            algorithm: Algorithm::from_label("reps").unwrap(),
            options: 1,
            trials: 1,
            iterations: 15,
            samples: 200,
            ..RunConfig::default()
        };
        let start = std::time::Instant::now();
        let result = run_trial(&task, &run, 0, &NoObserver).unwrap();
        let rows = &result.rows;
        let (first, last) = (rows[0].mean_reward, rows[rows.len() - 1].mean_reward);
        eprintln!(
            "{file}: mean reward {first:.0} -> {last:.0} in {} iterations ({:.1?})",
            rows.len(),
            start.elapsed()
        );
        assert!(
            first < 0.0 && last > 0.5 * first,
            "{file}: {first} -> {last}"
        );
    }
}

#[test]
fn the_keys_a_user_needs_have_their_toml_spelling() {
    let config = toml(
        r#"
        urdf = "arm.urdf"
        tip = "link3"
        context_range = [-0.25, 0.25]
        start_pose = [3.0, 0.5, -0.5]
        via_point_weight = 2e4
        acceleration_weight = 0.5
        [[via_points]]
        step = 60
        points = [[1, 1], [-1, 1]]
        [sim]
        gravity_world = [0, -9.81, 0]
        backend = "analytic"
        [sim.gains]
        kp = 300
        "#,
    )
    .unwrap();
    assert_eq!(config.tip.as_deref(), Some("link3"));
    assert_eq!(config.context_range, (-0.25, 0.25));
    assert_eq!(config.start_pose, [3.0, 0.5, -0.5]);
    assert_eq!(
        (config.via_point_weight, config.acceleration_weight),
        (2e4, 0.5)
    );
    assert_eq!(config.via_points.len(), 1);
    assert_eq!(config.via_points[0].points, [[1.0, 1.0], [-1.0, 1.0]]);
    assert_eq!(config.sim.gravity_world, [0.0, -9.81, 0.0]);
    assert_eq!(config.sim.backend, Backend::Analytic);
    assert_eq!(config.sim.gains.kp, 300.0);
    assert_eq!(config.sim.gains.kd, 20.0, "an unset gain keeps its default");
    config.validate().unwrap();
}

#[test]
fn misspelt_keys_are_named_at_every_level() {
    for (text, key) in [
        ("[sim]\ngravity = [0, -9.81, 0]\n", "gravity"),
        ("[sim.gains]\nkp = 1\nki = 2\n", "ki"),
        ("startpose = [0, 0, 0]\n", "startpose"),
    ] {
        let err = toml(text).unwrap_err();
        assert!(err.contains(key), "{key}: {err}");
    }
}

#[test]
fn a_task_file_names_its_arm_relative_to_itself() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("mine.task.toml");
    let arm = Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/planar_2link.urdf");
    std::fs::copy(arm, dir.path().join("arm.urdf")).unwrap();
    std::fs::write(
        &path,
        "urdf = \"arm.urdf\"\n[[via_points]]\nstep = 100\npoints = [[1.0, 0.5]]\n",
    )
    .unwrap();
    let task = ReachTask::new(ReachTaskConfig::from_file(&path).unwrap()).unwrap();
    assert_eq!(task.chain().dof(), 2);
    task.check_feasible().unwrap();
}
