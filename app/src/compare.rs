//! Two `reproduce` results directories compared configuration by configuration: are the
//! simulator backends (or two versions of the crate) statistically indistinguishable?
//!
//! For every configuration present in both, and every final metric below, the per-trial values
//! of the two runs are compared by Welch's t-test and the Mann–Whitney U test (two-sided). With
//! many comparisons some small p-values occur by chance, so the Holm–Bonferroni adjusted p-value
//! over the whole table is reported too: "indistinguishable" means no adjusted p below 0.05.
//! Metrics with fewer than [`DEFAULT_MIN_TRIALS`] trials on a side (or `--min-trials`) are shown
//! as "too few trials" and not tested; configurations that ran with different iterations or
//! samples are not compared at all.

use std::path::Path;

use serde::Serialize;

use crate::results::{load_results, CellData};
use crate::stats::{holm_adjusted, mann_whitney_u, welch_t_test, wilcoxon_signed_rank};
use versatile::experiment::records::LOOP_COLUMNS;
use versatile::math::mean_std;
use versatile::task::Metric;
use versatile::{Error, Result};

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
    /// Whether the metric was tested.
    pub status: RowStatus,
    /// Welch's t-test p.
    pub welch_p: f64,
    /// Mann–Whitney U p.
    pub mann_whitney_p: f64,
    /// Holm–Bonferroni adjusted min(Welch, Mann–Whitney) p over the tested rows of the table
    /// (the minimum of two tests counts as two tests: it is doubled before adjusting).
    pub adjusted_p: f64,
}

/// Whether a row was tested.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum RowStatus {
    /// Both tests ran; the row counts towards the verdict.
    #[serde(rename = "compared")]
    Compared,
    /// Fewer than [`CompareOptions::min_trials`] values on a side: shown, not tested (p-values
    /// NaN, `null` in JSON), not part of the verdict.
    #[serde(rename = "too few trials")]
    TooFewTrials,
}

/// Every comparison, and the verdict.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// One row per configuration and metric.
    pub rows: Vec<MetricComparison>,
    /// The smallest adjusted p-value over the tested rows.
    pub smallest_adjusted_p: f64,
    /// The fewest trials per side a row needed to be tested.
    pub min_trials: usize,
    /// Shared configurations not compared because they ran with different settings, and how.
    pub different_settings: Vec<String>,
}

impl Comparison {
    /// Whether no adjusted p-value is below `level` (false when nothing could be tested).
    #[must_use]
    pub fn indistinguishable(&self, level: f64) -> bool {
        self.smallest_adjusted_p >= level
    }

    /// Rows shown but not tested (too few trials).
    #[must_use]
    pub fn untested(&self) -> usize {
        self.rows
            .iter()
            .filter(|r| r.status != RowStatus::Compared)
            .count()
    }

    /// The table as Markdown.
    #[must_use]
    pub fn markdown(&self) -> String {
        let mut out = String::from(
            "| task | learner | K | metric | first (mean ± std) | second (mean ± std) | Welch p | Mann–Whitney p | Holm-adjusted p |\n|---|---|---|---|---|---|---|---|---|\n",
        );
        for r in &self.rows {
            let tests = match r.status {
                RowStatus::Compared => format!(
                    "{:.3} | {:.3} | {:.3}",
                    r.welch_p, r.mann_whitney_p, r.adjusted_p
                ),
                RowStatus::TooFewTrials => format!(
                    "too few trials ({} / {} < {}) | — | —",
                    r.trials.0, r.trials.1, self.min_trials
                ),
            };
            out.push_str(&format!(
                "| {} | {} | {} | {} | {:.4} ± {:.4} | {:.4} ± {:.4} | {tests} |\n",
                r.task, r.algo, r.options, r.metric, r.first.0, r.first.1, r.second.0, r.second.1,
            ));
        }
        out
    }
}

/// Final-iteration values of a `metrics.csv` column (a task's column: none when the task does
/// not report it), each with its trial.
fn final_row_values(cell: &CellData, metric: &str) -> Vec<(usize, f64)> {
    let last = cell.rows.iter().map(|r| r.iteration).max().unwrap_or(0);
    cell.rows
        .iter()
        .filter(|r| r.iteration == last)
        .filter_map(|r| {
            let v = match metric {
                "best_option_reward" => r.best_option_reward,
                "active_options" => r.active_options as f64,
                _ => r.task_metric(metric)?,
            };
            v.is_finite().then_some((r.trial, v))
        })
        .collect()
}

