//! `versatile reproduce gaussian-width`: the Gaussian Task's sensitivity to the initial option
//! width. HiREPS, LHiREPS-EM and LHiREPS (non-EM) with K = 10 at initial standard deviations
//! 0.5 (the default), 1.0, 1.5 and 2.5; everything else as in the Gaussian grid. Each
//! configuration writes the run loop's files into `OUT/gaussian-width/w<STD>/<algo>-k10/`
//! (outside `OUT/gaussian/`, so the thesis grid's figures and claims never mix widths), and the
//! grid's record into `OUT/reproduce-gaussian-width.json`. The report's section on it is
//! [`crate::report_width`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use versatile::experiment::{check_output_dir, run_experiment, NoObserver, Output, RunConfig};
use versatile::task::{GaussianTask, GaussianTaskConfig};
use versatile::{Error, Result};

use crate::grid::{write_grid_record, GridRecord, ALGOS};
use crate::reproduce::ReproduceConfig;

/// The initial standard deviations of the grid (0.5 is the default; 1.5 the earlier guess).
pub const WIDTHS: [f64; 4] = [0.5, 1.0, 1.5, 2.5];
/// K of every configuration (thesis §5.1's middle K).
pub const WIDTH_OPTIONS: usize = 10;
/// The grid's name: its subdirectory of `OUT` and its record `OUT/reproduce-<name>.json`.
pub const WIDTH_GRID: &str = "gaussian-width";
/// The Gaussian grid's iterations (thesis §5.1).
const ITERATIONS: usize = 70;

/// One configuration: an initial width and a learner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WidthCell {
    /// The initial option standard deviation.
    pub width: f64,
    /// Learner label.
    pub algo: &'static str,
}

impl WidthCell {
    /// Its directory relative to `OUT`: `gaussian-width/w<STD>/<algo>-k10`.
    #[must_use]
    pub fn dir(&self) -> PathBuf {
        PathBuf::from(WIDTH_GRID)
            .join(format!("w{}", self.width))
            .join(format!("{}-k{WIDTH_OPTIONS}", self.algo))
    }
}

/// Every configuration, width-major.
#[must_use]
pub fn width_cells() -> Vec<WidthCell> {
    WIDTHS
        .iter()
        .flat_map(|&width| ALGOS.iter().map(move |&algo| WidthCell { width, algo }))
        .collect()
}

/// The task of a cell: the grid's Gaussian Task (initial mean range included) at its width.
fn task_config(config: &ReproduceConfig, cell: &WidthCell) -> GaussianTaskConfig {
    GaussianTaskConfig {
        initial_std: cell.width,
        ..config.gaussian.clone()
    }
}

fn run_config(config: &ReproduceConfig, cell: &WidthCell) -> Result<RunConfig> {
    config.grid_run_config(cell.algo, WIDTH_OPTIONS, ITERATIONS)
}

fn json(task: &GaussianTaskConfig) -> Result<serde_json::Value> {
    serde_json::to_value(task).map_err(|e| Error::Serialization {
        what: "task configuration".into(),
        reason: e.to_string(),
    })
}

/// Refuses, before anything runs, a configuration directory that holds results of other
/// settings (another width, mean range, seed, trial count…).
///
/// # Errors
/// What [`check_output_dir`] or [`GaussianTask::new`] refuses.
pub fn check_width_cells(config: &ReproduceConfig) -> Result<()> {
    for cell in width_cells() {
        let task = task_config(config, &cell);
        GaussianTask::new(task.clone())?;
        let run = run_config(config, &cell)?;
        run.validate()?;
        check_output_dir(
            &config.out.join(cell.dir()),
            "gaussian",
            &json(&task)?,
            &run,
        )?;
    }
    Ok(())
}

/// Runs every configuration (in parallel; one that fails is recorded and the others go on) and
/// writes `OUT/reproduce-gaussian-width.json`.
///
/// # Errors
/// A record that cannot be written.
pub fn run_width_grid(config: &ReproduceConfig) -> Result<GridRecord> {
    let start = Instant::now();
    let outcomes = width_cells()
        .into_par_iter()
        .map(|cell| {
            let run = || -> Result<usize> {
                let task_config = task_config(config, &cell);
                let task = GaussianTask::new(task_config.clone())?;
                let output = Output {
                    dir: Some(config.out.join(cell.dir())),
                    resume: config.resume,
                    log_warnings: true,
                };
                let run = run_config(config, &cell)?;
                let result =
                    run_experiment(&task, &json(&task_config)?, &run, &output, &NoObserver)?;
                Ok(result.resumed_trials)
            };
            (cell.dir(), run())
        })
        .collect();
    let record = GridRecord {
        gaussian_task: Some(config.gaussian.clone()),
        ..config.grid_record(WIDTH_GRID, ITERATIONS, start, outcomes)
    };
    write_grid_record(&config.out, &record)?;
    Ok(record)
}

/// `OUT/reproduce-gaussian-width.json`.
#[must_use]
pub fn record_path(out: &Path) -> PathBuf {
    crate::grid::record_path(out, WIDTH_GRID)
}
