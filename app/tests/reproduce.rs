//! `versatile reproduce` on tiny grids: resuming an interrupted grid gives the same files as an
//! uninterrupted run, and every figure of the thesis's §5 is written.

use std::path::{Path, PathBuf};
use std::process::Command;

use versatile_app::reproduce::{reproduce, GridTask, ReproduceConfig};

fn tiny(out: &Path, tasks: Vec<GridTask>) -> ReproduceConfig {
    ReproduceConfig {
        tasks,
        trials: 2,
        iterations: Some(3),
        samples: 50,
        out: out.to_path_buf(),
        urdf: Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .join("robots/planar_3link.urdf"),
        progress: false,
        command: "test".into(),
        ..ReproduceConfig::default()
    }
}

fn cell(out: &Path, name: &str) -> PathBuf {
    out.join("gaussian").join(name)
}

fn remove(path: &Path) {
    if path.is_dir() {
        std::fs::remove_dir_all(path).expect("remove dir");
    } else {
        std::fs::remove_file(path).expect("remove file");
    }
}

/// Leaves `dir` as a run killed during `missing` would: those trials' files gone (one of them
/// half-written as a `.tmp`), the configuration's final files not yet written.
fn interrupt(dir: &Path, missing: &[usize]) {
    for t in missing {
        for suffix in [".json", ".metrics.csv", ".options.csv"] {
            let p = dir.join("trials").join(format!("trial-{t:03}{suffix}"));
            if p.exists() {
                remove(&p);
            }
        }
    }
    std::fs::write(
        dir.join("trials")
            .join(format!("trial-{:03}.metrics.csv.tmp", missing[0])),
        "algo,opt",
    )
    .expect("write partial file");
    for f in [
        "metrics.csv",
        "options.csv",
        "policies.json",
        "summary.json",
    ] {
        remove(&dir.join(f));
    }
}

#[test]
fn an_interrupted_grid_resumes_to_the_same_results() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    reproduce(&tiny(&a, vec![GridTask::Gaussian])).expect("uninterrupted run");
    reproduce(&tiny(&b, vec![GridTask::Gaussian])).expect("first run");
    interrupt(&cell(&b, "lhireps-k10"), &[1]);
    interrupt(&cell(&b, "hireps-k5"), &[0, 1]);
    // A configuration that had not started at all.
    remove(&cell(&b, "lhireps-em-k20"));

    let mut config = tiny(&b, vec![GridTask::Gaussian]);
    config.resume = true;
    let report = reproduce(&config).expect("resumed run");
    assert_eq!(report.grids[0].resumed_trials, 9 * 2 - 1 - 2 - 2);
    for algo in ["hireps", "lhireps-em", "lhireps"] {
        for k in [5, 10, 20] {
            let name = format!("{algo}-k{k}");
            for file in [
                "metrics.csv",
                "options.csv",
                "summary.json",
                "policies.json",
            ] {
                let read = |out: &Path| {
                    std::fs::read(cell(out, &name).join(file))
                        .unwrap_or_else(|e| panic!("{name}/{file}: {e}"))
                };
                assert!(read(&a) == read(&b), "{name}/{file} differs after resume");
            }
        }
    }
    let summary = |out: &Path| std::fs::read(out.join("summary.json")).expect("summary");
    assert_eq!(summary(&a), summary(&b));
}

#[test]
fn resume_refuses_a_directory_of_another_configuration() {
    let tmp = tempfile::tempdir().expect("tempdir");
    reproduce(&tiny(tmp.path(), vec![GridTask::Gaussian])).expect("run");
    let mut config = tiny(tmp.path(), vec![GridTask::Gaussian]);
    config.resume = true;
    config.iterations = Some(4);
    let err = reproduce(&config).expect_err("a directory of other settings is refused");
    assert!(
        matches!(&err, versatile::Error::ResultsMismatch { setting, old, new, .. }
            if setting == "config.iterations" && old == "3" && new == "4"),
        "{err}"
    );
}

const FIGURES: [&str; 19] = [
    "fig-5.1",
    "fig-5.2",
    "fig-5.3",
    "fig-5.4",
    "fig-5.5",
    "fig-5.6",
    "fig-5.7",
    "fig-5.8",
    "fig-5.9",
    "fig-5.10",
    "fig-5.13a",
    "fig-5.13b",
    "fig-5.13c",
    "fig-5.13d",
    "fig-5.14",
    "fig-5.15",
    "fig-5.16",
    "fig-5.17",
    "fig-A.1",
];

