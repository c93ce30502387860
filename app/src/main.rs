//! The `versatile` command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use versatile::experiment::{run_experiment, NoObserver, Observer, Output, RunConfig};
use versatile::learner::Algorithm;
use versatile::robot::{describe, fk_json, write_simulation_csv, Backend, PlanarChain};
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig};
use versatile::{Error, Result};
use versatile_app::gaussian_init::GaussianInitArgs;
use versatile_app::progress::ProgressBarObserver;
use versatile_app::reproduce::{GridTask, ReproduceConfig};

// rapier allocates and frees small buffers on every step; mimalloc serves them faster than
// glibc's malloc (feature `mimalloc`, on by default; results are the same bits either way).
#[cfg(feature = "mimalloc")]
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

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
    #[command(
        mut_arg("iterations", |a| a.help("Iterations per trial [default: 70, thesis §5.1]")),
        mut_arg("out", |a| a.help("Results directory [default: results/gaussian]"))
    )]
    Gaussian(GaussianArgs),
    /// Train on the planar reaching task of thesis §5.2; also draws arm.svg.
    #[command(
        mut_arg("iterations", |a| a.help("Iterations per trial [default: 100, thesis §5.2]")),
        mut_arg("out", |a| a.help("Results directory [default: results/reach]"))
    )]
    Reach(ReachArgs),
    /// Load a planar URDF and describe it; optionally print FK or a passive simulation.
    Robot(RobotArgs),
    /// Write a damaged copy of a planar URDF: stuck or offset joints, longer links, weaker
    /// motors, payloads.
    Damage(versatile_app::damage_cmd::DamageArgs),
    /// Run the thesis's §5 grids and write their figures and REPRODUCTION.md.
    Reproduce(ReproduceArgs),
    /// Compare two `reproduce` results directories (e.g. the two backends) configuration by
    /// configuration: Welch and Mann–Whitney tests per final metric, Holm-adjusted.
    Compare(CompareArgs),
    /// Evaluate every option of a trained policy on an arm and a task (e.g. a damaged arm).
    Eval(versatile_app::eval_cmd::EvalArgs),
    /// Pick the backup option of a trained policy that still works on a changed arm, within a
    /// budget of episodes; optionally fine-tune it.
    Adapt(versatile_app::adapt_cmd::AdaptArgs),
    /// Train every learner on the healthy arm and measure how its backups recover from damages
    /// and task changes (writes DAMAGE.md).
    Study(versatile_app::study_cmd::StudyArgs),
}

/// `versatile compare FIRST SECOND`.
#[derive(Args)]
struct CompareArgs {
    /// The first results directory.
    first: PathBuf,
    /// The second results directory.
    second: PathBuf,
    /// Compare only this task's configurations (`gaussian` or `reach`).
    #[arg(long)]
    task: Option<String>,
    /// Also write the comparison as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Fewest trials per side for a metric to be tested; rows with fewer are shown as "too few
    /// trials" and left out of the verdict (default 5: below it only Welch's test, on variances
    /// from 2–4 values, could call two runs different).
    #[arg(long, default_value_t = versatile_app::compare::DEFAULT_MIN_TRIALS)]
    min_trials: usize,
}

/// Which grid `versatile reproduce` runs.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Grid {
    /// Gaussian Task: HiREPS, LHiREPS-EM, LHiREPS × K = 5, 10, 20; 70 iterations.
    Gaussian,
    /// Reaching task: HiREPS, LHiREPS-EM, LHiREPS × K = 2, 5, 10; 100 iterations.
    Reach,
    /// Gaussian Task, K = 10: HiREPS, LHiREPS-EM, LHiREPS × initial option std 0.5, 1.0, 1.5,
    /// 2.5 (the sensitivity to the initial width); not sharded.
    GaussianWidth,
    /// LHiREPS-plus against LHiREPS-EM and LHiREPS: Gaussian Task K = 10, reaching task K = 5
    /// and 10, paired by trial seed; not sharded.
    Plus,
    /// Both grids, the width grid and the plus grid (with --shard: both grids only).
    All,
    /// Run nothing: rebuild summary.json, the figures and REPRODUCTION.md from DIR.
    Report,
}

