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
}

/// Shorthand for `Result<T, versatile::Error>`.
pub type Result<T, E = Error> = std::result::Result<T, E>;
