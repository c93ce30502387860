//! The run loop's configuration.

use serde::{Deserialize, Serialize};

use crate::learner::Algorithm;
use crate::{Error, Result};

/// How many trials of how many iterations, with how many samples. Defaults: SPEC.md §1 (the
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
    /// Whether the previous iteration's samples join the batch (SPEC: 500 new + 500 reused). Default true.
    pub reuse_previous: bool,
    /// Master seed: trial t uses ChaCha8 stream t of this seed. Default 1.
    pub seed: u64,
}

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