/// `versatile reproduce GRID`.
#[derive(Args)]
struct ReproduceArgs {
    /// The grid.
    grid: Grid,
    /// Trials per configuration.
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Results directory: one subdirectory per configuration, figures/, summary.json, REPRODUCTION.md.
    #[arg(long, default_value = "results/reproduce")]
    out: PathBuf,
    /// The reaching task's simulator: rapier (reference) or analytic (fast).
    #[arg(long, default_value = "rapier")]
    backend: Backend,
    /// Continue an interrupted run: trials already finished in DIR are loaded, not run again.
    #[arg(long)]
    resume: bool,
    /// The reaching task's arm.
    #[arg(long, default_value = "robots/planar_3link.urdf")]
    urdf: PathBuf,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Also write ROOT/REPRODUCTION.md with the figures copied to ROOT/docs/figures/.
    #[arg(long, value_name = "ROOT")]
    publish: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Run only shard I of N (I from 0): its share of the (configuration, trial) pairs, for one
    /// task of a cluster array job; merge the shards with `reproduce report --from DIR...`.
    #[arg(long, value_name = "I/N")]
    shard: Option<versatile_app::grid::Shard>,
    /// With `report`: merge these shard directories into --out, then build the report there.
    #[arg(long, value_name = "DIR", num_args = 1..)]
    from: Vec<PathBuf>,
    /// Iterations per trial instead of the thesis's (tests, quick looks).
    #[arg(long, hide = true)]
    iterations: Option<usize>,
    /// New samples per iteration (tests, quick looks).
    #[arg(long, hide = true, default_value_t = 500)]
    samples: usize,
    /// The Gaussian grid's initial options (the width grid takes only the mean range).
    #[command(flatten)]
    init: GaussianInitArgs,
}

/// `versatile gaussian`: the training options plus the initial options.
#[derive(Args)]
struct GaussianArgs {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    init: GaussianInitArgs,
}

/// `versatile reach`: the training options plus the task, the arm and the simulator.
#[derive(Args)]
struct ReachArgs {
    #[command(flatten)]
    run: RunArgs,
    /// A task file (TOML or JSON, e.g. robots/planar_2link.task.toml); keys it omits take
    /// their defaults (docs/defaults.md).
    #[arg(long)]
    task: Option<PathBuf>,
    /// The arm's URDF; replaces the task file's `urdf` [default: the task file's, else
    /// robots/planar_3link.urdf]
    #[arg(long)]
    urdf: Option<PathBuf>,
    /// Simulator: rapier (reference) or analytic (fast); replaces the task file's
    /// `sim.backend` [default: the task file's, else rapier]
    #[arg(long)]
    backend: Option<Backend>,
    /// Episodes simulated together in one batch (1 to 256): SIMD lanes of the analytic
    /// backend, arms of one rapier world. Only the speed changes, never a result. Replaces
    /// the task file's `sim.lanes` [default: the task file's, else 32]
    #[arg(long)]
    lanes: Option<usize>,
}

/// `versatile robot PATH`.
#[derive(Args)]
struct RobotArgs {
    /// The URDF file.
    path: PathBuf,
    /// Print forward kinematics (JSON) at these joint angles (rad), one per joint, e.g.
    /// `--fk 0,0.5,-0.5`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    fk: Option<Vec<f64>>,
    /// Print a passive simulation of this many seconds as CSV, streamed as it runs (needs --q0;
    /// at most 10 million steps).
    #[arg(long, allow_hyphen_values = true)]
    simulate: Option<f64>,
    /// Start angles of the simulation (rad), one per joint, e.g. `--q0 1.57,0,0`.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    q0: Option<Vec<f64>>,
    /// Gravity of the simulation in the URDF root frame (m/s²), e.g. `--gravity 0,-9.81,0`.
    /// Default: none.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    gravity: Option<Vec<f64>>,
    /// Simulation step (s). Default 0.01 (the reaching task's control step).
    #[arg(long, allow_hyphen_values = true)]
    dt: Option<f64>,
    /// Simulator: rapier or analytic. Default rapier (the reference backend).
    #[arg(long)]
    backend: Option<Backend>,
}

