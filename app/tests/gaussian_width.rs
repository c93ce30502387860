//! The Gaussian Task's initial options on the command line (`--init-std`, `--init-mean-low`,
//! `--init-mean-high`) and the initial-width grid (`reproduce gaussian-width`).

use std::path::Path;
use std::process::Output;

mod support;
use support::{assert_resumes_but_refuses, report_with_section, stderr, versatile};

fn run_json(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("run.json")).unwrap()).unwrap()
}

fn gaussian(out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "gaussian",
        "--algo",
        "lhireps-em",
        "--trials",
        "1",
        "--iterations",
        "2",
        "--samples",
        "60",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    versatile(&args)
}

#[test]
fn the_initial_options_are_recorded_and_resume_refuses_another_width() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let first = gaussian(&out, &[]);
    assert!(first.status.success(), "{}", stderr(&first));
    let task = &run_json(&out)["task_config"];
    assert_eq!(task["initial_std"], 0.5);
    assert_eq!(task["initial_mean_range"], serde_json::json!([-10.0, 10.0]));

    let other = gaussian(&out, &["--init-std", "1.5", "--resume"]);
    assert!(!other.status.success(), "resumed with another width");
    let same = gaussian(&out, &["--init-std", "0.5", "--resume"]);
    assert!(same.status.success(), "{}", stderr(&same));

    let wide = dir.path().join("wide");
    let run = gaussian(
        &wide,
        &[
            "--init-std",
            "2.5",
            "--init-mean-low",
            "-3",
            "--init-mean-high",
            "4",
        ],
    );
    assert!(run.status.success(), "{}", stderr(&run));
    let task = &run_json(&wide)["task_config"];
    assert_eq!(task["initial_std"], 2.5);
    assert_eq!(task["initial_mean_range"], serde_json::json!([-3.0, 4.0]));
}

#[test]
fn bad_initial_options_are_refused_naming_the_flag_and_writing_nothing() {
    let dir = tempfile::tempdir().unwrap();
    for (extra, flag) in [
        (&["--init-std", "0"][..], "--init-std"),
        (&["--init-std", "-1"][..], "--init-std"),
        (&["--init-std", "nan"][..], "--init-std"),
        (&["--init-std", "1e-200"][..], "--init-std"),
        (&["--init-mean-low", "10"][..], "--init-mean-low"),
        (&["--init-mean-high", "-11"][..], "--init-mean-high"),
        (&["--init-mean-low", "-inf"][..], "--init-mean-low"),
    ] {
        let out = dir.path().join("bad");
        let run = gaussian(&out, extra);
        assert!(!run.status.success(), "{extra:?} accepted");
        let err = stderr(&run);
        assert!(err.contains(flag), "{extra:?}: {err}");
        assert!(!out.exists(), "{extra:?} wrote {}", out.display());
    }
    let reach = versatile(&[
        "reproduce",
        "reach",
        "--init-std",
        "1",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(stderr(&reach).contains("--init-std"), "{}", stderr(&reach));
    let width = versatile(&[
        "reproduce",
        "gaussian-width",
        "--init-std",
        "1",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(stderr(&width).contains("--init-std"), "{}", stderr(&width));
}

#[test]
fn the_width_grid_runs_every_width_and_its_table_is_in_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grid");
    let args = [
        "reproduce",
        "gaussian-width",
        "--trials",
        "2",
        "--iterations",
        "3",
        "--samples",
        "60",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ];
    let run = versatile(&args);
    assert!(run.status.success(), "{}", stderr(&run));
    for width in ["w0.5", "w1", "w1.5", "w2.5"] {
        for algo in ["hireps", "lhireps-em", "lhireps"] {
            let cell = out
                .join("gaussian-width")
                .join(width)
                .join(format!("{algo}-k10"));
            assert!(cell.join("summary.json").is_file(), "{}", cell.display());
            let expected: f64 = width[1..].parse().unwrap();
            assert_eq!(run_json(&cell)["task_config"]["initial_std"], expected);
        }
    }
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("reproduce-gaussian-width.json")).unwrap())
            .unwrap();
    assert_eq!(record["task"], "gaussian-width");
    assert_eq!(record["trials"], 2);
    let report = report_with_section(&out, "## The Gaussian Task's initial option width");
    // 12 rows: 4 widths × 3 learners.
    let rows = report
        .lines()
        .filter(|l| {
            l.starts_with("| 0.5 |")
                || l.starts_with("| 1 |")
                || l.starts_with("| 1.5 |")
                || l.starts_with("| 2.5 |")
        })
        .count();
    assert_eq!(rows, 12, "{report}");

    // The same command again with --resume loads every trial; with another mean range it is
    // refused before anything runs.
    assert_resumes_but_refuses(&args, &["--init-mean-low", "-5"], "another mean range");
}
