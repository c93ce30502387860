//! Results are never lost or mislabelled: a results directory refuses other settings and stays
//! byte for byte as it was; a failed update keeps the old policy and says so; the command line
//! names the flag that is wrong.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Output as ProcessOutput;

use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::Algorithm;
use versatile::task::{GaussianTask, GaussianTaskConfig};
use versatile::Error;

mod support;
use support::{stderr, versatile};

/// The command failed and its error says `needle`.
fn assert_refused(out: &ProcessOutput, needle: &str) {
    assert!(!out.status.success(), "accepted: {}", stderr(out));
    assert!(stderr(out).contains(needle), "{needle}: {}", stderr(out));
}

/// Every file below `dir` with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut files = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for entry in std::fs::read_dir(&d).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                let name = path.strip_prefix(dir).unwrap().display().to_string();
                files.insert(name, std::fs::read(&path).unwrap());
            }
        }
    }
    files
}

fn small_config() -> RunConfig {
    RunConfig {
        algorithm: Algorithm::from_label("lhireps-em").unwrap(),
        options: 3,
        trials: 2,
        iterations: 3,
        samples: 60,
        ..RunConfig::default()
    }
}

fn run(dir: &Path, config: &RunConfig, resume: bool) -> versatile::Result<usize> {
    let task_config = GaussianTaskConfig::default();
    let task = GaussianTask::new(task_config.clone())?;
    let output = Output {
        dir: Some(dir.to_path_buf()),
        resume,
        ..Output::default()
    };
    let json = serde_json::to_value(&task_config).unwrap();
    run_experiment(&task, &json, config, &output, &NoObserver).map(|r| r.resumed_trials)
}

#[test]
fn a_directory_of_other_settings_is_refused_with_or_without_resume_and_left_untouched() {
    let dir = tempfile::tempdir().unwrap();
    let config = small_config();
    run(dir.path(), &config, false).unwrap();
    let before = snapshot(dir.path());
    let changes: [(&str, RunConfig); 4] = [
        (
            "config.iterations",
            RunConfig {
                iterations: 4,
                ..config.clone()
            },
        ),
        (
            "config.algorithm.algo",
            RunConfig {
                algorithm: Algorithm::from_label("hireps").unwrap(),
                ..config.clone()
            },
        ),
        (
            "config.seed",
            RunConfig {
                seed: 7,
                ..config.clone()
            },
        ),
        (
            "config.samples",
            RunConfig {
                samples: 61,
                ..config.clone()
            },
        ),
    ];
    for (setting, changed) in &changes {
        for resume in [true, false] {
            let err = run(dir.path(), changed, resume).unwrap_err();
            assert!(
                matches!(&err, Error::ResultsMismatch { setting: s, .. } if s == setting),
                "{setting}, resume {resume}: {err}"
            );
            assert_eq!(
                snapshot(dir.path()),
                before,
                "{setting}: the directory changed"
            );
        }
    }
}

#[test]
fn resume_with_more_trials_reuses_the_finished_ones() {
    let dir = tempfile::tempdir().unwrap();
    let config = small_config();
    run(dir.path(), &config, false).unwrap();
    let more = RunConfig {
        trials: 3,
        ..config.clone()
    };
    assert_eq!(run(dir.path(), &more, true).unwrap(), 2);
    let fresh = tempfile::tempdir().unwrap();
    run(fresh.path(), &more, false).unwrap();
    for file in [
        "metrics.csv",
        "options.csv",
        "policies.json",
        "summary.json",
    ] {
        assert_eq!(
            std::fs::read(dir.path().join(file)).unwrap(),
            std::fs::read(fresh.path().join(file)).unwrap(),
            "{file}"
        );
    }
}

#[test]
fn the_cli_refuses_another_task_in_a_gaussian_directory() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let common = ["--trials", "2", "--iterations", "2", "--samples", "40"];
    let first = versatile(&[&["gaussian", "--quiet", "--out", out][..], &common[..]].concat());
    assert!(first.status.success(), "{}", stderr(&first));
    let before = snapshot(dir.path());
    let reach = versatile(
        &[
            &[
                "reach",
                "--quiet",
                "--backend",
                "analytic",
                "--resume",
                "--out",
                out,
            ][..],
            &common[..],
        ]
        .concat(),
    );
    assert_refused(&reach, "`task` was \"gaussian\", now \"reach\"");
    let seed = versatile(
        &[
            &[
                "gaussian", "--quiet", "--resume", "--seed", "2", "--out", out,
            ][..],
            &common[..],
        ]
        .concat(),
    );
    assert_refused(&seed, "`config.seed` was 1, now 2");
    assert_eq!(snapshot(dir.path()), before);
}