#[test]
fn a_tiny_grid_writes_every_figure_and_the_report() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().join("results");
    let mut config = tiny(&out, vec![GridTask::Gaussian, GridTask::Reach]);
    config.publish = Some(tmp.path().to_path_buf());
    let report = reproduce(&config).expect("run");
    assert_eq!(report.summaries.len(), 18);
    for task in ["gaussian", "reach"] {
        for algo in ["hireps", "lhireps-em", "lhireps"] {
            let ks = if task == "gaussian" {
                [5, 10, 20]
            } else {
                [2, 5, 10]
            };
            for k in ks {
                let dir = out.join(task).join(format!("{algo}-k{k}"));
                for f in [
                    "run.json",
                    "metrics.csv",
                    "options.csv",
                    "summary.json",
                    "policies.json",
                ] {
                    assert!(dir.join(f).is_file(), "{}/{f} missing", dir.display());
                }
            }
        }
    }
    let summaries: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(summaries.as_array().map(Vec::len), Some(18));
    let reach = summaries
        .as_array()
        .into_iter()
        .flatten()
        .filter(|s| s["task"] == "reach");
    for s in reach {
        assert!(
            s["final"]["leave_one_out_diversity"]["mean"].is_number(),
            "{s}"
        );
    }
    let markdown = std::fs::read_to_string(tmp.path().join("REPRODUCTION.md")).expect("md");
    for name in FIGURES {
        let svg = std::fs::read_to_string(out.join("figures").join(format!("{name}.svg")))
            .unwrap_or_else(|e| panic!("{name}.svg: {e}"));
        assert!(
            svg.starts_with("<svg ") && svg.trim_end().ends_with("</svg>"),
            "{name}"
        );
        assert!(!svg.contains("NaN"), "{name} has NaN");
        assert!(tmp
            .path()
            .join(format!("docs/figures/{name}.svg"))
            .is_file());
        assert!(
            markdown.contains(&format!("](docs/figures/{name}.svg)")),
            "{name} not embedded"
        );
    }
    assert_eq!(report.figures.len(), FIGURES.len());
    assert!(markdown.contains("Reduced runs"));
    assert!(markdown.contains("| 5.14 |"));
}

#[test]
fn the_cli_runs_a_grid_and_rebuilds_the_report() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = tmp.path().to_str().expect("utf-8 path");
    let run = |args: &[&str]| {
        let o = Command::new(env!("CARGO_BIN_EXE_versatile"))
            .args(args)
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .output()
            .expect("run versatile");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let grid = [
        "reproduce",
        "gaussian",
        "--trials",
        "1",
        "--iterations",
        "2",
        "--samples",
        "20",
        "--quiet",
        "--out",
        out,
    ];
    run(&grid);
    let resumed = run(&[&grid[..], &["--resume"]].concat());
    assert!(resumed.contains("resumed: 9 trials"), "{resumed}");
    std::fs::remove_file(tmp.path().join("REPRODUCTION.md")).expect("remove");
    run(&["reproduce", "report", "--out", out]);
    let md = std::fs::read_to_string(tmp.path().join("REPRODUCTION.md")).expect("md");
    assert!(
        md.contains("versatile reproduce gaussian --trials 1"),
        "{md}"
    );
}

#[test]
fn compare_finds_a_run_identical_to_itself_and_rejects_unrelated_directories() {
    use versatile_app::compare::{compare, CompareOptions};
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let mut config = tiny(&a, vec![GridTask::Gaussian]);
    config.trials = 5;
    reproduce(&config).expect("first run");
    let mut other = tiny(&b, vec![GridTask::Gaussian]);
    other.trials = 5;
    other.seed = 99;
    reproduce(&other).expect("second run");

    let all = CompareOptions::default();
    let same = compare(&a, &a, &all).expect("self comparison");
    assert!(!same.rows.is_empty());
    assert!(same
        .rows
        .iter()
        .all(|r| r.welch_p == 1.0 && r.adjusted_p == 1.0));
    assert!(same.indistinguishable(0.05));

    let gaussian = CompareOptions {
        task: Some("gaussian".into()),
        ..CompareOptions::default()
    };
    let different_seeds = compare(&a, &b, &gaussian).expect("comparison");
    assert_eq!(different_seeds.rows.len(), same.rows.len());
    assert!(different_seeds
        .rows
        .iter()
        .all(|r| (0.0..=1.0).contains(&r.mann_whitney_p) && r.trials == (5, 5)));
    assert!(different_seeds.markdown().lines().count() == same.rows.len() + 2);

    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    assert!(compare(&a, &empty, &all).is_err());
    let reach = CompareOptions {
        task: Some("reach".into()),
        ..CompareOptions::default()
    };
    assert!(compare(&a, &b, &reach).is_err());
}
