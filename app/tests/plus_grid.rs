//! `versatile reproduce plus` at tiny size: every configuration of the LHiREPS-plus grid is
//! written where the report finds it, and the report's section has the goal table and the
//! paired tests.

use std::path::Path;

mod support;
use support::{assert_resumes_but_refuses, report_with_section, stderr, versatile};

fn tiny_args(out: &Path) -> Vec<String> {
    [
        "reproduce",
        "plus",
        "--trials",
        "5",
        "--iterations",
        "3",
        "--samples",
        "50",
        "--backend",
        "analytic",
        "--quiet",
        "--out",
    ]
    .iter()
    .map(ToString::to_string)
    .chain([out.display().to_string()])
    .collect()
}

#[test]
fn the_plus_grid_runs_every_configuration_and_its_goals_are_in_the_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("grid");
    let args = tiny_args(&out);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let run = versatile(&args);
    assert!(run.status.success(), "{}", stderr(&run));
    for (task, k) in [("gaussian", 10), ("reach", 5), ("reach", 10)] {
        for algo in ["lhireps-plus", "lhireps-em", "lhireps"] {
            let cell = out.join("plus").join(task).join(format!("{algo}-k{k}"));
            for file in ["run.json", "metrics.csv", "summary.json", "policies.json"] {
                assert!(cell.join(file).is_file(), "{}", cell.join(file).display());
            }
        }
    }
    // The thesis grids' directories are not touched: their figures and claims stay the thesis's.
    assert!(!out.join("gaussian").exists() && !out.join("reach").exists());
    let record: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("reproduce-plus.json")).unwrap()).unwrap();
    assert_eq!(record["task"], "plus");
    assert_eq!(record["trials"], 5);
    assert_eq!(record["backend"], "analytic");

    let report = report_with_section(&out, "## Beyond the thesis: LHiREPS-plus");
    let goals = report
        .lines()
        .filter(|l| l.ends_with("| ✅ met |") || l.ends_with("| ❌ not met |"))
        .count();
    assert_eq!(goals, 6, "{report}");
    // 12 paired rows (3 configurations × 2 baselines × 2 metrics), each tested with 5 pairs.
    let paired: Vec<&str> = report
        .lines()
        .filter(|l| l.starts_with("| LHiREPS-plus, "))
        .collect();
    assert_eq!(paired.len(), 12, "{report}");
    assert!(
        paired.iter().all(|l| !l.contains("too few pairs")),
        "{report}"
    );

    // The same command with --resume loads every trial; with another seed it is refused
    // before anything runs (a configuration's directory never mixes settings).
    assert_resumes_but_refuses(&args, &["--seed", "2"], "another seed");
}

#[test]
fn the_plus_grid_is_not_sharded() {
    let refused = versatile(&[
        "reproduce",
        "plus",
        "--shard",
        "0/2",
        "--out",
        "/nonexistent/x",
    ]);
    assert!(!refused.status.success());
    assert!(stderr(&refused).contains("--shard"), "{}", stderr(&refused));
}
