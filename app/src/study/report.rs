//! The damage study's report: `summary.json`, `figures/` and `DAMAGE.md`, built from the records
//! alone (so `study damage --resume` on a finished directory rebuilds it without running).
//!
//! Every reward is read relative to the oracle of its changed task ([`super::relative`]); a
//! learner "recovers" a change when the median over trials of its selected backup's relative
//! reward is ≥ [`RECOVERED`]. Learners are compared per change with Mann–Whitney U tests on the
//! relative rewards after selection (two-sided), Holm-adjusted over every test of the study.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{median, quantile, relative, OracleRecord, StudyConfig, StudyResults, LEARNERS};
use crate::plot::{BarPlot, BarSeries, LinePlot, LineSeries};
use crate::stats::{holm_adjusted, mann_whitney_u};
use versatile::experiment::records::{to_json, write_atomic};
use versatile::{Error, Result};

/// The share of the oracle's reward that counts as recovered: 0.9 (the bar of the study's
/// goal: 90 % of retraining from scratch).
pub const RECOVERED: f64 = 0.9;
/// The Holm-adjusted p-value below which a difference counts.
pub const ALPHA: f64 = 0.05;

/// One learner on one change, over the trials.
#[derive(Debug, Clone, Serialize)]
pub struct CellSummary {
    /// `lhireps-em-k10`, …
    pub learner: String,
    /// The change.
    pub change: String,
    /// Trials.
    pub trials: usize,
    /// Median relative reward of the healthy best option on the changed task (no adaptation).
    pub relative_before: f64,
    /// Median relative reward of the selected backup (after ≤ budget episodes).
    pub relative_selected: f64,
    /// Its interquartile range.
    pub relative_selected_iqr: (f64, f64),
    /// Median relative reward after fine-tuning.
    pub relative_finetuned: f64,
    /// Median share of its healthy reward the selected backup keeps: R_healthy / R_selected
    /// (the selected option's own healthy reward; 1 = unharmed by the change).
    pub kept_of_healthy: f64,
    /// Mean success rate (every via-point within 5 cm) of the selected backup.
    pub success_selected: f64,
    /// Mean success rate after fine-tuning.
    pub success_finetuned: f64,
    /// Share of trials whose selected backup reached [`RECOVERED`] of the oracle.
    pub recovered_share: f64,
    /// Median episodes until the best reward so far reached [`RECOVERED`] of the oracle, over
    /// the trials that got there in selection (`None`: fewer than half did).
    pub episodes_to_recover: Option<f64>,
    /// The same with fine-tuning (its episodes counted).
    pub episodes_to_recover_finetuned: Option<f64>,
    /// Median selection episodes spent.
    pub episodes_used: f64,
}

/// One test: an LHiREPS learner against a baseline on one change.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// The change.
    pub change: String,
    /// The LHiREPS learner.
    pub learner: String,
    /// The baseline.
    pub baseline: String,
    /// Median relative reward after selection, learner minus baseline.
    pub median_difference: f64,
    /// Two-sided Mann–Whitney p-value.
    pub p: f64,
    /// Holm-adjusted over every comparison of the study.
    pub p_holm: f64,
}

/// The whole study in numbers (`summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct StudySummary {
    /// Settings.
    pub config: StudyConfig,
    /// The oracles.
    pub oracles: Vec<OracleRecord>,
    /// Learner × change.
    pub cells: Vec<CellSummary>,
    /// LHiREPS against each baseline, per change.
    pub comparisons: Vec<Comparison>,
}

fn mean(values: impl Iterator<Item = f64>) -> f64 {
    let v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        f64::NAN
    } else {
        v.iter().sum::<f64>() / v.len() as f64
    }
}

/// Episodes until the curve's reward reaches [`RECOVERED`] of `oracle`.
fn episodes_to_recover(curve: &[(usize, f64)], oracle: f64) -> Option<usize> {
    curve
        .iter()
        .find(|(_, r)| relative(*r, oracle) >= RECOVERED)
        .map(|(e, _)| *e)
}

/// The median of the trials that recovered, when at least half of them did.
fn median_if_most(values: &[Option<usize>]) -> Option<f64> {
    let got: Vec<f64> = values.iter().flatten().map(|&e| e as f64).collect();
    (2 * got.len() >= values.len() && !got.is_empty()).then(|| median(&got))
}

