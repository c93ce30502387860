//! Same seed → same bits, whatever the thread count; an interrupted run resumes to the same files.

use std::path::Path;

use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::Algorithm;
use versatile::task::{GaussianTask, GaussianTaskConfig};

fn run_in(dir: &Path, threads: usize, algo: &str, resume: bool, trials: usize) -> String {
    run_counting(dir, threads, algo, resume, trials).0
}

fn run_counting(
    dir: &Path,
    threads: usize,
    algo: &str,
    resume: bool,
    trials: usize,
) -> (String, usize) {
    let task = GaussianTask::new(GaussianTaskConfig::default()).unwrap();
    let config = RunConfig {
        algorithm: Algorithm::from_label(algo).unwrap(),
        options: 4,
        trials,
        iterations: 6,
        samples: 100,
        ..RunConfig::default()
    };
    let output = Output {
        dir: Some(dir.to_path_buf()),
        resume,
        log_warnings: false,
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let result = pool
        .install(|| {
            run_experiment(
                &task,
                &serde_json::Value::Null,
                &config,
                &output,
                &NoObserver,
            )
        })
        .unwrap();
    (
        std::fs::read_to_string(dir.join("metrics.csv")).unwrap(),
        result.resumed_trials,
    )
}

#[test]
fn same_seed_gives_identical_metrics_whatever_the_thread_count() {
    for algo in ["hireps", "lhireps-em", "lhireps", "lhireps-plus"] {
        let a = tempfile::tempdir().unwrap();
        let b = tempfile::tempdir().unwrap();
        let one = run_in(a.path(), 1, algo, false, 3);
        let two = run_in(b.path(), 2, algo, false, 3);
        assert!(one.len() > 100);
        assert!(
            one == two,
            "{algo}: metrics.csv differs between 1 and 2 threads"
        );
        let options_a = std::fs::read_to_string(a.path().join("options.csv")).unwrap();
        let options_b = std::fs::read_to_string(b.path().join("options.csv")).unwrap();
        assert!(options_a == options_b, "{algo}: options.csv differs");
    }
}

#[test]
fn a_resumed_run_gives_the_same_metrics_as_an_uninterrupted_one() {
    let full = tempfile::tempdir().unwrap();
    let reference = run_in(full.path(), 2, "lhireps-em", false, 3);
    let partial = tempfile::tempdir().unwrap();
    // "Interrupted" after trial 0 and 1: only their trial files exist.
    run_in(partial.path(), 2, "lhireps-em", false, 2);
    std::fs::remove_file(partial.path().join("metrics.csv")).unwrap();
    let (resumed, loaded) = run_counting(partial.path(), 2, "lhireps-em", true, 3);
    assert_eq!(loaded, 2, "trials 0 and 1 come from the files");
    let differing: Vec<(&str, &str)> = reference
        .lines()
        .zip(resumed.lines())
        .filter(|(a, b)| a != b)
        .take(2)
        .collect();
    assert!(
        reference == resumed,
        "resumed metrics differ: {differing:?}"
    );
}

// The batch of the learner benches: 10 options, 15-D actions, 1000 samples.
#[path = "../benches/support/update_batch.rs"]
mod update_batch;

/// A learner's update called from a thread outside rayon's pool (as the benches and a user's
/// own loop call it) is the same bits as inside a one-thread pool, where every parallel part
/// runs in order: the update moves onto the pool once, and what runs beside what there (the
/// gating step beside the refits, the options' KL terms) does not change a sum's order.
#[test]
fn an_update_is_the_same_bits_outside_the_pool_and_on_one_thread() {
    use versatile::learner::Learner;
    let (policy, batch) = update_batch::setup(10);
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for algo in ["hireps", "lhireps-em", "lhireps", "lhireps-plus"] {
        let learner = Algorithm::from_label(algo).unwrap();
        let outside = learner.update(&policy, &batch).unwrap();
        let inside = one.install(|| learner.update(&policy, &batch)).unwrap();
        assert_eq!(
            serde_json::to_string(&outside.policy).unwrap(),
            serde_json::to_string(&inside.policy).unwrap(),
            "{algo}: the policy differs"
        );
        assert_eq!(
            outside.report.kl_policy.to_bits(),
            inside.report.kl_policy.to_bits(),
            "{algo}: the policy KL differs"
        );
    }
}
