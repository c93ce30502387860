//! What a run records: one row per trial × iteration, one per trial × iteration × option, and
//! the summary; written atomically and durably so an interrupted run (a kill, a crash, a full
//! disk) leaves only whole files.

use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// One trial × iteration (`metrics.csv`): the run loop's columns ([`LOOP_COLUMNS`]), then the
/// task's metrics of the iteration's policy ([`crate::task::Task::policy_metrics`]), one column
/// each, named by the task, in the task's order.
///
/// Write and read rows with [`metrics_csv`] and [`read_metrics_csv`]: the task's columns have
/// names only the rows know, so the generic [`to_csv`] refuses these rows (with an error, never
/// by dropping the columns), and a plain CSV deserialiser would leave `task_metrics` empty.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MetricsRow {
    /// Learner label.
    pub algo: String,
    /// K.
    pub options: usize,
    /// Trial index.
    pub trial: usize,
    /// Iteration index (0 = the initial policy's samples).
    pub iteration: usize,
    /// Normalised mean reward of the best option (highest mean reward in the last iteration),
    /// traced back over all iterations; NaN in an iteration where that option drew no samples
    /// (a HiREPS option that died and later came back).
    pub best_option_reward: f64,
    /// Options with p(o) > 1e-10, p(o) averaged over the batch's states.
    pub active_options: usize,
    /// Σ_o samples with q(o|s,a) > 1e-10.
    pub effective_samples: usize,
    /// Mean (normalised) reward of the iteration's new samples.
    pub mean_reward: f64,
    /// KL realised by the sample weights.
    pub kl_weights: f64,
    /// KL between the new and the old parametric policy.
    pub kl_policy: f64,
    /// κ used by the update.
    pub kappa: f64,
    /// Mean η over live options (reward units).
    pub eta: f64,
    /// Mean ξ over live options (reward units).
    pub xi: f64,
    /// Gating η (LHiREPS).
    pub gating_eta: f64,
    /// Gating β (LHiREPS).
    pub gating_beta: f64,
    /// E_s KL of the gating step.
    pub gating_kl: f64,
    /// E_s entropy of the gating after the step.
    pub gating_entropy: f64,
    /// Options that kept their parameters for lack of weight.
    pub dead_options: usize,
    /// Multipliers at a bound, `;`-separated.
    pub at_bound: String,
    /// Number of warnings the update raised.
    pub warnings: usize,
    /// The task's metrics, name → value, in the task's order (the Gaussian Task: `diversity`,
    /// `best_option_reward_without_best_mode`, `best_option_reward_without_two_best_modes`).
    /// Serialised as bare values after the loop's columns (see [`metrics_csv`]).
    #[serde(serialize_with = "values_only", skip_deserializing)]
    pub task_metrics: Vec<(String, f64)>,
}

/// The run loop's columns of `metrics.csv`, in order (the fields of [`MetricsRow`] before
/// `task_metrics`); the task's columns follow them.
pub const LOOP_COLUMNS: [&str; 20] = [
    "algo",
    "options",
    "trial",
    "iteration",
    "best_option_reward",
    "active_options",
    "effective_samples",
    "mean_reward",
    "kl_weights",
    "kl_policy",
    "kappa",
    "eta",
    "xi",
    "gating_eta",
    "gating_beta",
    "gating_kl",
    "gating_entropy",
    "dead_options",
    "at_bound",
    "warnings",
];

impl MetricsRow {
    /// The task's metric `name` in this row, if the task reports one of that name.
    #[must_use]
    pub fn task_metric(&self, name: &str) -> Option<f64> {
        self.task_metrics
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| *v)
    }
}

fn values_only<S: serde::Serializer>(metrics: &[(String, f64)], s: S) -> Result<S::Ok, S::Error> {
    s.collect_seq(metrics.iter().map(|(_, v)| v))
}