/// Summarises the records.
#[must_use]
pub fn summarise(config: &StudyConfig, results: &StudyResults) -> StudySummary {
    let oracle = |name: &str| results.oracle_reward(name);
    let all_changes = config.selected_changes().unwrap_or_default();
    let mut cells = Vec::new();
    let mut relative_selected = std::collections::HashMap::new();
    for (label, k) in LEARNERS {
        let learner = super::learner_name(label, k);
        let trials: Vec<_> = results
            .trials
            .iter()
            .filter(|t| t.learner == learner)
            .collect();
        for change in &all_changes {
            let records: Vec<_> = trials
                .iter()
                .filter_map(|t| t.changes.iter().find(|c| c.change == change.name))
                .collect();
            let oracles: Vec<f64> = records
                .iter()
                .map(|r| oracle(&change.oracle_name(r.variant)))
                .collect();
            let rel = |f: &dyn Fn(&super::ChangeRecord) -> f64| -> Vec<f64> {
                records
                    .iter()
                    .zip(&oracles)
                    .map(|(r, o)| relative(f(r), *o))
                    .collect()
            };
            let selected = rel(&|r| r.reward_selected);
            let finetuned = rel(&|r| r.reward_finetuned.unwrap_or(f64::NAN));
            let before = rel(&|r| r.reward_before);
            let to_recover: Vec<Option<usize>> = records
                .iter()
                .zip(&oracles)
                .map(|(r, o)| episodes_to_recover(&r.selection_curve, *o))
                .collect();
            let to_recover_ft: Vec<Option<usize>> = records
                .iter()
                .zip(&oracles)
                .map(|(r, o)| {
                    let both: Vec<_> = r
                        .selection_curve
                        .iter()
                        .chain(&r.finetune_curve)
                        .copied()
                        .collect();
                    episodes_to_recover(&both, *o)
                })
                .collect();
            cells.push(CellSummary {
                learner: learner.clone(),
                change: change.name.to_owned(),
                trials: records.len(),
                relative_before: median(&before),
                relative_selected: median(&selected),
                relative_selected_iqr: (quantile(&selected, 0.25), quantile(&selected, 0.75)),
                relative_finetuned: median(&finetuned),
                kept_of_healthy: median(
                    &records
                        .iter()
                        .map(|r| relative(r.reward_selected, r.reward_healthy))
                        .collect::<Vec<_>>(),
                ),
                success_selected: mean(records.iter().filter_map(|r| r.success_selected)),
                success_finetuned: mean(records.iter().filter_map(|r| r.success_finetuned)),
                recovered_share: selected.iter().filter(|x| **x >= RECOVERED).count() as f64
                    / selected.len().max(1) as f64,
                episodes_to_recover: median_if_most(&to_recover),
                episodes_to_recover_finetuned: median_if_most(&to_recover_ft),
                episodes_used: median(
                    &records
                        .iter()
                        .map(|r| r.episodes_used as f64)
                        .collect::<Vec<_>>(),
                ),
            });
            relative_selected.insert((learner.clone(), change.name), selected);
        }
    }
    let mut comparisons = Vec::new();
    for (label, k) in LEARNERS.iter().filter(|(l, _)| l.starts_with("lhireps")) {
        let learner = super::learner_name(label, *k);
        let baselines = [
            super::learner_name("reps", 1),
            super::learner_name("reps-independent", *k),
            super::learner_name("hireps", *k),
        ];
        for change in &all_changes {
            for baseline in &baselines {
                let (Some(a), Some(b)) = (
                    relative_selected.get(&(learner.clone(), change.name)),
                    relative_selected.get(&(baseline.clone(), change.name)),
                ) else {
                    continue;
                };
                let finite = |v: &[f64]| {
                    v.iter()
                        .copied()
                        .filter(|x| x.is_finite())
                        .collect::<Vec<_>>()
                };
                let (a, b) = (finite(a), finite(b));
                let p = if a.len() >= 2 && b.len() >= 2 {
                    mann_whitney_u(&a, &b).p
                } else {
                    f64::NAN
                };
                comparisons.push(Comparison {
                    change: change.name.to_owned(),
                    learner: learner.clone(),
                    baseline: baseline.clone(),
                    median_difference: median(&a) - median(&b),
                    p,
                    p_holm: f64::NAN,
                });
            }
        }
    }
    let ps: Vec<f64> = comparisons.iter().map(|c| c.p).collect();
    for (c, p) in comparisons.iter_mut().zip(holm_adjusted(&ps)) {
        c.p_holm = p;
    }
    StudySummary {
        config: config.clone(),
        oracles: results.oracles.clone(),
        cells,
        comparisons,
    }
}

