//! A `reproduce` results directory read back: one [`CellData`] per configuration, and the
//! per-iteration statistics the figures and claims are built from.

use std::path::{Path, PathBuf};

use super::records::{MetricsRow, OptionRow};
use super::{RunConfig, Summary};
use crate::math::mean_std;
use crate::policy::MixedOptions;
use crate::{Error, Result};

/// One configuration's results, read back from its directory.
#[derive(Debug, Clone)]
pub struct CellData {
    /// The directory.
    pub dir: PathBuf,
    /// `gaussian` or `reach`.
    pub task: String,
    /// Learner label.
    pub algo: String,
    /// K.
    pub options: usize,
    /// The run loop's configuration (`run.json`).
    pub config: RunConfig,
    /// The task's configuration (`run.json`).
    pub task_config: serde_json::Value,
    /// `metrics.csv`.
    pub rows: Vec<MetricsRow>,
    /// `options.csv`.
    pub option_rows: Vec<OptionRow>,
    /// `policies.json`: the trained policy of every trial.
    pub policies: Vec<MixedOptions>,
    /// `summary.json`.
    pub summary: Summary,
}

fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| Error::Serialization {
        what: path.display().to_string(),
        reason: e.to_string(),
    })
}

fn read_csv<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let mut r = csv::Reader::from_path(path).map_err(|e| Error::Serialization {
        what: path.display().to_string(),
        reason: e.to_string(),
    })?;
    r.deserialize()
        .collect::<std::result::Result<Vec<T>, _>>()
        .map_err(|e| Error::Serialization {
            what: path.display().to_string(),
            reason: e.to_string(),
        })
}

/// Every finished configuration under `out/gaussian/` and `out/reach/` (those with a
/// `summary.json`), sorted by task, learner and K.
pub fn load_cells(out: &Path) -> Result<Vec<CellData>> {
    let mut cells = Vec::new();
    for task in ["gaussian", "reach"] {
        let Ok(entries) = std::fs::read_dir(out.join(task)) else {
            continue;
        };
        for entry in entries.flatten() {
            let dir = entry.path();
            if !dir.join("summary.json").is_file() {
                continue;
            }
            let run: serde_json::Value = read(&dir.join("run.json"))?;
            let config: RunConfig = serde_json::from_value(run["config"].clone()).map_err(|e| {
                Error::Serialization {
                    what: dir.join("run.json").display().to_string(),
                    reason: e.to_string(),
                }
            })?;
            let summary: Summary = read(&dir.join("summary.json"))?;
            cells.push(CellData {
                task: task.to_string(),
                algo: summary.algo.clone(),
                options: summary.options,
                config,
                task_config: run["task_config"].clone(),
                rows: read_csv(&dir.join("metrics.csv"))?,
                option_rows: read_csv(&dir.join("options.csv"))?,
                policies: read(&dir.join("policies.json"))?,
                summary,
                dir,
            });
        }
    }
    let order = |a: &str| super::reproduce::ALGOS.iter().position(|x| *x == a);
    cells.sort_by(|a, b| {
        (a.task.as_str(), order(&a.algo), a.options).cmp(&(
            b.task.as_str(),
            order(&b.algo),
            b.options,
        ))
    });
    Ok(cells)
}

/// The cell of `task`, `algo`, `K`, if it was run.
#[must_use]
pub fn find<'a>(cells: &'a [CellData], task: &str, algo: &str, k: usize) -> Option<&'a CellData> {
    cells
        .iter()
        .find(|c| c.task == task && c.algo == algo && c.options == k)
}

/// Mean and std over trials of a column, per iteration (NaN values skipped).
#[must_use]
pub fn curve(rows: &[MetricsRow], column: impl Fn(&MetricsRow) -> f64) -> (Vec<f64>, Vec<f64>) {
    let n = rows.iter().map(|r| r.iteration + 1).max().unwrap_or(0);
    let mut values = vec![Vec::new(); n];
    for r in rows {
        let v = column(r);
        if v.is_finite() {
            values[r.iteration].push(v);
        }
    }
    values.iter().map(|v| mean_std(v)).unzip()
}

/// The thesis's name of a learner.
#[must_use]
pub fn algo_name(algo: &str) -> &'static str {
    match algo {
        "hireps" => "HiREPS",
        "lhireps-em" => "LHiREPS EM",
        "lhireps" => "LHiREPS non-EM",
        "reps" => "REPS",
        _ => "?",
    }
}
