//! The crate's one error type.
use thiserror::Error;

/// Every fallible operation of the crate returns this error.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is out of its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        /// The parameter's name as it appears in the config or on the command line.
        name: &'static str,
        /// The offending value.
        value: String,
        /// What the valid range is.
        reason: String,
    },

    // --- learning ---
    /// Inputs whose shapes disagree.
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    ShapeMismatch {
        /// What was being built or combined.
        what: &'static str,
        /// The expected shape.
        expected: String,
        /// The shape found.
        got: String,
    },
    /// A NaN or infinity where a finite number is required.
    #[error("non-finite value in {what}")]
    NonFinite {
        /// Where it was found.
        what: &'static str,
    },
    /// A reward of the batch is NaN or infinite.
    #[error("reward of sample {index} is {value}: rewards must be finite")]
    NonFiniteReward {
        /// Index of the sample in the batch.
        index: usize,
        /// The reward found.
        value: f64,
    },
    /// A covariance without a Cholesky factor.
    #[error("{what} is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix.
        what: &'static str,
    },
    /// A bound that no distribution can meet on this batch (e.g. a KL bound ε ≥ log N).
    #[error("infeasible bound `{name}` = {value}: {reason}")]
    InfeasibleBound {
        /// The bound's name (`epsilon`, `alpha`, …).
        name: &'static str,
        /// Its value.
        value: f64,
        /// Why it cannot be met.
        reason: String,
    },
    /// A dual optimisation that did not produce a usable solution.
    #[error("the {dual} dual did not converge: {reason}")]
    DualFailed {
        /// Which dual (`reps`, `hireps`, `lhireps option 3`, `gating`).
        dual: String,
        /// What went wrong.
        reason: String,
    },
    /// A learner applied to a policy it does not handle.
    #[error("{learner} cannot update this policy: {reason}")]
    UnsupportedPolicy {
        /// The learner.
        learner: &'static str,
        /// Why.
        reason: String,
    },

    // --- experiment ---
    /// Reading or writing results failed.
    #[error("i/o error on {path}: {source}")]
    Io {
        /// The file or directory.
        path: String,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A results file could not be (de)serialised.
    #[error("could not serialise {what}: {reason}")]
    Serialization {
        /// What was being written or read.
        what: String,
        /// The serialiser's message.
        reason: String,
    },
}

impl Error {
    /// Shorthand for [`Error::InvalidParameter`].
    pub fn invalid(
        name: &'static str,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self::InvalidParameter {
            name,
            value: value.to_string(),
            reason: reason.into(),
        }
    }

    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}

/// Shorthand for `Result<T, versatile::Error>`.
pub type Result<T, E = Error> = std::result::Result<T, E>;