fn cell<'a>(summary: &'a StudySummary, learner: &str, change: &str) -> Option<&'a CellSummary> {
    summary
        .cells
        .iter()
        .find(|c| c.learner == learner && c.change == change)
}

fn fmt(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.2}")
    } else {
        "–".into()
    }
}

fn fmt_episodes(x: Option<f64>, budget: usize) -> String {
    x.map_or_else(|| format!("> {budget}"), |e| format!("{e:.0}"))
}

/// The goal's verdict, computed: which learners recover which changes.
fn goal_lines(summary: &StudySummary) -> String {
    let selected = summary.config.selected_changes().unwrap_or_default();
    let n = selected.len();
    let mut out = String::new();
    for (label, k) in LEARNERS {
        let learner = super::learner_name(label, k);
        let recovered = selected
            .iter()
            .filter(|c| {
                cell(summary, &learner, c.name).is_some_and(|s| s.relative_selected >= RECOVERED)
            })
            .count();
        let _ = writeln!(
            out,
            "| {learner} | {recovered} of {n} ({:.0} %) |",
            100.0 * recovered as f64 / n as f64
        );
    }
    out
}

/// How many changes each LHiREPS learner wins and loses against each baseline (REPS, K
/// independent REPS runs and HiREPS with the same K).
fn wins_and_losses(summary: &StudySummary) -> String {
    let mut out = String::new();
    for (label, k) in LEARNERS.iter().filter(|(l, _)| l.starts_with("lhireps")) {
        let learner = super::learner_name(label, *k);
        for baseline in [
            super::learner_name("reps-independent", *k),
            super::learner_name("hireps", *k),
            super::learner_name("reps", 1),
        ] {
            let tests: Vec<_> = summary
                .comparisons
                .iter()
                .filter(|c| c.learner == learner && c.baseline == baseline)
                .collect();
            let wins = tests
                .iter()
                .filter(|c| c.p_holm < ALPHA && c.median_difference > 0.0)
                .count();
            let losses = tests
                .iter()
                .filter(|c| c.p_holm < ALPHA && c.median_difference < 0.0)
                .count();
            let _ = writeln!(
                out,
                "| {learner} | {baseline} | {wins} | {losses} | {} |",
                tests.len() - wins - losses
            );
        }
    }
    out
}

