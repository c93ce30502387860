//! `versatile reproduce`: the thesis's §5 experiment grids, their figures and `REPRODUCTION.md`.
//!
//! The Gaussian Task grid (70 iterations) and the reaching grid (100 iterations) each run HiREPS,
//! LHiREPS-EM and LHiREPS (non-EM) with three numbers of options. Every configuration writes the
//! run loop's files into `OUT/<task>/<algo>-k<K>/`; trials are saved as they finish, so an
//! interrupted run continues with `--resume`. Afterwards everything is rebuilt from the files in
//! `OUT`: `OUT/summary.json` (every configuration's summary), `OUT/figures/*.svg` and
//! `OUT/REPRODUCTION.md`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use crate::{figures, report, results};
use versatile::experiment::records::{to_json, write_atomic, MetricsRow};
use versatile::experiment::{
    check_output_dir, run_experiment, run_trials, Observer, Output, RunConfig, Summary, TrialResult,
};
use versatile::learner::Algorithm;
use versatile::robot::Backend;
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig, Task};
use versatile::{Error, Result};

use crate::grid::{record_path, write_grid_record};
pub use crate::grid::{Cell, GridRecord, GridTask, Shard, ALGOS, GAUSSIAN_OPTIONS, REACH_OPTIONS};

/// What `reproduce` runs, and where.
#[derive(Debug, Clone)]
pub struct ReproduceConfig {
    /// The grids to run, in order.
    pub tasks: Vec<GridTask>,
    /// Trials per configuration (thesis: 20).
    pub trials: usize,
    /// Iterations per trial; `None` = the thesis's (70 / 100). For tests and quick looks.
    pub iterations: Option<usize>,
    /// New samples per iteration (thesis: 500, plus the previous 500 reused).
    pub samples: usize,
    /// Master seed.
    pub seed: u64,
    /// Results directory.
    pub out: PathBuf,
    /// The reaching task's simulator.
    pub backend: Backend,
    /// The reaching task's arm.
    pub urdf: PathBuf,
    /// Reuse trials already finished in `out`.
    pub resume: bool,
    /// Show a progress bar over the whole grid.
    pub progress: bool,
    /// The command line, recorded in `reproduce-<task>.json` and the report.
    pub command: String,
    /// Also copy the figures to `DIR/docs/figures/` and write `DIR/REPRODUCTION.md`.
    pub publish: Option<PathBuf>,
    /// Run only this shard's (configuration, trial) pairs ([`Shard::assign`]) and write only
    /// their trial files and the grid records; `reproduce report --from` merges the shards.
    pub shard: Option<Shard>,
    /// The Gaussian grid's task (its initial options; default [`GaussianTaskConfig::default`]).
    /// The width grid takes its initial mean range from here.
    pub gaussian: GaussianTaskConfig,
    /// Also run the initial-width grid ([`crate::width_grid`]) after `tasks` (never sharded).
    pub width_grid: bool,
    /// Also run the LHiREPS-plus grid ([`crate::plus_grid`]) after the others (never sharded).
    pub plus_grid: bool,
}

impl Default for ReproduceConfig {
    fn default() -> Self {
        Self {
            tasks: vec![GridTask::Gaussian, GridTask::Reach],
            trials: 20,
            iterations: None,
            samples: 500,
            seed: 1,
            out: PathBuf::from("results/reproduce"),
            backend: Backend::Rapier,
            urdf: PathBuf::from("robots/planar_3link.urdf"),
            resume: false,
            progress: true,
            command: String::new(),
            publish: None,
            shard: None,
            gaussian: GaussianTaskConfig::default(),
            width_grid: false,
            plus_grid: false,
        }
    }
}

impl ReproduceConfig {
    /// The run loop's configuration of one cell.
    pub fn run_config(&self, cell: &Cell) -> Result<RunConfig> {
        self.grid_run_config(cell.algo, cell.options, cell.task.iterations())
    }

    /// The run loop's configuration of learner `algo` with K = `options` in any grid (the
    /// thesis's, the initial-width or the plus grid) whose trials run `default_iterations`
    /// unless [`Self::iterations`] says otherwise.
    pub(crate) fn grid_run_config(
        &self,
        algo: &str,
        options: usize,
        default_iterations: usize,
    ) -> Result<RunConfig> {
        Ok(RunConfig {
            algorithm: Algorithm::from_label(algo)?,
            options,
            trials: self.trials,
            iterations: self.iterations.unwrap_or(default_iterations),
            samples: self.samples,
            reuse_previous: true,
            seed: self.seed,
            strict: false,
        })
    }

