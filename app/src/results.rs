//! A `reproduce` results directory read back: one [`CellData`] per configuration, and the
//! per-iteration statistics the figures and claims are built from.

use std::path::{Path, PathBuf};

use versatile::experiment::records::{read_metrics_csv, MetricsRow, OptionRow};
use versatile::experiment::{RunConfig, Summary};
use versatile::math::mean_std;
use versatile::policy::MixedOptions;
use versatile::{Error, Result};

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

/// A damaged results file, with the way back: the final files of a configuration are rebuilt
/// from its `trials/` by the run loop.
pub(super) fn damaged(path: &Path, reason: impl std::fmt::Display) -> Error {
    Error::ResultsFile {
        path: path.display().to_string(),
        reason: format!(
            "{reason}; if the configuration's trials/ are intact, the same `versatile reproduce` \
             command with --resume rewrites it, otherwise delete the configuration's directory \
             and run it again"
        ),
    }
}

fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| damaged(path, e))
}

fn read_csv<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let mut r = csv::Reader::from_path(path).map_err(|e| {
        if !matches!(e.kind(), csv::ErrorKind::Io(_)) {
            return damaged(path, e);
        }
        match e.into_kind() {
            csv::ErrorKind::Io(io) => Error::io(path, io),
            other => damaged(path, format!("{other:?}")),
        }
    })?;
    r.deserialize()
        .collect::<std::result::Result<Vec<T>, _>>()
        .map_err(|e| damaged(path, e))
}

/// The task columns of a `reproduce` configuration's `metrics.csv` that the figures and claims
/// read (the reaching task's results are in `summary.json` and the trial files).
#[must_use]
pub fn task_columns(task: &str) -> &'static [&'static str] {
    match task {
        "gaussian" => &[
            "diversity",
            "best_option_reward_without_best_mode",
            "best_option_reward_without_two_best_modes",
        ],
        _ => &[],
    }
}

/// `metrics.csv`, with every column of [`task_columns`] present.
fn read_rows(path: &Path, task: &str) -> Result<Vec<MetricsRow>> {
    let rows = read_metrics_csv(path).map_err(|e| match e {
        Error::ResultsFile { reason, .. } => damaged(path, reason),
        other => other,
    })?;
    if let Some(first) = rows.first() {
        if let Some(missing) = task_columns(task)
            .iter()
            .find(|c| first.task_metric(c).is_none())
        {
            return Err(damaged(
                path,
                format!("no column `{missing}`, which the {task} figures and claims read"),
            ));
        }
    }
    Ok(rows)
}

/// A task column's value in a row of [`load_cells`]; NaN where the task has no such metric
/// (never for a column of [`task_columns`]: [`load_cells`] refuses a file without it).
#[must_use]
pub fn task_value(row: &MetricsRow, name: &str) -> f64 {
    row.task_metric(name).unwrap_or(f64::NAN)
}

/// Every finished configuration under `out/gaussian/` and `out/reach/` (those with a
/// `summary.json`), sorted by task, learner and K. An empty list when there is none; see
/// [`load_results`] for a loader that says why.
pub fn load_cells(out: &Path) -> Result<Vec<CellData>> {
    let mut cells = Vec::new();
    for dir in configuration_dirs(out) {
        let task = dir
            .parent()
            .and_then(Path::file_name)
            .map_or_else(String::new, |t| t.to_string_lossy().into_owned());
        if !dir.join("summary.json").is_file() {
            continue;
        }
        let run: serde_json::Value = read(&dir.join("run.json"))?;
        let config: RunConfig = serde_json::from_value(run["config"].clone())
            .map_err(|e| damaged(&dir.join("run.json"), e))?;
        let summary: Summary = read(&dir.join("summary.json"))?;
        check_name(out, &dir, &task, &summary)?;
        let rows = read_rows(&dir.join("metrics.csv"), &task)?;
        cells.push(CellData {
            task,
            algo: summary.algo.clone(),
            options: summary.options,
            config,
            task_config: run["task_config"].clone(),
            rows,
            option_rows: read_csv(&dir.join("options.csv"))?,
            policies: read(&dir.join("policies.json"))?,
            summary,
            dir,
        });
    }
    let order = |a: &str| crate::grid::ALGOS.iter().position(|x| *x == a);
    cells.sort_by(|a, b| {
        (a.task.as_str(), order(&a.algo), a.options).cmp(&(
            b.task.as_str(),
            order(&b.algo),
            b.options,
        ))
    });
    Ok(cells)
}

