//! The `versatile` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use versatile::experiment::{run_experiment, NoObserver, Output, RunConfig};
use versatile::learner::Algorithm;
use versatile::task::{GaussianTask, GaussianTaskConfig};
use versatile::Result;

#[derive(Parser)]
#[command(
    name = "versatile",
    version,
    about = "Learning versatile solutions with policy search (REPS, HiREPS, LHiREPS)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train on the 1-D Gaussian Task of thesis §5.1.
    Gaussian(RunArgs),
}

/// Options shared by every training command. Defaults: SPEC.md.
#[derive(Args)]
struct RunArgs {
    /// Learner: reps, hireps, lhireps-em, lhireps (non-EM).
    #[arg(long, default_value = "lhireps")]
    algo: String,
    /// Number of options K (REPS: 1).
    #[arg(long, default_value_t = 10)]
    options: usize,
    /// Independent trials.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Iterations per trial (default: 70 for gaussian).
    #[arg(long)]
    iterations: Option<usize>,
    /// New samples per iteration (the previous iteration's are reused as well).
    #[arg(long, default_value_t = 500)]
    samples: usize,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Results directory.
    #[arg(long, default_value = "results/gaussian")]
    out: PathBuf,
    /// Reuse trials already finished in the results directory.
    #[arg(long)]
    resume: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

impl RunArgs {
    fn config(&self, default_iterations: usize) -> Result<RunConfig> {
        Ok(RunConfig {
            algorithm: Algorithm::from_label(&self.algo)?,
            options: self.options,
            trials: self.trials,
            iterations: self.iterations.unwrap_or(default_iterations),
            samples: self.samples,
            reuse_previous: true,
            seed: self.seed,
        })
    }
}

fn gaussian(args: &RunArgs) -> Result<()> {
    let task_config = GaussianTaskConfig::default();
    let task = GaussianTask::new(task_config.clone())?;
    let config = args.config(70)?;
    let output = Output {
        dir: Some(args.out.clone()),
        resume: args.resume,
        progress: !args.quiet,
    };
    let task_json = serde_json::to_value(&task_config).unwrap_or_default();
    let result = run_experiment(&task, &task_json, &config, &output, &NoObserver)?;
    println!(
        "{}",
        serde_json::to_string_pretty(&result.summary).unwrap_or_default()
    );
    eprintln!("results in {}", args.out.display());
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Gaussian(args) => gaussian(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