#[test]
fn a_refused_reproduce_resume_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    let grid = [
        "reproduce",
        "gaussian",
        "--trials",
        "1",
        "--iterations",
        "2",
        "--samples",
        "40",
        "--quiet",
        "--out",
        out,
    ];
    let first = versatile(&grid);
    assert!(first.status.success(), "{}", stderr(&first));
    assert!(
        !stderr(&first).contains("interrupted"),
        "a finished run does not talk of interruptions: {}",
        stderr(&first)
    );
    let before = snapshot(dir.path());
    assert!(before.contains_key("REPRODUCTION.md"));
    let refused = versatile(&[&grid[..], &["--resume", "--seed", "3"][..]].concat());
    assert_refused(&refused, "`config.seed` was 1, now 3");
    assert_eq!(snapshot(dir.path()), before);
}

#[test]
fn a_failed_update_keeps_the_policy_and_records_why_unless_strict() {
    let dir = tempfile::tempdir().unwrap();
    // A bound this small leaves the option duals no room: they do not converge.
    let config = RunConfig {
        algorithm: Algorithm::from_label("lhireps-em")
            .unwrap()
            .with_epsilon(1e-300),
        trials: 1,
        ..small_config()
    };
    run(dir.path(), &config, false).unwrap();
    let warnings = std::fs::read_to_string(dir.path().join("warnings.csv")).unwrap();
    let lines: Vec<&str> = warnings.lines().collect();
    assert_eq!(lines[0], "trial,iteration,message");
    assert!(lines.len() > 1, "{warnings}");
    assert!(
        lines[1..]
            .iter()
            .all(|l| l.contains("update failed, policy kept")),
        "{warnings}"
    );
    // Each row counts its iteration's warning.
    let metrics = versatile::experiment::read_metrics_csv(&dir.path().join("metrics.csv")).unwrap();
    assert!(metrics.iter().all(|r| r.warnings == 1), "{metrics:?}");
    // Every kept step leaves the policy as the task's initial one.
    let policies: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("policies.json")).unwrap()).unwrap();
    let task = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(config.seed);
    rng.set_stream(0);
    let initial = versatile::task::Task::initial_policy(&task, config.options, &mut rng).unwrap();
    assert_eq!(policies[0], serde_json::to_value(&initial).unwrap());

    let strict = RunConfig {
        strict: true,
        ..config
    };
    let other = tempfile::tempdir().unwrap();
    let err = run(other.path(), &strict, false).unwrap_err();
    assert!(matches!(err, Error::DualFailed { .. }), "{err}");
}

#[test]
fn the_cli_names_the_flag_and_bounds_the_work() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x");
    let out = out.to_str().unwrap();
    // (arguments after `gaussian`, what the error must say)
    let refused: [(&[&str], &[&str]); 8] = [
        (&["--epsilon", "0"], &["`--epsilon`"]),
        (&["--epsilon", "nan"], &["`--epsilon`"]),
        (&["--epsilon", "inf"], &["`--epsilon`"]),
        (&["--epsilon", "-1"], &["`--epsilon`"]),
        (
            &["--epsilon", "5", "--samples", "100"],
            &["`--epsilon` = 5", "log N"],
        ),
        (
            &["--algo", "hireps", "--option-epsilon", "0.2"],
            &["`--option-epsilon`"],
        ),
        // Refused at once, with the limit in the message.
        (
            &["--options", "100000", "--samples", "10"],
            &["`--options` = 100000", "at most 1000"],
        ),
        (
            &["--options", "20", "--samples", "10"],
            &["`--options` = 20"],
        ),
    ];
    for (args, expected) in refused {
        let r = versatile(&[&["gaussian", "--out", out][..], args].concat());
        for e in expected {
            assert_refused(&r, e);
        }
    }
    assert!(
        !Path::new(out).exists(),
        "nothing is written for a refused run"
    );
    // REPS defaults to one option; learner names are case-insensitive.
    let r = versatile(&[
        "gaussian",
        "--algo",
        "REPS",
        "--trials",
        "1",
        "--iterations",
        "2",
        "--samples",
        "40",
        "--quiet",
        "--out",
        out,
    ]);
    assert!(r.status.success(), "{}", stderr(&r));
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(Path::new(out).join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["options"], 1);
    assert_eq!(summary["algo"], "reps");
    let r = versatile(&["gaussian", "--algo", "cma", "--out", out]);
    assert!(
        stderr(&r).contains("reps, hireps, lhireps-em, lhireps"),
        "{}",
        stderr(&r)
    );
}

