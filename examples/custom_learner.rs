//! A learner written outside the crate — the cross-entropy method — driven by the crate's run
//! loop, with everything the built-in learners get: a results directory, resume, refusal of
//! changed settings, and the same bits for the same seed.
//!
//! ```text
//! cargo run --release --example custom_learner [OUT]     # default OUT: results/custom-learner
//! ```
//!
//! The cross-entropy method (Rubinstein 1999) refits a Gaussian to the best `elite_fraction` of
//! the batch, then moves the old mean and covariance a fraction `smoothing` of the way to it.
//! It learns one option of the mixed-options policy, here on the Gaussian Task of thesis §5.1.
//! The example runs it, runs it again with `resume` (every trial is loaded, none is run), runs
//! it once more in a second directory, checks that all three `metrics.csv` are byte-identical,
//! and shows that another `elite_fraction` is refused in the first directory.

use std::path::{Path, PathBuf};

use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::{Batch, Learner, RunShape, Update, UpdateReport};
use versatile::policy::{LinearGaussian, MixedOptions};
use versatile::task::{GaussianTask, GaussianTaskConfig};
use versatile::{Error, Result};

/// The cross-entropy method's settings: serialisable, because the run loop records them in
/// `run.json` and compares them on resume.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CrossEntropy {
    /// Share of the batch (best rewards first) the new Gaussian is fitted to.
    elite_fraction: f64,
    /// How far the option moves towards the elite fit per update, in (0, 1].
    smoothing: f64,
}

impl Learner for CrossEntropy {
    fn name(&self) -> &'static str {
        "cem"
    }

    /// Checked once, before any trial runs or anything is written.
    fn check(&self, shape: &RunShape) -> Result<()> {
        let elite = (shape.samples as f64 * self.elite_fraction).ceil();
        if !(self.elite_fraction > 0.0 && self.elite_fraction <= 1.0) || elite < 2.0 {
            return Err(Error::invalid(
                "elite_fraction",
                self.elite_fraction,
                "must be in (0, 1] and keep at least 2 samples",
            ));
        }
        if !(self.smoothing > 0.0 && self.smoothing <= 1.0) {
            return Err(Error::invalid(
                "smoothing",
                self.smoothing,
                "must be in (0, 1]",
            ));
        }
        if shape.options != 1 {
            return Err(Error::invalid(
                "options",
                shape.options,
                "the cross-entropy method learns one option",
            ));
        }
        Ok(())
    }

    fn update(&self, policy: &MixedOptions, batch: &Batch) -> Result<Update> {
        let mut order: Vec<usize> = (0..batch.len()).collect();
        order.sort_by(|&a, &b| batch.rewards[b].total_cmp(&batch.rewards[a]));
        let elite = ((batch.len() as f64 * self.elite_fraction).ceil() as usize).max(2);
        let d = batch.actions.ncols();
        let rows = || {
            order[..elite]
                .iter()
                .map(|&i| batch.actions.row(i).transpose())
        };
        let elite_mean = rows().fold(DVector::zeros(d), |m, a| m + a) / elite as f64;
        let elite_covariance = rows().fold(DMatrix::zeros(d, d), |c, a| {
            let x = a - &elite_mean;
            c + &x * x.transpose()
        }) / elite as f64;
        let old = &policy.options()[0];
        let s = self.smoothing;
        let mean = old.bias() * (1.0 - s) + elite_mean * s;
        // A floor keeps the Cholesky factor: an elite of identical actions has no spread.
        let covariance =
            old.covariance() * (1.0 - s) + elite_covariance * s + DMatrix::identity(d, d) * 1e-9;
        let mut new = policy.clone();
        new.set_option(
            0,
            LinearGaussian::new(mean, old.gain().clone(), covariance)?,
        )?;
        Ok(Update {
            policy: new,
            report: UpdateReport::default(),
        })
    }
}

fn run(dir: &Path, learner: CrossEntropy, resume: bool) -> Result<usize> {
    let task_config = GaussianTaskConfig::default();
    let task = GaussianTask::new(task_config.clone())?;
    let json = serde_json::to_value(&task_config).map_err(|e| Error::Serialization {
        what: "task configuration".into(),
        reason: e.to_string(),
    })?;
    let config = RunConfig {
        options: 1,
        trials: 4,
        iterations: 30,
        samples: 200,
        ..RunConfig::default()
    }
    .with_learner(learner);
    let output = Output {
        dir: Some(dir.to_path_buf()),
        resume,
        ..Output::default()
    };
    let result = run_experiment(&task, &json, &config, &output, &NoObserver)?;
    let best = &result.summary.final_metrics["best_option_reward"];
    println!(
        "{}: best option's normalised reward {:.3} ± {:.3} over {} trials ({} loaded, not run)",
        dir.display(),
        best.mean,
        best.std,
        result.trials.len(),
        result.resumed_trials
    );
    Ok(result.resumed_trials)
}

fn read(path: PathBuf) -> Result<Vec<u8>> {
    std::fs::read(&path).map_err(|e| Error::io(&path, e))
}

fn main() -> Result<()> {
    let out = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("results/custom-learner"), PathBuf::from);
    demo(&out)
}

/// Runs, resumes, reruns and checks; fails unless every check holds.
fn demo(out: &Path) -> Result<()> {
    let first = out.join("run");
    let again = out.join("same-seed");
    for dir in [&first, &again] {
        if dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
    }
    let cem = CrossEntropy {
        elite_fraction: 0.1,
        smoothing: 0.7,
    };
    run(&first, cem.clone(), false)?;
    let before = read(first.join("metrics.csv"))?;
    let loaded = run(&first, cem.clone(), true)?;
    run(&again, cem.clone(), false)?;
    let resumed_same = read(first.join("metrics.csv"))? == before;
    let seed_same = read(again.join("metrics.csv"))? == before;
    println!("resume loaded {loaded} of 4 trials; metrics.csv identical after resume: {resumed_same}, in a fresh run of the same seed: {seed_same}");
    if loaded != 4 || !resumed_same || !seed_same {
        return Err(Error::invalid(
            "custom_learner",
            "determinism",
            "resume or the same seed gave other results",
        ));
    }
    let other = CrossEntropy {
        elite_fraction: 0.2,
        ..cem
    };
    match run(&first, other, true) {
        Err(e @ Error::ResultsMismatch { .. }) => {
            println!("another elite_fraction is refused: {e}")
        }
        Err(e) => return Err(e),
        Ok(_) => {
            return Err(Error::invalid(
                "custom_learner",
                "resume",
                "a run with other settings reused the directory",
            ))
        }
    }
    Ok(())
}

/// `cargo test` runs the example (see `[[example]]` in Cargo.toml), so CI checks it.
#[test]
fn the_example_runs_and_its_checks_hold() {
    let dir = tempfile::tempdir().expect("tempdir");
    demo(dir.path()).expect("the example's checks");
}
