//! `versatile reach --task FILE`: the shipped task files run, `--urdf` and `--backend` replace
//! the file's values, and an infeasible task is refused before training with what is wrong.

mod support;
use support::{stderr, versatile};

const SMALL: [&str; 7] = [
    "--trials",
    "1",
    "--samples",
    "20",
    "--options",
    "2",
    "--quiet",
];

fn run_json(dir: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("run.json")).expect("run.json");
    serde_json::from_str(&text).expect("run.json is JSON")
}

/// The task's configuration as `run.json` records it.
fn task_of(run: &serde_json::Value) -> &serde_json::Value {
    run.get("task_config")
        .or_else(|| run.get("task"))
        .unwrap_or_else(|| panic!("no task configuration in {run}"))
}

#[test]
fn reach_runs_the_2_link_task_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("run");
    let mut args = vec![
        "reach",
        "--task",
        "robots/planar_2link.task.toml",
        "--backend",
        "analytic",
        "--iterations",
        "5",
        "--out",
        out_dir.to_str().unwrap(),
    ];
    args.extend(SMALL);
    let out = versatile(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    let csv = std::fs::read_to_string(out_dir.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 5, "{csv}");
    let run = run_json(&out_dir);
    let task = task_of(&run);
    assert!(
        task["urdf"]
            .as_str()
            .unwrap()
            .ends_with("robots/planar_2link.urdf"),
        "{task}"
    );
    // --backend replaced the file's (default) rapier; the file's via-points were used.
    assert_eq!(task["sim"]["backend"], "analytic", "{task}");
    assert_eq!(task["via_points"][0]["points"][1][1], 1.15, "{task}");
    assert!(out_dir.join("arm.svg").exists());
}

#[test]
fn reach_refuses_an_infeasible_task_before_training() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out_dir = dir.path().join("run");
    // The 3-link task's via-points on the 2-link arm (--urdf replaces the file's arm).
    let mut args = vec![
        "reach",
        "--task",
        "robots/planar_3link.task.toml",
        "--urdf",
        "robots/planar_2link.urdf",
        "--backend",
        "analytic",
        "--iterations",
        "1",
        "--out",
        out_dir.to_str().unwrap(),
    ];
    args.extend(SMALL);
    let out = versatile(&args);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("infeasible task: via-point set 0 (step 50), point 0 (-1, 2)"),
        "{err}"
    );
    assert!(err.contains("beyond the arm's reach of 1.4000 m"), "{err}");
    // The other four points are listed too.
    assert_eq!(
        err.matches("also infeasible: via-point set").count(),
        4,
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!out_dir.exists(), "nothing is written for a refused task");
}

#[test]
fn reach_names_a_bad_task_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("typo.task.toml");
    std::fs::write(&path, "[sim]\ngravity = [0, -9.81, 0]\n").unwrap();
    let out = versatile(&[
        "reach",
        "--task",
        path.to_str().unwrap(),
        "--iterations",
        "1",
    ]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("typo.task.toml") && err.contains("gravity"),
        "{err}"
    );
}

/// The 2-link arm cannot do the default task: the refusal points to the arm's own task file.
#[test]
fn an_arm_with_a_task_file_of_its_own_is_pointed_to_it() {
    let dir = tempfile::tempdir().expect("temp dir");
    let out = dir.path().join("r");
    let mut args = vec![
        "reach",
        "--backend",
        "analytic",
        "--urdf",
        "robots/planar_2link.urdf",
        "--out",
        out.to_str().expect("utf-8 path"),
    ];
    args.extend(SMALL);
    let result = versatile(&args);
    assert!(!result.status.success());
    let err = stderr(&result);
    assert!(
        err.contains("--task robots/planar_2link.task.toml")
            && err.contains("beyond the arm's reach"),
        "{err}"
    );
    assert!(!out.exists(), "nothing is written");
}

/// `--lanes` changes only the speed: one episode at a time and 7 to a batch give the same
/// metrics to the bit, a run resumes with another batch size, and 0 lanes is refused by name.
#[test]
fn lanes_change_no_result_and_zero_is_refused() {
    let dir = tempfile::tempdir().expect("tempdir");
    // A 3-iteration analytic run into DIR/name with `extra` arguments; its metrics.
    let run = |name: &str, extra: &[&str]| {
        let out_dir = dir.path().join(name);
        let out_path = out_dir.to_str().unwrap().to_string();
        let mut args = vec!["reach", "--backend", "analytic", "--iterations", "3"];
        args.extend(extra);
        args.extend(["--out", out_path.as_str()]);
        args.extend(SMALL);
        let out = versatile(&args);
        assert!(out.status.success(), "{}", stderr(&out));
        std::fs::read_to_string(out_dir.join("metrics.csv")).unwrap()
    };
    let one = run("one", &["--lanes", "1"]);
    assert_eq!(one, run("seven", &["--lanes", "7"]));
    // The same directory again with another batch size and --resume is the same experiment.
    assert_eq!(one, run("one", &["--lanes", "32", "--resume"]));
    let out = versatile(&["reach", "--backend", "analytic", "--lanes", "0", "--quiet"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("lanes") && err.contains("between 1 and 256"),
        "{err}"
    );
}
