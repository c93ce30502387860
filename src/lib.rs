#![doc = include_str!("../README.md")]
#![forbid(unsafe_code)]

pub mod dmp;
pub mod error;
pub mod experiment;
pub mod learner;
pub mod math;
pub mod policy;
pub mod robot;
pub mod task;

pub use error::{Error, Result};

/// The types most programs need.
pub mod prelude {
    pub use crate::error::{Error, Result};
}
