//! Trains a mixture of movement options on the reaching task of thesis §5.2 (defaults: docs/defaults.md) and
//! draws what it learned.
//!
//! ```text
//! cargo run --release --example reach                      # LHiREPS, K = 10, rapier, 100 iterations
//! cargo run --release --example reach -- --backend analytic --iterations 50 --out results/quick
//! ```
//!
//! Writes `run.json`, `metrics.csv`, `options.csv`, `summary.json` (the run loop), the trained
//! policy `policy.json` and `arm.svg`: the start poses for a few contexts, each live option's mean
//! tip trajectory at those contexts in its own colour, and the reaching points.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use clap::Parser;
use versatile::experiment::records::{to_json, write_atomic};
use versatile::experiment::{
    run_experiment, MetricsRow, Observer, Observers, OptionRow, Output, RunConfig,
};
use versatile::learner::Algorithm;
use versatile::robot::Backend;
use versatile::task::{ReachTask, ReachTaskConfig};
use versatile::Result;
use versatile_app::progress::ProgressBarObserver;
use versatile_app::write_arm_figure;

// rapier allocates and frees small buffers on every step; mimalloc serves them faster than
// glibc's malloc (results are the same bits either way).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(about = "LHiREPS on the planar reaching task (thesis §5.2)")]
struct Args {
    /// The arm.
    #[arg(long, default_value = "robots/planar_3link.urdf")]
    urdf: PathBuf,
    /// Simulator: rapier or analytic.
    #[arg(long, default_value = "rapier")]
    backend: Backend,
    /// Iterations.
    #[arg(long, default_value_t = 100)]
    iterations: usize,
    /// Number of options K.
    #[arg(long, default_value_t = 10)]
    options: usize,
    /// Learner: reps, hireps, lhireps-em, lhireps (non-EM).
    #[arg(long, default_value = "lhireps")]
    algo: String,
    /// Independent trials.
    #[arg(long, default_value_t = 1)]
    trials: usize,
    /// New samples per iteration (the previous iteration's are reused as well).
    #[arg(long, default_value_t = 500)]
    samples: usize,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Results directory (not the `versatile reach` command's `results/reach`, so that the two
    /// never mix their files).
    #[arg(long, default_value = "results/reach-example")]
    out: PathBuf,
}

/// One line per iteration, printed above the progress bar it is composed with.
struct Progress<'a> {
    bar: &'a ProgressBarObserver,
    best: Mutex<f64>,
    /// The bound the sample weights' KL is held to (the KL between the new and the old
    /// parametric policy is the weighted fit's, which no bound constrains).
    epsilon: f64,
}

impl Observer for Progress<'_> {
    fn iteration_options(&self, rows: &[OptionRow]) {
        let best = rows
            .iter()
            .map(|r| r.mean_reward)
            .filter(|r| r.is_finite())
            .fold(f64::NAN, f64::max);
        if let Ok(mut b) = self.best.lock() {
            *b = best;
        }
    }

    fn iteration(&self, row: &MetricsRow) {
        let best = self.best.lock().map_or(f64::NAN, |b| *b);
        let line = format!(
            "trial {:>2} iter {:>3}  best option {:>10.1}  active {:>2}  mean {:>10.1}  \
             KL(weights) {:.3} (bound {})  KL(policy) {:.3}",
            row.trial,
            row.iteration,
            best,
            row.active_options,
            row.mean_reward,
            row.kl_weights,
            self.epsilon,
            row.kl_policy
        );
        self.bar.println(&line);
    }
}

fn main() -> std::process::ExitCode {
    match run(&Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> Result<()> {
    let mut task_config = ReachTaskConfig {
        urdf: args.urdf.clone(),
        ..ReachTaskConfig::default()
    };
    task_config.sim.backend = args.backend;
    let task = ReachTask::new(task_config.clone())?;
    for w in task.warnings() {
        eprintln!("warning: {w}");
    }
    let config = RunConfig {
        algorithm: Algorithm::from_label(&args.algo)?,
        options: args.options,
        trials: args.trials,
        iterations: args.iterations,
        samples: args.samples,
        reuse_previous: true,
        seed: args.seed,
        strict: false,
    };
    let bar = ProgressBarObserver::new();
    // REPS's and HiREPS's ε, LHiREPS's option bound ε_o: what `kl_weights` is held to.
    let epsilon = config.algorithm.kl_bounds()[0].1;
    let progress = Progress {
        bar: &bar,
        best: Mutex::new(f64::NAN),
        epsilon,
    };
    let output = Output {
        dir: Some(args.out.clone()),
        resume: false,
        log_warnings: true,
    };
    let task_json =
        serde_json::to_value(&task_config).map_err(|e| versatile::Error::Serialization {
            what: "task configuration".into(),
            reason: e.to_string(),
        })?;
    let start = Instant::now();
    // The bar first: it prints the loop's messages above itself.
    let observer = Observers(&[&bar, &progress]);
    let result = run_experiment(&task, &task_json, &config, &output, &observer)?;
    let seconds = start.elapsed().as_secs_f64();
    let episodes = config.trials * config.iterations * config.samples;
    println!(
        "{} trial(s) × {} iterations in {seconds:.1} s: {episodes} training episodes, {:.0} episodes/s \
         (including the updates)",
        config.trials,
        config.iterations,
        episodes as f64 / seconds
    );
    println!(
        "{}",
        serde_json::to_string_pretty(&result.summary).unwrap_or_else(|e| e.to_string())
    );
    let policy = &result.trials[0].policy;
    write_atomic(&args.out.join("policy.json"), &to_json(policy, "policy")?)?;
    let svg_path = args.out.join("arm.svg");
    write_arm_figure(&task, policy, &svg_path)?;
    eprintln!(
        "wrote {} (policy.json, arm.svg, metrics.csv, summary.json, …)",
        args.out.display()
    );
    Ok(())
}