/// Refuses task metric names a `metrics.csv` cannot hold: a name of the loop's columns, the
/// same name twice, or an empty name.
pub(crate) fn check_task_columns<'a>(names: impl IntoIterator<Item = &'a str>) -> Result<()> {
    let mut seen: Vec<&str> = Vec::new();
    for name in names {
        let reason = if name.is_empty() {
            Some("a metric needs a name: it is a column of metrics.csv")
        } else if LOOP_COLUMNS.contains(&name) {
            Some("the run loop has a metrics.csv column of this name; rename the task's metric")
        } else if seen.contains(&name) {
            Some("the task reports two metrics of this name in one iteration")
        } else {
            None
        };
        if let Some(reason) = reason {
            return Err(Error::invalid("task metric", format!("`{name}`"), reason));
        }
        seen.push(name);
    }
    Ok(())
}

/// `metrics.csv` (or a trial's `trial-NNN.metrics.csv`): the loop's columns, then the task's,
/// named after the first row's task metrics. Every row must report the same task metrics in
/// the same order (one task, one run).
///
/// # Errors
/// [`Error::Serialization`] when a row's task metrics differ from the first row's, or
/// [`Error::InvalidParameter`] for a name that is not a valid column: one of
/// [`LOOP_COLUMNS`], the same name twice, or an empty name.
pub fn metrics_csv(rows: &[&MetricsRow]) -> Result<Vec<u8>> {
    let serialization = |reason: String| Error::Serialization {
        what: "metrics.csv".into(),
        reason,
    };
    let names: Vec<&str> = rows.first().map_or_else(Vec::new, |r| {
        r.task_metrics.iter().map(|(n, _)| n.as_str()).collect()
    });
    check_task_columns(names.iter().copied())?;
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    w.write_record(LOOP_COLUMNS.iter().copied().chain(names.iter().copied()))
        .map_err(|e| serialization(e.to_string()))?;
    for r in rows {
        if !r
            .task_metrics
            .iter()
            .map(|(n, _)| n.as_str())
            .eq(names.iter().copied())
        {
            return Err(serialization(format!(
                "trial {} iteration {} reports the task metrics {:?}, the first row {:?}: one \
                 file holds one task's columns",
                r.trial,
                r.iteration,
                r.task_metrics.iter().map(|(n, _)| n).collect::<Vec<_>>(),
                names
            )));
        }
        w.serialize(r).map_err(|e| serialization(e.to_string()))?;
    }
    w.into_inner().map_err(|e| serialization(e.to_string()))
}

/// Rows of a `metrics.csv` written by [`metrics_csv`]: every column that is not one of
/// [`LOOP_COLUMNS`] is a task metric, read back by its name, in the file's order.
///
/// # Errors
/// [`Error::Io`] when the file cannot be read, [`Error::ResultsFile`] naming the file and what
/// is wrong (a missing loop column, a value that is not a number).
pub fn read_metrics_csv(path: &Path) -> Result<Vec<MetricsRow>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let damaged = |reason: String| Error::ResultsFile {
        path: path.display().to_string(),
        reason,
    };
    let mut r = csv::Reader::from_reader(bytes.as_slice());
    let headers = r.headers().map_err(|e| damaged(e.to_string()))?.clone();
    if let Some(missing) = LOOP_COLUMNS
        .iter()
        .find(|c| !headers.iter().any(|h| h == **c))
    {
        return Err(damaged(format!("no column `{missing}`")));
    }
    let task_columns: Vec<(usize, &str)> = headers
        .iter()
        .enumerate()
        .filter(|(_, h)| !LOOP_COLUMNS.contains(h))
        .collect();
    let mut rows = Vec::new();
    for (line, record) in r.records().enumerate() {
        let record = record.map_err(|e| damaged(e.to_string()))?;
        let mut row: MetricsRow = record
            .deserialize(Some(&headers))
            .map_err(|e| damaged(e.to_string()))?;
        row.task_metrics = task_columns
            .iter()
            .map(|(i, name)| {
                let text = record.get(*i).unwrap_or_default();
                text.parse::<f64>()
                    .map(|v| ((*name).to_string(), v))
                    .map_err(|_| {
                        damaged(format!(
                            "row {}: column `{name}` holds `{text}`, not a number",
                            line + 1
                        ))
                    })
            })
            .collect::<Result<_>>()?;
        rows.push(row);
    }
    Ok(rows)
}

