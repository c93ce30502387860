//! `versatile reproduce report` (the `rebuild` of a results directory) refuses directories that
//! hold nothing to report, says why, and writes nothing into them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use versatile::Error;
use versatile_app::reproduce::{rebuild, reproduce, GridTask, ReproduceConfig};

mod support;
use support::versatile;

/// Every file under `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).expect("read dir").flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let bytes = std::fs::read(&path).expect("read file");
                files.insert(path, bytes);
            }
        }
    }
    files
}

fn tiny(out: &Path) -> ReproduceConfig {
    ReproduceConfig {
        tasks: vec![GridTask::Gaussian],
        trials: 2,
        iterations: Some(3),
        samples: 50,
        out: out.to_path_buf(),
        progress: false,
        command: "test".into(),
        ..ReproduceConfig::default()
    }
}

fn reason_of(e: &Error) -> String {
    match e {
        Error::InvalidParameter { name, reason, .. } => {
            assert_eq!(*name, "out", "{e}");
            reason.clone()
        }
        other => panic!("expected an invalid `out`, got {other}"),
    }
}

#[test]
fn report_refuses_a_single_runs_directory_and_leaves_it_untouched() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("run");
    let d = dir.to_str().expect("utf-8 path");
    let made = versatile(&[
        "gaussian",
        "--trials",
        "2",
        "--iterations",
        "3",
        "--samples",
        "50",
        "--quiet",
        "--out",
        d,
    ]);
    assert!(made.status.success(), "{made:?}");
    let before = snapshot(&dir);
    assert!(before.contains_key(&dir.join("summary.json")));

    let report = versatile(&["reproduce", "report", "--out", d]);
    let stderr = String::from_utf8_lossy(&report.stderr);
    assert!(!report.status.success(), "must fail: {stderr}");
    assert!(
        stderr.contains("single run's directory") && stderr.contains("run.json"),
        "{stderr}"
    );
    assert!(stderr.contains("gaussian/<algo>-k<K>/"), "{stderr}");
    assert!(snapshot(&dir) == before, "the run's directory was modified");
}

#[test]
fn report_on_a_missing_directory_says_it_does_not_exist_and_creates_nothing() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path().join("no-such-dir");
    let report = versatile(&["reproduce", "report", "--out", dir.to_str().expect("utf-8")]);
    let stderr = String::from_utf8_lossy(&report.stderr);
    assert!(!report.status.success(), "{stderr}");
    assert!(stderr.contains("does not exist"), "{stderr}");
    assert!(!stderr.contains("summary.json.tmp"), "{stderr}");
    assert!(!dir.exists());
    let publish = tmp.path().join("publish");
    let e = rebuild(&dir, Some(&publish)).expect_err("missing directory");
    assert!(reason_of(&e).contains("does not exist"), "{e}");
    assert!(!dir.exists() && !publish.exists());
}

#[test]
fn rebuild_never_replaces_a_report_when_no_configuration_is_left() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("results");
    reproduce(&tiny(&out)).expect("tiny grid");
    // Every configuration's final files gone (interrupted before any finished, or deleted):
    // the report of the earlier run must survive a rebuild.
    for entry in std::fs::read_dir(out.join("gaussian"))
        .expect("cells")
        .flatten()
    {
        std::fs::remove_file(entry.path().join("summary.json")).expect("remove summary");
    }
    let before = snapshot(&out);
    assert!(before.contains_key(&out.join("REPRODUCTION.md")));
    let e = rebuild(&out, Some(tmp.path())).expect_err("nothing to report");
    let reason = reason_of(&e);
    assert!(reason.contains("nothing written"), "{reason}");
    assert!(
        reason.contains("gaussian/hireps-k5 (2 finished trials)") && reason.contains("--resume"),
        "{reason}"
    );
    assert!(
        snapshot(&out) == before,
        "the results directory was modified"
    );
    assert!(!tmp.path().join("REPRODUCTION.md").exists());

    // A directory without any configuration says what it expected.
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let reason = reason_of(&rebuild(&empty, None).expect_err("empty"));
    assert!(
        reason.contains("no reproduce configurations") && reason.contains("<algo>-k<K>"),
        "{reason}"
    );
    assert!(snapshot(&empty).is_empty(), "wrote into an empty directory");
}

#[test]
fn rebuild_of_a_grid_whose_every_configuration_failed_names_the_failures() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("results");
    std::fs::create_dir_all(&out).expect("mkdir");
    let mut config = tiny(&out);
    config.trials = 1;
    reproduce(&config).expect("grid");
    // As after a grid in which every configuration failed: no configuration directory, and
    // the grid's record lists the failures.
    for entry in std::fs::read_dir(out.join("gaussian"))
        .expect("cells")
        .flatten()
    {
        std::fs::remove_dir_all(entry.path()).expect("remove cell");
    }
    let record = out.join("reproduce-gaussian.json");
    let mut json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&record).expect("record")).expect("json");
    json["failed"] = serde_json::json!([["gaussian/hireps-k5", "the dual did not converge"]]);
    std::fs::write(&record, serde_json::to_vec(&json).expect("json")).expect("write");
    let before = snapshot(&out);
    let reason = reason_of(&rebuild(&out, None).expect_err("nothing to report"));
    assert!(
        reason.contains("gaussian/hireps-k5: the dual did not converge"),
        "{reason}"
    );
    assert!(snapshot(&out) == before);
}

