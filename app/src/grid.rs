//! The two grids of the thesis's §5 — which learners, which numbers of options, how many
//! iterations — and the record of how a grid was run. Everything that reads or writes a
//! reproduction directory (`reproduce`, `results`, `figures`, `claims`, `report`) builds on this
//! module, which depends on none of them.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use versatile::experiment::records::{to_json, write_atomic};
use versatile::robot::Backend;
use versatile::{Error, Result};

/// The learners of every grid, in the thesis's order.
pub const ALGOS: [&str; 3] = ["hireps", "lhireps-em", "lhireps"];
/// Numbers of options on the Gaussian Task (thesis §5.1).
pub const GAUSSIAN_OPTIONS: [usize; 3] = [5, 10, 20];
/// Numbers of options on the reaching task (thesis §5.2).
pub const REACH_OPTIONS: [usize; 3] = [2, 5, 10];

/// One of the two grids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GridTask {
    /// The Gaussian Task, 70 iterations.
    Gaussian,
    /// The reaching task, 100 iterations.
    Reach,
}

impl GridTask {
    /// `gaussian` or `reach` (also the subdirectory of `OUT`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Gaussian => "gaussian",
            Self::Reach => "reach",
        }
    }

    /// The thesis's iterations per trial.
    #[must_use]
    pub fn iterations(self) -> usize {
        match self {
            Self::Gaussian => 70,
            Self::Reach => 100,
        }
    }

    /// The thesis's numbers of options.
    #[must_use]
    pub fn options(self) -> [usize; 3] {
        match self {
            Self::Gaussian => GAUSSIAN_OPTIONS,
            Self::Reach => REACH_OPTIONS,
        }
    }

    /// The grid's configurations: every learner × every K.
    #[must_use]
    pub fn cells(self) -> Vec<Cell> {
        ALGOS
            .iter()
            .flat_map(|&algo| {
                self.options().into_iter().map(move |options| Cell {
                    task: self,
                    algo,
                    options,
                })
            })
            .collect()
    }
}

/// One configuration of a grid.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cell {
    /// The task.
    pub task: GridTask,
    /// Learner label.
    pub algo: &'static str,
    /// K.
    pub options: usize,
}

impl Cell {
    /// Its results directory relative to `OUT`: `<task>/<algo>-k<K>`.
    #[must_use]
    pub fn dir(&self) -> PathBuf {
        PathBuf::from(self.task.name()).join(format!("{}-k{}", self.algo, self.options))
    }
}

/// `OUT/reproduce-<task>.json`: how a grid was run.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GridRecord {
    /// `gaussian` or `reach`.
    pub task: String,
    /// The command line.
    pub command: String,
    /// Master seed.
    pub seed: u64,
    /// Crate version.
    pub crate_version: String,
    /// Trials per configuration.
    pub trials: usize,
    /// Iterations per trial.
    pub iterations: usize,
    /// New samples per iteration.
    pub samples: usize,
    /// The reaching task's simulator (`null` for the Gaussian Task).
    pub backend: Option<Backend>,
    /// Rayon threads.
    pub threads: usize,
    /// Wall time of this invocation's grid (s); with `--resume`, of the resumed part only.
    pub wall_seconds: f64,
    /// Trials loaded from earlier runs instead of being run.
    pub resumed_trials: usize,
    /// Peak resident set size of the process so far (KiB, Linux `VmHWM`), if known.
    pub peak_rss_kb: Option<u64>,
    /// Configurations that stopped with an error (`<task>/<algo>-k<K>`, error); the others
    /// still ran. Their finished trials stay in `trials/` for a later `--resume`.
    #[serde(default)]
    pub failed: Vec<(String, String)>,
    /// The shard this record's directory holds (`I/N`), if the grid was run in shards.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<Shard>,
    /// The shard directories a merged grid was built from (`reproduce report --from`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub merged_from: Vec<String>,
    /// The Gaussian Task of a Gaussian grid (its initial options included); `null` for the
    /// reaching grid and in records written before the initial options were flags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gaussian_task: Option<versatile::task::GaussianTaskConfig>,
}