/// The values of `keyed` without their trials, for the unpaired tests.
fn values(keyed: Vec<(usize, f64)>) -> Vec<f64> {
    keyed.into_iter().map(|(_, v)| v).collect()
}

/// A task column that one configuration's `metrics.csv` has and the other's lacks cannot be
/// compared: the error names the column and the file without it.
fn check_same_task_column(a: &CellData, b: &CellData, metric: &str) -> Result<()> {
    if LOOP_COLUMNS.contains(&metric) {
        return Ok(());
    }
    let has = |c: &CellData| {
        c.rows
            .first()
            .is_some_and(|r| r.task_metric(metric).is_some())
    };
    let (lacking, having) = match (has(a), has(b)) {
        (true, false) => (b, a),
        (false, true) => (a, b),
        _ => return Ok(()),
    };
    Err(Error::ResultsFile {
        path: lacking.dir.join("metrics.csv").display().to_string(),
        reason: format!(
            "no column `{metric}`, which {} has: the two cannot be compared",
            having.dir.join("metrics.csv").display()
        ),
    })
}

#[derive(serde::Deserialize)]
struct TrialFinal {
    final_metrics: Vec<Metric>,
}

/// A per-trial final metric read from `trials/trial-NNN.json`, for every trial that has it,
/// each with its trial.
fn trial_values(cell: &CellData, metric: &str) -> Result<Vec<(usize, f64)>> {
    let mut values = Vec::new();
    for trial in 0..cell.summary.trials {
        let path = cell.dir.join(format!("trials/trial-{trial:03}.json"));
        let Ok(bytes) = std::fs::read(&path) else {
            continue;
        };
        let parsed: TrialFinal =
            serde_json::from_slice(&bytes).map_err(|e| crate::results::damaged(&path, e))?;
        values.extend(
            parsed
                .final_metrics
                .iter()
                .filter(|m| m.name == metric && m.value.is_finite())
                .map(|m| (trial, m.value)),
        );
    }
    Ok(values)
}

/// What [`compare`] compares.
#[derive(Debug, Clone)]
pub struct CompareOptions {
    /// Only this task's configurations (`gaussian` or `reach`), when given.
    pub task: Option<String>,
    /// Fewest trials with a value on each side for a metric to be tested.
    pub min_trials: usize,
}

/// The default of [`CompareOptions::min_trials`]. Our choice, because 5 per side is the fewest
/// at which the rank test alone can reach p < 0.05 after the doubling for taking the smaller of
/// two p-values (n = 4: min p = 2 × 0.030; n = 5: 2 × 0.012), so below it a "differs" could
/// only come from Welch's test, whose variance estimates from 2–4 values are too rough to trust
/// (with 2 trials, two seeds of the same code are routinely called different).
pub const DEFAULT_MIN_TRIALS: usize = 5;

impl Default for CompareOptions {
    fn default() -> Self {
        Self {
            task: None,
            min_trials: DEFAULT_MIN_TRIALS,
        }
    }
}

