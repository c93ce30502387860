//! The `versatile` binary end to end: `robot` (describe, FK, simulate, bad input) and a tiny
//! `gaussian` run.

use std::process::Command;

mod support;
use support::{stderr, stdout, versatile};

#[test]
fn robot_describes_the_3_link_arm() {
    let out = versatile(&["robot", "robots/planar_3link.urdf"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("robot name is: planar_3link"), "{text}");
    assert!(text.contains("3 DoF"), "{text}");
    for joint in ["joint1", "joint2", "joint3"] {
        assert!(text.contains(joint), "{text}");
    }
}

#[test]
fn robot_fk_at_zero_puts_the_tip_at_x_3() {
    let out = versatile(&["robot", "robots/planar_3link.urdf", "--fk", "0,0,0"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let json: serde_json::Value = serde_json::from_str(&stdout(&out)).expect("FK is JSON");
    let tip = json["tip"].as_str().expect("tip name");
    let frames = json["frames"].as_array().expect("frames");
    let frame = frames
        .iter()
        .find(|f| f["name"] == tip)
        .expect("the tip frame is listed");
    let (x, y) = (frame["x"].as_f64().unwrap(), frame["y"].as_f64().unwrap());
    assert!((x - 3.0).abs() < 1e-9 && y.abs() < 1e-9, "tip ({x}, {y})");
}

#[test]
fn robot_fk_accepts_negative_angles() {
    let out = versatile(&[
        "robot",
        "robots/planar_3link.urdf",
        "--fk",
        "-1.5,0.5,-0.25",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn robot_simulate_prints_csv() {
    for backend in ["rapier", "analytic"] {
        let out = versatile(&[
            "robot",
            "robots/planar_3link.urdf",
            "--simulate",
            "0.1",
            "--q0",
            "0,0,0",
            "--gravity",
            "0,-9.81,0",
            "--backend",
            backend,
        ]);
        assert!(out.status.success(), "{backend}: {}", stderr(&out));
        let text = stdout(&out);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], "t,q1,q2,q3");
        assert_eq!(lines.len(), 1 + 11, "{text}"); // t = 0, 0.01, …, 0.1
        let last: Vec<f64> = lines[11].split(',').map(|v| v.parse().unwrap()).collect();
        assert!((last[0] - 0.1).abs() < 1e-9);
        // Gravity along −y pulls the horizontal arm down: q1 decreases.
        assert!(last[1] < -1e-3, "{backend}: {last:?}");
    }
}

#[test]
fn robot_rejects_a_missing_urdf_with_its_path() {
    let out = versatile(&["robot", "no/such/arm.urdf"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("no/such/arm.urdf"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn robot_rejects_bad_arguments_without_panicking() {
    for args in [
        &["robot", "robots/planar_3link.urdf", "--fk", "0,0"][..],
        &["robot", "robots/planar_3link.urdf", "--fk", "a,b,c"],
        &["robot", "robots/planar_3link.urdf", "--simulate", "1"],
        &[
            "robot",
            "robots/planar_3link.urdf",
            "--simulate",
            "0.1",
            "--q0",
            "0,0,0",
            "--dt",
            "0",
        ],
        &[
            "robot",
            "robots/planar_3link.urdf",
            "--simulate",
            "0.1",
            "--q0",
            "0,0,0",
            "--gravity",
            "1,2",
        ],
        &[
            "robot",
            "robots/planar_3link.urdf",
            "--simulate",
            "0.1",
            "--q0",
            "0,0,0",
            "--backend",
            "mujoco",
        ],
        &["reach", "--urdf", "no/such/arm.urdf"],
        &["gaussian", "--algo", "ppo"],
    ] {
        let out = versatile(args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = stderr(&out);
        assert!(err.contains("error"), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
}

#[test]
fn tiny_gaussian_run_writes_the_documented_files() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("run");
    let out = versatile(&[
        "gaussian",
        "--trials",
        "2",
        "--iterations",
        "3",
        "--quiet",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    for file in [
        "run.json",
        "metrics.csv",
        "options.csv",
        "policies.json",
        "summary.json",
    ] {
        assert!(out_dir.join(file).is_file(), "{file} missing");
    }
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out_dir.join("summary.json")).unwrap()).unwrap();
    for key in ["task", "algo", "options", "trials", "iterations", "final"] {
        assert!(
            summary.get(key).is_some(),
            "summary.json lacks `{key}`: {summary}"
        );
    }
    assert_eq!(summary["task"], "gaussian");
    assert_eq!(summary["trials"], 2);
    assert_eq!(summary["iterations"], 3);
    for metric in ["diversity", "best_option_reward", "active_options"] {
        let stat = &summary["final"][metric];
        assert!(
            stat.get("mean").is_some() && stat.get("std").is_some(),
            "{metric}: {summary}"
        );
    }
    let csv = std::fs::read_to_string(out_dir.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * 3, "{csv}");
    assert!(
        csv.starts_with("algo,options,trial,iteration,best_option_reward,"),
        "{csv}"
    );
}

/// A locked joint is reported, and `reach` refuses to train on it (it is infeasible); the
/// nothing-written check: no results directory appears.
#[test]
fn reach_refuses_to_train_with_a_locked_joint() {
    let dir = tempfile::tempdir().expect("tempdir");
    let run = dir.path().join("run");
    let out = versatile(&[
        "reach",
        "--urdf",
        "tests/data/locked_wrist_3link.urdf",
        "--backend",
        "analytic",
        "--trials",
        "1",
        "--iterations",
        "1",
        "--samples",
        "20",
        "--options",
        "2",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("warning: joint `joint3` is locked"), "{err}");
    assert!(
        err.contains("infeasible task: joint `joint3` is locked at 0 rad"),
        "{err}"
    );
    assert!(!run.exists());
}

/// A relative URDF path is taken from the working directory: run from elsewhere, the default
/// arm is not found (the binary does not fall back to the source tree it was built from), and the
/// error names the path and the directory; an absolute path works from anywhere.
#[test]
fn reach_finds_robots_from_the_working_directory_not_the_build_tree() {
    let elsewhere = tempfile::tempdir().expect("tempdir");
    let run = |extra: &[&str]| {
        let out_dir = elsewhere.path().join("out");
        Command::new(env!("CARGO_BIN_EXE_versatile"))
            .args([
                "reach",
                "--trials",
                "1",
                "--iterations",
                "1",
                "--samples",
                "20",
            ])
            .args([
                "--options",
                "2",
                "--backend",
                "analytic",
                "--quiet",
                "--out",
            ])
            .arg(&out_dir)
            .args(extra)
            .current_dir(elsewhere.path())
            .output()
            .expect("run versatile")
    };
    let out = run(&[]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("robots/planar_3link.urdf"), "{err}");
    assert!(err.contains("relative to the working directory"), "{err}");
    let arm = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/planar_3link.urdf");
    let out = run(&["--urdf", arm]);
    assert!(out.status.success(), "{}", stderr(&out));
}
