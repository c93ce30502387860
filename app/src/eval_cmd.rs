//! `versatile eval`: every option of a trained policy on an arm and a task, as a table, as JSON
//! and as a figure of the best options' movements.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::Args;
use nalgebra::DVector;
use serde::Serialize;
use versatile::experiment::{
    evaluate_options, records, EvalConfig, OptionsReport, DEFAULT_EVAL_EPISODES,
};
use versatile::policy::MixedOptions;
use versatile::robot::Backend;
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask};
use versatile::{Error, Result};

use crate::plot::{Color, Legend, Polyline, TrajectoryPlot};
use crate::policy_source::{check_fits_arm, load_policy, reach_config, PolicySource};

/// `versatile eval --policy DIR`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The results directory of a training run (its policies.json and run.json, whose task
    /// the --urdf, --task and --backend flags override), or a policy JSON file (then the task
    /// is --task's or the defaults).
    #[arg(long)]
    pub policy: PathBuf,
    /// Which trial's policy [default: 0].
    #[arg(long)]
    pub trial: Option<usize>,
    /// The arm's URDF, instead of the run's (e.g. a damaged arm).
    #[arg(long)]
    pub urdf: Option<PathBuf>,
    /// A task file (TOML or JSON), instead of the run's task.
    #[arg(long)]
    pub task: Option<PathBuf>,
    /// The simulator, instead of the run's: rapier or analytic.
    #[arg(long)]
    pub backend: Option<Backend>,
    /// Episodes per option for each pass (mean action, sampled actions).
    #[arg(long, default_value_t = DEFAULT_EVAL_EPISODES)]
    pub episodes: usize,
    /// Seed of the contexts and the sampled actions.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Also write the evaluation as JSON here (and the figure as eval.svg beside it).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the figure of the best options' movements here.
    #[arg(long)]
    pub svg: Option<PathBuf>,
}

/// What `--json` writes: the evaluation and where the policy and the task came from.
#[derive(Serialize)]
struct EvalRecord<'a> {
    policy: String,
    trial: Option<usize>,
    task_config: serde_json::Value,
    #[serde(flatten)]
    report: &'a OptionsReport,
}

/// Names the flag behind a library error.
pub(crate) fn name_flag(error: Error) -> Error {
    match error {
        Error::InvalidParameter {
            name,
            value,
            reason,
        } => {
            let flag = match name {
                "episodes" => "--episodes",
                "budget" => "--budget",
                "fraction" => "--fraction",
                "samples" => "--samples",
                "iterations" => "--finetune",
                other => other,
            };
            Error::InvalidParameter {
                name: flag,
                value,
                reason,
            }
        }
        other => other,
    }
}

fn json_value<T: Serialize>(value: &T, what: &str) -> Result<serde_json::Value> {
    serde_json::to_value(value).map_err(|e| Error::Serialization {
        what: what.into(),
        reason: e.to_string(),
    })
}

/// Runs `versatile eval`.
///
/// # Errors
/// A policy or task that cannot be read, a policy that does not fit the task, an episode that
/// fails, an output that cannot be written.
pub fn run(args: &EvalArgs) -> Result<()> {
    let config = EvalConfig {
        episodes: args.episodes,
        seed: args.seed,
    };
    config.validate().map_err(name_flag)?;
    let source = load_policy(&args.policy, args.trial)?;
    let svg = args
        .svg
        .clone()
        .or_else(|| args.json.as_ref().map(|j| j.with_file_name("eval.svg")));
    if source.task.as_deref() == Some("gaussian") {
        return gaussian(args, &source, &config, svg.as_deref());
    }
    let task_config = reach_config(
        &source,
        args.task.as_deref(),
        args.urdf.as_deref(),
        args.backend,
    )?;
    let task = ReachTask::new(task_config.clone())?;
    for w in task.warnings() {
        eprintln!("warning: {w}");
    }
    check_fits_arm(&task, &source.policy)?;
    let report = evaluate_options(&task, &source.policy, &config).map_err(name_flag)?;
    println!(
        "{}",
        heading(
            &source,
            &format!(
                "reaching task on `{}` ({}), {}",
                task.chain().name(),
                task.simulator_name(),
                task_config.urdf.display()
            ),
            &report
        )
    );
    print!("{}", table(&report));
    if let Some(path) = &args.json {
        write_record(
            path,
            &source,
            json_value(&task_config, "task configuration")?,
            &report,
        )?;
        eprintln!("evaluation in {}", path.display());
    }
    if let Some(path) = &svg {
        write_figure(&task, &source.policy, &report, path)?;
        eprintln!("figure in {}", path.display());
    }
    Ok(())
}

fn gaussian(
    args: &EvalArgs,
    source: &PolicySource,
    config: &EvalConfig,
    svg: Option<&Path>,
) -> Result<()> {
    for (flag, given) in [
        ("--urdf", args.urdf.is_some()),
        ("--task", args.task.is_some()),
        ("--backend", args.backend.is_some()),
        ("--svg", svg.is_some() && args.svg.is_some()),
    ] {
        if given {
            return Err(Error::invalid(
                flag,
                "given",
                "the policy was trained on the Gaussian Task, which has no arm",
            ));
        }
    }
    let task_config: GaussianTaskConfig = match &source.task_config {
        Some(value) => serde_json::from_value(value.clone()).map_err(|e| Error::ResultsFile {
            path: source.file.with_file_name("run.json").display().to_string(),
            reason: format!("its task_config is not the Gaussian Task's: {e}"),
        })?,
        None => GaussianTaskConfig::default(),
    };
    let task = GaussianTask::new(task_config.clone())?;
    let report = evaluate_options(&task, &source.policy, config).map_err(name_flag)?;
    println!("{}", heading(source, "Gaussian Task", &report));
    print!("{}", table(&report));
    if let Some(path) = &args.json {
        write_record(
            path,
            source,
            json_value(&task_config, "task configuration")?,
            &report,
        )?;
        eprintln!("evaluation in {}", path.display());
    }
    Ok(())
}

