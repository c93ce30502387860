//! `versatile robot` as a demanding user drives it: every bad flag is named, the simulation CSV
//! streams, and no input makes it panic, hang or print `null`.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod support;
use support::versatile;

const ARM: &str = "robots/planar_3link.urdf";

/// Runs `robot ARM args`, expects failure, returns stderr.
fn fails(args: &[&str]) -> String {
    let mut all = vec!["robot", ARM];
    all.extend(args);
    let out = versatile(&all);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
    assert!(
        out.stdout.is_empty(),
        "{args:?}: nothing printed before the error"
    );
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
}

#[test]
fn fk_names_the_flag_and_the_expected_count() {
    let e = fails(&["--fk", "0,0"]);
    assert!(
        e.contains("`--fk`") && e.contains("expected 3") && e.contains("got 2"),
        "{e}"
    );
    for bad in ["nan,inf,0", "0,-inf,0", "0,0,NaN"] {
        let e = fails(&["--fk", bad]);
        assert!(e.contains("`--fk`") && e.contains("finite"), "{e}");
    }
}

#[test]
fn simulation_flags_are_checked_and_named() {
    for (args, flag) in [
        (&["--simulate", "1", "--q0", "0,0"][..], "--q0"),
        (&["--simulate", "1", "--q0", "nan,0,0"], "--q0"),
        (&["--simulate", "1", "--q0", "0,inf,0"], "--q0"),
        // Finite but absurd: rapier's f32 state overflowed ("state is not finite at t = 0").
        (&["--simulate", "1", "--q0", "1e300,0,0"], "--q0"),
        (
            &["--simulate", "1", "--q0", "0,0,0", "--gravity", "1e300,0,0"],
            "--gravity",
        ),
        (&["--simulate", "0", "--q0", "0,0,0"], "--simulate"),
        (&["--simulate", "-1", "--q0", "0,0,0"], "--simulate"),
        (&["--simulate", "nan", "--q0", "0,0,0"], "--simulate"),
        (&["--simulate", "inf", "--q0", "0,0,0"], "--simulate"),
        (&["--simulate", "1", "--q0", "0,0,0", "--dt", "0"], "--dt"),
        (
            &["--simulate", "1", "--q0", "0,0,0", "--dt", "-0.01"],
            "--dt",
        ),
        (&["--simulate", "1", "--q0", "0,0,0", "--dt", "inf"], "--dt"),
        (&["--simulate", "1", "--q0", "0,0,0", "--dt", "nan"], "--dt"),
        (
            &["--simulate", "1", "--q0", "0,0,0", "--gravity", "0,nan,0"],
            "--gravity",
        ),
        (
            &["--simulate", "1", "--q0", "0,0,0", "--gravity", "0,-9.81"],
            "--gravity",
        ),
        (&["--simulate", "1"], "--q0"),
        (&["--q0", "0,0,0"], "--q0"),
        (&["--gravity", "0,-9.81,0"], "--gravity"),
        (&["--dt", "0.001"], "--dt"),
        (&["--backend", "analytic"], "--backend"),
    ] {
        let e = fails(args);
        assert!(e.contains(&format!("`{flag}`")), "{args:?}: {e}");
    }
}

#[test]
fn too_many_steps_are_refused_at_once_with_the_limit() {
    let start = Instant::now();
    let e = fails(&["--simulate", "1e9", "--dt", "1e-9", "--q0", "0,0,0"]);
    assert!(start.elapsed() < Duration::from_secs(10), "refused at once");
    assert!(e.contains("10000000") && e.contains("`--simulate`"), "{e}");
}

/// The first rows arrive while the simulation runs (10 million analytic steps take seconds);
/// buffering everything printed nothing until the end.
#[test]
fn simulation_csv_streams_and_a_closed_pipe_ends_it_quietly() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_versatile"))
        .args([
            "robot",
            ARM,
            "--simulate",
            "5000",
            "--dt",
            "0.0005",
            "--q0",
            "1,0,0",
            "--backend",
            "analytic",
        ])
        .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "t,q1,q2,q3");
    assert!(lines.next().unwrap().unwrap().starts_with("0,1,0,0"));
    for _ in 0..1000 {
        lines.next().unwrap().unwrap();
    }
    let first_rows = start.elapsed();
    // Closing our end is what `| head` does: the command must stop without a panic.
    drop(lines);
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        assert!(
            Instant::now() < deadline,
            "did not stop after the pipe closed"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut stderr).unwrap();
    assert!(status.success(), "{status:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        first_rows < Duration::from_secs(5),
        "first rows after {first_rows:?}"
    );
}

#[test]
fn odd_files_get_errors_that_say_what_is_wrong() {
    let dir = tempfile::tempdir().unwrap();
    for (name, text, expected) in [
        ("empty.urdf", "", "empty file"),
        ("other.urdf", "<notrobot/>", "root element is <notrobot>"),
        ("bare.urdf", "<robot name=\"x\"/>", "has no <link> elements"),
        (
            "arm.urdf.xacro",
            "<robot name=\"a\" xmlns:xacro=\"http://www.ros.org/wiki/xacro\"><xacro:include filename=\"x\"/></robot>",
            "run xacro first",
        ),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        let out = versatile(&["robot", path.to_str().unwrap()]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1));
        assert!(stderr.contains(expected), "{name}: {stderr}");
    }
    // A directory is not a URDF.
    let out = versatile(&["robot", dir.path().to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read URDF"));
}

#[test]
fn ros_style_arms_describe_and_simulate() {
    for (file, q0) in [
        ("tests/data/ros_3link_continuous.urdf", "0.5,0,0"),
        ("tests/data/rrbot_like.urdf", "0.5,0"),
    ] {
        let out = versatile(&["robot", file]);
        assert!(out.status.success(), "{file}");
        let out = versatile(&[
            "robot",
            file,
            "--simulate",
            "0.1",
            "--q0",
            q0,
            "--gravity",
            "0,0,-9.81",
        ]);
        assert!(out.status.success(), "{file}");
        let csv = String::from_utf8_lossy(&out.stdout);
        assert_eq!(csv.lines().count(), 12, "{csv}");
        assert!(!csv.contains("NaN") && !csv.contains("inf"), "{csv}");
    }
}