    /// The record of the grid named `grid` that this call ran from `start` on, given each
    /// configuration's directory (relative to `OUT`) and what running it came to (the trials
    /// loaded instead of run, or the error it stopped with). Its simulator, shard and Gaussian
    /// Task are left empty for the caller to set where the grid has them.
    pub(crate) fn grid_record(
        &self,
        grid: &str,
        default_iterations: usize,
        start: Instant,
        outcomes: Vec<(PathBuf, Result<usize>)>,
    ) -> GridRecord {
        let mut resumed = 0;
        let mut failed = Vec::new();
        for (dir, outcome) in outcomes {
            match outcome {
                Ok(n) => resumed += n,
                Err(e) => failed.push((dir.display().to_string(), e.to_string())),
            }
        }
        GridRecord {
            task: grid.to_string(),
            command: self.command.clone(),
            seed: self.seed,
            crate_version: env!("CARGO_PKG_VERSION").to_string(),
            trials: self.trials,
            iterations: self.iterations.unwrap_or(default_iterations),
            samples: self.samples,
            backend: None,
            threads: rayon::current_num_threads(),
            wall_seconds: start.elapsed().as_secs_f64(),
            resumed_trials: resumed,
            peak_rss_kb: peak_rss_kb(),
            failed,
            shard: None,
            merged_from: Vec::new(),
            gaussian_task: None,
        }
    }
}

/// What a `reproduce` call did.
#[derive(Debug, Clone)]
pub struct ReproduceReport {
    /// One record per grid run.
    pub grids: Vec<GridRecord>,
    /// Every configuration's summary found in `OUT` (also `OUT/summary.json`).
    pub summaries: Vec<Summary>,
    /// The figure files written to `OUT/figures/`.
    pub figures: Vec<PathBuf>,
}

/// The process's peak RSS in KiB (Linux), from `/proc/self/status`.
#[must_use]
pub fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Counts a cell's iterations on the grid's bar, resumed trials included.
struct GridProgress<'a> {
    bar: &'a ProgressBar,
    iterations: usize,
    seen: Mutex<Vec<usize>>,
}

impl Observer for GridProgress<'_> {
    fn iteration(&self, row: &MetricsRow) {
        if let Ok(mut seen) = self.seen.lock() {
            if let Some(s) = seen.get_mut(row.trial) {
                *s += 1;
            }
        }
        self.bar.inc(1);
    }

    fn trial_done(&self, trial: &TrialResult) {
        // A trial loaded on resume ran no iterations here: count all of them now.
        let done = self
            .seen
            .lock()
            .ok()
            .and_then(|s| s.get(trial.trial).copied())
            .unwrap_or(0);
        self.bar.inc(self.iterations.saturating_sub(done) as u64);
    }
}

/// The reaching task's configuration for a grid run.
pub(crate) fn reach_config(config: &ReproduceConfig) -> ReachTaskConfig {
    let mut task_config = ReachTaskConfig {
        urdf: config.urdf.clone(),
        ..ReachTaskConfig::default()
    };
    task_config.sim.backend = config.backend;
    task_config
}

/// The task name and task configuration (as written to `run.json`) of a grid.
fn task_json(
    task: GridTask,
    config: &ReproduceConfig,
) -> Result<(&'static str, serde_json::Value)> {
    let json = match task {
        GridTask::Gaussian => serde_json::to_value(&config.gaussian),
        GridTask::Reach => serde_json::to_value(reach_config(config)),
    }
    .map_err(|e| Error::Serialization {
        what: "task configuration".into(),
        reason: e.to_string(),
    })?;
    Ok((task.name(), json))
}

/// Refuses the whole call, before anything runs or is written, when a setting is invalid (the
/// arm does not load, too few samples, no iterations) or a configuration's directory holds
/// results of other settings (another seed, backend, arm, sample count, crate version…).
fn check_cells(config: &ReproduceConfig) -> Result<()> {
    for &task in &config.tasks {
        if task == GridTask::Reach {
            ReachTask::new(reach_config(config))?;
        }
        let (name, json) = task_json(task, config)?;
        for cell in task.cells() {
            let run = config.run_config(&cell)?;
            run.validate()?;
            check_output_dir(&config.out.join(cell.dir()), name, &json, &run)?;
        }
    }
    Ok(())
}