/// One trial × iteration × option (`options.csv`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct OptionRow {
    /// Learner label.
    pub algo: String,
    /// K.
    pub options: usize,
    /// Trial.
    pub trial: usize,
    /// Iteration.
    pub iteration: usize,
    /// Option index.
    pub option: usize,
    /// Normalised mean reward of the option's new samples (NaN when it drew none).
    pub mean_reward: f64,
    /// p(o) averaged over the batch's states.
    pub gating_probability: f64,
    /// Samples with q(o|s,a) > 1e-10.
    pub effective_samples: usize,
    /// η of the option's step (reward units).
    pub eta: f64,
    /// ξ of the option's step.
    pub xi: f64,
    /// κ of the option's step.
    pub kappa: f64,
    /// KL realised by the option's weights.
    pub kl_weights: f64,
    /// Whether it kept its parameters.
    pub dead: bool,
}

/// The temporary file [`write_atomic`] writes `path` through: `path` with `.tmp` appended to
/// its name, in the same directory (a rename is only atomic within one file system).
fn temp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(TEMP_SUFFIX);
    path.with_file_name(name)
}

/// What a temporary file's name ends in; [`remove_stale_temp_files`] removes files ending in it.
pub const TEMP_SUFFIX: &str = ".tmp";

/// Writes `contents` to `path` durably through a temporary file and a rename, so that readers
/// (and a resumed run) never see a half-written file, and after a crash or power loss `path`
/// holds either its previous contents or `contents`, whole.
///
/// The temporary file is flushed to the disk (`fsync`) before the rename, and the directory
/// after it (on Unix), so the rename cannot reach the disk before the data it points at. A
/// failed write (e.g. a full disk) removes its temporary file and leaves `path` as it was.
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    let tmp = temp_path(path);
    let written = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(contents)?;
        file.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        // Name the file that was not written: the temporary one no longer exists.
        return Err(Error::io(path, e));
    }
    if let Err(e) = std::fs::rename(&tmp, path) {
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    sync_parent(path)
}

/// Flushes the directory entry of `path` (the rename) to the disk. Unix only: elsewhere a
/// directory cannot be opened as a file, and NTFS journals renames itself.
fn sync_parent(path: &Path) -> Result<()> {
    #[cfg(unix)]
    {
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d,
            _ => Path::new("."),
        };
        let synced = std::fs::File::open(dir).and_then(|d| d.sync_all());
        match synced {
            // Some file systems (e.g. some FUSE ones) cannot sync a directory; the rename is
            // still atomic there, only its durability is up to them.
            Err(e)
                if e.kind() == std::io::ErrorKind::InvalidInput
                    || e.kind() == std::io::ErrorKind::Unsupported =>
            {
                Ok(())
            }
            Err(e) => Err(Error::io(dir, e)),
            Ok(()) => Ok(()),
        }
    }
    #[cfg(not(unix))]
    {
        let _ = path;
        Ok(())
    }
}

