//! `versatile.GaussianTask`: the 1-D multimodal reward of thesis §5.1.

use numpy::{IntoPyArray, PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use versatile::task::{GaussianTask as Task, GaussianTaskConfig};

use crate::policy::Policy;
use crate::{to_py, value_error};

/// The Gaussian Task: reward a mixture of Gaussian bumps over one action value, no context.
#[pyclass(module = "versatile._core", name = "GaussianTask", frozen)]
pub struct GaussianTask {
    task: Task,
}

#[pymethods]
impl GaussianTask {
    /// The thesis's six modes, or `means` and `heights` of your own.
    #[new]
    #[pyo3(signature = (means = None, heights = None, initial_std = None, initial_mean_range = None))]
    fn new(
        means: Option<Vec<f64>>,
        heights: Option<Vec<f64>>,
        initial_std: Option<f64>,
        initial_mean_range: Option<(f64, f64)>,
    ) -> PyResult<Self> {
        let mut config = GaussianTaskConfig::default();
        if let Some(m) = means {
            config.means = m;
        }
        if let Some(h) = heights {
            config.heights = h;
        }
        if let Some(s) = initial_std {
            config.initial_std = s;
        }
        if let Some(r) = initial_mean_range {
            config.initial_mean_range = r;
        }
        Task::new(config).map(|task| Self { task }).map_err(to_py)
    }

    /// Size of an action: 1.
    #[getter]
    fn action_dim(&self) -> usize {
        1
    }

    /// Size of a context: 0.
    #[getter]
    fn context_dim(&self) -> usize {
        0
    }

    /// The largest reward.
    #[getter]
    fn maximum(&self) -> f64 {
        self.task.maximum()
    }

    /// The modes' means.
    #[getter]
    fn means(&self) -> Vec<f64> {
        self.task.config().means.clone()
    }

    /// The reward of each row of `actions` (N × 1); `contexts` is ignored (the task has none).
    #[pyo3(signature = (contexts, actions))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        contexts: Option<Bound<'py, PyAny>>,
        actions: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let _ = contexts;
        let a = actions.as_array();
        if a.ncols() != 1 {
            return Err(value_error(format!(
                "actions: expected 1 column (the Gaussian Task's action size), found {}",
                a.ncols()
            )));
        }
        Ok(a.column(0)
            .iter()
            .map(|&x| self.task.reward(x))
            .collect::<Vec<f64>>()
            .into_pyarray(py))
    }

    /// The policy's diversity: (1/M) Σₖ max over live options of E[exp(−(a − μₖ)²/2)] over the M
    /// modes (the crate's score of thesis §5.1).
    /// `live[o]` says which options count (default: all).
    #[pyo3(signature = (policy, live = None))]
    fn diversity(&self, policy: PyRef<'_, Policy>, live: Option<Vec<bool>>) -> PyResult<f64> {
        let live = live_mask(&policy, live)?;
        Ok(self.task.diversity(&policy.inner, &live))
    }

    /// The best live option's expected reward divided by the task's maximum.
    #[pyo3(signature = (policy, live = None))]
    fn best_option_reward(
        &self,
        policy: PyRef<'_, Policy>,
        live: Option<Vec<bool>>,
    ) -> PyResult<f64> {
        let live = live_mask(&policy, live)?;
        Ok(self.task.best_option_reward(&policy.inner, &live))
    }
}

fn live_mask(policy: &Policy, live: Option<Vec<bool>>) -> PyResult<Vec<bool>> {
    let k = policy.inner.len();
    match live {
        Some(l) if l.len() != k => Err(value_error(format!(
            "live: expected {k} values (one per option), found {}",
            l.len()
        ))),
        Some(l) => Ok(l),
        None => Ok(vec![true; k]),
    }
}
