//! The two grids of the thesis's §5 — which learners, which numbers of options, how many
//! iterations — and the record of how a grid was run. Everything that reads or writes a
//! reproduction directory (`reproduce`, `results`, `figures`, `claims`, `report`) builds on this
//! module, which depends on none of them.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use versatile::robot::Backend;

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
}