#[test]
fn help_shows_each_commands_own_defaults() {
    let gaussian = String::from_utf8(versatile(&["gaussian", "--help"]).stdout).unwrap();
    assert!(
        gaussian.contains("default: 70") && gaussian.contains("results/gaussian"),
        "{gaussian}"
    );
    assert!(
        !gaussian.contains("100") && !gaussian.contains("results/reach"),
        "{gaussian}"
    );
    let reach = String::from_utf8(versatile(&["reach", "--help"]).stdout).unwrap();
    assert!(
        reach.contains("default: 100") && reach.contains("results/reach"),
        "{reach}"
    );
}

#[test]
fn reproduce_refuses_invalid_settings_before_it_writes_anything() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grid");
    let out = out.to_str().unwrap();
    for (flags, wrong) in [
        (&["--iterations", "0"][..], "`iterations` = 0"),
        (
            &["--iterations", "2", "--samples", "1"][..],
            "`samples` = 1",
        ),
        (
            &["--iterations", "2", "--urdf", "no/such.urdf"][..],
            "no/such.urdf",
        ),
    ] {
        let args = [
            &["reproduce", "all", "--trials", "1", "--quiet", "--out", out][..],
            flags,
        ]
        .concat();
        let r = versatile(&args);
        assert!(!r.status.success());
        assert!(stderr(&r).contains(wrong), "{flags:?}: {}", stderr(&r));
        assert!(!Path::new(out).exists(), "{flags:?}: {out} was created");
    }
}

#[test]
fn an_output_path_that_is_a_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("results");
    std::fs::write(&file, "mine").unwrap();
    let err = run(&file, &small_config(), false).unwrap_err();
    assert!(
        err.to_string().contains("is a file, not a directory"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
}

#[test]
fn resume_runs_again_a_trial_whose_files_were_cut_short_and_removes_stale_temp_files() {
    let dir = tempfile::tempdir().unwrap();
    let config = RunConfig {
        trials: 3,
        ..small_config()
    };
    run(dir.path(), &config, false).unwrap();
    let whole = snapshot(dir.path());
    let trials = dir.path().join("trials");
    let cut = |name: &str, keep: usize| {
        let path = trials.join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        let kept: Vec<&str> = text.lines().take(keep).collect();
        std::fs::write(&path, kept.join("\n") + "\n").unwrap();
    };
    cut("trial-001.metrics.csv", 2); // header + 1 of 3 iterations
    cut("trial-002.options.csv", 1); // header only
    std::fs::remove_file(dir.path().join("metrics.csv")).unwrap();
    std::fs::write(trials.join("trial-000.json.tmp"), "").unwrap();
    std::fs::write(dir.path().join("summary.json.tmp"), "{").unwrap();
    assert_eq!(
        run(dir.path(), &config, true).unwrap(),
        1,
        "only trial 0 was whole"
    );
    assert_eq!(snapshot(dir.path()), whole);
}

#[test]
fn a_grid_whose_record_cannot_be_written_still_names_the_failed_configurations() {
    use versatile_app::reproduce::{reproduce, GridTask, ReproduceConfig};
    let dir = tempfile::tempdir().unwrap();
    // A configuration that cannot create its trials/ folder, and a record path that is a folder.
    let cell = dir.path().join("gaussian/hireps-k5");
    std::fs::create_dir_all(&cell).unwrap();
    std::fs::write(cell.join("trials"), "not a folder").unwrap();
    std::fs::create_dir_all(dir.path().join("reproduce-gaussian.json/x")).unwrap();
    let config = ReproduceConfig {
        tasks: vec![GridTask::Gaussian],
        trials: 1,
        iterations: Some(2),
        samples: 40,
        out: dir.path().to_path_buf(),
        progress: false,
        ..ReproduceConfig::default()
    };
    let err = reproduce(&config).unwrap_err();
    match &err {
        Error::GridIncomplete { task, failed, .. } => {
            assert_eq!(*task, "gaussian");
            assert_eq!(failed.len(), 1, "{err}");
            assert!(failed[0].0.contains("hireps-k5"), "{err}");
        }
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("reproduce-gaussian.json"), "{err}");
}
