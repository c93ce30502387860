//! Two `reproduce` results directories compared configuration by configuration: are the
//! simulator backends (or two versions of the crate) statistically indistinguishable?
//!
//! For every configuration present in both, and every final metric below, the per-trial values
//! of the two runs are compared by Welch's t-test and the Mann–Whitney U test (two-sided). With
//! many comparisons some small p-values occur by chance, so the Holm–Bonferroni adjusted p-value
//! over the whole table is reported too: "indistinguishable" means no adjusted p below 0.05.

use std::path::Path;

use serde::Serialize;

use super::results::{load_cells, CellData};
use crate::math::mean_std;
use crate::math::stats::{holm_adjusted, mann_whitney_u, welch_t_test};
use crate::task::Metric;
use crate::{Error, Result};

/// The final-iteration columns of `metrics.csv` that are compared.
const ROW_METRICS: [&str; 3] = ["best_option_reward", "active_options", "diversity"];
/// The per-trial final metrics (`trials/trial-NNN.json`) that are compared when present.
const TRIAL_METRICS: [&str; 2] = ["leave_one_out_diversity", "best_option_via_point_reward"];

/// One metric of one configuration in both runs.
#[derive(Debug, Clone, Serialize)]
pub struct MetricComparison {
    /// `gaussian` or `reach`.
    pub task: String,
    /// Learner label.
    pub algo: String,
    /// K.
    pub options: usize,
    /// Metric name.
    pub metric: String,
    /// Mean and std over the first run's trials.
    pub first: (f64, f64),
    /// Mean and std over the second run's trials.
    pub second: (f64, f64),
    /// Trials with a finite value in each run.
    pub trials: (usize, usize),
    /// Welch's t-test p.
    pub welch_p: f64,
    /// Mann–Whitney U p.
    pub mann_whitney_p: f64,
    /// Holm–Bonferroni adjusted min(Welch, Mann–Whitney) p over the whole table (the minimum of
    /// two tests counts as two tests: it is doubled before adjusting).
    pub adjusted_p: f64,
}

/// Every comparison, and the verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// One row per configuration and metric.
    pub rows: Vec<MetricComparison>,
    /// The smallest adjusted p-value (NaN when nothing could be compared).
    pub smallest_adjusted_p: f64,
}

impl Comparison {
    /// Whether no adjusted p-value is below `level` (false when nothing could be tested).
    #[must_use]
    pub fn indistinguishable(&self, level: f64) -> bool {
        self.smallest_adjusted_p >= level
    }

    /// The table as Markdown.
    #[must_use]
    pub fn markdown(&self) -> String {
        let mut out = String::from(
            "| task | learner | K | metric | first (mean ± std) | second (mean ± std) | Welch p | Mann–Whitney p | Holm-adjusted p |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in &self.rows {
            out.push_str(&format!(
                "| {} | {} | {} | {} | {:.4} ± {:.4} | {:.4} ± {:.4} | {:.3} | {:.3} | {:.3} |\n",
                r.task,
                r.algo,
                r.options,
                r.metric,
                r.first.0,
                r.first.1,
                r.second.0,
                r.second.1,
                r.welch_p,
                r.mann_whitney_p,
                r.adjusted_p
            ));
        }
        out
    }
}

/// Final-iteration values per trial of a `metrics.csv` column.
fn final_row_values(cell: &CellData, metric: &str) -> Vec<f64> {
    let last = cell.rows.iter().map(|r| r.iteration).max().unwrap_or(0);
    cell.rows
        .iter()
        .filter(|r| r.iteration == last)
        .map(|r| match metric {
            "best_option_reward" => r.best_option_reward,
            "active_options" => r.active_options as f64,
            _ => r.diversity,
        })
        .filter(|v| v.is_finite())
        .collect()
}

#[derive(serde::Deserialize)]
struct TrialFinal {
    final_metrics: Vec<Metric>,
}

/// A per-trial final metric read from `trials/trial-NNN.json`, for every trial that has it.
fn trial_values(cell: &CellData, metric: &str) -> Result<Vec<f64>> {
    let mut values = Vec::new();
    for trial in 0..cell.summary.trials {
        let path = cell.dir.join(format!("trials/trial-{trial:03}.json"));
        let Ok(bytes) = std::fs::read(&path) else {
            continue;
        };
        let parsed: TrialFinal =
            serde_json::from_slice(&bytes).map_err(|e| Error::Serialization {
                what: path.display().to_string(),
                reason: e.to_string(),
            })?;
        values.extend(
            parsed
                .final_metrics
                .iter()
                .filter(|m| m.name == metric && m.value.is_finite())
                .map(|m| m.value),
        );
    }
    Ok(values)
}

/// Compares every configuration the two results directories share (only those of `task`, when
/// given: `gaussian` or `reach`).
pub fn compare(first: &Path, second: &Path, task: Option<&str>) -> Result<Comparison> {
    let a = load_cells(first)?;
    let b = load_cells(second)?;
    let mut rows = Vec::new();
    for cell in a.iter().filter(|c| task.is_none_or(|t| c.task == t)) {
        let Some(other) = b
            .iter()
            .find(|c| c.task == cell.task && c.algo == cell.algo && c.options == cell.options)
        else {
            continue;
        };
        let mut pairs = Vec::new();
        for metric in ROW_METRICS {
            pairs.push((
                metric,
                final_row_values(cell, metric),
                final_row_values(other, metric),
            ));
        }
        for metric in TRIAL_METRICS {
            pairs.push((
                metric,
                trial_values(cell, metric)?,
                trial_values(other, metric)?,
            ));
        }
        for (metric, x, y) in pairs {
            if x.len() < 2 || y.len() < 2 {
                continue;
            }
            // A metric that is constant and equal in both (e.g. every option alive) says nothing.
            if x.iter().chain(&y).all(|v| *v == x[0]) {
                continue;
            }
            rows.push(MetricComparison {
                task: cell.task.clone(),
                algo: cell.algo.clone(),
                options: cell.options,
                metric: metric.to_string(),
                first: mean_std(&x),
                second: mean_std(&y),
                trials: (x.len(), y.len()),
                welch_p: welch_t_test(&x, &y).p,
                mann_whitney_p: mann_whitney_u(&x, &y).p,
                adjusted_p: f64::NAN,
            });
        }
    }
    if rows.is_empty() {
        return Err(Error::invalid(
            "results directories",
            format!("{} and {}", first.display(), second.display()),
            "they share no finished configuration with comparable metrics",
        ));
    }
    let raw: Vec<f64> = rows
        .iter()
        .map(|r| (2.0 * r.welch_p.min(r.mann_whitney_p)).min(1.0))
        .collect();
    let adjusted = holm_adjusted(&raw);
    for (r, p) in rows.iter_mut().zip(&adjusted) {
        r.adjusted_p = *p;
    }
    let smallest_adjusted_p = adjusted
        .iter()
        .copied()
        .filter(|p| p.is_finite())
        .fold(f64::NAN, f64::min);
    Ok(Comparison {
        rows,
        smallest_adjusted_p,
    })
}