/// A learner, as typed on the command line (any case).
#[derive(Clone, Copy, PartialEq, Eq, Debug, clap::ValueEnum)]
enum AlgoArg {
    /// Episodic contextual REPS (thesis §2.2): one option.
    Reps,
    /// HiREPS (thesis §2.3).
    Hireps,
    /// LHiREPS, EM variant (thesis §4).
    LhirepsEm,
    /// LHiREPS, non-EM variant (thesis §4).
    Lhireps,
    /// LHiREPS, non-EM step solved to its KKT point (docs/non-em.md).
    LhirepsExact,
    /// K independent REPS runs, one per option, sharing the episodes (a baseline for diversity).
    RepsIndependent,
    /// LHiREPS-EM plus a birth–death step that re-initialises redundant options (beyond the
    /// thesis; docs/lhireps-plus.md).
    LhirepsPlus,
}

impl AlgoArg {
    fn label(self) -> &'static str {
        match self {
            Self::Reps => "reps",
            Self::Hireps => "hireps",
            Self::LhirepsEm => "lhireps-em",
            Self::Lhireps => "lhireps",
            Self::LhirepsExact => "lhireps-exact",
            Self::RepsIndependent => "reps-independent",
            Self::LhirepsPlus => "lhireps-plus",
        }
    }
}

/// Options shared by every training command.
#[derive(Args)]
struct RunArgs {
    /// Learner.
    #[arg(long, value_enum, ignore_case = true, default_value_t = AlgoArg::Lhireps)]
    algo: AlgoArg,
    /// Number of options K [default: 10; 1 for reps].
    #[arg(long)]
    options: Option<usize>,
    /// Independent trials (thesis §5: 20).
    #[arg(long, default_value_t = 20)]
    trials: usize,
    /// Iterations per trial.
    #[arg(long)]
    iterations: Option<usize>,
    /// New samples per iteration (the previous iteration's are reused as well; thesis §5: 500).
    #[arg(long, default_value_t = 500)]
    samples: usize,
    /// Master seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Results directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Every KL bound ε (thesis §5: 0.5).
    #[arg(long, allow_hyphen_values = true)]
    epsilon: Option<f64>,
    /// LHiREPS only: the options' KL bound ε_o [default: --epsilon].
    #[arg(long, allow_hyphen_values = true)]
    option_epsilon: Option<f64>,
    /// Continue the run in the results directory: trials already finished there are loaded, not
    /// run again (the directory must have been made with the same settings).
    #[arg(long)]
    resume: bool,
    /// Stop the run when an update fails (a dual that does not converge, a bound the batch cannot
    /// meet). Default: keep the old policy for that iteration, record a warning and go on.
    #[arg(long)]
    strict: bool,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// A KL bound typed on the command line: finite and positive.
fn check_bound(flag: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::invalid(
            flag,
            value,
            "a KL bound must be finite and > 0",
        ))
    }
}

impl RunArgs {
    fn config(&self, default_iterations: usize) -> Result<RunConfig> {
        let mut algorithm = Algorithm::from_label(self.algo.label())?;
        if let Some(e) = self.epsilon {
            algorithm = algorithm.with_epsilon(check_bound("--epsilon", e)?);
        }
        if let Some(e) = self.option_epsilon {
            let e = check_bound("--option-epsilon", e)?;
            match &mut algorithm {
                Algorithm::Lhireps(c) => c.option_epsilon = e,
                Algorithm::LhirepsPlus(c) => c.lhireps.option_epsilon = e,
                other => {
                    return Err(Error::invalid(
                        "--option-epsilon",
                        e,
                        format!(
                            "only LHiREPS (lhireps, lhireps-em, lhireps-exact) has a separate option bound; \
                             {} has one bound, set it with --epsilon",
                            other.label()
                        ),
                    ))
                }
            }
        }
        let default_options = if self.algo == AlgoArg::Reps { 1 } else { 10 };
        let config = RunConfig {
            algorithm,
            options: self.options.unwrap_or(default_options),
            trials: self.trials,
            iterations: self.iterations.unwrap_or(default_iterations),
            samples: self.samples,
            reuse_previous: true,
            seed: self.seed,
            strict: self.strict,
        };
        config.validate().map_err(|e| self.name_flag(e))?;
        Ok(config)
    }

