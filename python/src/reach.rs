//! `versatile.ReachEnv`: the planar arm reaching via-points (thesis §5.2) as a batch
//! environment. Episodes run in Rust on rayon's threads with the GIL released, each thread on a
//! simulator of its own kept between calls.

use std::path::PathBuf;
use std::sync::Mutex;

use nalgebra::DVector;
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use versatile::robot::Backend;
use versatile::task::{Evaluation, ReachTask, ReachTaskConfig, ReachWorker, Task};
use versatile::{Error, Result};

use crate::arrays::{matrix, rows};
use crate::{to_py, value_error};

/// The reaching task: a planar arm from URDF tracks the DMP trajectory an action encodes and is
/// rewarded for passing its via-points.
#[pyclass(module = "versatile._core", name = "ReachEnv", frozen, subclass)]
pub struct ReachEnv {
    task: ReachTask,
    /// Simulators kept between calls, one per thread that ran episodes.
    workers: Mutex<Vec<ReachWorker>>,
}

impl ReachEnv {
    fn take_workers(&self, n: usize) -> Result<Vec<ReachWorker>> {
        let mut kept = self.workers.lock().map_err(|_| Error::WorkerPanicked {
            task: "reach".into(),
        })?;
        let mut out: Vec<ReachWorker> = Vec::with_capacity(n);
        while out.len() < n {
            match kept.pop() {
                Some(w) => out.push(w),
                None => out.push(self.task.worker()?),
            }
        }
        Ok(out)
    }

    fn give_back(&self, workers: Vec<ReachWorker>) {
        if let Ok(mut kept) = self.workers.lock() {
            kept.extend(workers);
        }
    }

    /// Runs `chunk` on each thread's share of the (context, action) pairs, in parallel, on the
    /// kept simulators, and returns the results in order.
    fn run_all<O: Send>(
        &self,
        contexts: &[DVector<f64>],
        actions: &[DVector<f64>],
        chunk: impl Fn(&ReachTask, &mut ReachWorker, &[DVector<f64>], &[DVector<f64>]) -> Result<Vec<O>>
            + Sync,
    ) -> Result<Vec<O>> {
        let threads = rayon::current_num_threads().max(1);
        let size = contexts.len().div_ceil(threads).max(1);
        let mut workers = self.take_workers(contexts.len().div_ceil(size))?;
        let result = contexts
            .par_chunks(size)
            .zip(actions.par_chunks(size))
            .zip(workers.par_iter_mut())
            .map(|((ss, aa), worker)| chunk(&self.task, worker, ss, aa))
            .collect::<Result<Vec<Vec<O>>>>();
        self.give_back(workers);
        Ok(result?.into_iter().flatten().collect())
    }

    /// The episodes' rewards, each thread's share simulated as one batch
    /// ([`Task::evaluate_batch`]: many arms per Rapier world, lanes on the analytic backend).
    fn rewards(&self, contexts: &[DVector<f64>], actions: &[DVector<f64>]) -> Result<Vec<f64>> {
        self.run_all(contexts, actions, |task, worker, ss, aa| {
            task.evaluate_batch(worker, ss, aa)
                .into_iter()
                .map(|e| e.map(|e| e.reward))
                .collect()
        })
    }

    fn check_batch(&self, contexts: &[DVector<f64>], actions: &[DVector<f64>]) -> PyResult<()> {
        if contexts.len() != actions.len() {
            return Err(value_error(format!(
                "contexts and actions: {} and {} rows (one context per action)",
                contexts.len(),
                actions.len()
            )));
        }
        if let Some(i) = contexts.iter().position(|c| c.len() != 1) {
            return Err(value_error(format!(
                "contexts: expected 1 column (the reaching task's context), found {} in row {i}",
                contexts[i].len()
            )));
        }
        let d = self.task.action_dim();
        if let Some(i) = actions.iter().position(|a| a.len() != d) {
            return Err(value_error(format!(
                "actions: expected {d} columns ({} joints × {} basis functions), found {} in row {i}",
                self.task.chain().dof(),
                self.task.config().dmp.basis_functions,
                actions[i].len()
            )));
        }
        Ok(())
    }
}

#[pymethods]
impl ReachEnv {
    /// The reaching task: the crate's default, or a task file (TOML/JSON), with `urdf` and
    /// `backend` ("rapier" or "analytic") replacing the file's values.
    #[new]
    #[pyo3(signature = (urdf = None, task = None, backend = None))]
    fn new(urdf: Option<PathBuf>, task: Option<PathBuf>, backend: Option<&str>) -> PyResult<Self> {
        let mut config = match task {
            Some(path) => ReachTaskConfig::from_file(&path).map_err(to_py)?,
            None => ReachTaskConfig::default(),
        };
        if let Some(u) = urdf {
            config.urdf = u;
        }
        if let Some(b) = backend {
            config.sim.backend = b.parse::<Backend>().map_err(to_py)?;
        }
        let task = ReachTask::new(config).map_err(to_py)?;
        Ok(Self {
            task,
            workers: Mutex::new(Vec::new()),
        })
    }

    /// Size of an action: joints × DMP basis functions.
    #[getter]
    fn action_dim(&self) -> usize {
        self.task.action_dim()
    }

    /// Size of a context: 1 (the offset of the start pose).
    #[getter]
    fn context_dim(&self) -> usize {
        self.task.context_dim()
    }

    /// The arm's joints.
    #[getter]
    fn joints(&self) -> usize {
        self.task.chain().dof()
    }

    /// The simulator's name.
    #[getter]
    fn simulator(&self) -> String {
        self.task.simulator_name()
    }

