//! The run loop's configuration.

use serde::{Deserialize, Serialize};

use crate::learner::Algorithm;
use crate::{Error, Result};

/// How many trials of how many iterations, with how many samples. Defaults: thesis §5.1 (the
/// Gaussian Task's 70 iterations; the reaching task uses 100).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunConfig {
    /// The learner and its hyperparameters.
    pub algorithm: Algorithm,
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

impl RunConfig {
    /// Checks every setting once, before any trial runs.
    pub fn validate(&self) -> Result<()> {
        self.algorithm.validate()?;
        if self.options == 0 {
            return Err(Error::invalid("options", 0, "at least one option"));
        }
        if matches!(self.algorithm, Algorithm::Reps(_)) && self.options != 1 {
            return Err(Error::invalid(
                "options",
                self.options,
                "REPS learns exactly one option",
            ));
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
        // A KL bound must stay below log N on the smallest batch (the first iteration's).
        for (name, epsilon) in self.algorithm.kl_bounds() {
            let limit = (self.samples as f64).ln();
            if epsilon >= limit {
                return Err(Error::invalid(
                    name,
                    epsilon,
                    format!(
                        "a KL bound must be below log N = {limit:.4} for N = {} samples",
                        self.samples
                    ),
                ));
            }
        }
        if let Algorithm::Lhireps(c) = &self.algorithm {
            let alpha = c.alpha_for(self.options);
            if self.options > 1 && alpha >= (self.options as f64).ln() {
                return Err(Error::invalid(
                    "alpha",
                    alpha,
                    format!("must be below log K = {:.4}", (self.options as f64).ln()),
                ));
            }
        }
        Ok(())
    }
}
