//! `versatile._core.Optimizer`: a learner driven by ask/tell ([`versatile::experiment::AskTell`]).
//! The Python classes `REPS`, `HiREPS` and `LHiREPS` build one with their keyword arguments.

use nalgebra::{DMatrix, DVector};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use versatile::experiment::{option_liveness, AskTell, MAX_OPTIONS};
use versatile::learner::{Algorithm, Learner, RunShape};
use versatile::policy::{Features, LinearGaussian, MixedOptions};
use versatile::{Error, Result};

use crate::arrays::{matrix, rows, same_rows};
use crate::policy::Policy;
use crate::{to_py, value_error};

/// The learner `label` with `settings` (a JSON object of its configuration's fields) laid over
/// its defaults, nested objects field by field (`{"lhireps": {"kappa": 0.2}}` keeps the other
/// LHiREPS settings of LHiREPS-plus); unknown fields and invalid values are errors naming them.
fn algorithm(label: &str, settings: &str) -> Result<Algorithm> {
    let base = Algorithm::from_label(label)?;
    let mut value = serde_json::to_value(&base)
        .map_err(|e| Error::invalid("algorithm", label, e.to_string()))?;
    let extra: serde_json::Value = serde_json::from_str(settings)
        .map_err(|e| Error::invalid("settings", settings, format!("not a JSON object: {e}")))?;
    let (true, Some(fields)) = (value.is_object(), extra.as_object()) else {
        return Err(Error::invalid("settings", settings, "not a JSON object"));
    };
    if fields.contains_key("algo") {
        return Err(Error::invalid(
            "settings",
            "algo",
            "the learner is chosen by its class",
        ));
    }
    merge(&mut value, &extra);
    let algorithm: Algorithm = serde_json::from_value(value)
        .map_err(|e| Error::invalid("settings", settings, format!("{label}: {e}")))?;
    algorithm.validate()?;
    Ok(algorithm)
}

/// Lays `extra` over `base`: objects field by field, anything else replaced.
fn merge(base: &mut serde_json::Value, extra: &serde_json::Value) {
    match (base.as_object_mut(), extra.as_object()) {
        (Some(fields), Some(extra)) => {
            for (k, v) in extra {
                merge(
                    fields.entry(k.clone()).or_insert(serde_json::Value::Null),
                    v,
                );
            }
        }
        _ => *base = extra.clone(),
    }
}

/// The features a policy of `context_dim` context values uses by default: none (options) and a
/// bias (gating) without contexts, as the Gaussian Task's policy; linear options and a
/// quadratic gating with contexts, as the reaching task's (thesis §5.2).
fn features(name: Option<&str>, context_dim: usize, option: bool) -> Result<Features> {
    match name {
        Some(n) => serde_json::from_value(serde_json::Value::String(n.to_owned())).map_err(|_| {
            Error::invalid(
                if option {
                    "option_features"
                } else {
                    "gating_features"
                },
                n,
                "expected none, bias, linear, affine or quadratic",
            )
        }),
        None if context_dim == 0 => Ok(if option {
            Features::None
        } else {
            Features::Bias
        }),
        None => Ok(if option {
            Features::Linear
        } else {
            Features::Quadratic
        }),
    }
}

/// Settings of a fresh policy: K options with means drawn uniformly per dimension in
/// [`low`, `high`), covariance `std`² I, zero gains, a uniform gating.
struct Start<'a> {
    options: usize,
    action_dim: usize,
    context_dim: usize,
    low: &'a [f64],
    high: &'a [f64],
    std: f64,
    option_features: Features,
    gating_features: Features,
}

impl Start<'_> {
    /// Draws option by option, dimension by dimension, from `rng` (for one dimension and no
    /// context, the Gaussian Task's initial policy).
    fn policy(&self, rng: &mut ChaCha8Rng) -> Result<MixedOptions> {
        let d = self.action_dim;
        if self.low.len() != d || self.high.len() != d {
            return Err(Error::ShapeMismatch {
                what: "init_mean_low / init_mean_high",
                expected: format!("{d} values (one per action dimension) or one"),
                found: format!("{} and {}", self.low.len(), self.high.len()),
            });
        }
        for (i, (lo, hi)) in self.low.iter().zip(self.high).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(Error::invalid(
                    "init_mean_low / init_mean_high",
                    format!("[{lo}, {hi}) in dimension {i}"),
                    "finite with low < high",
                ));
            }
        }
        if !(self.std.is_finite() && self.std > 0.0) {
            return Err(Error::invalid(
                "init_std",
                self.std,
                "must be finite and > 0",
            ));
        }
        let f = self.option_features.dim(self.context_dim);
        let options = (0..self.options)
            .map(|_| {
                let bias = DVector::from_fn(d, |i, _| rng.random_range(self.low[i]..self.high[i]));
                LinearGaussian::new(
                    bias,
                    DMatrix::zeros(d, f),
                    DMatrix::from_diagonal_element(d, d, self.std * self.std),
                )
            })
            .collect::<Result<Vec<_>>>()?;
        MixedOptions::new(
            self.option_features,
            self.gating_features,
            options,
            self.context_dim,
        )
    }
}

