//! A task written outside the crate — a reward with two solutions and a metric of its own —
//! trained by the crate's run loop with LHiREPS; the metric is a column of `metrics.csv`.
//!
//! ```text
//! cargo run --release --example custom_task [OUT]     # default OUT: results/custom-task
//! ```
//!
//! The task: a context s ~ U(−1, 1) is a height; the action a ∈ ℝ² is a point; there are two
//! goals, (−1, s) and (1, s), and the reward is −‖a − nearest goal‖². One option can only serve
//! one goal, so a versatile learner should end with options on both. The task reports
//! `goals_reached`: how many goals some live option's mean (at s = 0) lies within 0.25 of.

use std::path::{Path, PathBuf};

use nalgebra::DVector;
use rand::{Rng, RngExt};
use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::Algorithm;
use versatile::policy::{Features, LinearGaussian, MixedOptions};
use versatile::task::{Evaluation, Metric, RewardTerm, Task};
use versatile::{Error, Result};

/// Two goals at heights that follow the context.
struct TwoGoals {
    /// The goals' horizontal positions: (−goal_x, s) and (goal_x, s).
    goal_x: f64,
}

impl TwoGoals {
    fn goals(&self, s: f64) -> [[f64; 2]; 2] {
        [[-self.goal_x, s], [self.goal_x, s]]
    }
}

impl Task for TwoGoals {
    // No per-thread state: an episode is a formula.
    type Worker = ();

    fn name(&self) -> &'static str {
        "two-goals"
    }

    fn context_dim(&self) -> usize {
        1
    }

    fn action_dim(&self) -> usize {
        2
    }

    fn worker(&self) -> Result<()> {
        Ok(())
    }

    fn sample_context<R: Rng + ?Sized>(&self, rng: &mut R) -> DVector<f64> {
        DVector::from_element(1, rng.random_range(-1.0..1.0))
    }

    fn evaluate(&self, _: &mut (), s: &DVector<f64>, a: &DVector<f64>) -> Result<Evaluation> {
        let nearest = self
            .goals(s[0])
            .iter()
            .map(|g| (a[0] - g[0]).powi(2) + (a[1] - g[1]).powi(2))
            .fold(f64::INFINITY, f64::min);
        Ok(Evaluation::from_terms(vec![RewardTerm {
            name: "distance_to_nearest_goal",
            value: -nearest,
        }]))
    }

    /// Options a = b + k·s with b ~ U(−2, 2)², k = 0, Σ = I; a gating on (1, s).
    fn initial_policy<R: Rng + ?Sized>(&self, options: usize, rng: &mut R) -> Result<MixedOptions> {
        let options = (0..options)
            .map(|_| {
                let bias = DVector::from_fn(2, |_, _| rng.random_range(-2.0..2.0));
                LinearGaussian::isotropic(bias, 1.0, 1)
            })
            .collect::<Result<Vec<_>>>()?;
        MixedOptions::new(Features::Linear, Features::Affine, options, 1)
    }

    fn policy_metrics(&self, policy: &MixedOptions, live: &[bool]) -> Vec<Metric> {
        let s = [0.0];
        let features = policy.option_features().of(&s);
        let means: Vec<DVector<f64>> = policy
            .options()
            .iter()
            .zip(live)
            .filter(|(_, &live)| live)
            .map(|(o, _)| o.mean(&features))
            .collect();
        let reached = self
            .goals(s[0])
            .iter()
            .filter(|g| {
                means
                    .iter()
                    .any(|m| ((m[0] - g[0]).powi(2) + (m[1] - g[1]).powi(2)).sqrt() < 0.25)
            })
            .count();
        vec![Metric::new("goals_reached", reached as f64)]
    }
}

fn main() -> Result<()> {
    let out = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("results/custom-task"), PathBuf::from);
    demo(&out)
}

/// Trains, then reads `goals_reached` back from `metrics.csv`; fails if the column is missing.
fn demo(out: &Path) -> Result<()> {
    if out.exists() {
        std::fs::remove_dir_all(out).map_err(|e| Error::io(out, e))?;
    }
    let task = TwoGoals { goal_x: 1.0 };
    let config = RunConfig {
        algorithm: Algorithm::from_label("lhireps-em")?,
        options: 4,
        trials: 3,
        iterations: 25,
        samples: 200,
        ..RunConfig::default()
    };
    let output = Output {
        dir: Some(out.to_path_buf()),
        ..Output::default()
    };
    // The task's own settings, recorded in run.json (and compared on resume).
    let task_json = serde_json::json!({ "goal_x": task.goal_x });
    let result = run_experiment(&task, &task_json, &config, &output, &NoObserver)?;

    let path = out.join("metrics.csv");
    let mut reader = csv::Reader::from_path(&path).map_err(|e| Error::ResultsFile {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let header = reader.headers().map_err(|e| Error::ResultsFile {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    let column = |name: &str| {
        header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| Error::ResultsFile {
                path: path.display().to_string(),
                reason: format!("no column `{name}`"),
            })
    };
    let (trial, iteration, reached) = (
        column("trial")?,
        column("iteration")?,
        column("goals_reached")?,
    );
    println!("goals reached by the live options (metrics.csv, column goals_reached):");
    for record in reader.records() {
        let record = record.map_err(|e| Error::ResultsFile {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let it: usize = record[iteration].parse().unwrap_or(0);
        if it.is_multiple_of(8) || it + 1 == config.iterations {
            println!(
                "  trial {} iteration {:>2}: {}",
                &record[trial], it, &record[reached]
            );
        }
    }
    let final_reached = &result.summary.final_metrics["goals_reached"];
    println!(
        "final: {:.2} ± {:.2} of 2 goals over {} trials; results in {}",
        final_reached.mean,
        final_reached.std,
        result.trials.len(),
        out.display()
    );
    Ok(())
}

/// `cargo test` runs the example (see `[[example]]` in Cargo.toml), so CI checks it.
#[test]
fn the_example_runs_and_its_metric_is_a_column() {
    let dir = tempfile::tempdir().expect("tempdir");
    demo(dir.path()).expect("the example");
    let csv = std::fs::read_to_string(dir.path().join("metrics.csv")).expect("metrics.csv");
    let header = csv.lines().next().expect("header");
    assert!(header.ends_with(",goals_reached"), "{header}");
}
