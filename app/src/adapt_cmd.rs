//! `versatile adapt`: pick the backup option of a trained policy that still works on a changed
//! (e.g. damaged) arm within a small budget of episodes, optionally fine-tune, and write
//! `adapt.json`.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;
use versatile::experiment::{
    adapt, evaluate_options, prepare_settings_dir, records, AdaptConfig, AdaptReport, EvalConfig,
    FineTune, OptionsReport, DEFAULT_EVAL_EPISODES, DEFAULT_FRACTION,
};
use versatile::learner::Algorithm;
use versatile::robot::Backend;
use versatile::task::{ReachTask, ReachTaskConfig};
use versatile::{Error, Result};

use crate::eval_cmd::name_flag;
use crate::policy_source::{check_fits_arm, fingerprint, load_policy, reach_config};

/// The files `adapt` writes into its output directory besides `run.json`.
pub const OUTPUTS: [&str; 3] = ["adapt.json", "healthy.json", "finetuned_policy.json"];

/// `versatile adapt --policy DIR --urdf DAMAGED --budget B --out DIR2`.
#[derive(Args, Debug)]
pub struct AdaptArgs {
    /// The results directory of a training run (policies.json and run.json: the healthy task
    /// is the run's), or a policy JSON file (the healthy task is then the default one).
    #[arg(long)]
    pub policy: PathBuf,
    /// Which trial's policy [default: 0].
    #[arg(long)]
    pub trial: Option<usize>,
    /// The changed arm's URDF (e.g. a damaged arm).
    #[arg(long)]
    pub urdf: PathBuf,
    /// A task file (TOML or JSON) for the changed task, instead of the healthy one's.
    #[arg(long)]
    pub task: Option<PathBuf>,
    /// The simulator of both tasks, instead of the run's: rapier or analytic.
    #[arg(long)]
    pub backend: Option<Backend>,
    /// The most selection episodes on the changed arm.
    #[arg(long)]
    pub budget: usize,
    /// Stop the selection when an option's observed mean reward r reaches
    /// h − (1 − F)·|h|, h the best healthy mean reward (Cully et al. 2015's α).
    #[arg(long, default_value_t = DEFAULT_FRACTION, allow_hyphen_values = true)]
    pub fraction: f64,
    /// Fine-tune the policy on the changed task for this many iterations after the selection.
    #[arg(long, value_name = "I")]
    pub finetune: Option<usize>,
    /// New samples per fine-tuning iteration [default: 500, thesis §5].
    #[arg(long, value_name = "S")]
    pub samples: Option<usize>,
    /// The fine-tuning learner (reps, hireps, lhireps-em, lhireps) [default: the run's].
    #[arg(long)]
    pub algo: Option<String>,
    /// Episodes of each evaluation (the healthy predictions, the fresh evaluations on the
    /// changed arm).
    #[arg(long, default_value_t = DEFAULT_EVAL_EPISODES)]
    pub episodes: usize,
    /// Seed of every draw.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory: adapt.json, healthy.json, run.json (and finetuned_policy.json).
    #[arg(long)]
    pub out: PathBuf,
}

/// The fine-tuning's learner: `--algo`, else the run's, else LHiREPS (the thesis's method).
fn learner(args: &AdaptArgs, run: Option<&Algorithm>) -> Result<Algorithm> {
    match (&args.algo, run) {
        (Some(label), _) => Algorithm::from_label(label).map_err(|e| match e {
            Error::InvalidParameter { value, reason, .. } => Error::InvalidParameter {
                name: "--algo",
                value,
                reason,
            },
            other => other,
        }),
        (None, Some(run)) => Ok(run.clone()),
        (None, None) => Algorithm::from_label("lhireps"),
    }
}

fn urdf_fingerprint(config: &ReachTaskConfig) -> Result<String> {
    let bytes = std::fs::read(&config.urdf).map_err(|e| Error::io(&config.urdf, e))?;
    Ok(fingerprint(&bytes))
}

fn json_value<T: Serialize>(value: &T, what: &str) -> Result<serde_json::Value> {
    serde_json::to_value(value).map_err(|e| Error::Serialization {
        what: what.into(),
        reason: e.to_string(),
    })
}

/// What `adapt.json` holds: the report and the healthy evaluation's ranking.
#[derive(Serialize)]
struct AdaptRecord<'a> {
    #[serde(flatten)]
    report: &'a AdaptReport,
    healthy_ranking: Vec<usize>,
}

