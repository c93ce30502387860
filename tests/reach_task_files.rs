//! Task files: the shipped ones per arm (load, feasible, trainable), and the TOML spelling of
//! the keys a user needs to point the task at an arm (gravity, weights, via-points, context
//! range, tip, start pose, obstacles).

use std::path::Path;

use versatile::experiment::{run_trial, NoObserver, RunConfig};
use versatile::learner::Algorithm;
use versatile::robot::Backend;
use versatile::task::reach::{Obstacle, TaskFileFormat};
use versatile::task::{ReachTask, ReachTaskConfig};
use versatile::Error;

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
    // And it writes the same run.json record as before these keys existed.
    let record = serde_json::to_value(&config).unwrap();
    let keys: Vec<&str> = record
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    let mut before = vec![
        "urdf",
        "context_range",
        "start_angle",
        "goal",
        "dmp",
        "via_points",
        "via_point_weight",
        "acceleration_weight",
        "sim",
        "initial_std",
        "option_features",
        "gating_features",
        "diversity_samples",
        "diversity_via_point",
    ];
    before.sort_unstable();
    assert_eq!(keys, before);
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
        link_radius = 0
        obstacle_weight = 1e3
        obstacle_clearance = 0.1
        obstacles = [
          { shape = "circle", center = [0, 1.5], radius = 0.2 },
          { shape = "box", center = [1, -1], half_extents = [0.3, 0.1], angle = 0.5 },
          { shape = "capsule", a = [-2, -1], b = [-1, -1.5], radius = 0.1 },
        ]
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
    assert_eq!(
        (
            config.link_radius,
            config.obstacle_weight,
            config.obstacle_clearance
        ),
        (0.0, 1e3, 0.1)
    );
    assert_eq!(
        config.obstacles,
        [
            Obstacle::Circle {
                center: [0.0, 1.5],
                radius: 0.2
            },
            Obstacle::Box {
                center: [1.0, -1.0],
                half_extents: [0.3, 0.1],
                angle: 0.5
            },
            Obstacle::Capsule {
                a: [-2.0, -1.0],
                b: [-1.0, -1.5],
                radius: 0.1
            },
        ]
    );
    config.validate().unwrap();
    // The same as JSON, and `[[obstacles]]` tables work too.
    let json = ReachTaskConfig::from_str_as(
        r#"{"obstacles": [{"shape": "box", "center": [1, 2], "half_extents": [0.5, 0.5]}]}"#,
        TaskFileFormat::Json,
    )
    .unwrap();
    let tables =
        toml("[[obstacles]]\nshape = \"box\"\ncenter = [1, 2]\nhalf_extents = [0.5, 0.5]\n")
            .unwrap();
    assert_eq!(json, tables);
    assert_eq!(
        tables.obstacles,
        [Obstacle::Box {
            center: [1.0, 2.0],
            half_extents: [0.5, 0.5],
            angle: 0.0
        }]
    );
}

#[test]
fn misspelt_keys_are_named_at_every_level() {
    for (text, key) in [
        ("[sim]\ngravity = [0, -9.81, 0]\n", "gravity"),
        ("[sim.gains]\nkp = 1\nki = 2\n", "ki"),
        (
            "obstacles = [{shape = \"circle\", centre = [0, 1], radius = 1}]\n",
            "centre",
        ),
        (
            "obstacles = [{shape = \"disc\", center = [0, 1], radius = 1}]\n",
            "disc",
        ),
        ("startpose = [0, 0, 0]\n", "startpose"),
    ] {
        let err = toml(text).unwrap_err();
        assert!(err.contains(key), "{key}: {err}");
    }
}

#[test]
fn bad_obstacles_are_named() {
    let named = |text: &str| -> String {
        match toml(text).unwrap().validate() {
            Err(Error::InvalidParameter { name, value, .. }) => format!("{name}: {value}"),
            other => panic!("{text}: {other:?}"),
        }
    };
    let message = named("obstacles = [{shape = \"circle\", center = [0, 1], radius = 1}, {shape = \"circle\", center = [0, 1], radius = 0}]\n");
    assert!(
        message.contains("obstacles") && message.contains("#1 (circle) radius = 0"),
        "{message}"
    );
    let message =
        named("obstacles = [{shape = \"box\", center = [0, 1e9], half_extents = [1, 1]}]\n");
    assert!(message.contains("#0 (box) center"), "{message}");
    let message =
        named("obstacles = [{shape = \"box\", center = [0, 1], half_extents = [1, -1]}]\n");
    assert!(message.contains("half_extents = -1"), "{message}");
    let message =
        named("obstacles = [{shape = \"capsule\", a = [0, 1], b = [1, 1], radius = -0.1}]\n");
    assert!(message.contains("#0 (capsule) radius"), "{message}");
    assert!(named("link_radius = -0.01\n").starts_with("link_radius"));
    assert!(named("obstacle_weight = -1\n").starts_with("obstacle_weight"));
    assert!(named("obstacle_clearance = 1e9\n").starts_with("obstacle_clearance"));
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

/// The example in robots/README.md is a valid task (apart from its made-up arm).
#[test]
fn the_readme_example_parses() {
    let readme = std::fs::read_to_string("robots/README.md").unwrap();
    let start = readme.find("```toml\n").expect("a TOML example") + "```toml\n".len();
    let end = start + readme[start..].find("```").unwrap();
    let config = toml(&readme[start..end]).unwrap();
    config.validate().unwrap();
    assert_eq!(config.obstacles.len(), 3);
    assert_eq!(config.sim.gravity_world, [0.0, -9.81, 0.0]);
}