fn write_record(
    path: &Path,
    source: &PolicySource,
    task_config: serde_json::Value,
    report: &OptionsReport,
) -> Result<()> {
    let record = EvalRecord {
        policy: source.file.display().to_string(),
        trial: source.trial,
        task_config,
        report,
    };
    records::write_atomic(path, &records::to_json(&record, "evaluation")?)
}

fn heading(source: &PolicySource, task: &str, report: &OptionsReport) -> String {
    let trial = source
        .trial
        .map_or_else(String::new, |t| format!(", trial {t}"));
    format!(
        "policy {}{trial}: {} options on the {task}\n{} episodes per option and pass, seed {}; \
         reward = mean-action episodes (what a deployed robot executes), sampled = actions \
         drawn from the option",
        source.file.display(),
        report.options.len(),
        report.episodes,
        report.seed
    )
}

/// A number for the table: fixed-point when it reads well, else scientific.
fn num(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e6 || x.abs() < 1e-2) {
        format!("{x:.3e}")
    } else {
        format!("{x:.2}")
    }
}

/// One row per option: live, p(o), reward ± std, success rate, sampled reward ± std, terms.
#[must_use]
pub fn table(report: &OptionsReport) -> String {
    let terms: Vec<&str> = report
        .options
        .first()
        .map(|o| o.terms.0.iter().map(|t| t.name.as_str()).collect())
        .unwrap_or_default();
    let mut out = format!(
        "{:>6}  {:>4}  {:>7}  {:>22}  {:>7}  {:>22}",
        "option", "live", "p(o)", "reward ± std", "success", "sampled reward ± std"
    );
    for t in &terms {
        let _ = write!(out, "  {t:>20}");
    }
    out.push('\n');
    for o in &report.options {
        let success = o
            .success_rate
            .map_or_else(|| "-".to_string(), |r| format!("{:.0} %", 100.0 * r));
        let _ = write!(
            out,
            "{:>6}  {:>4}  {:>7.3}  {:>22}  {:>7}  {:>22}",
            o.option,
            if o.live { "yes" } else { "no" },
            o.gating_probability,
            format!("{} ± {}", num(o.mean_reward), num(o.std_reward)),
            success,
            format!(
                "{} ± {}",
                num(o.sampled_mean_reward),
                num(o.sampled_std_reward)
            ),
        );
        for t in &terms {
            let v = o.terms.get(t).map_or_else(|| "-".to_string(), num);
            let _ = write!(out, "  {v:>20}");
        }
        out.push('\n');
    }
    match report.best_option {
        Some(b) => {
            let _ = writeln!(
                out,
                "best option: {b} (mean reward {})",
                num(report.options[b].mean_reward)
            );
        }
        None => out.push_str("best option: none (no live option)\n"),
    }
    out
}

/// The figure: at the middle of the context range, the start pose, and for the three best
/// live options their mean action's tip path and final pose; the via-points.
///
/// # Errors
/// A rollout that fails, or the file cannot be written.
pub fn write_figure(
    task: &ReachTask,
    policy: &MixedOptions,
    report: &OptionsReport,
    path: &Path,
) -> Result<()> {
    let (lo, hi) = task.config().context_range;
    let s = 0.5 * (lo + hi);
    let chain = task.chain();
    let pose = |q: &[f64]| -> Result<Vec<(f64, f64)>> {
        let mut points: Vec<(f64, f64)> = chain.body_poses(q)?.iter().map(|b| (b.x, b.y)).collect();
        let tip = chain.tip_position(q)?;
        points.push((tip[0], tip[1]));
        Ok(points)
    };
    let mut plot = TrajectoryPlot::new()
        .title(format!(
            "{} ({}): mean movements of the best options at s = {s:.2}",
            chain.name(),
            task.simulator_name()
        ))
        .x_label("x [m]")
        .y_label("y [m]")
        .equal_aspect(true)
        .legend(Legend::Auto)
        .line(
            Polyline::new("start pose", pose(&task.start_pose(s))?)
                .color(Color::GREY)
                .opacity(0.7)
                .vertex_markers(3.0),
        );
    let mut worker = versatile::task::Task::worker(task)?;
    let context = DVector::from_element(1, s);
    for o in report.ranking().into_iter().take(3) {
        let x = versatile::task::Task::policy_context(task, &context);
        let mean = policy.options()[o].mean(&policy.option_features().of(x.as_slice()));
        let rollout = task.rollout(&mut worker, &context, &mean)?;
        let success = match versatile::task::Task::success(task, &rollout.evaluation) {
            Some(true) => ", reaches",
            Some(false) => ", misses",
            None => "",
        };
        let color = Color::palette(o);
        plot = plot.line(
            Polyline::new(
                format!(
                    "option {o}: R {}{success} (mean over contexts {})",
                    num(rollout.evaluation.reward),
                    num(report.options[o].mean_reward)
                ),
                rollout.tip.iter().map(|t| (t[0], t[1])),
            )
            .color(color)
            .width(1.5),
        );
        if let Some(last) = rollout.joints.last() {
            plot = plot.line(
                Polyline::new("", pose(last)?)
                    .color(color)
                    .opacity(0.5)
                    .vertex_markers(2.5),
            );
        }
    }
    crate::arm_figure::task_geometry(plot, task).write_svg(path)
}
