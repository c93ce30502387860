//! The report's section on the LHiREPS-plus grid ([`crate::plus_grid`]): the goals the crate
//! set for the learner (docs/lhireps-plus.md), each with what was measured and whether it is
//! met, the Gaussian Task's per-learner numbers behind them, and the paired tests against
//! LHiREPS-EM and LHiREPS (non-EM).

use std::fmt::Write as _;
use std::path::Path;

use versatile::math::mean_std;
use versatile::task::{GaussianTask, GaussianTaskConfig};
use versatile::{Error, Result};

use crate::compare::{paired_table, PairedComparison};
use crate::grid::{grid_present, GridRecord};
use crate::plus_grid::{plus_cells, record_path, PlusCell, PLUS_GRID};
use crate::report_width::modes_held_within;
use crate::results::{algo_name, find, load_cells, CellData};

/// A mode counts as held when a live option's mean is within this of its centre (our choice:
/// the initial option std of the Gaussian Task, 0.5, so the option sits on the mode's peak; the
/// width grid's looser 1.0 would count an option between two modes 3 apart for neither, but one
/// at 0.9 from a centre as holding it).
pub const PLUS_HELD_DISTANCE: f64 = 0.5;
/// The goals' thresholds (docs/lhireps-plus.md; our choice, set before the measurement).
const DIVERSITY_GOAL: f64 = 0.95;
const ALL_HELD_GOAL: f64 = 0.9;
const BEST_BY_ITERATION: usize = 8;
const BEST_LEVEL: f64 = 0.95;
const WITHOUT_BEST_LEVEL: f64 = 0.99;
const REACH_REWARD_LOSS: f64 = 0.10;
const LEVEL: f64 = 0.05;
/// Fewest pairs for a paired test (as `versatile compare`'s default, for the same reason).
const MIN_PAIRS: usize = crate::compare::DEFAULT_MIN_TRIALS;

/// Whether `out` holds any of the plus grid: its record or a finished configuration.
#[must_use]
pub fn present(out: &Path) -> bool {
    grid_present(out, PLUS_GRID, plus_cells().iter().map(PlusCell::dir))
}

/// The Gaussian Task's goal measures of one configuration.
struct GaussianRow {
    algo: String,
    trials: usize,
    diversity: (f64, f64),
    /// Fraction of trials holding every mode.
    all_held: f64,
    /// Fraction of trials whose best option reached [`BEST_LEVEL`] by [`BEST_BY_ITERATION`].
    early_best: f64,
    /// The latest first iteration at [`BEST_LEVEL`] over trials (`None`: some trial never).
    latest_first: Option<usize>,
    /// Fraction of trials whose final best option without the best mode is ≥ [`WITHOUT_BEST_LEVEL`].
    without_best: f64,
    without_best_min: f64,
}

fn fraction(flags: &[bool]) -> f64 {
    flags.iter().filter(|f| **f).count() as f64 / flags.len().max(1) as f64
}