/// Writes `summary.json`, `figures/*.svg` and `DAMAGE.md` into `dir`.
///
/// # Errors
/// A file that cannot be written.
pub fn write_report(
    dir: &Path,
    summary: &StudySummary,
    results: &StudyResults,
    command: &str,
) -> Result<Vec<PathBuf>> {
    write_atomic(
        &dir.join("summary.json"),
        &to_json(summary, "summary.json")?,
    )?;
    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures).map_err(|e| Error::io(&figures, e))?;
    let mut written = Vec::new();
    let all_changes = summary.config.selected_changes().unwrap_or_default();
    let learners: Vec<String> = LEARNERS
        .iter()
        .map(|(l, k)| super::learner_name(l, *k))
        .collect();

    // Relative reward of the selected backup per change (grouped bars).
    let mut bars = BarPlot::new(all_changes.iter().map(|c| c.name))
        .title("Selected backup after ≤ B episodes, relative to retraining (median)")
        .size(1500.0, 450.0)
        .y_label("R_oracle / R");
    for learner in learners
        .iter()
        .filter(|l| l.ends_with("k10") || l.as_str() == "reps-k1")
    {
        let means: Vec<f64> = all_changes
            .iter()
            .map(|c| {
                cell(summary, learner, c.name).map_or(f64::NAN, |s| s.relative_selected.min(2.0))
            })
            .collect();
        bars = bars.series(BarSeries::new(learner.clone(), means));
    }
    let path = figures.join("relative_selected.svg");
    bars.write_svg(&path)?;
    written.push(path);

    // Recovery against episodes: the median over changes of each cell's median curve point.
    let mut lines = LinePlot::new()
        .title("Recovery: best reward so far relative to retraining (median over changes)")
        .x_label("episodes on the changed arm or task")
        .y_label("R_oracle / R");
    let per_learner = summary_curves(summary, results);
    for (learner, (x, y)) in learners.iter().zip(per_learner) {
        lines = lines.series(LineSeries::new(learner.clone(), x, y));
    }
    let path = figures.join("recovery.svg");
    lines.write_svg(&path)?;
    written.push(path);

    let mut md = String::new();
    let c = &summary.config;
    let _ = writeln!(md, "# Backups in use: the damage study\n");
    let _ = writeln!(
        md,
        "Does a policy trained for several solutions recover when the robot or its task changes? \
         Each learner trains {} policies on the healthy three-link arm (the reaching task of \
         thesis §5.2: {} iterations of {} new samples, the previous ones reused), then adapts each \
         of them to {} changes: a selection of at most B = {} episodes among its options \
         (Intelligent-Trial-and-Error style, Cully et al. 2015; stop at {} of the best healthy \
         prediction), then {} fine-tuning iterations of {} samples. The **oracle** retrains REPS \
         from scratch on each changed task with the full training budget ({} runs, the best of \
         them). A reward is read relative to the oracle: R_oracle / R (rewards are ≤ 0; 1 = as \
         good as the best retraining, > 1 = better than it). Backend: {:?}; seed {}.\n",
        c.trials,
        c.iterations,
        c.samples,
        all_changes.len(),
        c.budget,
        c.fraction,
        c.finetune_iterations,
        c.finetune_samples,
        c.oracle_trials,
        c.backend,
        c.seed
    );
    let _ = writeln!(md, "Command: `{command}`\n");
    let _ = writeln!(md, "## The goal\n");
    let _ = writeln!(
        md,
        "Changes on which the median selected backup reaches {:.0} % of the oracle within B = {} \
         episodes:\n\n| learner | changes recovered |\n|---|---|",
        100.0 * RECOVERED,
        c.budget
    );
    md.push_str(&goal_lines(summary));
    let _ = writeln!(
        md,
        "\nLHiREPS against K independent REPS runs of the same episode budget, HiREPS with the \
         same K and REPS (relative reward after selection; two-sided Mann–Whitney, \
         Holm-adjusted over all {} tests, p < {ALPHA}):\n\n\
         | learner | baseline | changes won | lost | no difference |\n|---|---|---|---|---|",
        summary.comparisons.len()
    );
    md.push_str(&wins_and_losses(summary));

    let _ = writeln!(md, "\n## Summary\n");
    let _ = writeln!(
        md,
        "Median over changes of each cell's median: rewards relative to the oracle (before = the \
         healthy best option on the changed task, selected = the backup chosen within B episodes, \
         fine-tuned), and the share of its own healthy reward the selected backup keeps \
         (R_healthy / R); mean success rate and share of trials recovered.\n\n\
         | learner | before | selected | fine-tuned | kept of healthy | recovered share | success selected | success fine-tuned |\n|---|---|---|---|---|---|---|---|"
    );
    for learner in &learners {
        let cells: Vec<&CellSummary> = summary
            .cells
            .iter()
            .filter(|s| &s.learner == learner)
            .collect();
        let med = |f: &dyn Fn(&CellSummary) -> f64| {
            median(&cells.iter().map(|s| f(s)).collect::<Vec<_>>())
        };
        let _ = writeln!(
            md,
            "| {learner} | {} | {} | {} | {} | {} | {} | {} |",
            fmt(med(&|s| s.relative_before)),
            fmt(med(&|s| s.relative_selected)),
            fmt(med(&|s| s.relative_finetuned)),
            fmt(med(&|s| s.kept_of_healthy)),
            fmt(mean(cells.iter().map(|s| s.recovered_share))),
            fmt(mean(cells.iter().map(|s| s.success_selected))),
            fmt(mean(cells.iter().map(|s| s.success_finetuned))),
        );
    }
    let _ = writeln!(
        md,
        "\n![selected](figures/relative_selected.svg)\n\n![recovery](figures/recovery.svg)\n"
    );
    let (label, k, names) = super::ROLLOUT_FIGURES;
    let _ = writeln!(
        md,
        "What the backups do: the live options' mean tip paths of trial 0 of {} on four changed \
         arms and tasks (the start poses in grey, the reaching points as markers, obstacles outlined).\n",
        super::learner_name(label, k)
    );
    for name in names {
        let _ = writeln!(md, "![{name}](figures/rollouts-{name}.svg)\n");
    }

    let _ = writeln!(md, "## Per change\n");
    for change in &all_changes {
        let oracle_names: Vec<&OracleRecord> = summary
            .oracles
            .iter()
            .filter(|o| o.name == change.name || o.name.starts_with(&format!("{}-p", change.name)))
            .collect();
        let _ = writeln!(md, "### {} — {}\n", change.name, change.description);
        let _ = writeln!(
            md,
            "Oracle (REPS from scratch, best and median reward of its runs): {}\n",
            oracle_names
                .iter()
                .map(|o| format!("{} {:.1} (median {:.1})", o.name, o.best, o.median))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let _ = writeln!(
            md,
            "| learner | before | selected [IQR] | fine-tuned | kept of healthy | recovered | success sel. / ft. | episodes to 90 % (sel. / ft.) |\n|---|---|---|---|---|---|---|---|"
        );
        for learner in &learners {
            if let Some(s) = cell(summary, learner, change.name) {
                let _ = writeln!(
                    md,
                    "| {learner} | {} | {} [{}, {}] | {} | {} | {:.0} % | {} / {} | {} / {} |",
                    fmt(s.relative_before),
                    fmt(s.relative_selected),
                    fmt(s.relative_selected_iqr.0),
                    fmt(s.relative_selected_iqr.1),
                    fmt(s.relative_finetuned),
                    fmt(s.kept_of_healthy),
                    100.0 * s.recovered_share,
                    fmt(s.success_selected),
                    fmt(s.success_finetuned),
                    fmt_episodes(s.episodes_to_recover, c.budget),
                    s.episodes_to_recover_finetuned
                        .map_or_else(|| "never".into(), |e| format!("{e:.0}")),
                );
            }
        }
        let _ = writeln!(md);
    }
    let _ = writeln!(md, "## Tests\n\n| change | learner | baseline | median difference | p | p (Holm) |\n|---|---|---|---|---|---|");
    for t in &summary.comparisons {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.2e} | {:.2e} |",
            t.change,
            t.learner,
            t.baseline,
            fmt(t.median_difference),
            t.p,
            t.p_holm
        );
    }
    let path = dir.join("DAMAGE.md");
    write_atomic(&path, md.as_bytes())?;
    written.push(path);
    Ok(written)
}

