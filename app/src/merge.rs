//! `versatile reproduce report --from DIR... --out OUT`: the shards of a grid run
//! (`reproduce --shard I/N`), merged into one results directory that is the same, file for file
//! (`metrics.csv`, `options.csv`, `summary.json`, …), as the unsharded run.
//!
//! Everything is checked before anything is written: every shard directory must come from the
//! same grid settings (seed, trials, iterations, samples, backend, arm, crate version: each
//! configuration's `run.json` is compared like a `--resume`), the shards must be 0 … N − 1 of
//! one N, each exactly once, and together they must hold every trial of every configuration.
//! Then the trial files are copied into `OUT`, each configuration is finished by the run loop
//! from them alone ([`versatile::experiment::run_experiment`] with resume, which runs nothing
//! when every trial is there), and the summary, figures and report are rebuilt.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use versatile::experiment::records::write_atomic;
use versatile::experiment::{
    check_output_dir, run_experiment, unfinished_trials, NoObserver, Output, RunConfig,
};
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig, Task};
use versatile::{Error, Result};

use crate::grid::{write_grid_record, GridRecord, GridTask};
use crate::reproduce::{load_grid_records, rebuild};

/// A configuration's settings as its `run.json` in a shard records them.
struct CellSettings {
    task_name: String,
    task_config: serde_json::Value,
    config: RunConfig,
}

fn read_settings(dir: &Path) -> Result<CellSettings> {
    let path = dir.join("run.json");
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    let bad = |reason: String| Error::ResultsFile {
        path: path.display().to_string(),
        reason,
    };
    let value: serde_json::Value =
        serde_json::from_slice(&bytes).map_err(|e| bad(e.to_string()))?;
    let field = |name: &str| {
        value
            .get(name)
            .cloned()
            .ok_or_else(|| bad(format!("no `{name}`")))
    };
    let task_name = field("task")?
        .as_str()
        .map(str::to_string)
        .ok_or_else(|| bad("`task` is not a string".into()))?;
    let config: RunConfig =
        serde_json::from_value(field("config")?).map_err(|e| bad(format!("config: {e}")))?;
    Ok(CellSettings {
        task_name,
        task_config: field("task_config")?,
        config,
    })
}

/// The grid records of every shard directory, checked to be the shards 0 … N − 1 of one run.
fn check_shards(from: &[PathBuf]) -> Result<BTreeMap<String, Vec<GridRecord>>> {
    let mut by_task: BTreeMap<String, Vec<GridRecord>> = BTreeMap::new();
    for dir in from {
        if !dir.is_dir() {
            return Err(Error::invalid(
                "--from",
                dir.display(),
                "not a directory (a shard's --out)",
            ));
        }
        let records = load_grid_records(dir);
        if records.is_empty() {
            return Err(Error::invalid(
                "--from",
                dir.display(),
                "holds no reproduce-<task>.json: not the results of `reproduce --shard I/N`",
            ));
        }
        for r in records {
            by_task.entry(r.task.clone()).or_default().push(r);
        }
    }
    for (task, records) in &by_task {
        let first = &records[0];
        let count = first.shard.map(|s| s.count).ok_or_else(|| {
            Error::invalid(
                "--from",
                task,
                "a directory holds an unsharded run; merge only the shards of one run",
            )
        })?;
        for r in records {
            let same = [
                ("seed", r.seed == first.seed),
                ("crate_version", r.crate_version == first.crate_version),
                ("trials", r.trials == first.trials),
                ("iterations", r.iterations == first.iterations),
                ("samples", r.samples == first.samples),
                ("backend", r.backend == first.backend),
                ("shard count", r.shard.map(|s| s.count) == Some(count)),
            ];
            if let Some((setting, _)) = same.iter().find(|(_, same)| !same) {
                return Err(Error::invalid(
                    "--from",
                    task,
                    format!("the shards differ in {setting}: they are not shards of one run"),
                ));
            }
        }
        let mut indices: Vec<usize> = records
            .iter()
            .filter_map(|r| r.shard.map(|s| s.index))
            .collect();
        indices.sort_unstable();
        if indices != (0..count).collect::<Vec<_>>() {
            return Err(Error::invalid(
                "--from",
                task,
                format!(
                    "the {task} grid has shards {indices:?} of {count}: each of 0 … {} is \
                     needed exactly once",
                    count - 1
                ),
            ));
        }
    }
    Ok(by_task)
}

/// Copies `src`'s trial files into `dst/trials/`; a file both hold must have the same bytes.
fn copy_trial_files(src: &Path, dst: &Path) -> Result<()> {
    let src_trials = src.join("trials");
    let Ok(entries) = std::fs::read_dir(&src_trials) else {
        return Ok(());
    };
    let dst_trials = dst.join("trials");
    std::fs::create_dir_all(&dst_trials).map_err(|e| Error::io(&dst_trials, e))?;
    let mut names: Vec<_> = entries
        .flatten()
        .map(|e| e.file_name())
        .filter(|n| {
            let n = n.to_string_lossy();
            n.starts_with("trial-") && !n.ends_with(versatile::experiment::records::TEMP_SUFFIX)
        })
        .collect();
    names.sort();
    for name in names {
        let from = src_trials.join(&name);
        let to = dst_trials.join(&name);
        let bytes = std::fs::read(&from).map_err(|e| Error::io(&from, e))?;
        if let Ok(existing) = std::fs::read(&to) {
            if existing != bytes {
                return Err(Error::ResultsFile {
                    path: to.display().to_string(),
                    reason: format!(
                        "differs from {}: two shards ran the same trial differently",
                        from.display()
                    ),
                });
            }
            continue;
        }
        write_atomic(&to, &bytes)?;
    }
    Ok(())
}

