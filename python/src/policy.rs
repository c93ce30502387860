//! `versatile.Policy`: a trained mixture of options (the CLI's policy JSON), read-only, with its
//! parameters as numpy arrays.

use std::path::{Path, PathBuf};

use nalgebra::DMatrix;
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray2};
use pyo3::prelude::*;
use versatile::policy::MixedOptions;
use versatile::Error;

use crate::arrays::{dmatrix, rows, stack};
use crate::{to_py, value_error};

/// A mixture of linear-Gaussian options under a softmax gating.
#[pyclass(module = "versatile._core", name = "Policy", frozen)]
#[derive(Clone)]
pub struct Policy {
    pub(crate) inner: MixedOptions,
}

impl Policy {
    /// The policy's contexts as rows, or one empty context when it takes none.
    fn contexts(&self, contexts: Option<PyReadonlyArray2<'_, f64>>) -> PyResult<Vec<Vec<f64>>> {
        match contexts {
            Some(c) => Ok(rows(&c)
                .into_iter()
                .map(|r| r.as_slice().to_vec())
                .collect()),
            None if self.context_free() => Ok(vec![Vec::new()]),
            None => Err(value_error(
                "this policy's options or gating depend on the context: pass contexts",
            )),
        }
    }

    /// Whether neither the options nor the gating read the context.
    pub(crate) fn context_free(&self) -> bool {
        let p = &self.inner;
        p.option_features().dim(0) == p.options()[0].feature_dim()
            && p.gating_features().dim(0) == p.gating().parameters().ncols()
    }

    fn check_width(&self, context: &[f64]) -> PyResult<()> {
        let p = &self.inner;
        let (of, gf) = (
            p.option_features().dim(context.len()),
            p.gating_features().dim(context.len()),
        );
        if of == p.options()[0].feature_dim() && gf == p.gating().parameters().ncols() {
            return Ok(());
        }
        Err(value_error(format!(
            "a context of {} values does not fit this policy ({} option features of {:?}, {} \
             gating features of {:?})",
            context.len(),
            p.options()[0].feature_dim(),
            p.option_features(),
            p.gating().parameters().ncols(),
            p.gating_features()
        )))
    }
}

/// Reads a policy from `path`: a policy's JSON (`Policy.save`), a `policies.json` of a training
/// run (one policy per trial), or a results directory holding one.
pub(crate) fn read_policy(path: &Path, trial: Option<usize>) -> versatile::Result<MixedOptions> {
    let file = if path.is_dir() {
        path.join("policies.json")
    } else {
        path.to_path_buf()
    };
    let text = std::fs::read_to_string(&file).map_err(|e| Error::io(&file, e))?;
    let bad = |reason: String| Error::ResultsFile {
        path: file.display().to_string(),
        reason,
    };
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
    let value = match value {
        serde_json::Value::Array(list) => {
            let n = list.len();
            let t = trial.unwrap_or(0);
            list.into_iter().nth(t).ok_or_else(|| {
                bad(format!(
                    "holds {n} trials' policies; trial {t} is not one of them"
                ))
            })?
        }
        one => {
            if trial.is_some_and(|t| t > 0) {
                return Err(bad(format!(
                    "holds one policy; trial {} asked for",
                    trial.unwrap_or(0)
                )));
            }
            one
        }
    };
    let policy: MixedOptions =
        serde_json::from_value(value).map_err(|e| bad(format!("not a policy: {e}")))?;
    policy.check()?;
    Ok(policy)
}

#[pymethods]
impl Policy {
    /// A policy from its JSON text (as `to_json` writes it).
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<Self> {
        let inner: MixedOptions =
            serde_json::from_str(text).map_err(|e| value_error(format!("not a policy: {e}")))?;
        inner.check().map_err(to_py)?;
        Ok(Self { inner })
    }