/// Per learner, (episodes, median over changes of the per-change median over trials of the
/// best-so-far relative reward). The x values are the selection episodes 1 ..= B (a selection
/// that stopped early keeps its best) and then B + i·S for fine-tuning step i of S samples (the
/// few episodes a stopped selection left unspent are not shifted out: at most B of them).
fn summary_curves(summary: &StudySummary, results: &StudyResults) -> Vec<(Vec<f64>, Vec<f64>)> {
    let c = &summary.config;
    let oracle = |name: &str| results.oracle_reward(name);
    let points = c.budget + c.finetune_iterations;
    let x: Vec<f64> = (1..=c.budget)
        .map(|e| e as f64)
        .chain((1..=c.finetune_iterations).map(|i| (c.budget + i * c.finetune_samples) as f64))
        .collect();
    let all_changes = c.selected_changes().unwrap_or_default();
    LEARNERS
        .iter()
        .map(|(l, k)| {
            let learner = super::learner_name(l, *k);
            let mut per_change: Vec<Vec<f64>> = vec![Vec::new(); points];
            for change in &all_changes {
                let mut per_trial: Vec<Vec<f64>> = vec![Vec::new(); points];
                for t in results.trials.iter().filter(|t| t.learner == learner) {
                    let Some(r) = t.changes.iter().find(|r| r.change == change.name) else {
                        continue;
                    };
                    let o = oracle(&change.oracle_name(r.variant));
                    let mut best = f64::NEG_INFINITY;
                    let mut si = r.selection_curve.iter().peekable();
                    for (slot, e) in (1..=c.budget).enumerate() {
                        while let Some((_, reward)) = si.next_if(|(pe, _)| *pe <= e) {
                            best = best.max(*reward);
                        }
                        per_trial[slot].push(relative(best, o));
                    }
                    for (i, (_, reward)) in r
                        .finetune_curve
                        .iter()
                        .take(c.finetune_iterations)
                        .enumerate()
                    {
                        best = best.max(*reward);
                        per_trial[c.budget + i].push(relative(best, o));
                    }
                }
                for (slot, values) in per_trial.iter().enumerate() {
                    per_change[slot].push(median(values));
                }
            }
            let y = per_change.iter().map(|v| median(v)).collect();
            (x.clone(), y)
        })
        .collect()
}
