//! `summary.json`: the final metrics of a run's trials, averaged where averaging means something.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::runner::metric;
use super::{RunConfig, TrialResult};
use crate::learner::Learner;
use crate::math::mean_std;
use crate::task::MetricKind;

/// Mean and standard deviation over trials.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
pub struct Stat {
    /// Mean over trials (NaN values skipped).
    pub mean: f64,
    /// Population standard deviation over trials.
    pub std: f64,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Summary {
    /// Task name.
    pub task: String,
    /// Learner label.
    pub algo: String,
    /// K.
    pub options: usize,
    /// Trials.
    pub trials: usize,
    /// Iterations.
    pub iterations: usize,
    /// Final-iteration metrics over trials (quantities only).
    #[serde(rename = "final")]
    pub final_metrics: BTreeMap<String, Stat>,
    /// Final metrics that are indices (e.g. `best_option`): one value per trial, in trial order,
    /// `null` where a trial has none. Never averaged.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub per_trial: BTreeMap<String, Vec<Option<usize>>>,
}

/// Summarises trials: mean ± std of each final metric.
#[must_use]
pub fn summarize<L: Learner>(task: &str, config: &RunConfig<L>, trials: &[TrialResult]) -> Summary {
    let mut names: Vec<String> = Vec::new();
    let mut index_names: Vec<String> = Vec::new();
    for t in trials {
        for m in &t.final_metrics {
            let list = match m.kind {
                MetricKind::Quantity => &mut names,
                MetricKind::Index => &mut index_names,
            };
            if !list.iter().any(|n| *n == m.name) {
                list.push(m.name.to_string());
            }
        }
    }
    let per_trial = index_names
        .into_iter()
        .map(|name| {
            let values = trials
                .iter()
                .map(|t| {
                    let v = metric(&t.final_metrics, &name);
                    // An index is stored as an exact small integer.
                    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                    (v.is_finite() && v >= 0.0).then_some(v as usize)
                })
                .collect();
            (name, values)
        })
        .collect();
    let final_metrics = names
        .into_iter()
        .map(|name| {
            let values: Vec<f64> = trials
                .iter()
                .map(|t| metric(&t.final_metrics, &name))
                .filter(|v| v.is_finite())
                .collect();
            let (mean, std) = mean_std(&values);
            (name, Stat { mean, std })
        })
        .collect();
    Summary {
        task: task.to_string(),
        algo: config.algorithm.name().to_string(),
        options: config.options,
        trials: config.trials,
        iterations: config.iterations,
        final_metrics,
        per_trial,
    }
}