fn gaussian_row(cell: &CellData) -> Result<GaussianRow> {
    let task_config: GaussianTaskConfig = serde_json::from_value(cell.task_config.clone())
        .map_err(|e| Error::ResultsFile {
            path: cell.dir.join("run.json").display().to_string(),
            reason: e.to_string(),
        })?;
    let task = GaussianTask::new(task_config)?;
    let modes = task.config().means.len();
    let all_held: Vec<bool> = cell
        .policies
        .iter()
        .map(|p| modes_held_within(&task, p, PLUS_HELD_DISTANCE) == modes)
        .collect();
    let trials = cell.summary.trials;
    let last = cell.rows.iter().map(|r| r.iteration).max().unwrap_or(0);
    let mut first = vec![None; trials];
    let mut without = vec![f64::NAN; trials];
    let mut diversity = vec![f64::NAN; trials];
    for r in cell.rows.iter().filter(|r| r.trial < trials) {
        if r.best_option_reward >= BEST_LEVEL {
            let f = first[r.trial].get_or_insert(r.iteration);
            *f = (*f).min(r.iteration);
        }
        if r.iteration == last {
            without[r.trial] = r
                .task_metric("best_option_reward_without_best_mode")
                .unwrap_or(f64::NAN);
            diversity[r.trial] = r.task_metric("diversity").unwrap_or(f64::NAN);
        }
    }
    let early: Vec<bool> = first
        .iter()
        .map(|f| f.is_some_and(|i| i <= BEST_BY_ITERATION))
        .collect();
    let latest_first = first
        .iter()
        .copied()
        .collect::<Option<Vec<usize>>>()
        .and_then(|f| f.into_iter().max());
    let without_ok: Vec<bool> = without.iter().map(|w| *w >= WITHOUT_BEST_LEVEL).collect();
    Ok(GaussianRow {
        algo: cell.algo.clone(),
        trials,
        diversity: mean_std(&diversity),
        all_held: fraction(&all_held),
        early_best: fraction(&early),
        latest_first,
        without_best: fraction(&without_ok),
        without_best_min: without.iter().copied().fold(f64::INFINITY, f64::min),
    })
}

fn percent(f: f64) -> String {
    format!("{:.0} %", 100.0 * f)
}

fn met(ok: bool) -> &'static str {
    if ok {
        "✅ met"
    } else {
        "❌ not met"
    }
}

fn p_text(p: f64) -> String {
    if p.is_nan() {
        "— (too few pairs)".into()
    } else if p < 0.001 {
        format!("{p:.1e}")
    } else {
        format!("{p:.3}")
    }
}

fn label(cell: &str) -> String {
    // `reach/lhireps-em-k5` → `LHiREPS EM, reach K = 5`.
    let (task, rest) = cell.split_once('/').unwrap_or(("", cell));
    let (algo, k) = rest.rsplit_once("-k").unwrap_or((rest, "?"));
    let name = match algo {
        "lhireps-plus" => "LHiREPS-plus",
        other => algo_name(other),
    };
    format!("{name}, {task} K = {k}")
}

fn paired_rows_table(text: &mut String, rows: &[PairedComparison]) {
    text.push_str(
        "| first | second | metric | pairs | median first / second | mean first / second | \
         median of differences | Wilcoxon p | Holm-adjusted p |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let _ = writeln!(
            text,
            "| {} | {} | {} | {} | {:.4} / {:.4} | {:.4} ± {:.4} / {:.4} ± {:.4} | {:.4} | {} | {} |",
            label(&r.first),
            label(&r.second),
            r.metric,
            r.pairs,
            r.first_median,
            r.second_median,
            r.first_mean.0,
            r.first_mean.1,
            r.second_mean.0,
            r.second_mean.1,
            r.median_difference,
            p_text(r.p),
            p_text(r.adjusted_p)
        );
    }
}

fn record_line(text: &mut String, out: &Path) {
    let Ok(bytes) = std::fs::read(record_path(out)) else {
        return;
    };
    let Ok(g) = serde_json::from_slice::<GridRecord>(&bytes) else {
        return;
    };
    let _ = writeln!(
        text,
        "How it was made: `{}` — {} trials, seed {}, {} new samples per iteration (+ as many \
         reused), {} iterations, backend {}, versatile {}, {} threads, wall time {:.1} s.\n",
        g.command,
        g.trials,
        g.seed,
        g.samples,
        if g.iterations == crate::grid::GridTask::Reach.iterations() {
            "70 (Gaussian) / 100 (reach)".to_string()
        } else {
            g.iterations.to_string()
        },
        g.backend.map_or("—".into(), |b| format!("{b:?}")),
        g.crate_version,
        g.threads,
        g.wall_seconds
    );
}