/// Finishes one configuration in `dir` from its trial files (runs nothing: every trial is there).
fn finish<T: Task>(task: &T, settings: &CellSettings, dir: &Path) -> Result<()> {
    let output = Output {
        dir: Some(dir.to_path_buf()),
        resume: true,
        ..Output::default()
    };
    let result = run_experiment(
        task,
        &settings.task_config,
        &settings.config,
        &output,
        &NoObserver,
    )?;
    if result.resumed_trials != settings.config.trials {
        return Err(Error::ResultsFile {
            path: dir.display().to_string(),
            reason: format!(
                "{} of {} trials had to be run again while merging",
                settings.config.trials - result.resumed_trials,
                settings.config.trials
            ),
        });
    }
    Ok(())
}

fn action_dim(settings: &CellSettings) -> Result<usize> {
    Ok(match settings.task_name.as_str() {
        "gaussian" => gaussian_task(settings)?.action_dim(),
        _ => reach_task(settings)?.action_dim(),
    })
}

fn gaussian_task(settings: &CellSettings) -> Result<GaussianTask> {
    let config: GaussianTaskConfig = serde_json::from_value(settings.task_config.clone())
        .map_err(|e| Error::invalid("task_config", "gaussian", e.to_string()))?;
    GaussianTask::new(config)
}

fn reach_task(settings: &CellSettings) -> Result<ReachTask> {
    let config: ReachTaskConfig = serde_json::from_value(settings.task_config.clone())
        .map_err(|e| Error::invalid("task_config", "reach", e.to_string()))?;
    ReachTask::new(config)
}

/// Merges the shard directories `from` into `out` and rebuilds the summary, the figures and the
/// report there (and, with `publish`, in `PUBLISH` as [`rebuild`] does). `command` is recorded
/// in the merged grid records.
///
/// # Errors
/// Shards of different settings, a missing or repeated shard, a trial no shard finished, an
/// `out` that holds results of other settings or is one of `from`: all before anything is
/// written.
pub fn merge(
    from: &[PathBuf],
    out: &Path,
    publish: Option<&Path>,
    command: &str,
) -> Result<(Vec<versatile::experiment::Summary>, Vec<PathBuf>)> {
    if from.is_empty() {
        return Err(Error::invalid(
            "--from",
            "nothing",
            "give the shard directories",
        ));
    }
    let canonical = |p: &Path| std::fs::canonicalize(p).unwrap_or_else(|_| p.to_path_buf());
    if from.iter().any(|f| canonical(f) == canonical(out)) {
        return Err(Error::invalid(
            "--out",
            out.display(),
            "is one of the --from directories: merge into a new directory",
        ));
    }
    let by_task = check_shards(from)?;
    // Every configuration: the shards agree on its settings, `out` holds nothing else, and
    // together they finished every trial.
    let mut plan = Vec::new();
    for task in by_task.keys() {
        let grid = match task.as_str() {
            "gaussian" => GridTask::Gaussian,
            "reach" => GridTask::Reach,
            other => return Err(Error::invalid("--from", other, "an unknown grid")),
        };
        for cell in grid.cells() {
            let dirs: Vec<PathBuf> = from
                .iter()
                .map(|f| f.join(cell.dir()))
                .filter(|d| d.join("run.json").is_file())
                .collect();
            let Some(first) = dirs.first() else {
                return Err(Error::invalid(
                    "--from",
                    cell.dir().display(),
                    "no shard holds this configuration",
                ));
            };
            let settings = read_settings(first)?;
            for d in dirs.iter().chain([&out.join(cell.dir())]) {
                check_output_dir(
                    d,
                    &settings.task_name,
                    &settings.task_config,
                    &settings.config,
                )?;
            }
            let dim = action_dim(&settings)?;
            let mut missing: Vec<usize> = (0..settings.config.trials).collect();
            for d in &dirs {
                let unfinished = unfinished_trials(d, &settings.config, dim);
                missing.retain(|t| unfinished.contains(t));
            }
            if !missing.is_empty() {
                return Err(Error::invalid(
                    "--from",
                    cell.dir().display(),
                    format!(
                        "no shard finished trial(s) {missing:?}: run the missing shards (or \
                         rerun them with --resume) before merging"
                    ),
                ));
            }
            plan.push((cell, settings, dirs));
        }
    }
    for (cell, settings, dirs) in &plan {
        let dst = out.join(cell.dir());
        // `run.json` first: a directory of trial files without it is refused as unknown.
        std::fs::create_dir_all(&dst).map_err(|e| Error::io(&dst, e))?;
        let record = dirs[0].join("run.json");
        let bytes = std::fs::read(&record).map_err(|e| Error::io(&record, e))?;
        write_atomic(&dst.join("run.json"), &bytes)?;
        for d in dirs {
            copy_trial_files(d, &dst)?;
        }
        match settings.task_name.as_str() {
            "gaussian" => finish(&gaussian_task(settings)?, settings, &dst)?,
            _ => finish(&reach_task(settings)?, settings, &dst)?,
        }
    }
    for records in by_task.values() {
        let mut merged = records[0].clone();
        merged.command = command.to_string();
        merged.shard = None;
        merged.wall_seconds = records.iter().map(|r| r.wall_seconds).sum();
        merged.resumed_trials = records.iter().map(|r| r.resumed_trials).sum();
        merged.peak_rss_kb = records.iter().filter_map(|r| r.peak_rss_kb).max();
        merged.failed = records.iter().flat_map(|r| r.failed.clone()).collect();
        merged.merged_from = from.iter().map(|f| f.display().to_string()).collect();
        write_grid_record(out, &merged)?;
    }
    rebuild(out, publish)
}