/// `gaussian/hireps-k5 (20 trials), …` per task: what a results directory holds.
fn inventory(cells: &[CellData]) -> String {
    cells
        .iter()
        .map(|c| {
            format!(
                "{}/{}-k{} ({} trials)",
                c.task, c.algo, c.options, c.summary.trials
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Why two configurations of the same name cannot be compared (different run lengths or
/// sample sizes measure different things), if they cannot.
fn incomparable(a: &CellData, b: &CellData) -> Option<String> {
    let (x, y) = (&a.config, &b.config);
    let mut differences = Vec::new();
    if x.iterations != y.iterations {
        differences.push(format!("iterations {} vs {}", x.iterations, y.iterations));
    }
    if x.samples != y.samples {
        differences.push(format!("samples {} vs {}", x.samples, y.samples));
    }
    if x.reuse_previous != y.reuse_previous {
        differences.push(format!(
            "reuse of the previous samples {} vs {}",
            x.reuse_previous, y.reuse_previous
        ));
    }
    (!differences.is_empty()).then(|| {
        format!(
            "{}/{}-k{}: {}",
            a.task,
            a.algo,
            a.options,
            differences.join(", ")
        )
    })
}

/// Compares every configuration the two results directories share.
///
/// A metric with fewer than `options.min_trials` values on a side is listed as
/// [`RowStatus::TooFewTrials`] and left out of the Holm adjustment and the verdict. When nothing
/// can be tested the error says why: a directory is missing or holds no finished configuration,
/// the task filter leaves nothing, the two share no configuration (listing what each has),
/// the shared ones ran with different settings, or every one has too few trials.
pub fn compare(first: &Path, second: &Path, options: &CompareOptions) -> Result<Comparison> {
    if options.min_trials < 2 {
        return Err(Error::invalid(
            "min-trials",
            options.min_trials,
            "at least 2: Welch's test needs two values per side",
        ));
    }
    let in_task = |c: &&CellData| options.task.as_deref().is_none_or(|t| c.task == t);
    let all_a = load_results(first, "first")?;
    let all_b = load_results(second, "second")?;
    let a: Vec<&CellData> = all_a.iter().filter(in_task).collect();
    let b: Vec<&CellData> = all_b.iter().filter(in_task).collect();
    let nothing = |reason: String| {
        Error::invalid(
            "results directories",
            format!("{} and {}", first.display(), second.display()),
            format!("nothing to compare: {reason}"),
        )
    };
    if let Some(task) = options.task.as_deref() {
        for (side, dir, cells, all) in
            [("first", first, &a, &all_a), ("second", second, &b, &all_b)]
        {
            if cells.is_empty() {
                return Err(nothing(format!(
                    "the {side} directory {} has no {task} configuration (it has {})",
                    dir.display(),
                    inventory(all)
                )));
            }
        }
    }
    let mut rows = Vec::new();
    let mut different_settings = Vec::new();
    let mut shared = 0;
    for cell in &a {
        let Some(other) = b
            .iter()
            .find(|c| c.task == cell.task && c.algo == cell.algo && c.options == cell.options)
        else {
            continue;
        };
        shared += 1;
        if let Some(why) = incomparable(cell, other) {
            different_settings.push(why);
            continue;
        }
        let mut pairs = Vec::new();
        for metric in ROW_METRICS {
            check_same_task_column(cell, other, metric)?;
            pairs.push((
                metric,
                values(final_row_values(cell, metric)),
                values(final_row_values(other, metric)),
            ));
        }
        for metric in TRIAL_METRICS {
            pairs.push((
                metric,
                values(trial_values(cell, metric)?),
                values(trial_values(other, metric)?),
            ));
        }
        for (metric, x, y) in pairs {
            if x.is_empty() || y.is_empty() {
                continue;
            }
            // A metric that is constant and equal in both (e.g. every option alive) says nothing.
            if x.iter().chain(&y).all(|v| *v == x[0]) {
                continue;
            }
            let testable = x.len().min(y.len()) >= options.min_trials;
            rows.push(MetricComparison {
                task: cell.task.clone(),
                algo: cell.algo.clone(),
                options: cell.options,
                metric: metric.to_string(),
                first: mean_std(&x),
                second: mean_std(&y),
                trials: (x.len(), y.len()),
                status: if testable {
                    RowStatus::Compared
                } else {
                    RowStatus::TooFewTrials
                },
                welch_p: if testable {
                    welch_t_test(&x, &y).p
                } else {
                    f64::NAN
                },
                mann_whitney_p: if testable {
                    mann_whitney_u(&x, &y).p
                } else {
                    f64::NAN
                },
                adjusted_p: f64::NAN,
            });
        }
    }
    if !rows.iter().any(|r| r.status == RowStatus::Compared) {
        let reason = if shared == 0 {
            format!(
                "the two share no configuration; the first has {}; the second has {}",
                inventory(&all_a),
                inventory(&all_b)
            )
        } else if !rows.is_empty() {
            let fewest =
                |side: fn(&MetricComparison) -> usize| rows.iter().map(side).min().unwrap_or(0);
            format!(
                "every shared metric has fewer than {} trials on a side (fewest: {} in the first, \
                 {} in the second); tests on so few trials are unreliable (two seeds of the same \
                 code look different); run more trials, or lower --min-trials knowingly",
                options.min_trials,
                fewest(|r| r.trials.0),
                fewest(|r| r.trials.1)
            )
        } else if !different_settings.is_empty() {
            format!(
                "the shared configurations ran with different settings ({})",
                different_settings.join("; ")
            )
        } else {
            "every shared metric is constant and equal in both runs".to_string()
        };
        return Err(nothing(reason));
    }
    // Untested rows stay NaN, so that Holm neither adjusts them nor counts them.
    let raw: Vec<f64> = rows
        .iter()
        .map(|r| match r.status {
            RowStatus::Compared => (2.0 * r.welch_p.min(r.mann_whitney_p)).min(1.0),
            RowStatus::TooFewTrials => f64::NAN,
        })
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
        min_trials: options.min_trials,
        different_settings,
    })
}

/// A metric's final value per trial of one configuration, keyed by trial index: a
/// `metrics.csv` column ([`ROW_METRICS`] or a task column) at the last iteration, or else a
/// per-trial final metric of `trials/trial-NNN.json` (e.g. `leave_one_out_diversity`).
fn per_trial_values(cell: &CellData, metric: &str) -> Result<Vec<(usize, f64)>> {
    let from_rows = ROW_METRICS.contains(&metric)
        || cell
            .rows
            .first()
            .is_some_and(|r| r.task_metric(metric).is_some());
    if from_rows {
        Ok(final_row_values(cell, metric))
    } else {
        trial_values(cell, metric)
    }
}

/// One paired comparison: a metric of two configurations run with the same seed, trial t of
/// one against trial t of the other (the same initial policy and sample stream seed).
#[derive(Debug, Clone, Serialize)]
pub struct PairedComparison {
    /// Task, learner and K of the first configuration (`gaussian/lhireps-plus-k10`).
    pub first: String,
    /// The same of the second.
    pub second: String,
    /// Metric name.
    pub metric: String,
    /// Trials with a value in both.
    pub pairs: usize,
    /// Median over the first's trials (of those paired).
    pub first_median: f64,
    /// Median over the second's trials (of those paired).
    pub second_median: f64,
    /// Mean and std over the first's paired trials.
    pub first_mean: (f64, f64),
    /// Mean and std over the second's paired trials.
    pub second_mean: (f64, f64),
    /// Median of the per-trial differences first − second.
    pub median_difference: f64,
    /// The Wilcoxon signed-rank p (two-sided; NaN with fewer than `min_trials` pairs).
    pub p: f64,
    /// Holm–Bonferroni adjusted `p` over the rows of the table it was computed in.
    pub adjusted_p: f64,
}

fn median(values: &[f64]) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Paired comparisons of (first, second, metric) triples, each by the Wilcoxon signed-rank test
/// over the trials both have, with Holm–Bonferroni over the table's tested rows. A row with
/// fewer than `min_trials` pairs is kept with NaN p-values and left out of the adjustment.
///
/// # Errors
/// A damaged trial file; [`Error::InvalidParameter`] when `min_trials` < 2, or when the two
/// configurations of a row ran with different iterations, samples or seeds (not paired).
pub fn paired_table(
    rows: &[(&CellData, &CellData, &str)],
    min_trials: usize,
) -> Result<Vec<PairedComparison>> {
    if min_trials < 2 {
        return Err(Error::invalid(
            "min-trials",
            min_trials,
            "at least 2 pairs for a paired test",
        ));
    }
    let name = |c: &CellData| format!("{}/{}-k{}", c.task, c.algo, c.options);
    let mut out = Vec::new();
    for &(a, b, metric) in rows {
        if let Some(why) = incomparable(a, b) {
            return Err(Error::invalid("paired comparison", name(a), why));
        }
        if a.config.seed != b.config.seed {
            return Err(Error::invalid(
                "paired comparison",
                format!("{} and {}", name(a), name(b)),
                format!(
                    "seeds {} and {}: trials are paired only under one seed",
                    a.config.seed, b.config.seed
                ),
            ));
        }
        let x = per_trial_values(a, metric)?;
        let y = per_trial_values(b, metric)?;
        let (xs, ys): (Vec<f64>, Vec<f64>) = x
            .iter()
            .filter_map(|(t, v)| y.iter().find(|(u, _)| u == t).map(|(_, w)| (*v, *w)))
            .unzip();
        let differences: Vec<f64> = xs.iter().zip(&ys).map(|(u, v)| u - v).collect();
        out.push(PairedComparison {
            first: name(a),
            second: name(b),
            metric: metric.to_string(),
            pairs: xs.len(),
            first_median: median(&xs),
            second_median: median(&ys),
            first_mean: mean_std(&xs),
            second_mean: mean_std(&ys),
            median_difference: median(&differences),
            p: if xs.len() >= min_trials {
                wilcoxon_signed_rank(&xs, &ys).p
            } else {
                f64::NAN
            },
            adjusted_p: f64::NAN,
        });
    }
    let raw: Vec<f64> = out.iter().map(|r| r.p).collect();
    for (r, p) in out.iter_mut().zip(holm_adjusted(&raw)) {
        r.adjusted_p = p;
    }
    Ok(out)
}
