//! How many modes a learner holds: trains on the Gaussian Task (initial option std 0.5 unless
//! told otherwise) or the reaching task and prints one CSV line per trial with the final
//! metrics (the measurements behind docs/lhireps-plus.md).
//!
//! ```text
//! cargo run --release --example every_mode -- --algo lhireps-plus --trials 20
//! cargo run --release --example every_mode -- --task reach --backend analytic --options 5
//! ```
//!
//! Gaussian columns: final diversity, modes held (a live option's mean within 0.5 of the mode
//! centre, our choice: within the initial std), the first iteration whose best option reaches
//! 0.95 of the maximum, the best option without the best mode. Reach columns: the final metrics.

use std::time::Instant;

use clap::Parser;
use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig, TrialResult};
use versatile::learner::Algorithm;
use versatile::robot::Backend;
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig};
use versatile::Result;

#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
struct Args {
    /// gaussian or reach.
    #[arg(long, default_value = "gaussian")]
    task: String,
    /// Learner label.
    #[arg(long, default_value = "lhireps-plus")]
    algo: String,
    /// Options K.
    #[arg(long, default_value_t = 10)]
    options: usize,
    /// Trials.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Iterations [default: 70 Gaussian, 100 reach].
    #[arg(long)]
    iterations: Option<usize>,
    /// New samples per iteration.
    #[arg(long, default_value_t = 500)]
    samples: usize,
    /// Gaussian Task: initial option standard deviation.
    #[arg(long, default_value_t = 0.5)]
    initial_std: f64,
    /// Reaching task: simulator.
    #[arg(long, default_value = "analytic")]
    backend: Backend,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// lhireps-plus: the explained radius [default: the learner's].
    #[arg(long)]
    explained_radius: Option<f64>,
    /// lhireps-plus: the redundancy threshold [default: the learner's].
    #[arg(long)]
    redundancy_threshold: Option<f64>,
}

fn metric(t: &TrialResult, name: &str) -> f64 {
    t.final_metrics
        .iter()
        .find(|m| m.name == name)
        .map_or(f64::NAN, |m| m.value)
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut algorithm = Algorithm::from_label(&args.algo)?;
    if let Algorithm::LhirepsPlus(c) = &mut algorithm {
        c.explained_radius = args.explained_radius.unwrap_or(c.explained_radius);
        c.redundancy_threshold = args.redundancy_threshold.unwrap_or(c.redundancy_threshold);
    }
    let config = |iterations: usize| RunConfig {
        algorithm: algorithm.clone(),
        options: args.options,
        trials: args.trials,
        iterations: args.iterations.unwrap_or(iterations),
        samples: args.samples,
        seed: args.seed,
        ..RunConfig::default()
    };
    let start = Instant::now();
    if args.task == "gaussian" {
        let task_config = GaussianTaskConfig {
            initial_std: args.initial_std,
            ..GaussianTaskConfig::default()
        };
        let task = GaussianTask::new(task_config.clone())?;
        let json = serde_json::to_value(&task_config).expect("serialisable");
        let result = run_experiment(&task, &json, &config(70), &Output::default(), &NoObserver)?;
        kl_excess(&result.trials, 0.5);
        println!(
            "trial,diversity,modes_held,first_iteration_best_095,best_without_best_mode,warnings"
        );
        for t in &result.trials {
            let held = task_config
                .means
                .iter()
                .filter(|mu| {
                    t.policy.options().iter().enumerate().any(|(o, option)| {
                        let share = t.policy.gating().log_probabilities(&[1.0])[o].exp();
                        share > 1e-10 && (option.bias()[0] - **mu).abs() < 0.5
                    })
                })
                .count();
            let first = t
                .rows
                .iter()
                .position(|r| r.best_option_reward >= 0.95)
                .map_or(-1, |i| i as i64);
            println!(
                "{},{:.6},{},{},{:.6},{}",
                t.trial,
                metric(t, "diversity"),
                held,
                first,
                metric(t, "best_option_reward_without_best_mode"),
                t.warnings.len()
            );
        }
    } else {
        let task_config = ReachTaskConfig {
            sim: versatile::robot::SimConfig {
                backend: args.backend,
                ..ReachTaskConfig::default().sim
            },
            ..ReachTaskConfig::default()
        };
        let task = ReachTask::new(task_config.clone())?;
        let json = serde_json::to_value(&task_config).expect("serialisable");
        let result = run_experiment(&task, &json, &config(100), &Output::default(), &NoObserver)?;
        kl_excess(&result.trials, 0.5);
        let names: Vec<String> = result.trials[0]
            .final_metrics
            .iter()
            .map(|m| m.name.to_string())
            .collect();
        println!("trial,{}", names.join(","));
        for t in &result.trials {
            let values: Vec<String> = names
                .iter()
                .map(|n| format!("{:.6}", metric(t, n)))
                .collect();
            println!("{},{}", t.trial, values.join(","));
        }
    }
    eprintln!("{:.1} s", start.elapsed().as_secs_f64());
    Ok(())
}

/// Option steps whose realised KL exceeds the bound by more than 1e-3 relative, and the largest.
fn kl_excess(trials: &[TrialResult], epsilon: f64) {
    let steps: Vec<f64> = trials
        .iter()
        .flat_map(|t| &t.option_rows)
        .filter(|r| !r.dead && r.kl_weights.is_finite())
        .map(|r| r.kl_weights)
        .collect();
    let over = steps
        .iter()
        .filter(|k| **k > epsilon * (1.0 + 1e-3))
        .count();
    let max = steps.iter().copied().fold(0.0, f64::max);
    if std::env::var_os("EVERY_MODE_DEBUG").is_some() {
        for r in trials.iter().flat_map(|t| &t.option_rows) {
            if !r.dead && r.kl_weights > epsilon * (1.0 + 1e-3) {
                eprintln!("{r:?}");
            }
        }
    }
    eprintln!(
        "option steps: {} of {} above ε = {epsilon} (largest realised KL {max:.6})",
        over,
        steps.len()
    );
}