/// What `ask` returns: actions N × action_dim and the options that drew them.
type AskedArrays<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<i64>>);

/// A learner, its policy and its random stream, asked for actions and told their rewards.
#[pyclass(module = "versatile._core", name = "Optimizer")]
pub struct Optimizer {
    driver: AskTell,
    context_dim: usize,
    /// Wall time of the last update inside Rust (s): what `tell` costs beyond it is the binding's.
    last_update_seconds: f64,
}

impl Optimizer {
    fn context_rows(
        &self,
        contexts: Option<PyReadonlyArray2<'_, f64>>,
        n: usize,
    ) -> PyResult<Vec<DVector<f64>>> {
        match contexts {
            Some(c) => {
                let c = rows(&c);
                if let Some(bad) = c.iter().position(|r| r.len() != self.context_dim) {
                    return Err(value_error(format!(
                        "contexts: expected {} columns (context_dim), found {} in row {bad}",
                        self.context_dim,
                        c[bad].len()
                    )));
                }
                Ok(c)
            }
            None if self.context_dim == 0 => Ok(vec![DVector::zeros(0); n]),
            None => Err(value_error(format!(
                "this learner takes contexts: pass an array of shape (N, {})",
                self.context_dim
            ))),
        }
    }
}

#[pymethods]
impl Optimizer {
    #[new]
    #[pyo3(signature = (
        algo, settings, options, action_dim, context_dim, seed, init_mean_low, init_mean_high,
        init_std, reuse_previous, strict, policy = None, option_features = None,
        gating_features = None
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        algo: &str,
        settings: &str,
        options: usize,
        action_dim: usize,
        context_dim: usize,
        seed: u64,
        init_mean_low: Vec<f64>,
        init_mean_high: Vec<f64>,
        init_std: f64,
        reuse_previous: bool,
        strict: bool,
        policy: Option<PyRef<'_, Policy>>,
        option_features: Option<&str>,
        gating_features: Option<&str>,
    ) -> PyResult<Self> {
        let learner = algorithm(algo, settings).map_err(to_py)?;
        if options == 0 || options > MAX_OPTIONS {
            return Err(to_py(Error::invalid(
                "options",
                options,
                format!("between 1 and {MAX_OPTIONS}"),
            )));
        }
        if action_dim == 0 {
            return Err(to_py(Error::invalid("action_dim", 0, "at least 1")));
        }
        // Checks that need no batch (e.g. REPS takes one option); batch sizes are checked at
        // every tell.
        learner
            .check(&RunShape::new(options, usize::MAX / 4))
            .map_err(to_py)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let start = match policy {
            Some(p) => {
                let p = p.inner.clone();
                if p.len() != options || p.action_dim() != action_dim {
                    return Err(to_py(Error::ShapeMismatch {
                        what: "starting policy",
                        expected: format!("{options} options of {action_dim} action values"),
                        found: format!("{} options of {} action values", p.len(), p.action_dim()),
                    }));
                }
                p
            }
            None => Start {
                options,
                action_dim,
                context_dim,
                low: &init_mean_low,
                high: &init_mean_high,
                std: init_std,
                option_features: features(option_features, context_dim, true).map_err(to_py)?,
                gating_features: features(gating_features, context_dim, false).map_err(to_py)?,
            }
            .policy(&mut rng)
            .map_err(to_py)?,
        };
        let checked = Policy {
            inner: start.clone(),
        };
        if policy_width_mismatch(&checked, context_dim) {
            return Err(value_error(format!(
                "the policy's features do not fit contexts of {context_dim} values"
            )));
        }
        let driver = AskTell::new(learner, start, seed)
            .map_err(to_py)?
            .with_reuse_previous(reuse_previous)
            .with_strict(strict)
            .with_context_dim(context_dim)
            .with_generator(rng);
        Ok(Self {
            driver,
            context_dim,
            last_update_seconds: f64::NAN,
        })
    }

    /// Draws `n` actions (a learner without contexts) or one per row of `contexts`: returns
    /// (actions N × action_dim float64, options N int64).
    #[pyo3(signature = (n = None, contexts = None))]
    fn ask<'py>(
        &mut self,
        py: Python<'py>,
        n: Option<usize>,
        contexts: Option<PyReadonlyArray2<'py, f64>>,
    ) -> PyResult<AskedArrays<'py>> {
        let xs = match (n, contexts) {
            (Some(_), Some(_)) => return Err(value_error("pass either n or contexts, not both")),
            (None, None) => return Err(value_error("pass n (the number of samples) or contexts")),
            (Some(n), None) => self.context_rows(None, n)?,
            (None, Some(c)) => self.context_rows(Some(c), 0)?,
        };
        let d = self.driver.policy().action_dim();
        let asked = self.driver.ask(&xs).map_err(to_py)?;
        let options: Vec<i64> = asked.options.iter().map(|&o| o as i64).collect();
        Ok((matrix(py, &asked.actions, d), options.into_pyarray(py)))
    }

    /// Updates the policy from `rewards` (higher is better) of `actions`. Without `contexts`
    /// and `options`, they are the last ask's; `behaviours` (N × d_b) describe the episodes
    /// (only LHiREPS-plus reads them). Returns the update's report as JSON.
    #[pyo3(signature = (actions, rewards, contexts = None, options = None, behaviours = None))]
    fn tell(
        &mut self,
        py: Python<'_>,
        actions: PyReadonlyArray2<'_, f64>,
        rewards: PyReadonlyArray1<'_, f64>,
        contexts: Option<PyReadonlyArray2<'_, f64>>,
        options: Option<PyReadonlyArray1<'_, i64>>,
        behaviours: Option<PyReadonlyArray2<'_, f64>>,
    ) -> PyResult<String> {
        let rewards: Vec<f64> = rewards.as_array().iter().copied().collect();
        let behaviours: Option<Vec<Vec<f64>>> = behaviours.map(|b| {
            b.as_array()
                .rows()
                .into_iter()
                .map(|r| r.iter().copied().collect())
                .collect()
        });
        let asked = self.driver.asked();
        // The usual loop tells the asked actions back: compare in place, convert only when they
        // differ.
        let same_as_asked = contexts.is_none()
            && options.is_none()
            && asked.is_some_and(|a| same_rows(&actions, &a.actions));
        let actions = if same_as_asked {
            Vec::new()
        } else {
            rows(&actions)
        };
        let started = std::time::Instant::now();
        let report = if same_as_asked {
            let driver = &mut self.driver;
            py.detach(|| match behaviours {
                Some(b) => driver.tell_with_behaviours(&rewards, b),
                None => driver.tell(&rewards),
            })
            .map_err(to_py)?
        } else {
            // Without contexts or options, the last ask's are taken when it drew as many rows.
            let asked = asked.filter(|a| a.actions.len() == actions.len());
            let contexts = match contexts {
                Some(c) => self.context_rows(Some(c), 0)?,
                None => match asked {
                    Some(a) => a.contexts.clone(),
                    None => self.context_rows(None, actions.len())?,
                },
            };
            let options =
                match options {
                    Some(o) => o
                        .as_array()
                        .iter()
                        .map(|&o| {
                            usize::try_from(o).map_err(|_| {
                                value_error(format!("options: {o} is not an option index"))
                            })
                        })
                        .collect::<PyResult<Vec<usize>>>()?,
                    None => match asked {
                        Some(a) => a.options.clone(),
                        None => return Err(value_error(
                            "tell without a matching ask: pass options (the option that drew each \
                             action)",
                        )),
                    },
                };
            let driver = &mut self.driver;
            py.detach(|| match behaviours {
                Some(b) => {
                    driver.tell_samples_with_behaviours(contexts, actions, options, rewards, b)
                }
                None => driver.tell_samples(contexts, actions, options, rewards),
            })
            .map_err(to_py)?
        };
        self.last_update_seconds = started.elapsed().as_secs_f64();
        let told = self.driver.last_contexts();
        let (probabilities, live) =
            option_liveness(self.driver.policy(), told.iter().map(|c| c.as_slice()));
        let mut value = serde_json::to_value(&report).map_err(|e| value_error(e.to_string()))?;
        if let Some(fields) = value.as_object_mut() {
            fields.insert(
                "live_options".into(),
                live.iter().filter(|l| **l).count().into(),
            );
            fields.insert("option_probabilities".into(), probabilities.into());
            fields.insert("updates".into(), self.driver.updates().into());
        }
        Ok(value.to_string())
    }

    /// The current policy.
    #[getter]
    fn policy(&self) -> Policy {
        Policy {
            inner: self.driver.policy().clone(),
        }
    }

    /// Wall time of the last `tell`'s update inside Rust, in seconds.
    #[getter]
    fn last_update_seconds(&self) -> f64 {
        self.last_update_seconds
    }

    /// How many updates `tell` has made.
    #[getter]
    fn updates(&self) -> usize {
        self.driver.updates()
    }

    /// The learner's configuration as JSON (the `algorithm` of the CLI's run.json).
    #[getter]
    fn settings(&self) -> PyResult<String> {
        serde_json::to_string(self.driver.learner()).map_err(|e| value_error(e.to_string()))
    }

    /// The learner's label (`lhireps-em`, `reps`, …).
    #[getter]
    fn label(&self) -> &'static str {
        self.driver.learner().name()
    }

    /// Size of a context.
    #[getter]
    fn context_dim(&self) -> usize {
        self.context_dim
    }
}

/// Whether `policy`'s features cannot be made from contexts of `context_dim` values.
fn policy_width_mismatch(policy: &Policy, context_dim: usize) -> bool {
    let p = &policy.inner;
    p.option_features().dim(context_dim) != p.options()[0].feature_dim()
        || p.gating_features().dim(context_dim) != p.gating().parameters().ncols()
}