/// The configurations of `task` this call runs, each with the trials it runs: all of them, or
/// the shard's share (configurations where the shard has none are left out).
fn cells_to_run(task: GridTask, config: &ReproduceConfig) -> Vec<(Cell, Vec<usize>)> {
    match config.shard {
        None => task
            .cells()
            .into_iter()
            .map(|c| (c, (0..config.trials).collect()))
            .collect(),
        Some(shard) => shard
            .assign(&config.tasks, config.trials)
            .into_iter()
            .filter(|(cell, trials)| cell.task == task && !trials.is_empty())
            .collect(),
    }
}

/// Runs `cells` in parallel; one that fails does not stop the others. Each configuration's
/// directory (relative to `OUT`) comes with the trials it loaded instead of running, or its error.
fn run_cells<T: Task>(
    task: &T,
    task_json: &serde_json::Value,
    cells: &[(Cell, Vec<usize>)],
    config: &ReproduceConfig,
    bar: &ProgressBar,
) -> Vec<(PathBuf, Result<usize>)> {
    cells
        .par_iter()
        .map(|(cell, trials)| {
            let run_cell = || -> Result<usize> {
                let run = config.run_config(cell)?;
                let dir = config.out.join(cell.dir());
                let observer = GridProgress {
                    bar,
                    iterations: run.iterations,
                    seen: Mutex::new(vec![0; run.trials]),
                };
                let output = Output {
                    dir: Some(dir),
                    resume: config.resume,
                    log_warnings: true,
                };
                if config.shard.is_some() {
                    run_trials(task, task_json, &run, trials, &output, &observer)
                } else {
                    Ok(run_experiment(task, task_json, &run, &output, &observer)?.resumed_trials)
                }
            };
            (cell.dir(), run_cell())
        })
        .collect()
}

fn run_grid(task: GridTask, config: &ReproduceConfig, bar: &ProgressBar) -> Result<GridRecord> {
    let start = Instant::now();
    let cells = cells_to_run(task, config);
    let outcomes = match task {
        GridTask::Gaussian => {
            let t = GaussianTask::new(config.gaussian.clone())?;
            let (_, json) = task_json(task, config)?;
            run_cells(&t, &json, &cells, config, bar)
        }
        GridTask::Reach => {
            let t = ReachTask::new(reach_config(config))?;
            for w in t.warnings() {
                bar.suspend(|| eprintln!("warning: {w}"));
            }
            let (_, json) = task_json(task, config)?;
            run_cells(&t, &json, &cells, config, bar)
        }
    };
    Ok(GridRecord {
        backend: (task == GridTask::Reach).then_some(config.backend),
        shard: config.shard,
        gaussian_task: (task == GridTask::Gaussian).then(|| config.gaussian.clone()),
        ..config.grid_record(task.name(), task.iterations(), start, outcomes)
    })
}