/// `OUT/reproduce-<grid>.json`: where the record of the grid named `grid` lives.
#[must_use]
pub fn record_path(out: &Path, grid: &str) -> PathBuf {
    out.join(format!("reproduce-{grid}.json"))
}

/// Whether `out` holds any of the grid named `grid`: its record, or a finished configuration
/// (a `summary.json` in one of `dirs`, which are relative to `out`).
#[must_use]
pub fn grid_present(out: &Path, grid: &str, dirs: impl IntoIterator<Item = PathBuf>) -> bool {
    record_path(out, grid).is_file()
        || dirs
            .into_iter()
            .any(|d| out.join(d).join("summary.json").is_file())
}

/// Writes `record` to `OUT/reproduce-<its task>.json` ([`record_path`]).
///
/// # Errors
/// What [`to_json`] or [`write_atomic`] refuses.
pub fn write_grid_record(out: &Path, record: &GridRecord) -> Result<()> {
    write_atomic(
        &record_path(out, &record.task),
        &to_json(record, "reproduce record")?,
    )
}

/// One of `count` shards of a grid (`--shard I/N`, I counted from 0 as in a Slurm array's
/// `SLURM_ARRAY_TASK_ID` or a Kubernetes indexed Job's `JOB_COMPLETION_INDEX`).
///
/// The grid's (configuration, trial) pairs are numbered in order — grids as given, then learner,
/// K and trial — and pair j belongs to shard j mod N: every shard gets every configuration's
/// share, so the slow reaching configurations spread evenly.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// I, from 0 to N − 1.
    pub index: usize,
    /// N ≥ 1.
    pub count: usize,
}

impl Shard {
    /// The shard `index` of `count`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`--shard`) unless 0 ≤ index < count.
    pub fn new(index: usize, count: usize) -> Result<Self> {
        if count == 0 || index >= count {
            return Err(Error::invalid(
                "--shard",
                format!("{index}/{count}"),
                "I/N with N ≥ 1 and I from 0 to N − 1 (e.g. 0/3, 1/3, 2/3)",
            ));
        }
        Ok(Self { index, count })
    }

    /// The trials of each configuration of `tasks` (with `trials` each) that this shard runs.
    #[must_use]
    pub fn assign(self, tasks: &[GridTask], trials: usize) -> Vec<(Cell, Vec<usize>)> {
        let mut pair = 0;
        let mut out = Vec::new();
        for task in tasks {
            for cell in task.cells() {
                let mine: Vec<usize> = (0..trials)
                    .filter(|_| {
                        let is_mine = pair % self.count == self.index;
                        pair += 1;
                        is_mine
                    })
                    .collect();
                out.push((cell, mine));
            }
        }
        out
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl std::str::FromStr for Shard {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        let bad = || {
            Error::invalid(
                "--shard",
                s,
                "I/N with N ≥ 1 and I from 0 to N − 1 (e.g. 0/3, 1/3, 2/3)",
            )
        };
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let parse = |x: &str| x.trim().parse::<usize>().map_err(|_| bad());
        Self::new(parse(i)?, parse(n)?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_pair_once_and_evenly() {
        let tasks = [GridTask::Gaussian, GridTask::Reach];
        let trials = 4;
        let n = 3;
        let mut seen = std::collections::BTreeMap::new();
        let mut sizes = Vec::new();
        for i in 0..n {
            let mut size = 0;
            for (cell, mine) in Shard::new(i, n).unwrap().assign(&tasks, trials) {
                for t in mine {
                    *seen.entry((cell.dir(), t)).or_insert(0) += 1;
                    size += 1;
                }
            }
            sizes.push(size);
        }
        assert_eq!(seen.len(), 18 * trials);
        assert!(seen.values().all(|&c| c == 1));
        assert_eq!(sizes, vec![24, 24, 24]);
    }

    #[test]
    fn a_shard_is_i_of_n_counted_from_zero() {
        assert_eq!("2/3".parse::<Shard>().unwrap(), Shard::new(2, 3).unwrap());
        for bad in ["3/3", "1/0", "1", "a/3", "-1/3", ""] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("--shard"), "{bad}: {e}");
        }
    }
}