    /// Names the command-line flag behind a configuration error (`--epsilon` rather than the
    /// `option_epsilon` it was copied into).
    fn name_flag(&self, error: Error) -> Error {
        let Error::InvalidParameter {
            name,
            value,
            reason,
        } = error
        else {
            return error;
        };
        let flag = match name {
            "option_epsilon" if self.option_epsilon.is_some() => "--option-epsilon",
            "epsilon" | "option_epsilon" | "gating_epsilon" if self.epsilon.is_some() => {
                "--epsilon"
            }
            "options" => "--options",
            "samples" => "--samples",
            "trials" => "--trials",
            "iterations" => "--iterations",
            other => other,
        };
        Error::InvalidParameter {
            name: flag,
            value,
            reason,
        }
    }
}

/// What `train` writes besides the run loop's files.
trait AfterTraining<T> {
    fn write(
        &self,
        task: &T,
        result: &versatile::experiment::ExperimentResult,
        out: &std::path::Path,
    ) -> Result<()>;
}

/// Nothing more.
struct NothingMore;
impl<T> AfterTraining<T> for NothingMore {
    fn write(
        &self,
        _: &T,
        _: &versatile::experiment::ExperimentResult,
        _: &std::path::Path,
    ) -> Result<()> {
        Ok(())
    }
}

fn train<T: versatile::task::Task>(
    task: &T,
    task_json: serde_json::Value,
    args: &RunArgs,
    default_iterations: usize,
    default_out: &str,
    after: &dyn AfterTraining<T>,
) -> Result<()> {
    let config = args.config(default_iterations)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(default_out));
    let output = Output {
        dir: Some(out.clone()),
        resume: args.resume,
        log_warnings: true,
    };
    let observer: Box<dyn Observer> = if args.quiet {
        Box::new(NoObserver)
    } else {
        Box::new(ProgressBarObserver::new())
    };
    let result = run_experiment(task, &task_json, &config, &output, observer.as_ref())?;
    if result.resumed_trials > 0 {
        eprintln!(
            "resumed: {} of {} trials were already finished in {} and were not run again",
            result.resumed_trials,
            config.trials,
            out.display()
        );
    }
    let warnings: usize = result.trials.iter().map(|t| t.warnings.len()).sum();
    if warnings > 0 {
        eprintln!(
            "{warnings} warnings in all, every one in {}",
            out.join("warnings.csv").display()
        );
    }
    after.write(task, &result, &out)?;
    println!("{}", json_text(&result.summary, "summary")?);
    eprintln!("results in {}", out.display());
    Ok(())
}

fn json_text<T: serde::Serialize>(value: &T, what: &str) -> Result<String> {
    serde_json::to_string_pretty(value).map_err(|e| Error::Serialization {
        what: what.into(),
        reason: e.to_string(),
    })
}

fn json_value<T: serde::Serialize>(value: &T, what: &str) -> Result<serde_json::Value> {
    serde_json::to_value(value).map_err(|e| Error::Serialization {
        what: what.into(),
        reason: e.to_string(),
    })
}

fn gaussian(args: &GaussianArgs) -> Result<()> {
    let task_config = args.init.apply(GaussianTaskConfig::default())?;
    let task = GaussianTask::new(task_config.clone())?;
    let task_json = json_value(&task_config, "task configuration")?;
    train(
        &task,
        task_json,
        &args.run,
        70,
        "results/gaussian",
        &NothingMore,
    )
}

/// `arm.svg` of the first trial's policy, as the reach example draws it.
struct ArmFigure;
impl AfterTraining<ReachTask> for ArmFigure {
    fn write(
        &self,
        task: &ReachTask,
        result: &versatile::experiment::ExperimentResult,
        out: &std::path::Path,
    ) -> Result<()> {
        if let Some(first) = result.trials.first() {
            let path = out.join("arm.svg");
            versatile_app::write_arm_figure(task, &first.policy, &path)?;
            eprintln!("arm figure of trial 0: {}", path.display());
        }
        Ok(())
    }
}