/// Removes the temporary files ([`TEMP_SUFFIX`]) an interrupted run left in the results
/// directory `dir` and in `dir/trials/`; returns how many it removed. Call it before a run
/// writes into `dir` (no other process may be writing there at the same time). Directories and
/// other files are left alone; a missing `dir` or `dir/trials/` has nothing to remove.
pub fn remove_stale_temp_files(dir: &Path) -> Result<usize> {
    let mut removed = 0;
    for d in [dir.to_path_buf(), dir.join("trials")] {
        let entries = match std::fs::read_dir(&d) {
            Ok(entries) => entries,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => continue,
            Err(e) => return Err(Error::io(&d, e)),
        };
        for entry in entries {
            let entry = entry.map_err(|e| Error::io(&d, e))?;
            let stale = entry.file_name().to_string_lossy().ends_with(TEMP_SUFFIX)
                && !entry
                    .file_type()
                    .map_err(|e| Error::io(entry.path(), e))?
                    .is_dir();
            if stale {
                std::fs::remove_file(entry.path()).map_err(|e| Error::io(entry.path(), e))?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// Rows as CSV text (with a header).
pub fn to_csv<T: Serialize>(rows: &[T]) -> Result<Vec<u8>> {
    let mut w = csv::Writer::from_writer(Vec::new());
    for r in rows {
        w.serialize(r).map_err(|e| Error::Serialization {
            what: "csv row".into(),
            reason: e.to_string(),
        })?;
    }
    w.into_inner().map_err(|e| Error::Serialization {
        what: "csv".into(),
        reason: e.to_string(),
    })
}

/// A value as pretty JSON bytes.
pub fn to_json<T: Serialize + ?Sized>(value: &T, what: &str) -> Result<Vec<u8>> {
    serde_json::to_vec_pretty(value).map_err(|e| Error::Serialization {
        what: what.into(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(dir: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }

    fn row(task_metrics: Vec<(String, f64)>) -> MetricsRow {
        MetricsRow {
            algo: "lhireps".into(),
            options: 3,
            trial: 1,
            iteration: 2,
            best_option_reward: 0.1 + 0.2,
            active_options: 3,
            effective_samples: 17,
            mean_reward: -1e-300,
            kl_weights: f64::NAN,
            kl_policy: f64::INFINITY,
            kappa: 0.5,
            eta: 1.0 / 3.0,
            xi: -0.0,
            gating_eta: 2.0,
            gating_beta: 3.0,
            gating_kl: 4.0,
            gating_entropy: 5.0,
            dead_options: 0,
            at_bound: "eta[0];xi[1]".into(),
            warnings: 1,
            task_metrics,
        }
    }

    #[test]
    fn metrics_csv_writes_the_task_columns_after_the_loops_and_reads_them_back_bit_for_bit() {
        let metrics = vec![
            ("my_metric".to_string(), 0.1 + 0.7),
            ("nothing".to_string(), f64::NAN),
        ];
        let rows = [row(metrics.clone()), row(metrics)];
        let bytes = metrics_csv(&rows.iter().collect::<Vec<_>>()).unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        let header = text.lines().next().unwrap();
        assert_eq!(
            header,
            format!("{},my_metric,nothing", LOOP_COLUMNS.join(","))
        );
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        std::fs::write(&path, &bytes).unwrap();
        let back = read_metrics_csv(&path).unwrap();
        // Debug prints every f64 exactly (and NaN, which `==` would not accept).
        assert_eq!(format!("{back:?}"), format!("{rows:?}"));
        assert_eq!(back[0].task_metric("my_metric"), Some(0.1 + 0.7));
        assert_eq!(back[0].task_metric("diversity"), None);
    }

    #[test]
    fn the_generic_csv_writer_refuses_metrics_rows_instead_of_dropping_their_task_columns() {
        assert!(to_csv(&[row(vec![("my_metric".into(), 1.0)])]).is_err());
    }

    #[test]
    fn a_task_column_that_clashes_or_changes_is_refused() {
        let clash = row(vec![("mean_reward".into(), 1.0)]);
        let err = metrics_csv(&[&clash]).unwrap_err();
        assert!(
            matches!(&err, Error::InvalidParameter { value, .. } if value == "`mean_reward`"),
            "{err}"
        );
        let twice = row(vec![("a".into(), 1.0), ("a".into(), 2.0)]);
        assert!(metrics_csv(&[&twice]).is_err());
        let (first, other) = (row(vec![("a".into(), 1.0)]), row(vec![("b".into(), 1.0)]));
        let err = metrics_csv(&[&first, &other]).unwrap_err();
        assert!(matches!(&err, Error::Serialization { .. }), "{err}");
    }

    #[test]
    fn a_metrics_file_without_a_loop_column_or_with_a_bad_value_names_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        let good =
            String::from_utf8(metrics_csv(&[&row(vec![("m".into(), 1.0)])]).unwrap()).unwrap();
        std::fs::write(&path, good.replacen("mean_reward", "mean", 1)).unwrap();
        let err = read_metrics_csv(&path).unwrap_err().to_string();
        assert!(
            err.contains("`mean_reward`") && err.contains("metrics.csv"),
            "{err}"
        );
        let (head, body) = good.split_once('\n').unwrap();
        let body = body.trim_end().rsplit_once(',').unwrap().0.to_string() + ",high\n";
        std::fs::write(&path, format!("{head}\n{body}")).unwrap();
        let err = read_metrics_csv(&path).unwrap_err().to_string();
        assert!(err.contains("`m`") && err.contains("high"), "{err}");
    }

    #[test]
    fn write_atomic_replaces_the_file_and_leaves_no_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("summary.json");
        write_atomic(&path, b"old").unwrap();
        write_atomic(&path, b"new contents").unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), b"new contents");
        assert_eq!(names(dir.path()), ["summary.json"]);
    }

    /// A full disk: the temporary file is a symlink to `/dev/full`, whose writes fail with
    /// ENOSPC. The previous file must survive and the temporary file must be gone.
    #[cfg(target_os = "linux")]
    #[test]
    fn a_write_onto_a_full_disk_keeps_the_old_file_and_removes_its_temp_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("trial-003.json");
        write_atomic(&path, b"the last complete trial").unwrap();
        let tmp = dir.path().join("trial-003.json.tmp");
        std::os::unix::fs::symlink("/dev/full", &tmp).unwrap();
        let err = write_atomic(&path, b"a newer trial").unwrap_err();
        match &err {
            Error::Io { path: p, source } => {
                assert_eq!(*p, path.display().to_string(), "{err}");
                assert_eq!(source.raw_os_error(), Some(28), "ENOSPC expected: {err}");
            }
            other => panic!("expected an i/o error, got {other}"),
        }
        assert_eq!(std::fs::read(&path).unwrap(), b"the last complete trial");
        assert_eq!(names(dir.path()), ["trial-003.json"]);
    }

    /// A rename that fails (the target is a non-empty directory) removes the temporary file too.
    #[test]
    fn a_failed_rename_removes_the_temp_file_and_names_the_target() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("metrics.csv");
        std::fs::create_dir(&path).unwrap();
        std::fs::write(path.join("inside"), b"x").unwrap();
        let err = write_atomic(&path, b"rows").unwrap_err();
        assert!(
            matches!(&err, Error::Io { path: p, .. } if *p == path.display().to_string()),
            "{err}"
        );
        assert_eq!(names(dir.path()), ["metrics.csv"]);
        assert_eq!(names(&path), ["inside"]);
    }

    #[test]
    fn stale_temp_files_are_removed_from_the_directory_and_trials() {
        let dir = tempfile::tempdir().unwrap();
        let trials = dir.path().join("trials");
        std::fs::create_dir(&trials).unwrap();
        for f in ["metrics.csv", "metrics.csv.tmp", "summary.json.tmp"] {
            std::fs::write(dir.path().join(f), b"").unwrap();
        }
        for f in [
            "trial-000.json",
            "trial-001.options.csv.tmp",
            "trial-001.json.tmp",
        ] {
            std::fs::write(trials.join(f), b"").unwrap();
        }
        // Not ours to remove: a directory with the suffix, and files one level further down.
        std::fs::create_dir(dir.path().join("figures.tmp")).unwrap();
        std::fs::create_dir(trials.join("deeper")).unwrap();
        std::fs::write(trials.join("deeper").join("x.tmp"), b"").unwrap();
        assert_eq!(remove_stale_temp_files(dir.path()).unwrap(), 4);
        assert_eq!(names(dir.path()), ["figures.tmp", "metrics.csv", "trials"]);
        assert_eq!(names(&trials), ["deeper", "trial-000.json"]);
        assert_eq!(names(&trials.join("deeper")), ["x.tmp"]);
        assert_eq!(remove_stale_temp_files(dir.path()).unwrap(), 0);
    }

    #[test]
    fn a_missing_results_directory_has_no_stale_temp_files() {
        let dir = tempfile::tempdir().unwrap();
        assert_eq!(
            remove_stale_temp_files(&dir.path().join("not-yet")).unwrap(),
            0
        );
        // Without trials/ (e.g. the top of a `reproduce` directory).
        std::fs::write(dir.path().join("REPRODUCTION.md.tmp"), b"").unwrap();
        assert_eq!(remove_stale_temp_files(dir.path()).unwrap(), 1);
    }
}