#[test]
fn the_report_shows_paths_relative_to_itself() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let root = tmp.path().join("repo");
    let out = root.join("results");
    let mut config = tiny(&out);
    config.trials = 1;
    config.publish = Some(root.clone());
    config.command = format!(
        "versatile reproduce gaussian --out {} --publish {} --urdf {}/robots/arm.urdf",
        out.display(),
        root.display(),
        root.display()
    );
    reproduce(&config).expect("tiny grid");
    let published = std::fs::read_to_string(root.join("REPRODUCTION.md")).expect("published");
    let local = std::fs::read_to_string(out.join("REPRODUCTION.md")).expect("local");
    let tmp_path = tmp.path().display().to_string();
    for md in [&published, &local] {
        assert!(
            !md.contains(&tmp_path),
            "absolute path in the report:\n{md}"
        );
    }
    assert!(
        published.contains("--out results --publish . --urdf robots/arm.urdf"),
        "{published}"
    );
    assert!(
        local.contains("--out . --publish .. --urdf ../robots/arm.urdf"),
        "{local}"
    );
    assert!(local.contains("1 trial × 3 iterations") && local.contains("(1 trial, 3 iterations"));
}

#[test]
fn the_report_flags_configurations_left_from_another_run() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (short, out) = (tmp.path().join("short"), tmp.path().join("results"));
    reproduce(&tiny(&short)).expect("3 iterations");
    let mut config = tiny(&out);
    config.iterations = Some(4);
    reproduce(&config).expect("4 iterations");
    // One configuration of the 4-iteration directory is a leftover of the 3-iteration run.
    let cell = Path::new("gaussian").join("hireps-k5");
    std::fs::remove_dir_all(out.join(&cell)).expect("remove");
    std::fs::rename(short.join(&cell), out.join(&cell)).expect("move");
    rebuild(&out, None).expect("rebuild");
    let md = std::fs::read_to_string(out.join("REPRODUCTION.md")).expect("report");
    assert!(
        md.contains("**Configurations from another run**: `gaussian/hireps-k5` (3 iterations)."),
        "{md}"
    );
}

#[test]
fn a_damaged_results_file_is_named_and_nothing_is_written() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("results");
    reproduce(&tiny(&out)).expect("tiny grid");
    let metrics = out.join("gaussian").join("hireps-k5").join("metrics.csv");
    let text = std::fs::read_to_string(&metrics).expect("metrics");
    std::fs::write(&metrics, &text[..text.len() / 2]).expect("truncate");
    let before = snapshot(&out);
    match rebuild(&out, None).expect_err("damaged metrics.csv") {
        Error::ResultsFile { path, reason } => {
            assert!(path.ends_with("hireps-k5/metrics.csv"), "{path}");
            assert!(reason.contains("--resume"), "{reason}");
        }
        other => panic!("expected a damaged results file, got {other}"),
    }
    assert!(snapshot(&out) == before);
}

#[test]
fn a_configuration_under_another_name_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("results");
    let mut config = tiny(&out);
    config.trials = 1;
    reproduce(&config).expect("tiny grid");
    // A backup copy would be a second, unlabelled hireps K=5 that the report silently ignored.
    let gaussian = out.join("gaussian");
    std::fs::create_dir_all(gaussian.join("hireps-k5-old")).expect("mkdir");
    for f in [
        "run.json",
        "summary.json",
        "metrics.csv",
        "options.csv",
        "policies.json",
    ] {
        std::fs::copy(
            gaussian.join("hireps-k5").join(f),
            gaussian.join("hireps-k5-old").join(f),
        )
        .expect("copy");
    }
    let before = snapshot(&out);
    match rebuild(&out, None).expect_err("misnamed configuration") {
        Error::ResultsFile { path, reason } => {
            assert!(path.contains("hireps-k5-old"), "{path}");
            assert!(
                reason.contains("gaussian/hireps-k5-old holds hireps with K = 5"),
                "{reason}"
            );
        }
        other => panic!("expected a misplaced results file, got {other}"),
    }
    assert!(snapshot(&out) == before);
}

/// A `run.json` whose Gaussian task settings cannot be read is an error naming them, not
/// figures silently drawn for the default task.
#[test]
fn an_unreadable_task_config_is_an_error_not_the_default_task() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("results");
    reproduce(&tiny(&out)).expect("tiny grid");
    let gaussian = out.join("gaussian");
    for cell in std::fs::read_dir(&gaussian).expect("gaussian cells") {
        let run = cell.expect("cell").path().join("run.json");
        if !run.exists() {
            continue;
        }
        let mut json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&run).expect("run.json")).expect("json");
        json["task_config"] = serde_json::json!({ "modes": "three" });
        std::fs::write(&run, json.to_string()).expect("write run.json");
    }
    match rebuild(&out, None).expect_err("unreadable task_config") {
        Error::Serialization { what, reason } => {
            assert_eq!(what, "gaussian task_config");
            assert!(reason.contains("modes"), "{reason}");
        }
        other => panic!("expected a serialisation error, got {other}"),
    }
}