fn reach(args: &ReachArgs) -> Result<()> {
    let mut task_config = match &args.task {
        Some(path) => ReachTaskConfig::from_file(path)?,
        None => ReachTaskConfig::default(),
    };
    if let Some(urdf) = &args.urdf {
        task_config.urdf.clone_from(urdf);
    }
    if let Some(backend) = args.backend {
        task_config.sim.backend = backend;
    }
    if let Some(lanes) = args.lanes {
        task_config.sim.lanes = Some(lanes);
    }
    let task = ReachTask::new(task_config.clone())?;
    for w in task.warnings() {
        eprintln!("warning: {w}");
    }
    // Training cannot succeed on these; the first is the error, the others are listed.
    let problems = task.feasibility();
    for problem in problems.iter().skip(1) {
        eprintln!("also infeasible: {problem}");
    }
    // An arm shipped with a task file of its own (robots/<arm>.task.toml): say so.
    let own_task = task_config.urdf.with_extension("task.toml");
    if !problems.is_empty() && args.task.is_none() && own_task.is_file() {
        eprintln!(
            "hint: {} describes a task this arm can do: --task {}",
            own_task.display(),
            own_task.display()
        );
    }
    task.check_feasible()?;
    let task_json = json_value(&task_config, "task configuration")?;
    train(
        &task,
        task_json,
        &args.run,
        100,
        "results/reach",
        &ArmFigure,
    )
}

fn reproduce(args: &ReproduceArgs) -> Result<()> {
    let command = std::env::args()
        .skip(1)
        .fold("versatile".to_string(), |a, b| a + " " + &b);
    if args.grid != Grid::Report && !args.from.is_empty() {
        return Err(Error::invalid(
            "--from",
            args.from[0].display(),
            "only `reproduce report` merges shard directories",
        ));
    }
    if args.grid == Grid::Report {
        if args.init.any() {
            return Err(Error::invalid(
                "--init-std/--init-mean-low/--init-mean-high",
                "report",
                "a report runs nothing: it shows the initial options its results were made with",
            ));
        }
        if args.shard.is_some() {
            return Err(Error::invalid(
                "--shard",
                "report",
                "a report is built from every shard: use --from DIR... instead",
            ));
        }
        let (summaries, figures) = if args.from.is_empty() {
            versatile_app::reproduce::rebuild(&args.out, args.publish.as_deref())?
        } else {
            versatile_app::merge::merge(&args.from, &args.out, args.publish.as_deref(), &command)?
        };
        eprintln!(
            "{} configurations, {} figures; wrote {}",
            summaries.len(),
            figures.len(),
            args.out.join("REPRODUCTION.md").display()
        );
        return Ok(());
    }
    let tasks = match args.grid {
        Grid::Gaussian => vec![GridTask::Gaussian],
        Grid::Reach => vec![GridTask::Reach],
        Grid::GaussianWidth | Grid::Plus => Vec::new(),
        _ => vec![GridTask::Gaussian, GridTask::Reach],
    };
    if args.init.any() && args.grid == Grid::Reach {
        return Err(Error::invalid(
            "--init-std/--init-mean-low/--init-mean-high",
            "reach",
            "these set the Gaussian Task's initial options; the reaching grid has none of them",
        ));
    }
    if args.init.init_std.is_some() && args.grid == Grid::GaussianWidth {
        return Err(Error::invalid(
            "--init-std",
            "gaussian-width",
            "the width grid runs every width of its own (0.5, 1.0, 1.5, 2.5)",
        ));
    }
    let gaussian = args.init.apply(GaussianTaskConfig::default())?;
    let config = ReproduceConfig {
        tasks,
        trials: args.trials,
        iterations: args.iterations,
        samples: args.samples,
        seed: args.seed,
        out: args.out.clone(),
        backend: args.backend,
        urdf: args.urdf.clone(),
        resume: args.resume,
        progress: !args.quiet,
        command,
        publish: args.publish.clone(),
        shard: args.shard,
        gaussian,
        width_grid: matches!(args.grid, Grid::GaussianWidth | Grid::All),
        plus_grid: matches!(args.grid, Grid::Plus | Grid::All),
    };
    let report = versatile_app::reproduce::reproduce(&config)?;
    for g in &report.grids {
        if g.resumed_trials > 0 {
            eprintln!(
                "resumed: {} trials of the {} grid were already finished in {} and were not run again",
                g.resumed_trials,
                g.task,
                args.out.display()
            );
        }
        eprintln!("{}: {:.1} s", g.task, g.wall_seconds);
        for (cell, error) in &g.failed {
            eprintln!("FAILED {cell}: {error}");
        }
    }
    if let Some(shard) = args.shard {
        eprintln!(
            "shard {shard}: trial files in {}; merge every shard with `versatile reproduce \
             report --from DIR... --out OUT`",
            args.out.display()
        );
    } else {
        eprintln!(
            "{} configurations, {} figures; wrote {}",
            report.summaries.len(),
            report.figures.len(),
            args.out.join("REPRODUCTION.md").display()
        );
    }
    let failed: usize = report.grids.iter().map(|g| g.failed.len()).sum();
    if failed > 0 {
        return Err(Error::ConfigurationsFailed { failed });
    }
    Ok(())
}

