//! `versatile eval` and `versatile adapt` end to end on a small reaching run (analytic
//! backend): the evaluation of a results directory is the library's evaluation of the trial's
//! policy, bit for bit; adapt's files and its guard; bad input as clear errors.

use std::path::{Path, PathBuf};

use versatile::experiment::{evaluate_options, run_trial, EvalConfig, NoObserver, RunConfig};
use versatile::learner::Algorithm;
use versatile::robot::{Backend, SimConfig};
use versatile::task::{ReachTask, ReachTaskConfig};

mod support;
use support::{stderr, stdout, versatile};

const ITERATIONS: usize = 6;
const SAMPLES: usize = 60;

/// `versatile reach` with 2 trials of 2 options into `dir/run`.
fn train(dir: &Path) -> PathBuf {
    let run = dir.join("run");
    let out = versatile(&[
        "reach",
        "--backend",
        "analytic",
        "--trials",
        "2",
        "--iterations",
        &ITERATIONS.to_string(),
        "--samples",
        &SAMPLES.to_string(),
        "--options",
        "2",
        "--seed",
        "3",
        "--quiet",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    run
}

fn read_json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

/// The evaluation of trial 1 of a results directory is the library's evaluation of the policy
/// `run_trial` trains for trial 1 with the same settings and seed: the CLI rebuilds the task
/// from run.json and takes the right trial's policy, and the numbers are the same bits.
#[test]
fn eval_of_a_results_directory_is_the_evaluation_of_the_trials_policy() {
    let dir = tempfile::tempdir().unwrap();
    let run = train(dir.path());
    let json = dir.path().join("eval.json");
    let out = versatile(&[
        "eval",
        "--policy",
        run.to_str().unwrap(),
        "--trial",
        "1",
        "--episodes",
        "12",
        "--seed",
        "4",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("best option:"), "{text}");
    assert!(text.contains("via_point_reward_50"), "{text}");
    let written = read_json(&json);
    assert!(
        dir.path().join("eval.svg").is_file(),
        "the figure goes beside the JSON"
    );

    let task = ReachTask::new(ReachTaskConfig {
        urdf: concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/planar_3link.urdf").into(),
        sim: SimConfig::default().with_backend(Backend::Analytic),
        ..ReachTaskConfig::default()
    })
    .unwrap();
    let config = RunConfig {
        algorithm: Algorithm::from_label("lhireps").unwrap(),
        options: 2,
        trials: 2,
        iterations: ITERATIONS,
        samples: SAMPLES,
        seed: 3,
        ..RunConfig::default()
    };
    let trial = run_trial(&task, &config, 1, &NoObserver).unwrap();
    let report = evaluate_options(
        &task,
        &trial.policy,
        &EvalConfig {
            episodes: 12,
            seed: 4,
        },
    )
    .unwrap();
    let expected = serde_json::to_value(&report).unwrap();
    assert_eq!(written["options"], expected["options"]);
    assert_eq!(written["best_option"], expected["best_option"]);
    assert_eq!(written["trial"], 1);
    // Every documented key of an option.
    for key in [
        "option",
        "live",
        "mean_reward",
        "std_reward",
        "success_rate",
        "terms",
        "sampled_mean_reward",
        "sampled_std_reward",
    ] {
        assert!(written["options"][0].get(key).is_some(), "{key}: {written}");
    }
    // Trial 0 is another policy.
    let out = versatile(&[
        "eval",
        "--policy",
        run.to_str().unwrap(),
        "--episodes",
        "12",
        "--seed",
        "4",
        "--json",
        json.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_ne!(read_json(&json)["options"], expected["options"]);
}

#[test]
fn eval_of_a_policy_file_on_a_damaged_arm_writes_the_figure_where_asked() {
    let dir = tempfile::tempdir().unwrap();
    let run = train(dir.path());
    let policies = read_json(&run.join("policies.json"));
    let file = dir.path().join("policy.json");
    std::fs::write(&file, policies[0].to_string()).unwrap();
    let svg = dir.path().join("figures/rollouts.svg");
    std::fs::create_dir_all(svg.parent().unwrap()).unwrap();
    let out = versatile(&[
        "eval",
        "--policy",
        file.to_str().unwrap(),
        "--urdf",
        "tests/data/locked_wrist_3link.urdf",
        "--backend",
        "analytic",
        "--episodes",
        "5",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stdout(&out).contains("locked_wrist_3link"),
        "{}",
        stdout(&out)
    );
    assert!(
        stderr(&out).contains("joint `joint3` is locked"),
        "{}",
        stderr(&out)
    );
    let figure = std::fs::read_to_string(&svg).unwrap();
    assert!(
        figure.starts_with("<svg") || figure.contains("<svg"),
        "{figure}"
    );
    assert!(figure.contains("option "), "{figure}");
}

#[test]
fn adapt_writes_its_report_and_refuses_a_directory_of_other_settings() {
    let dir = tempfile::tempdir().unwrap();
    let run = train(dir.path());
    let out_dir = dir.path().join("adapted");
    let adapt = |budget: &str| {
        versatile(&[
            "adapt",
            "--policy",
            run.to_str().unwrap(),
            "--urdf",
            "tests/data/locked_wrist_3link.urdf",
            "--budget",
            budget,
            "--finetune",
            "2",
            "--samples",
            "30",
            "--episodes",
            "6",
            "--out",
            out_dir.to_str().unwrap(),
        ])
    };
    let out = adapt("3");
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("episode   1: option"), "{text}");
    assert!(text.contains("selected option"), "{text}");
    let report = read_json(&out_dir.join("adapt.json"));
    for key in [
        "selected_option",
        "episodes_used",
        "reward_healthy",
        "reward_before",
        "reward_selected",
        "reward_finetuned",
        "curve",
        "success_before",
        "success_selected",
    ] {
        assert!(report.get(key).is_some(), "{key}: {report}");
    }
    assert!(report["episodes_used"].as_u64().unwrap() <= 3);
    assert!(report["reward_finetuned"].is_f64());
    let curve = report["curve"].as_array().unwrap();
    assert_eq!(
        curve.len() as u64,
        report["episodes_used"].as_u64().unwrap() + 2
    );
    let record = read_json(&out_dir.join("run.json"));
    assert_eq!(record["command"], "adapt");
    assert_eq!(record["seed"], 1);
    assert_eq!(record["crate_version"], env!("CARGO_PKG_VERSION"));
    assert_eq!(record["settings"]["adapt"]["budget"], 3);
    assert!(out_dir.join("healthy.json").is_file());
    assert!(out_dir.join("finetuned_policy.json").is_file());
    // The same command again rewrites the same report; other settings are refused and leave
    // the directory as it was.
    let before = std::fs::read(out_dir.join("adapt.json")).unwrap();
    let out = adapt("3");
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(std::fs::read(out_dir.join("adapt.json")).unwrap(), before);
    let out = adapt("4");
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("`settings.adapt.budget` was 3, now 4"),
        "{}",
        stderr(&out)
    );
    assert_eq!(std::fs::read(out_dir.join("adapt.json")).unwrap(), before);
    // The training run's own directory is no output directory.
    let out = versatile(&[
        "adapt",
        "--policy",
        run.to_str().unwrap(),
        "--urdf",
        "tests/data/locked_wrist_3link.urdf",
        "--budget",
        "2",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("holds results made with other settings"),
        "{}",
        stderr(&out)
    );
}

/// Bad input: a clear message naming what is wrong, a non-zero exit, no panic.
#[test]
fn bad_eval_and_adapt_input_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let run = train(dir.path());
    let run = run.to_str().unwrap();
    let not_a_policy = dir.path().join("summary.json");
    std::fs::copy(Path::new(run).join("summary.json"), &not_a_policy).unwrap();
    let out_dir = dir.path().join("out");
    let out = out_dir.to_str().unwrap();
    let damaged = "tests/data/locked_wrist_3link.urdf";
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["eval", "--policy", "no/such/dir"],
            "`--policy` = no/such/dir: does not exist",
        ),
        (
            vec!["eval", "--policy", dir.path().to_str().unwrap()],
            "holds no policies.json",
        ),
        (
            vec!["eval", "--policy", run, "--trial", "2"],
            "`--trial` = 2",
        ),
        (
            vec!["eval", "--policy", run, "--episodes", "0"],
            "`--episodes` = 0",
        ),
        (
            vec!["eval", "--policy", not_a_policy.to_str().unwrap()],
            "not a mixed-options policy",
        ),
        (
            vec![
                "eval",
                "--policy",
                run,
                "--urdf",
                "tests/data/rrbot_like.urdf",
            ],
            "2 joints × 5 DMP basis functions",
        ),
        (
            vec![
                "adapt", "--policy", run, "--urdf", damaged, "--budget", "0", "--out", out,
            ],
            "`--budget` = 0",
        ),
        (
            vec![
                "adapt",
                "--policy",
                "no/such/dir",
                "--urdf",
                damaged,
                "--budget",
                "3",
                "--out",
                out,
            ],
            "does not exist",
        ),
        (
            vec![
                "adapt", "--policy", run, "--trial", "7", "--urdf", damaged, "--budget", "3",
                "--out", out,
            ],
            "2 trials' policies",
        ),
        (
            vec![
                "adapt",
                "--policy",
                run,
                "--urdf",
                damaged,
                "--budget",
                "3",
                "--samples",
                "9",
                "--out",
                out,
            ],
            "only used with --finetune",
        ),
        (
            vec![
                "adapt",
                "--policy",
                run,
                "--urdf",
                damaged,
                "--budget",
                "3",
                "--fraction",
                "1.5",
                "--out",
                out,
            ],
            "`--fraction` = 1.5",
        ),
        (
            vec![
                "adapt",
                "--policy",
                run,
                "--urdf",
                damaged,
                "--budget",
                "3",
                "--finetune",
                "1",
                "--samples",
                "1",
                "--out",
                out,
            ],
            "`--samples` = 1",
        ),
        (
            vec![
                "adapt",
                "--policy",
                run,
                "--urdf",
                "no/such/arm.urdf",
                "--budget",
                "3",
                "--out",
                out,
            ],
            "no/such/arm.urdf",
        ),
    ];
    for (args, expected) in cases {
        let result = versatile(&args);
        let err = stderr(&result);
        assert!(!result.status.success(), "{args:?} should fail");
        assert!(err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{args:?}: {err}");
    }
    assert!(!out_dir.exists(), "no refused command wrote anything");
}
