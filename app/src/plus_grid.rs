//! `versatile reproduce plus`: LHiREPS-plus (docs/lhireps-plus.md, beyond the thesis) against
//! LHiREPS-EM and LHiREPS (non-EM) on the Gaussian Task with K = 10 and on the reaching task
//! with K = 5 and 10; everything else as in the thesis's grids (20 trials, 70 / 100 iterations,
//! 500 + 500 samples, the same seed, so trial t of every learner starts from the same initial
//! policy and the learners can be compared trial by trial). Each configuration writes the run
//! loop's files into `OUT/plus/<task>/<algo>-k<K>/` (outside `OUT/gaussian/` and `OUT/reach/`, so
//! the thesis grids' figures and claims never include a learner the thesis does not have; the
//! layout under `OUT/plus/` is itself a results directory, so `versatile compare` reads it too),
//! and the grid's record into `OUT/reproduce-plus.json`. The report's section on it is
//! [`crate::report_plus`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use versatile::experiment::{check_output_dir, run_experiment, NoObserver, Output, RunConfig};
use versatile::task::{GaussianTask, ReachTask};
use versatile::{Error, Result};

use crate::grid::{write_grid_record, GridRecord, GridTask};
use crate::reproduce::{reach_config, ReproduceConfig};

/// The grid's name: its subdirectory of `OUT` and its record `OUT/reproduce-<name>.json`.
pub const PLUS_GRID: &str = "plus";
/// The learners: the new one first, then the two it is compared with.
pub const PLUS_ALGOS: [&str; 3] = ["lhireps-plus", "lhireps-em", "lhireps"];
/// K on the Gaussian Task (thesis §5.1's middle K, where EM holds about 4–5 of 6 modes).
pub const PLUS_GAUSSIAN_OPTIONS: [usize; 1] = [10];
/// K on the reaching task (thesis §5.2's two larger K, where leave-one-out diversity means
/// something).
pub const PLUS_REACH_OPTIONS: [usize; 2] = [5, 10];

/// One configuration: a task, a learner and K.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlusCell {
    /// The task.
    pub task: GridTask,
    /// Learner label.
    pub algo: &'static str,
    /// K.
    pub options: usize,
}

impl PlusCell {
    /// Its directory relative to `OUT`: `plus/<task>/<algo>-k<K>`.
    #[must_use]
    pub fn dir(&self) -> PathBuf {
        PathBuf::from(PLUS_GRID)
            .join(self.task.name())
            .join(format!("{}-k{}", self.algo, self.options))
    }
}

/// Every configuration: Gaussian first, then reach; learner-major within a task.
#[must_use]
pub fn plus_cells() -> Vec<PlusCell> {
    let mut cells = Vec::new();
    for (task, ks) in [
        (GridTask::Gaussian, &PLUS_GAUSSIAN_OPTIONS[..]),
        (GridTask::Reach, &PLUS_REACH_OPTIONS[..]),
    ] {
        for algo in PLUS_ALGOS {
            for &options in ks {
                cells.push(PlusCell {
                    task,
                    algo,
                    options,
                });
            }
        }
    }
    cells
}

fn run_config(config: &ReproduceConfig, cell: &PlusCell) -> Result<RunConfig> {
    config.grid_run_config(cell.algo, cell.options, cell.task.iterations())
}

fn task_json(config: &ReproduceConfig, task: GridTask) -> Result<serde_json::Value> {
    match task {
        GridTask::Gaussian => serde_json::to_value(&config.gaussian),
        GridTask::Reach => serde_json::to_value(reach_config(config)),
    }
    .map_err(|e| Error::Serialization {
        what: "task configuration".into(),
        reason: e.to_string(),
    })
}

/// Refuses, before anything runs, an invalid setting (the arm does not load…) or a
/// configuration directory that holds results of other settings (another seed, backend, trial
/// count, initial options…).
///
/// # Errors
/// What [`check_output_dir`], [`GaussianTask::new`] or [`ReachTask::new`] refuses.
pub fn check_plus_cells(config: &ReproduceConfig) -> Result<()> {
    GaussianTask::new(config.gaussian.clone())?;
    ReachTask::new(reach_config(config))?;
    for cell in plus_cells() {
        let run = run_config(config, &cell)?;
        run.validate()?;
        check_output_dir(
            &config.out.join(cell.dir()),
            cell.task.name(),
            &task_json(config, cell.task)?,
            &run,
        )?;
    }
    Ok(())
}

fn run_cell(config: &ReproduceConfig, cell: &PlusCell) -> Result<usize> {
    let output = Output {
        dir: Some(config.out.join(cell.dir())),
        resume: config.resume,
        log_warnings: true,
    };
    let run = run_config(config, cell)?;
    let json = task_json(config, cell.task)?;
    let result = match cell.task {
        GridTask::Gaussian => {
            let task = GaussianTask::new(config.gaussian.clone())?;
            run_experiment(&task, &json, &run, &output, &NoObserver)?
        }
        GridTask::Reach => {
            let task = ReachTask::new(reach_config(config))?;
            run_experiment(&task, &json, &run, &output, &NoObserver)?
        }
    };
    Ok(result.resumed_trials)
}

/// Runs every configuration (in parallel; one that fails is recorded and the others go on) and
/// writes `OUT/reproduce-plus.json`.
///
/// # Errors
/// A record that cannot be written.
pub fn run_plus_grid(config: &ReproduceConfig) -> Result<GridRecord> {
    let start = Instant::now();
    let outcomes = plus_cells()
        .into_par_iter()
        .map(|cell| (cell.dir(), run_cell(config, &cell)))
        .collect();
    let record = GridRecord {
        backend: Some(config.backend),
        gaussian_task: Some(config.gaussian.clone()),
        ..config.grid_record(PLUS_GRID, GridTask::Reach.iterations(), start, outcomes)
    };
    write_grid_record(&config.out, &record)?;
    Ok(record)
}

/// `OUT/reproduce-plus.json`.
#[must_use]
pub fn record_path(out: &Path) -> PathBuf {
    crate::grid::record_path(out, PLUS_GRID)
}
