//! The run loop's recording pass: an iteration's `metrics.csv` and `options.csv` rows from its
//! fresh samples and its update's report, and the best option traced back once a trial ends.

use super::records::{check_task_columns, MetricsRow, OptionRow};
use super::sampling::Samples;
use crate::learner::{Batch, UpdateReport};
use crate::policy::MixedOptions;
use crate::task::Task;
use crate::{Error, Result};

/// What every row of a trial carries: the learner's label, K and the trial index.
pub(super) struct TrialLabels {
    pub(super) algo: String,
    pub(super) options: usize,
    pub(super) trial: usize,
}

/// One iteration as the rows see it: its fresh samples, the policy's p(o) and live options
/// on the batch, and the update's report.
pub(super) struct IterationView<'a> {
    pub(super) iteration: usize,
    pub(super) fresh: &'a Samples,
    /// The task's reward normaliser (1 without one).
    pub(super) scale: f64,
    pub(super) batch_len: usize,
    pub(super) probabilities: &'a [f64],
    pub(super) live: &'a [bool],
    pub(super) report: &'a UpdateReport,
}

/// The task's metrics of `policy` as `metrics.csv` columns; the names must be valid columns
/// and the same, in the same order, as in the trial's earlier rows.
pub(super) fn task_columns<T: Task>(
    task: &T,
    policy: &MixedOptions,
    live: &[bool],
    rows: &[MetricsRow],
) -> Result<Vec<(String, f64)>> {
    let columns: Vec<(String, f64)> = task
        .policy_metrics(policy, live)
        .into_iter()
        .map(|m| (m.name.into_owned(), m.value))
        .collect();
    let names = || columns.iter().map(|(n, _)| n.as_str());
    match rows.first() {
        None => check_task_columns(names())?,
        Some(first) if !names().eq(first.task_metrics.iter().map(|(n, _)| n.as_str())) => {
            return Err(Error::invalid(
                "task metrics",
                format!("{:?}", names().collect::<Vec<_>>()),
                format!(
                    "the {} task reported {:?} in iteration 0 of this trial: a task must \
                     report the same metrics, in the same order, every iteration (they are \
                     the columns of metrics.csv)",
                    task.name(),
                    first
                        .task_metrics
                        .iter()
                        .map(|(n, _)| n)
                        .collect::<Vec<_>>()
                ),
            ))
        }
        Some(_) => {}
    }
    Ok(columns)
}

/// The run loop's rule for a live option: its gating probability p(o), averaged over the
/// batch's contexts, exceeds this (docs/defaults.md; our choice: the thesis's Fig. 5.2 and
/// 5.15 count options "with non-zero probability", and 1e-10 is far below any probability a
/// live option has and far above rounding).
pub const LIVE_PROBABILITY: f64 = 1e-10;

/// p(o) over the batch's contexts and which options are live ([`option_liveness`]).
pub(super) fn live_options(policy: &MixedOptions, batch: &Batch) -> (Vec<f64>, Vec<bool>) {
    let contexts: Vec<Vec<f64>> = (0..batch.len()).map(|i| batch.context(i)).collect();
    option_liveness(policy, contexts.iter().map(Vec::as_slice))
}

/// p(o) = the mean of π(o|s) over `contexts` (the policy's view of them,
/// [`Task::policy_context`]) and which options are live, p(o) > [`LIVE_PROBABILITY`]: the rule
/// the run loop applies to every batch.
#[must_use]
pub fn option_liveness<'a>(
    policy: &MixedOptions,
    contexts: impl IntoIterator<Item = &'a [f64]>,
) -> (Vec<f64>, Vec<bool>) {
    let p = policy.option_probabilities(contexts);
    let live = p.iter().map(|p| *p > LIVE_PROBABILITY).collect();
    (p, live)
}

/// The mean of the finite values, NaN when there is none.
fn mean_of(values: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values.filter(|v| v.is_finite()) {
        sum += v;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        sum / n as f64
    }
}

/// The iteration's `options.csv` rows, one per option.
pub(super) fn option_rows_of(labels: &TrialLabels, view: &IterationView<'_>) -> Vec<OptionRow> {
    let fresh = view.fresh;
    let report = view.report;
    let k = labels.options;
    let mut rows = Vec::with_capacity(k);
    for (o, &gating_probability) in view.probabilities.iter().enumerate().take(k) {
        let mean_reward = mean_of(
            fresh
                .rewards
                .iter()
                .zip(&fresh.options)
                .filter(|(_, oo)| **oo == o)
                .map(|(r, _)| r / view.scale),
        );
        let r = report.options.get(o);
        rows.push(OptionRow {
            algo: labels.algo.clone(),
            options: k,
            trial: labels.trial,
            iteration: view.iteration,
            option: o,
            mean_reward,
            gating_probability,
            effective_samples: r.map_or(view.batch_len, |r| r.effective_samples),
            eta: r.map_or(f64::NAN, |r| r.eta),
            xi: r.map_or(f64::NAN, |r| r.xi),
            kappa: r.map_or(f64::NAN, |r| r.kappa),
            kl_weights: r.map_or(f64::NAN, |r| r.kl_weights),
            dead: r.is_some_and(|r| r.dead),
        });
    }
    rows
}