    /// The via-point steps, in the order of the tip columns of `evaluate(..., terms=True)`.
    #[getter]
    fn via_point_steps(&self) -> Vec<usize> {
        self.task
            .config()
            .via_points
            .iter()
            .map(|v| v.step)
            .collect()
    }

    /// The via-point candidates of each step (x, y in m).
    #[getter]
    fn via_points(&self) -> Vec<Vec<[f64; 2]>> {
        self.task
            .config()
            .via_points
            .iter()
            .map(|v| v.points.clone())
            .collect()
    }

    /// The task's configuration as JSON (the `task_config` of the CLI's run.json).
    #[getter]
    fn config(&self) -> PyResult<String> {
        serde_json::to_string(self.task.config()).map_err(|e| value_error(e.to_string()))
    }

    /// `n` contexts drawn from the task's context distribution, from ChaCha8 stream `stream` of
    /// `seed`: n × 1. (`versatile eval --seed S` draws its contexts from stream
    /// `EVAL_CONTEXT_STREAM` of S.)
    #[pyo3(signature = (n, seed = 0, stream = 0))]
    fn sample_contexts<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        seed: u64,
        stream: u64,
    ) -> Bound<'py, PyArray2<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        let c: Vec<DVector<f64>> = (0..n).map(|_| self.task.sample_context(&mut rng)).collect();
        matrix(py, &c, self.task.context_dim())
    }

    /// The reward of each episode (context row i, action row i), run in parallel. With
    /// `terms=True`, a dict: `reward`, one array per named reward term, `tips` (N × via-point
    /// steps × 2: the tip at each via-point step) and `behaviours` (N × 2·steps: the task's
    /// behaviour descriptor of each episode, the same tips in rows, what the crate's run loop
    /// passes to LHiREPS-plus; present when every episode has one).
    #[pyo3(signature = (contexts, actions, terms = false))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        contexts: PyReadonlyArray2<'py, f64>,
        actions: PyReadonlyArray2<'py, f64>,
        terms: bool,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (contexts, actions) = (rows(&contexts), rows(&actions));
        self.check_batch(&contexts, &actions)?;
        if !terms {
            let rewards = py
                .detach(|| self.rewards(&contexts, &actions))
                .map_err(to_py)?;
            return Ok(rewards.into_pyarray(py).into_any());
        }
        let steps = self.via_point_steps();
        let results: Vec<(Evaluation, Vec<[f64; 2]>)> = py
            .detach(|| {
                self.run_all(&contexts, &actions, |task, worker, ss, aa| {
                    ss.iter()
                        .zip(aa)
                        .map(|(s, a)| {
                            let r = task.rollout(worker, s, a)?;
                            let tips = steps.iter().map(|&k| r.tip[k]).collect();
                            Ok((r.evaluation, tips))
                        })
                        .collect()
                })
            })
            .map_err(to_py)?;
        let out = PyDict::new(py);
        let rewards: Vec<f64> = results.iter().map(|(e, _)| e.reward).collect();
        out.set_item("reward", rewards.into_pyarray(py))?;
        if let Some((first, _)) = results.first() {
            for (t, term) in first.terms.iter().enumerate() {
                let values: Vec<f64> = results.iter().map(|(e, _)| e.terms[t].value).collect();
                out.set_item(term.name, values.into_pyarray(py))?;
            }
        }
        let tips = Array3::from_shape_fn((results.len(), steps.len(), 2), |(i, k, x)| {
            results[i].1[k][x]
        });
        out.set_item("tips", tips.into_pyarray(py))?;
        // Only when every episode has a descriptor of one length (the reaching task's always do).
        let described: Option<Vec<&Vec<f64>>> =
            results.iter().map(|(e, _)| e.behaviour.as_ref()).collect();
        if let Some(described) = described {
            let width = described.first().map_or(0, |b| b.len());
            if described.iter().all(|b| b.len() == width) {
                let behaviours =
                    Array2::from_shape_fn((described.len(), width), |(i, j)| described[i][j]);
                out.set_item("behaviours", behaviours.into_pyarray(py))?;
            }
        }
        Ok(out.into_any())
    }

    /// One episode in full: a dict with `reward`, the named terms, `joints` ((steps + 1) ×
    /// joints, rad) and `tip` ((steps + 1) × 2, m).
    fn rollout<'py>(
        &self,
        py: Python<'py>,
        context: PyReadonlyArray1<'py, f64>,
        action: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let s = DVector::from_iterator(context.len()?, context.as_array().iter().copied());
        let a = DVector::from_iterator(action.len()?, action.as_array().iter().copied());
        self.check_batch(std::slice::from_ref(&s), std::slice::from_ref(&a))?;
        let r = py
            .detach(|| {
                let mut w = self.take_workers(1)?;
                let r = self.task.rollout(&mut w[0], &s, &a);
                self.give_back(w);
                r
            })
            .map_err(to_py)?;
        let out = PyDict::new(py);
        out.set_item("reward", r.evaluation.reward)?;
        for term in &r.evaluation.terms {
            out.set_item(term.name, term.value)?;
        }
        let dof = self.task.chain().dof();
        let joints = Array2::from_shape_fn((r.joints.len(), dof), |(i, j)| r.joints[i][j]);
        out.set_item("joints", joints.into_pyarray(py))?;
        let tip = Array2::from_shape_fn((r.tip.len(), 2), |(i, j)| r.tip[i][j]);
        out.set_item("tip", tip.into_pyarray(py))?;
        Ok(out)
    }

    fn __repr__(&self) -> String {
        format!(
            "ReachEnv(urdf={:?}, joints={}, simulator={:?}, action_dim={})",
            self.task.config().urdf,
            self.task.chain().dof(),
            self.task.simulator_name(),
            self.task.action_dim()
        )
    }
}