/// Appends the section to `text` when `out` holds the plus grid; nothing otherwise.
///
/// # Errors
/// A damaged results file of a finished configuration; configurations of one trial pair that
/// ran with other settings.
pub fn section(text: &mut String, out: &Path) -> Result<()> {
    if !present(out) {
        return Ok(());
    }
    let _ = writeln!(
        text,
        "\n## Beyond the thesis: LHiREPS-plus\n\n\
         `versatile reproduce {PLUS_GRID}` (docs/lhireps-plus.md): LHiREPS-EM followed by a \
         birth–death step that re-initialises redundant options, against LHiREPS-EM and LHiREPS \
         (non-EM) on the same seeds, so trial t of every learner starts from the same initial \
         policy and the learners are compared trial by trial (Wilcoxon signed-rank, two-sided, \
         Holm–Bonferroni). A mode is held when a live option's mean is within \
         {PLUS_HELD_DISTANCE} of its centre.\n"
    );
    record_line(text, out);
    let cells = load_cells(&out.join(PLUS_GRID))?;
    if cells.is_empty() {
        text.push_str("No configuration has finished.\n");
        return Ok(());
    }
    let get = |task: &str, algo: &str, k: usize| find(&cells, task, algo, k);

    // The goals.
    let mut goals: Vec<(String, String, &'static str)> = Vec::new();
    let plus_gaussian = get("gaussian", "lhireps-plus", 10)
        .map(gaussian_row)
        .transpose()?;
    if let Some(g) = &plus_gaussian {
        goals.push((
            format!("Gaussian Task, K = 10: final diversity ≥ {DIVERSITY_GOAL} (mean)"),
            format!("{:.4} ± {:.4}", g.diversity.0, g.diversity.1),
            met(g.diversity.0 >= DIVERSITY_GOAL),
        ));
        goals.push((
            format!(
                "all {} modes held in ≥ {} of trials",
                6,
                percent(ALL_HELD_GOAL)
            ),
            format!("{} of {} trials", percent(g.all_held), g.trials),
            met(g.all_held >= ALL_HELD_GOAL),
        ));
        goals.push((
            format!(
                "best option ≥ {BEST_LEVEL} (normalised) by iteration {BEST_BY_ITERATION} \
                 (counted from 0) in every trial"
            ),
            format!(
                "{} of trials (latest: {})",
                percent(g.early_best),
                g.latest_first
                    .map_or("never, in some trial".into(), |i| format!("iteration {i}"))
            ),
            met(g.early_best >= 1.0),
        ));
        goals.push((
            format!("best option without the best mode ≥ {WITHOUT_BEST_LEVEL} in every trial"),
            format!(
                "{} of trials (lowest {:.4})",
                percent(g.without_best),
                g.without_best_min
            ),
            met(g.without_best >= 1.0),
        ));
    } else {
        goals.push((
            "Gaussian Task, K = 10: the four goals on diversity, modes held, speed and the \
             best-mode-removed task"
                .into(),
            "not measured: `gaussian/lhireps-plus-k10` has not finished (`--resume` finishes it)"
                .into(),
            "— not measured",
        ));
    }
    // Reaching: the family of the goal is the two K, plus against EM.
    let reach_ks = crate::plus_grid::PLUS_REACH_OPTIONS;
    let mut family = Vec::new();
    for &k in &reach_ks {
        if let (Some(p), Some(e)) = (
            get("reach", "lhireps-plus", k),
            get("reach", "lhireps-em", k),
        ) {
            family.push((p, e, "leave_one_out_diversity"));
        }
    }
    for &k in &reach_ks {
        if !family.iter().any(|(p, _, _)| p.options == k) {
            goals.push((
                format!(
                    "reaching, K = {k}: leave-one-out diversity better than LHiREPS-EM (Holm p < \
                     {LEVEL}) at ≤ {:.0} % worse best-option reward",
                    100.0 * REACH_REWARD_LOSS
                ),
                "not measured: `reach/lhireps-plus-k{k}` or `reach/lhireps-em-k{k}` has not \
                 finished (`--resume` finishes it)"
                    .replace("{k}", &k.to_string()),
                "— not measured",
            ));
        }
    }
    let diversity_tests = paired_table(&family, MIN_PAIRS)?;
    for (row, (p, e, _)) in diversity_tests.iter().zip(&family) {
        let (rp, re) = (
            p.summary.final_metrics.get("best_option_reward"),
            e.summary.final_metrics.get("best_option_reward"),
        );
        let (rp, re) = (
            rp.map_or(f64::NAN, |s| s.mean),
            re.map_or(f64::NAN, |s| s.mean),
        );
        // Rewards are negative costs: "10 % worse" is 10 % more cost.
        let loss = (re - rp) / re.abs();
        let better = row.first_median > row.second_median && row.adjusted_p < LEVEL;
        let reward_ok = loss <= REACH_REWARD_LOSS;
        goals.push((
            format!(
                "reaching, K = {}: leave-one-out diversity better than LHiREPS-EM (Holm p < \
                 {LEVEL} over K = {}) at ≤ {:.0} % worse best-option reward",
                p.options,
                reach_ks.map(|k| k.to_string()).join(", "),
                100.0 * REACH_REWARD_LOSS
            ),
            format!(
                "median {:.1} vs {:.1}, Holm p {} (raw {}); best-option reward {:.1} vs {:.1} \
                 ({:+.1} %)",
                row.first_median,
                row.second_median,
                p_text(row.adjusted_p),
                p_text(row.p),
                rp,
                re,
                -100.0 * loss
            ),
            met(better && reward_ok),
        ));
    }
    if !goals.is_empty() {
        text.push_str("| goal | measured | |\n|---|---|---|\n");
        for (goal, measured, verdict) in &goals {
            let _ = writeln!(text, "| {goal} | {measured} | {verdict} |");
        }
        text.push('\n');
    }

    // The Gaussian numbers of every learner.
    let gaussian: Vec<GaussianRow> = cells
        .iter()
        .filter(|c| c.task == "gaussian")
        .map(gaussian_row)
        .collect::<Result<_>>()?;
    if !gaussian.is_empty() {
        text.push_str(
            "Gaussian Task, final values over trials:\n\n\
             | learner | K | trials | diversity | all six held | best ≥ 0.95 by iteration 8 | \
             without the best mode ≥ 0.99 |\n|---|---|---|---|---|---|---|\n",
        );
        for g in &gaussian {
            let _ = writeln!(
                text,
                "| {} | 10 | {} | {:.4} ± {:.4} | {} | {} | {} (lowest {:.4}) |",
                label(&format!("gaussian/{}-k10", g.algo))
                    .split(',')
                    .next()
                    .unwrap_or(""),
                g.trials,
                g.diversity.0,
                g.diversity.1,
                percent(g.all_held),
                percent(g.early_best),
                percent(g.without_best),
                g.without_best_min
            );
        }
        text.push('\n');
    }

    // Every paired comparison, Holm over this table.
    let mut rows = Vec::new();
    for (task, ks, diversity) in [
        ("gaussian", &[10][..], "diversity"),
        ("reach", &reach_ks[..], "leave_one_out_diversity"),
    ] {
        for &k in ks {
            for other in ["lhireps-em", "lhireps"] {
                if let (Some(p), Some(o)) = (get(task, "lhireps-plus", k), get(task, other, k)) {
                    rows.push((p, o, diversity));
                    rows.push((p, o, "best_option_reward"));
                }
            }
        }
    }
    let table = paired_table(&rows, MIN_PAIRS)?;
    if !table.is_empty() {
        text.push_str(
            "Every paired comparison (trial t against trial t; Holm over this table's rows, so \
             its adjusted p-values are more conservative than the goal's, which adjusts over \
             its own two rows):\n\n",
        );
        paired_rows_table(text, &table);
    }
    Ok(())
}
