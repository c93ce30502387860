//! `reproduce --shard I/N` and `reproduce report --from DIR...`: a grid run in three shards and
//! merged is the unsharded run, file for file; shards of different runs, a missing shard or a
//! missing trial are refused before anything is written.

use std::path::{Path, PathBuf};
use std::process::Command;

use versatile_app::grid::Shard;
use versatile_app::merge::merge;
use versatile_app::reproduce::{reproduce, GridTask, ReproduceConfig};

fn tiny(out: &Path, shard: Option<Shard>) -> ReproduceConfig {
    ReproduceConfig {
        tasks: vec![GridTask::Gaussian],
        trials: 4,
        iterations: Some(3),
        samples: 40,
        out: out.to_path_buf(),
        progress: false,
        command: "test".into(),
        shard,
        ..ReproduceConfig::default()
    }
}

fn shards(root: &Path, n: usize, seed_of: impl Fn(usize) -> u64) -> Vec<PathBuf> {
    (0..n)
        .map(|i| {
            let dir = root.join(format!("shard-{i}"));
            let config = ReproduceConfig {
                seed: seed_of(i),
                ..tiny(&dir, Some(Shard::new(i, n).unwrap()))
            };
            reproduce(&config).expect("shard");
            dir
        })
        .collect()
}

/// Every file below `dir`, by relative path.
fn files(dir: &Path) -> std::collections::BTreeMap<PathBuf, Vec<u8>> {
    let mut out = std::collections::BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).expect("read dir").flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn three_shards_merged_are_the_unsharded_run_file_for_file() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    reproduce(&tiny(&whole, None)).expect("unsharded");
    let parts = shards(tmp.path(), 3, |_| 1);
    // A shard holds trial files only: no configuration is summarised yet.
    for part in &parts {
        let f = files(part);
        assert!(f
            .keys()
            .any(|p| p.to_string_lossy().contains("trials/trial-")));
        assert!(
            !f.keys().any(|p| p.ends_with("metrics.csv")),
            "{:?}",
            f.keys()
        );
    }
    let merged = tmp.path().join("merged");
    merge(&parts, &merged, None, "merge").expect("merge");
    let (a, b) = (files(&whole), files(&merged));
    let mut compared = 0;
    for (path, bytes) in &a {
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        // The grid record and the report hold the command and the wall time; figures are drawn
        // from the files compared here.
        if name.starts_with("reproduce-") || name == "REPRODUCTION.md" {
            continue;
        }
        assert_eq!(
            Some(bytes),
            b.get(path),
            "{} differs after sharding",
            path.display()
        );
        compared += 1;
    }
    assert_eq!(a.len(), b.len(), "same files");
    // 9 configurations × (run.json, metrics, options, warnings, policies, summary, 4 × 3 trial
    // files) + summary.json + figures.
    assert!(compared > 9 * 18, "compared {compared} files");
    for name in ["metrics.csv", "summary.json"] {
        let p = Path::new("gaussian/hireps-k5").join(name);
        assert!(a.contains_key(&p), "{}", p.display());
    }
}

#[test]
fn shards_of_different_runs_a_missing_shard_or_trial_are_refused_and_nothing_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let parts = shards(tmp.path(), 3, |i| if i == 2 { 7 } else { 1 });
    let merged = tmp.path().join("merged");
    let e = merge(&parts, &merged, None, "merge")
        .unwrap_err()
        .to_string();
    assert!(e.contains("seed"), "{e}");
    assert!(!merged.exists());

    let e = merge(&parts[..2], &merged, None, "merge")
        .unwrap_err()
        .to_string();
    assert!(e.contains("shards [0, 1] of 3"), "{e}");
    assert!(!merged.exists());

    let good = shards(&tmp.path().join("good"), 3, |_| 1);
    let lost = good[1].join("gaussian/lhireps-k10/trials/trial-000.json");
    let trial_owner = good
        .iter()
        .find(|g| {
            g.join("gaussian/lhireps-k10/trials/trial-000.json")
                .exists()
        })
        .expect("some shard ran trial 0");
    let lost = if lost.exists() {
        lost
    } else {
        trial_owner.join("gaussian/lhireps-k10/trials/trial-000.json")
    };
    std::fs::remove_file(&lost).unwrap();
    let e = merge(&good, &merged, None, "merge")
        .unwrap_err()
        .to_string();
    assert!(e.contains("gaussian/lhireps-k10"), "{e}");
    assert!(e.contains("[0]"), "{e}");
    assert!(!merged.exists());

    let e = merge(&good, &good[0], None, "merge")
        .unwrap_err()
        .to_string();
    assert!(e.contains("--out"), "{e}");
}

#[test]
fn the_command_line_runs_a_shard_and_merges() {
    let tmp = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_versatile"))
            .args(args)
            .current_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
            .output()
            .expect("run versatile")
    };
    let dirs: Vec<String> = (0..2)
        .map(|i| tmp.path().join(format!("s{i}")).display().to_string())
        .collect();
    for (i, dir) in dirs.iter().enumerate() {
        let shard = format!("{i}/2");
        let out = run(&[
            "reproduce",
            "gaussian",
            "--trials",
            "2",
            "--iterations",
            "2",
            "--samples",
            "30",
            "--quiet",
            "--shard",
            &shard,
            "--out",
            dir,
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let merged = tmp.path().join("m").display().to_string();
    let out = run(&[
        "reproduce",
        "report",
        "--from",
        &dirs[0],
        &dirs[1],
        "--out",
        &merged,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(Path::new(&merged).join("REPRODUCTION.md").is_file());
    let out = run(&["reproduce", "gaussian", "--shard", "2/2", "--out", &merged]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--shard"));
}