/// Runs the grids of `config.tasks` (a configuration that fails is recorded in
/// [`GridRecord::failed`] and the others go on), then rebuilds `OUT/summary.json`, the figures and the report
/// from everything in `OUT` (so grids run by separate calls into one `OUT` share one report).
pub fn reproduce(config: &ReproduceConfig) -> Result<ReproduceReport> {
    if config.trials == 0 {
        return Err(Error::invalid("trials", 0, "at least one trial"));
    }
    if config.plus_grid && config.shard.is_some() && config.tasks.is_empty() {
        return Err(Error::invalid(
            "--shard",
            crate::plus_grid::PLUS_GRID,
            "the LHiREPS-plus grid is not sharded: run it without --shard",
        ));
    }
    if config.width_grid && config.shard.is_some() && config.tasks.is_empty() {
        return Err(Error::invalid(
            "--shard",
            "gaussian-width",
            "the initial-width grid is not sharded (it takes about a minute): run it without --shard",
        ));
    }
    // With --shard, `all` runs only the thesis's grids.
    let width_grid = config.width_grid && config.shard.is_none();
    let plus_grid = config.plus_grid && config.shard.is_none();
    check_cells(config)?;
    if width_grid {
        crate::width_grid::check_width_cells(config)?;
    }
    if plus_grid {
        crate::plus_grid::check_plus_cells(config)?;
    }
    std::fs::create_dir_all(&config.out).map_err(|e| Error::io(&config.out, e))?;
    let total: usize = config
        .tasks
        .iter()
        .map(|&t| {
            let trials: usize = cells_to_run(t, config).iter().map(|(_, t)| t.len()).sum();
            trials * config.iterations.unwrap_or(t.iterations())
        })
        .sum();
    let bar = if config.progress {
        let bar = ProgressBar::new(total as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "reproduce {msg} [{elapsed_precise}] {wide_bar} {pos}/{len} iterations, ETA {eta}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let mut grids = Vec::new();
    for &task in &config.tasks {
        bar.set_message(task.name());
        let record = run_grid(task, config, &bar)?;
        if let Err(cause) = write_grid_record(&config.out, &record) {
            // The record could not be written (a full disk): say which configurations had
            // already failed, and why, or that news is lost with it.
            return Err(Error::GridIncomplete {
                task: task.name(),
                cause: cause.to_string(),
                failed: record.failed,
            });
        }
        grids.push(record);
    }
    bar.finish_and_clear();
    if width_grid {
        if config.progress {
            eprintln!("reproduce {}: running", crate::width_grid::WIDTH_GRID);
        }
        grids.push(crate::width_grid::run_width_grid(config)?);
    }
    if plus_grid {
        if config.progress {
            eprintln!("reproduce {}: running", crate::plus_grid::PLUS_GRID);
        }
        grids.push(crate::plus_grid::run_plus_grid(config)?);
    }
    if config.shard.is_some() {
        // A shard holds part of every configuration: there is nothing to summarise until
        // `reproduce report --from` has merged all of them.
        return Ok(ReproduceReport {
            grids,
            summaries: Vec::new(),
            figures: Vec::new(),
        });
    }
    let (summaries, figures) = rebuild(&config.out, config.publish.as_deref())?;
    Ok(ReproduceReport {
        grids,
        summaries,
        figures,
    })
}

/// Rebuilds `OUT/summary.json`, `OUT/figures/` and `OUT/REPRODUCTION.md` from the results files
/// (`versatile reproduce report`); with `publish`, also `PUBLISH/docs/figures/` and
/// `PUBLISH/REPRODUCTION.md`.
///
/// Everything is read before anything is written, and a directory without a finished
/// configuration (missing, a single run's directory, every configuration failed or unfinished)
/// is an error that leaves `OUT` and `PUBLISH` untouched: a report of nothing must never replace
/// a report of something.
pub fn rebuild(out: &Path, publish: Option<&Path>) -> Result<(Vec<Summary>, Vec<PathBuf>)> {
    let cells = match results::load_results(out, "out") {
        Ok(cells) => cells,
        // Only the initial-width or the plus grid was run: their sections are the report.
        Err(Error::InvalidParameter { .. })
            if crate::report_width::present(out) || crate::report_plus::present(out) =>
        {
            Vec::new()
        }
        Err(Error::InvalidParameter {
            name,
            value,
            reason,
        }) => {
            let failed: Vec<String> = load_grid_records(out)
                .iter()
                .flat_map(|g| g.failed.iter().map(|(cell, e)| format!("{cell}: {e}")))
                .collect();
            let reason = if failed.is_empty() {
                reason
            } else {
                format!(
                    "{reason}; the configurations that failed: {}",
                    failed.join("; ")
                )
            };
            return Err(Error::InvalidParameter {
                name,
                value,
                reason: format!("nothing to report, nothing written: {reason}"),
            });
        }
        Err(e) => return Err(e),
    };
    let summaries: Vec<Summary> = cells.iter().map(|c| c.summary.clone()).collect();
    write_atomic(&out.join("summary.json"), &to_json(&summaries, "summary")?)?;
    let figure_dir = out.join("figures");
    let written = figures::write_figures(&cells, &figure_dir)?;
    let grids = load_grid_records(out);
    let paths = report::ReportPaths {
        out,
        publish,
        report_dir: out,
    };
    let markdown = report::markdown(&cells, &grids, &written, "figures", &paths)?;
    write_atomic(&out.join("REPRODUCTION.md"), markdown.as_bytes())?;
    if let Some(root) = publish {
        let docs = root.join("docs").join("figures");
        std::fs::create_dir_all(&docs).map_err(|e| Error::io(&docs, e))?;
        for f in &written {
            if let Some(name) = f.file_name() {
                std::fs::copy(f, docs.join(name)).map_err(|e| Error::io(f, e))?;
            }
        }
        let paths = report::ReportPaths {
            report_dir: root,
            ..paths
        };
        let markdown = report::markdown(&cells, &grids, &written, "docs/figures", &paths)?;
        write_atomic(&root.join("REPRODUCTION.md"), markdown.as_bytes())?;
    }
    Ok((summaries, written))
}

/// The `reproduce-<task>.json` records in `out`.
#[must_use]
pub fn load_grid_records(out: &Path) -> Vec<GridRecord> {
    [GridTask::Gaussian, GridTask::Reach]
        .iter()
        .filter_map(|t| {
            let bytes = std::fs::read(record_path(out, t.name())).ok()?;
            serde_json::from_slice(&bytes).ok()
        })
        .collect()
}