/// The passive simulation `versatile robot --simulate` prints.
struct RobotSimulation {
    q0: Vec<f64>,
    gravity: [f64; 3],
    dt: f64,
    seconds: f64,
    backend: Backend,
}

/// What `versatile robot` prints, checked in full before anything is printed; the description
/// when neither is asked for.
struct RobotOutput {
    fk: Option<Vec<f64>>,
    simulation: Option<RobotSimulation>,
}

/// Checks every `robot` flag against the chain, naming the flag that is wrong.
fn robot_output(args: &RobotArgs, chain: &PlanarChain) -> Result<RobotOutput> {
    let dof = chain.dof();
    let angles = |flag: &'static str, values: &[f64]| -> Result<Vec<f64>> {
        if values.len() != dof {
            return Err(Error::invalid(
                flag,
                format!("{values:?}"),
                format!(
                    "expected {dof} comma-separated angles (rad), one per joint of `{}`, got {}",
                    chain.name(),
                    values.len()
                ),
            ));
        }
        let bound = versatile::robot::urdf_checks::MAX_URDF_MAGNITUDE;
        if let Some(x) = values.iter().find(|x| !(x.is_finite() && x.abs() <= bound)) {
            return Err(Error::invalid(
                flag,
                format!("{values:?}"),
                format!(
                    "every angle must be a finite number of at most {bound:e} rad, found {x:?}"
                ),
            ));
        }
        Ok(values.to_vec())
    };
    let fk = args.fk.as_deref().map(|q| angles("--fk", q)).transpose()?;
    let Some(seconds) = args.simulate else {
        for (flag, given) in [
            ("--q0", args.q0.is_some()),
            ("--gravity", args.gravity.is_some()),
            ("--dt", args.dt.is_some()),
            ("--backend", args.backend.is_some()),
        ] {
            if given {
                return Err(Error::invalid(
                    flag,
                    "given",
                    "only used with --simulate SECONDS",
                ));
            }
        }
        return Ok(RobotOutput {
            fk,
            simulation: None,
        });
    };
    if !(seconds.is_finite() && seconds > 0.0) {
        return Err(Error::invalid(
            "--simulate",
            seconds,
            "a finite, positive number of seconds",
        ));
    }
    let Some(q0) = args.q0.as_deref() else {
        return Err(Error::invalid(
            "--q0",
            "missing",
            format!(
                "--simulate needs the start angles, e.g. --q0 {}",
                vec!["0"; dof].join(",")
            ),
        ));
    };
    let q0 = angles("--q0", q0)?;
    let dt = args.dt.unwrap_or(0.01);
    if !(dt.is_finite() && dt > 0.0) {
        return Err(Error::invalid(
            "--dt",
            dt,
            "a finite, positive step in seconds",
        ));
    }
    let gravity = match args.gravity.as_deref() {
        None => [0.0; 3],
        Some(&[x, y, z]) if [x, y, z].iter().all(|g| g.is_finite() && g.abs() <= 1e6) => [x, y, z],
        Some(other) => {
            return Err(Error::invalid(
                "--gravity",
                format!("{other:?}"),
                "three finite comma-separated numbers GX,GY,GZ (m/s²), each at most 1e6",
            ))
        }
    };
    let steps = (seconds / dt).round();
    if steps > versatile::robot::MAX_SIMULATION_STEPS as f64 {
        return Err(Error::invalid(
            "--simulate",
            seconds,
            format!(
                "{seconds:?} s at --dt {dt:?} is {steps:e} steps, more than the limit of {} \
                 (hundreds of MB of CSV): simulate less or use a larger --dt",
                versatile::robot::MAX_SIMULATION_STEPS
            ),
        ));
    }
    let backend = args.backend.unwrap_or_default();
    Ok(RobotOutput {
        fk,
        simulation: Some(RobotSimulation {
            q0,
            gravity,
            dt,
            seconds,
            backend,
        }),
    })
}

