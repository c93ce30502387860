//! The Python module `versatile._core`: the learners as ask/tell objects, policies, and the
//! reaching arm and the Gaussian Task as batch environments. The Python package `versatile`
//! (python/versatile/) wraps it with keyword signatures and numpy conversions.
//!
//! Every crate error becomes a Python exception carrying the crate's message: `OSError` for a
//! file that cannot be read or written, `ValueError` for everything else. Batch evaluations
//! release the GIL and run on rayon's threads.

use pyo3::exceptions::{PyOSError, PyValueError};
use pyo3::prelude::*;

mod arrays;
mod gaussian;
mod optimizer;
mod policy;
mod reach;

/// The crate's error as a Python exception with its message.
pub(crate) fn to_py(error: versatile::Error) -> PyErr {
    match error {
        versatile::Error::Io { .. } => PyOSError::new_err(error.to_string()),
        other => PyValueError::new_err(other.to_string()),
    }
}

/// A `ValueError` with `message`.
pub(crate) fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add(
        "EVAL_CONTEXT_STREAM",
        versatile::experiment::EVAL_STREAM_BASE,
    )?;
    m.add_class::<optimizer::Optimizer>()?;
    m.add_class::<policy::Policy>()?;
    m.add_class::<reach::ReachEnv>()?;
    m.add_class::<gaussian::GaussianTask>()?;
    m.add_function(wrap_pyfunction!(policy::load, m)?)?;
    Ok(())
}