/// Runs `versatile adapt`.
///
/// # Errors
/// Bad flags (a budget of 0, `--samples` without `--finetune`, a fraction outside [0, 1]), a
/// policy or task that cannot be read or does not fit the arm, an output directory of other
/// settings, an episode or update that fails.
pub fn run(args: &AdaptArgs) -> Result<()> {
    if args.samples.is_some() && args.finetune.is_none() {
        return Err(Error::invalid(
            "--samples",
            args.samples.unwrap_or_default(),
            "only used with --finetune I",
        ));
    }
    let source = load_policy(&args.policy, args.trial)?;
    let finetune = args
        .finetune
        .map(|iterations| -> Result<FineTune> {
            Ok(FineTune {
                learner: learner(args, source.algorithm.as_ref())?,
                iterations,
                samples: args.samples.unwrap_or(500),
            })
        })
        .transpose()?;
    let config = AdaptConfig {
        budget: args.budget,
        fraction: args.fraction,
        eval: EvalConfig {
            episodes: args.episodes,
            seed: args.seed,
        },
        finetune,
    };
    config.validate().map_err(name_flag)?;
    config
        .validate_finetune(source.policy.len())
        .map_err(name_flag)?;
    let healthy_config = reach_config(&source, None, None, args.backend)?;
    let changed_config = reach_config(
        &source,
        args.task.as_deref(),
        Some(&args.urdf),
        args.backend,
    )?;
    let healthy_task = ReachTask::new(healthy_config.clone())?;
    let changed_task = ReachTask::new(changed_config.clone())?;
    for w in changed_task.warnings() {
        eprintln!("warning: changed arm: {w}");
    }
    check_fits_arm(&healthy_task, &source.policy)?;
    check_fits_arm(&changed_task, &source.policy)?;
    let policy_bytes = serde_json::to_vec(&source.policy).map_err(|e| Error::Serialization {
        what: "policy".into(),
        reason: e.to_string(),
    })?;
    let settings = serde_json::json!({
        "policy": source.file.display().to_string(),
        "trial": source.trial,
        "policy_fingerprint": fingerprint(&policy_bytes),
        "healthy_task": json_value(&healthy_config, "task configuration")?,
        "changed_task": json_value(&changed_config, "task configuration")?,
        "healthy_urdf_fingerprint": urdf_fingerprint(&healthy_config)?,
        "changed_urdf_fingerprint": urdf_fingerprint(&changed_config)?,
        "adapt": json_value(&config, "adapt settings")?,
    });
    prepare_settings_dir(&args.out, "adapt", &settings, args.seed, &OUTPUTS)?;
    if source.task.is_none() {
        eprintln!(
            "note: {} does not say which task it was trained on; the healthy predictions are \
             those of the default reaching task on {}",
            source.file.display(),
            healthy_config.urdf.display()
        );
    }
    let healthy =
        evaluate_options(&healthy_task, &source.policy, &config.eval).map_err(name_flag)?;
    println!(
        "healthy predictions ({} on `{}`, {} episodes per option):",
        healthy_task.simulator_name(),
        healthy_task.chain().name(),
        config.eval.episodes
    );
    print!("{}", crate::eval_cmd::table(&healthy));
    let report = adapt(&changed_task, &source.policy, &healthy, &config).map_err(name_flag)?;
    println!("{}", trace(&report, args.budget, &changed_task, &healthy));
    write_outputs(args, &healthy, &report)
}

fn write_outputs(args: &AdaptArgs, healthy: &OptionsReport, report: &AdaptReport) -> Result<()> {
    let dir = &args.out;
    records::write_atomic(
        &dir.join("healthy.json"),
        &records::to_json(healthy, "healthy evaluation")?,
    )?;
    if let Some(policy) = &report.finetuned_policy {
        records::write_atomic(
            &dir.join("finetuned_policy.json"),
            &records::to_json(policy, "fine-tuned policy")?,
        )?;
    }
    let record = AdaptRecord {
        report,
        healthy_ranking: healthy.ranking(),
    };
    records::write_atomic(
        &dir.join("adapt.json"),
        &records::to_json(&record, "adapt.json")?,
    )?;
    eprintln!("results in {}", dir.display());
    Ok(())
}

/// The selection trace (option tried, reward) and the summary.
fn trace(report: &AdaptReport, budget: usize, task: &ReachTask, healthy: &OptionsReport) -> String {
    use std::fmt::Write as _;
    let mut out = format!(
        "selection on `{}` (threshold {:.2}: the best healthy mean reward {:.2} of option {}):\n",
        task.chain().name(),
        report.threshold,
        healthy.options[report.healthy_best_option].mean_reward,
        report.healthy_best_option
    );
    for t in &report.trace {
        let _ = writeln!(
            out,
            "  episode {:>3}: option {} (predicted {:.2}) at s = {:.3}: reward {:.2}",
            t.episode,
            t.option,
            t.prediction,
            t.context.first().copied().unwrap_or(f64::NAN),
            t.reward
        );
    }
    let rate = |r: Option<f64>| r.map_or_else(|| "-".into(), |r| format!("{:.0} %", 100.0 * r));
    let _ = writeln!(
        out,
        "stopped: {} after {} of {} episodes; selected option {} (healthy {:.2})",
        match report.stop {
            versatile::experiment::SelectionStop::Threshold => "threshold reached",
            versatile::experiment::SelectionStop::Budget => "budget spent",
        },
        report.episodes_used,
        budget,
        report.selected_option,
        report.reward_healthy
    );
    let _ = writeln!(
        out,
        "on the changed arm ({} fresh episodes each): healthy-best option {} {:.2} (success {}), \
         selected option {} {:.2} (success {})",
        healthy.episodes,
        report.healthy_best_option,
        report.reward_before,
        rate(report.success_before),
        report.selected_option,
        report.reward_selected,
        rate(report.success_selected)
    );
    if let Some(r) = report.reward_finetuned {
        let _ = writeln!(
            out,
            "fine-tuned ({} episodes): selected option {} {r:.2} (success {})",
            report.finetune_episodes,
            report.selected_option,
            rate(report.success_finetuned)
        );
    }
    out
}
