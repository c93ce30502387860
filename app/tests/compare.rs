//! `versatile compare`: too few trials are not tested, and "nothing to compare" says why.

use std::path::Path;

use versatile::Error;
use versatile_app::compare::{compare, CompareOptions, RowStatus};
use versatile_app::reproduce::{reproduce, GridTask, ReproduceConfig};

fn grid(out: &Path, trials: usize, seed: u64) {
    reproduce(&ReproduceConfig {
        tasks: vec![GridTask::Gaussian],
        trials,
        iterations: Some(3),
        samples: 50,
        seed,
        out: out.to_path_buf(),
        progress: false,
        command: "test".into(),
        ..ReproduceConfig::default()
    })
    .expect("tiny grid");
}

fn reason(e: &Error) -> (&'static str, String) {
    match e {
        Error::InvalidParameter { name, reason, .. } => (*name, reason.clone()),
        other => panic!("expected an invalid parameter, got {other}"),
    }
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).expect("mkdir");
    for entry in std::fs::read_dir(from).expect("read dir").flatten() {
        let target = to.join(entry.file_name());
        if entry.path().is_dir() {
            copy_dir(&entry.path(), &target);
        } else {
            std::fs::copy(entry.path(), target).expect("copy");
        }
    }
}

#[test]
fn two_trials_per_side_are_refused_unless_min_trials_is_lowered() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    grid(&a, 2, 1);
    grid(&b, 2, 2);
    let e = compare(&a, &b, &CompareOptions::default()).expect_err("2 trials per side");
    let (name, why) = reason(&e);
    assert_eq!(name, "results directories");
    assert!(
        why.contains("fewer than 5 trials") && why.contains("--min-trials"),
        "{why}"
    );
    let lowered = CompareOptions {
        min_trials: 2,
        ..CompareOptions::default()
    };
    let c = compare(&a, &b, &lowered).expect("knowingly lowered");
    assert!(c.rows.iter().all(|r| r.status == RowStatus::Compared));
    let too_low = CompareOptions {
        min_trials: 1,
        ..CompareOptions::default()
    };
    assert_eq!(
        reason(&compare(&a, &b, &too_low).expect_err("1")).0,
        "min-trials"
    );
}

#[test]
fn rows_with_too_few_trials_are_shown_but_left_out_of_the_verdict() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b, few) = (
        tmp.path().join("a"),
        tmp.path().join("b"),
        tmp.path().join("few"),
    );
    grid(&a, 5, 1);
    grid(&b, 5, 2);
    grid(&few, 2, 3);
    // One configuration of the second run has only 2 trials.
    let cell = Path::new("gaussian").join("hireps-k5");
    std::fs::remove_dir_all(b.join(&cell)).expect("remove");
    copy_dir(&few.join(&cell), &b.join(&cell));

    let c = compare(&a, &b, &CompareOptions::default()).expect("comparison");
    let (short, tested): (Vec<_>, Vec<_>) = c
        .rows
        .iter()
        .partition(|r| r.algo == "hireps" && r.options == 5);
    assert!(!short.is_empty() && !tested.is_empty());
    for r in &short {
        assert_eq!(r.status, RowStatus::TooFewTrials, "{r:?}");
        assert_eq!(r.trials, (5, 2));
        assert!(r.welch_p.is_nan() && r.adjusted_p.is_nan(), "{r:?}");
    }
    assert!(tested.iter().all(|r| r.status == RowStatus::Compared));
    // Holm counts only the tested rows: the largest raw p is adjusted by a factor of 1.
    let raws: Vec<f64> = tested
        .iter()
        .map(|r| (2.0 * r.welch_p.min(r.mann_whitney_p)).min(1.0))
        .collect();
    let smallest = raws.iter().copied().fold(f64::INFINITY, f64::min);
    let expected = (smallest * tested.len() as f64).min(1.0);
    assert!(
        (c.smallest_adjusted_p - expected).abs() < 1e-12,
        "{} vs {expected}",
        c.smallest_adjusted_p
    );
    assert_eq!(c.untested(), short.len());
    assert!(c.markdown().contains("too few trials (5 / 2 < 5)"));
    let json = serde_json::to_value(&c).expect("json");
    assert!(json["rows"]
        .as_array()
        .expect("rows")
        .iter()
        .any(|r| r["status"] == "too few trials" && r["welch_p"].is_null()));
}

#[test]
fn nothing_to_compare_says_why() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, longer) = (tmp.path().join("a"), tmp.path().join("longer"));
    grid(&a, 5, 1);
    let all = CompareOptions::default();

    let missing = tmp.path().join("missing");
    let (name, why) = reason(&compare(&a, &missing, &all).expect_err("missing"));
    assert_eq!(name, "second");
    assert!(why.contains("does not exist"), "{why}");

    let single = tmp.path().join("single");
    std::fs::create_dir_all(&single).expect("mkdir");
    std::fs::write(single.join("run.json"), "{}").expect("write");
    let (name, why) = reason(&compare(&single, &a, &all).expect_err("single run"));
    assert_eq!(name, "first");
    assert!(why.contains("single run's directory"), "{why}");

    let reach = CompareOptions {
        task: Some("reach".into()),
        ..CompareOptions::default()
    };
    let (_, why) = reason(&compare(&a, &a, &reach).expect_err("no reach"));
    assert!(
        why.contains("no reach configuration") && why.contains("gaussian/hireps-k5 (5 trials)"),
        "{why}"
    );

    // Only one configuration in the second directory, of another K than any in the first.
    let other = tmp.path().join("other");
    copy_dir(
        &a.join("gaussian").join("lhireps-k10"),
        &other.join("gaussian").join("lhireps-k10"),
    );
    let first_only = tmp.path().join("first-only");
    copy_dir(
        &a.join("gaussian").join("hireps-k5"),
        &first_only.join("gaussian").join("hireps-k5"),
    );
    let (_, why) = reason(&compare(&first_only, &other, &all).expect_err("disjoint"));
    assert!(
        why.contains("share no configuration")
            && why.contains("the first has gaussian/hireps-k5 (5 trials)")
            && why.contains("the second has gaussian/lhireps-k10 (5 trials)"),
        "{why}"
    );

    // Same configurations, different run lengths: their final values are not comparable.
    reproduce(&ReproduceConfig {
        tasks: vec![GridTask::Gaussian],
        trials: 5,
        iterations: Some(4),
        samples: 50,
        out: longer.clone(),
        progress: false,
        ..ReproduceConfig::default()
    })
    .expect("longer grid");
    let (_, why) = reason(&compare(&a, &longer, &all).expect_err("different settings"));
    assert!(
        why.contains("different settings") && why.contains("iterations 3 vs 4"),
        "{why}"
    );
}