fn robot(args: &RobotArgs) -> Result<()> {
    use std::io::Write as _;
    let chain = PlanarChain::from_urdf_file(&args.path)?;
    let output = robot_output(args, &chain)?;
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let io = |e: std::io::Error| Error::io("standard output", e);
    let result = (|| {
        if output.fk.is_none() && output.simulation.is_none() {
            return write!(out, "{}", describe(&chain)).map_err(io);
        }
        if let Some(q) = &output.fk {
            let json = fk_json(&chain, q)?;
            let text = serde_json::to_string_pretty(&json).map_err(|e| Error::Serialization {
                what: "FK".into(),
                reason: e.to_string(),
            })?;
            writeln!(out, "{text}").map_err(io)?;
        }
        if let Some(sim) = &output.simulation {
            write_simulation_csv(
                &chain,
                &sim.q0,
                sim.gravity,
                sim.dt,
                sim.seconds,
                sim.backend,
                &mut out,
            )?;
        }
        Ok(())
    })()
    .and_then(|()| out.flush().map_err(io));
    match result {
        // The reader went away (`| head`): what it wanted was printed.
        Err(Error::Io { source, .. }) if source.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        other => other,
    }
}

fn compare(args: &CompareArgs) -> Result<()> {
    if let Some(task) = args.task.as_deref() {
        if task != "gaussian" && task != "reach" {
            return Err(Error::invalid("task", task, "gaussian or reach"));
        }
    }
    let options = versatile_app::compare::CompareOptions {
        task: args.task.clone(),
        min_trials: args.min_trials,
    };
    let comparison = versatile_app::compare::compare(&args.first, &args.second, &options)?;
    print!("{}", comparison.markdown());
    let verdict = if comparison.indistinguishable(0.05) {
        "no Holm-adjusted p below 0.05: indistinguishable at this sample size"
    } else {
        "some Holm-adjusted p below 0.05: the runs differ"
    };
    let untested = comparison.untested();
    println!(
        "\n{} comparisons; smallest Holm-adjusted p = {:.3} ({verdict})",
        comparison.rows.len() - untested,
        comparison.smallest_adjusted_p
    );
    if untested > 0 {
        println!(
            "{untested} rows have fewer than {} trials on a side: shown as \"too few trials\", not tested, not part of the verdict",
            comparison.min_trials
        );
    }
    for why in &comparison.different_settings {
        println!("not compared, different run settings: {why}");
    }
    if let Some(path) = &args.json {
        let bytes = versatile::experiment::records::to_json(&comparison, "comparison")?;
        versatile::experiment::records::write_atomic(path, &bytes)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Gaussian(args) => gaussian(args),
        Command::Reach(args) => reach(args),
        Command::Robot(args) => robot(args),
        Command::Damage(args) => versatile_app::damage_cmd::run(args),
        Command::Reproduce(args) => reproduce(args),
        Command::Compare(args) => compare(args),
        Command::Eval(args) => versatile_app::eval_cmd::run(args),
        Command::Adapt(args) => versatile_app::adapt_cmd::run(args),
        Command::Study(args) => versatile_app::study_cmd::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