    /// The policy as JSON: the format of the CLI's policy files.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner).map_err(|e| value_error(e.to_string()))
    }

    /// Writes the policy's JSON to `path` (readable by `versatile.load`, `versatile eval`
    /// and `versatile adapt`).
    fn save(&self, path: PathBuf) -> PyResult<()> {
        let text = self.to_json()?;
        std::fs::write(&path, text).map_err(|e| to_py(Error::io(&path, e)))
    }

    /// Number of options K.
    #[getter]
    fn options(&self) -> usize {
        self.inner.len()
    }

    /// Size of an action.
    #[getter]
    fn action_dim(&self) -> usize {
        self.inner.action_dim()
    }

    /// The options' biases, K × action_dim (their means when they take no context).
    #[getter]
    fn biases<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let o = self.inner.options();
        Array2::from_shape_fn((o.len(), self.inner.action_dim()), |(k, i)| o[k].bias()[i])
            .into_pyarray(py)
    }

    /// The options' gains on their context features, K × action_dim × features.
    #[getter]
    fn gains<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let o = self.inner.options();
        let g: Vec<DMatrix<f64>> = o.iter().map(|x| x.gain().clone()).collect();
        stack(py, &g, (self.inner.action_dim(), o[0].feature_dim()))
    }

    /// The options' covariances, K × action_dim × action_dim.
    #[getter]
    fn covariances<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray3<f64>> {
        let c: Vec<DMatrix<f64>> = self
            .inner
            .options()
            .iter()
            .map(|x| x.covariance().clone())
            .collect();
        let d = self.inner.action_dim();
        stack(py, &c, (d, d))
    }

    /// The softmax gating's parameters, K × gating features.
    #[getter]
    fn gating_parameters<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        dmatrix(py, self.inner.gating().parameters())
    }

    /// The options' means at each context: K × action_dim without contexts (a context-free
    /// policy), N × K × action_dim with an N × context_dim array.
    #[pyo3(signature = (contexts = None))]
    fn means<'py>(
        &self,
        py: Python<'py>,
        contexts: Option<PyReadonlyArray2<'py, f64>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let given = contexts.is_some();
        let xs = self.contexts(contexts)?;
        let (k, d) = (self.inner.len(), self.inner.action_dim());
        let mut out = Array3::<f64>::zeros((xs.len(), k, d));
        for (n, x) in xs.iter().enumerate() {
            self.check_width(x)?;
            let f = self.inner.option_features().of(x);
            for (o, option) in self.inner.options().iter().enumerate() {
                for (i, m) in option.mean(&f).iter().enumerate() {
                    out[(n, o, i)] = *m;
                }
            }
        }
        if given {
            return Ok(out.into_pyarray(py).into_any());
        }
        let one = out.index_axis_move(numpy::ndarray::Axis(0), 0);
        Ok(one.into_pyarray(py).into_any())
    }

    /// The gating's option probabilities π(o|s): K without contexts, N × K with them.
    #[pyo3(signature = (contexts = None))]
    fn gating_probabilities<'py>(
        &self,
        py: Python<'py>,
        contexts: Option<PyReadonlyArray2<'py, f64>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let given = contexts.is_some();
        let xs = self.contexts(contexts)?;
        let k = self.inner.len();
        let mut out = Array2::<f64>::zeros((xs.len(), k));
        for (n, x) in xs.iter().enumerate() {
            self.check_width(x)?;
            let log = self
                .inner
                .gating()
                .log_probabilities(&self.inner.gating_features().of(x));
            for (o, l) in log.iter().enumerate() {
                out[(n, o)] = l.exp();
            }
        }
        if given {
            return Ok(out.into_pyarray(py).into_any());
        }
        let one: Array1<f64> = out.row(0).to_owned();
        Ok(PyArray1::from_owned_array(py, one).into_any())
    }

    fn __repr__(&self) -> String {
        format!(
            "Policy(options={}, action_dim={}, option_features={:?}, gating_features={:?})",
            self.inner.len(),
            self.inner.action_dim(),
            self.inner.option_features(),
            self.inner.gating_features()
        )
    }
}

/// Reads a policy: a policy's JSON, a training run's `policies.json` (trial `trial`, default 0)
/// or a results directory.
#[pyfunction]
#[pyo3(signature = (path, trial = None))]
pub(crate) fn load(path: PathBuf, trial: Option<usize>) -> PyResult<Policy> {
    read_policy(&path, trial)
        .map(|inner| Policy { inner })
        .map_err(to_py)
}