/// The iteration's `metrics.csv` row; its `best_option_reward` stays NaN until
/// [`fill_best_option_reward`] knows the best option.
pub(super) fn metrics_row(
    labels: &TrialLabels,
    view: &IterationView<'_>,
    task_metrics: Vec<(String, f64)>,
) -> MetricsRow {
    let report = view.report;
    let live_reports: Vec<_> = report.options.iter().filter(|o| !o.dead).collect();
    let gating = report.gating.as_ref();
    MetricsRow {
        algo: labels.algo.clone(),
        options: labels.options,
        trial: labels.trial,
        iteration: view.iteration,
        best_option_reward: f64::NAN, // filled in once the last iteration names the best option
        active_options: view.live.iter().filter(|l| **l).count(),
        effective_samples: report.options.iter().map(|o| o.effective_samples).sum(),
        mean_reward: mean_of(view.fresh.rewards.iter().map(|r| r / view.scale)),
        kl_weights: report.kl_weights,
        kl_policy: report.kl_policy,
        kappa: report.kappa,
        eta: mean_of(live_reports.iter().map(|o| o.eta)),
        xi: mean_of(live_reports.iter().map(|o| o.xi)),
        gating_eta: gating.map_or(f64::NAN, |g| g.eta),
        gating_beta: gating.map_or(f64::NAN, |g| g.beta),
        gating_kl: gating.map_or(f64::NAN, |g| g.kl),
        gating_entropy: gating.map_or(f64::NAN, |g| g.entropy),
        dead_options: report.dead_options,
        at_bound: report.at_bound.join(";"),
        warnings: report.warnings.len(),
        task_metrics,
    }
}

/// Traces the best option (the highest mean reward in the last of `iterations`) back over
/// every row; the rows keep NaN when no option drew a finite reward then.
pub(super) fn fill_best_option_reward(
    rows: &mut [MetricsRow],
    option_rows: &[OptionRow],
    options: usize,
    iterations: usize,
) {
    let k = options;
    let last = &option_rows[(iterations - 1) * k..];
    let best = last
        .iter()
        .filter(|r| r.mean_reward.is_finite())
        .max_by(|a, b| a.mean_reward.total_cmp(&b.mean_reward))
        .map(|r| r.option);
    if let Some(best) = best {
        for (it, row) in rows.iter_mut().enumerate() {
            row.best_option_reward = option_rows[it * k + best].mean_reward;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples(rewards: Vec<f64>, options: Vec<usize>) -> Samples {
        Samples {
            contexts: Vec::new(),
            actions: Vec::new(),
            options,
            rewards,
            behaviours: None,
        }
    }

    #[test]
    fn rows_normalise_rewards_and_trace_the_best_option_back() {
        let labels = TrialLabels {
            algo: "hireps".into(),
            options: 2,
            trial: 3,
        };
        let report = UpdateReport::default();
        // Iteration 0: option 1 draws nothing; iteration 1: option 1 has the higher mean.
        let iterations = [
            samples(vec![2.0, 4.0], vec![0, 0]),
            samples(vec![1.0, 3.0, 5.0], vec![0, 1, 1]),
        ];
        let (mut rows, mut option_rows) = (Vec::new(), Vec::new());
        for (iteration, fresh) in iterations.iter().enumerate() {
            let view = IterationView {
                iteration,
                fresh,
                scale: 2.0,
                batch_len: 7,
                probabilities: &[0.25, 0.75],
                live: &[true, false],
                report: &report,
            };
            option_rows.extend(option_rows_of(&labels, &view));
            rows.push(metrics_row(&labels, &view, vec![("diversity".into(), 0.5)]));
        }
        assert_eq!(option_rows.len(), 4);
        assert_eq!(option_rows[0].mean_reward, 1.5);
        assert!(option_rows[1].mean_reward.is_nan());
        assert_eq!(
            (option_rows[2].mean_reward, option_rows[3].mean_reward),
            (0.5, 2.0)
        );
        assert_eq!(option_rows[3].gating_probability, 0.75);
        // Without an option report the row counts the whole batch and has no multipliers.
        assert_eq!(option_rows[3].effective_samples, 7);
        assert!(option_rows[3].eta.is_nan() && !option_rows[3].dead);
        assert_eq!((option_rows[3].trial, option_rows[3].iteration), (3, 1));
        assert_eq!(rows[1].mean_reward, 1.5);
        assert_eq!(rows[1].active_options, 1);
        assert!(rows.iter().all(|r| r.best_option_reward.is_nan()));
        fill_best_option_reward(&mut rows, &option_rows, 2, 2);
        // Option 1 is best in the last iteration; it drew nothing in iteration 0.
        assert!(rows[0].best_option_reward.is_nan());
        assert_eq!(rows[1].best_option_reward, 2.0);
    }

    #[test]
    fn an_option_without_finite_rewards_is_never_the_best() {
        let labels = TrialLabels {
            algo: "reps".into(),
            options: 2,
            trial: 0,
        };
        let report = UpdateReport::default();
        // Option 0 draws nothing (its mean is NaN, which `total_cmp` ranks above every
        // number); option 1's NaN reward is left out of its mean.
        let fresh = samples(vec![f64::NAN, 3.0], vec![1, 1]);
        let view = IterationView {
            iteration: 0,
            fresh: &fresh,
            scale: 1.0,
            batch_len: 2,
            probabilities: &[0.5, 0.5],
            live: &[true, true],
            report: &report,
        };
        let option_rows = option_rows_of(&labels, &view);
        let mut rows = vec![metrics_row(&labels, &view, Vec::new())];
        assert_eq!(rows[0].mean_reward, 3.0);
        fill_best_option_reward(&mut rows, &option_rows, 2, 1);
        assert_eq!(rows[0].best_option_reward, 3.0);
    }
}
