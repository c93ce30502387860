//! The crate's one error type.
use thiserror::Error;

/// Every fallible operation of the crate returns this error.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum Error {
    /// A configuration value is out of its valid range.
    #[error("invalid parameter `{name}` = {value}: {reason}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        reason: String,
    },

    // --- dmp ---
    /// A DMP weight vector whose length is not `joints × basis_functions`.
    #[error(
        "wrong number of DMP weights: expected {expected} ({joints} joints × {basis_functions} basis functions), got {got}"
    )]
    DmpWeightCount {
        expected: usize,
        got: usize,
        joints: usize,
        basis_functions: usize,
    },
    /// A DMP start or goal vector whose length is not the DMP's joint count.
    #[error("DMP `{what}` has {got} entries, expected one per joint ({expected})")]
    DmpJointCount {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// A NaN or infinite DMP input (weight, start or goal), which would poison the whole trajectory.
    #[error("DMP `{what}`[{index}] is not finite: {value}")]
    DmpNonFinite {
        what: &'static str,
        index: usize,
        value: f64,
    },

    // --- plot ---
    /// A figure could not be written to disk.
    #[error("cannot write plot `{}`: {source}", path.display())]
    PlotWrite {
        path: std::path::PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// An SVG could not be rasterised (only with the `png` feature).
    #[error("cannot render plot `{}` to PNG: {reason}", path.display())]
    PlotRender {
        path: std::path::PathBuf,
        reason: String,
    },
}

/// Shorthand for `Result<T, versatile::Error>`.
pub type Result<T, E = Error> = std::result::Result<T, E>;