/// A configuration directory must be named after what it holds, `<task>/<algo>-k<K>`: the
/// report and `compare` find configurations by that name, so a copy under another name (a
/// backup, a single run moved in) would be a second, unlabelled version of one configuration.
fn check_name(out: &Path, dir: &Path, task: &str, summary: &Summary) -> Result<()> {
    let expected = format!("{}-k{}", summary.algo, summary.options);
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned());
    if summary.task == task && name.as_deref() == Some(expected.as_str()) {
        return Ok(());
    }
    Err(Error::ResultsFile {
        path: dir.join("summary.json").display().to_string(),
        reason: format!(
            "{} holds {} with K = {} on the {} task (its summary.json), which its place does not \
             say; it must be {}/{task}/{expected}: rename it or move it out of {}",
            relative_name(out, dir),
            summary.algo,
            summary.options,
            summary.task,
            out.display(),
            out.join(task).display()
        ),
    })
}

/// The configuration directories `out/<task>/<name>/` (finished or not), sorted.
fn configuration_dirs(out: &Path) -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = ["gaussian", "reach"]
        .iter()
        .filter_map(|task| std::fs::read_dir(out.join(task)).ok())
        .flat_map(|entries| entries.flatten().map(|e| e.path()))
        .filter(|d| d.is_dir())
        .collect();
    dirs.sort();
    dirs
}

/// Configuration directories under `out` without a `summary.json` (not run to the end, or
/// interrupted), as `<task>/<name>`, with the number of finished trials in their `trials/`.
#[must_use]
pub fn unfinished(out: &Path) -> Vec<(String, usize)> {
    configuration_dirs(out)
        .into_iter()
        .filter(|d| !d.join("summary.json").is_file())
        .map(|d| {
            let trials = std::fs::read_dir(d.join("trials")).map_or(0, |entries| {
                entries
                    .flatten()
                    .filter(|e| {
                        let name = e.file_name();
                        let name = name.to_string_lossy();
                        name.starts_with("trial-") && name.ends_with(".json")
                    })
                    .count()
            });
            (relative_name(out, &d), trials)
        })
        .collect()
}

fn relative_name(out: &Path, dir: &Path) -> String {
    dir.strip_prefix(out)
        .unwrap_or(dir)
        .to_string_lossy()
        .into_owned()
}

/// Like [`load_cells`], but a directory with no finished configuration is an error that says
/// why (it does not exist, it is one run's directory, its configurations are unfinished or
/// empty), reported as the parameter `param` (`out`, `first`, …).
pub fn load_results(dir: &Path, param: &'static str) -> Result<Vec<CellData>> {
    if !dir.exists() {
        return Err(Error::invalid(
            param,
            dir.display(),
            "the directory does not exist",
        ));
    }
    if !dir.is_dir() {
        return Err(Error::invalid(param, dir.display(), "not a directory"));
    }
    let cells = load_cells(dir)?;
    if cells.is_empty() {
        return Err(Error::invalid(param, dir.display(), why_empty(dir)));
    }
    Ok(cells)
}

/// Why `dir` holds no finished `reproduce` configuration.
fn why_empty(dir: &Path) -> String {
    let expected = format!(
        "`versatile reproduce` writes one directory per configuration, {0}/gaussian/<algo>-k<K>/ \
         and {0}/reach/<algo>-k<K>/, each with a summary.json",
        dir.display()
    );
    if dir.join("run.json").is_file() {
        return format!(
            "it looks like a single run's directory (it has run.json, as written by \
             `versatile gaussian` or `versatile reach`), not a reproduce results directory; {expected}"
        );
    }
    let unfinished = unfinished(dir);
    if unfinished.is_empty() {
        return format!("it holds no reproduce configurations; {expected}");
    }
    let list: Vec<String> = unfinished
        .iter()
        .map(|(name, trials)| format!("{name} ({trials} finished trials)"))
        .collect();
    format!(
        "none of its configurations finished (no summary.json in {}); run the same \
         `versatile reproduce` command with --resume to finish them",
        list.join(", ")
    )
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
        "lhireps-exact" => "LHiREPS exact non-EM",
        "lhireps-plus" => "LHiREPS-plus",
        "reps" => "REPS",
        _ => "?",
    }
}
