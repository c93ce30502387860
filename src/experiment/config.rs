//! The run loop's configuration.

use serde::{Deserialize, Serialize};

use crate::learner::{Algorithm, Learner, RunShape};
use crate::{Error, Result};

/// How many trials of how many iterations, with how many samples, and the learner `L`.
/// Defaults: thesis §5.1 (the Gaussian Task's 70 iterations; the reaching task uses 100).
///
/// `L` is any [`Learner`]; the built-in ones are the serialisable [`Algorithm`] (the default).
/// A run writes `L`'s settings into `run.json` (so `L: Serialize`) and reads them back to
/// refuse a `resume` with other settings (so `L: Deserialize`). Build a configuration for your
/// own learner with [`RunConfig::with_learner`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig<L = Algorithm> {
    /// The learner and its hyperparameters (the name is kept for `run.json`'s sake).
    pub algorithm: L,
    /// Number of options K.
    pub options: usize,
    /// Independent trials. Default 20.
    pub trials: usize,
    /// Iterations (policy updates) per trial. Default 70.
    pub iterations: usize,
    /// New samples per iteration. Default 500.
    pub samples: usize,
    /// Whether the previous iteration's samples join the batch (thesis §5.1: 500 new + 500 reused). Default true.
    pub reuse_previous: bool,
    /// Master seed: trial t uses ChaCha8 stream t of this seed. Default 1.
    pub seed: u64,
    /// Whether an update that fails (a dual that does not converge, a bound that cannot be met on
    /// the batch) stops the run. Default false: the policy is kept for that iteration, the failure
    /// is recorded as a warning (`warnings.csv`, the trial's files, stderr) and the run goes on.
    #[serde(default)]
    pub strict: bool,
}

/// The most options a run accepts (our choice: the learners' cost grows as samples × options,
/// and more options than this has no use on any task here; a typo such as `--options 100000`
/// is refused at once instead of running for minutes).
pub const MAX_OPTIONS: usize = 1000;
/// The most new samples per iteration a run accepts (our choice: a batch of twice this many
/// samples, times K options, must fit in memory).
pub const MAX_SAMPLES: usize = 1_000_000;

impl Default for RunConfig {
    fn default() -> Self {
        Self {
            algorithm: Algorithm::from_label("lhireps").expect("known label"),
            options: 10,
            trials: 20,
            iterations: 70,
            samples: 500,
            reuse_previous: true,
            seed: 1,
            strict: false,
        }
    }
}

impl<L> RunConfig<L> {
    /// The same run with another learner (e.g. `RunConfig::default().with_learner(mine)`).
    #[must_use]
    pub fn with_learner<M>(self, learner: M) -> RunConfig<M> {
        RunConfig {
            algorithm: learner,
            options: self.options,
            trials: self.trials,
            iterations: self.iterations,
            samples: self.samples,
            reuse_previous: self.reuse_previous,
            seed: self.seed,
            strict: self.strict,
        }
    }

    /// The shape of the run the learner is checked against ([`Learner::check`]).
    #[must_use]
    pub fn shape(&self) -> RunShape {
        RunShape::new(self.options, self.samples)
    }
}

impl<L: Learner> RunConfig<L> {
    /// Checks every setting once, before any trial runs: the loop's own (options, trials,
    /// iterations, samples), then the learner's ([`Learner::check`]).
    pub fn validate(&self) -> Result<()> {
        if self.options == 0 {
            return Err(Error::invalid("options", 0, "at least one option"));
        }
        if self.options > MAX_OPTIONS {
            return Err(Error::invalid(
                "options",
                self.options,
                format!("at most {MAX_OPTIONS} options"),
            ));
        }
        if self.trials == 0 {
            return Err(Error::invalid("trials", 0, "at least one trial"));
        }
        if self.iterations == 0 {
            return Err(Error::invalid("iterations", 0, "at least one iteration"));
        }
        if self.samples < 2 {
            return Err(Error::invalid(
                "samples",
                self.samples,
                "at least 2 samples per iteration",
            ));
        }
        if self.samples > MAX_SAMPLES {
            return Err(Error::invalid(
                "samples",
                self.samples,
                format!("at most {MAX_SAMPLES} new samples per iteration"),
            ));
        }
        if self.options > self.samples {
            return Err(Error::invalid(
                "options",
                self.options,
                format!(
                    "more options than the {} new samples per iteration: most options would \
                     never be sampled; use at most {} options or more samples",
                    self.samples, self.samples
                ),
            ));
        }
        self.algorithm.check(&self.shape())
    }
}
