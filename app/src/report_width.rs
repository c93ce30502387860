//! The report's section on the initial-width grid ([`crate::width_grid`]): per initial width
//! and learner, the final and peak diversity, the modes held and the best option's reward.

use std::fmt::Write as _;
use std::path::Path;

use versatile::experiment::records::{read_metrics_csv, MetricsRow};
use versatile::experiment::{option_liveness, Summary};
use versatile::math::mean_std;
use versatile::policy::MixedOptions;
use versatile::task::{GaussianTask, GaussianTaskConfig};
use versatile::{Error, Result};

use crate::grid::grid_present;
use crate::results::{algo_name, curve, task_value};
use crate::width_grid::{width_cells, WidthCell, WIDTH_GRID, WIDTH_OPTIONS};

/// A mode counts as held when a live option's mean is within this of its centre (our choice:
/// the modes are 3 apart and each has unit width, so such an option sits on that mode's peak).
pub const HELD_DISTANCE: f64 = 1.0;

/// One width configuration's results.
struct WidthRow {
    cell: WidthCell,
    trials: usize,
    final_diversity: (f64, f64),
    peak_diversity: f64,
    peak_iteration: usize,
    modes_held: (f64, f64),
    best_option_reward: (f64, f64),
}

/// Whether `out` holds any of the width grid: its record or a finished configuration.
#[must_use]
pub fn present(out: &Path) -> bool {
    grid_present(out, WIDTH_GRID, width_cells().iter().map(WidthCell::dir))
}

/// The number of `task`'s modes that a live option of `policy` holds ([`HELD_DISTANCE`]).
#[must_use]
pub fn modes_held(task: &GaussianTask, policy: &MixedOptions) -> usize {
    modes_held_within(task, policy, HELD_DISTANCE)
}

/// The number of `task`'s modes with a live option of `policy` whose mean is within `distance`
/// of the mode's centre.
#[must_use]
pub fn modes_held_within(task: &GaussianTask, policy: &MixedOptions, distance: f64) -> usize {
    let (_, live) = option_liveness(policy, [&[][..]]);
    task.config()
        .means
        .iter()
        .filter(|mu| {
            policy
                .options()
                .iter()
                .zip(&live)
                .any(|(o, l)| *l && (o.bias()[0] - **mu).abs() < distance)
        })
        .count()
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| Error::ResultsFile {
        path: path.display().to_string(),
        reason: e.to_string(),
    })
}

fn load(out: &Path, cell: WidthCell) -> Result<Option<WidthRow>> {
    let dir = out.join(cell.dir());
    if !dir.join("summary.json").is_file() {
        return Ok(None);
    }
    let summary: Summary = read_json(&dir.join("summary.json"))?;
    let run: serde_json::Value = read_json(&dir.join("run.json"))?;
    let task_config: GaussianTaskConfig = serde_json::from_value(run["task_config"].clone())
        .map_err(|e| Error::ResultsFile {
            path: dir.join("run.json").display().to_string(),
            reason: e.to_string(),
        })?;
    let task = GaussianTask::new(task_config)?;
    let rows: Vec<MetricsRow> = read_metrics_csv(&dir.join("metrics.csv"))?;
    let policies: Vec<MixedOptions> = read_json(&dir.join("policies.json"))?;
    let (mean_curve, _) = curve(&rows, |r| task_value(r, "diversity"));
    let (peak_iteration, peak_diversity) = mean_curve
        .iter()
        .copied()
        .enumerate()
        .filter(|(_, v)| v.is_finite())
        .fold((0, f64::NAN), |best, (i, v)| {
            if best.1.is_nan() || v > best.1 {
                (i, v)
            } else {
                best
            }
        });
    let held: Vec<f64> = policies
        .iter()
        .map(|p| modes_held(&task, p) as f64)
        .collect();
    let stat = |name: &str| {
        summary
            .final_metrics
            .get(name)
            .map_or((f64::NAN, f64::NAN), |s| (s.mean, s.std))
    };
    Ok(Some(WidthRow {
        cell,
        trials: summary.trials,
        final_diversity: stat("diversity"),
        peak_diversity,
        peak_iteration,
        modes_held: mean_std(&held),
        best_option_reward: stat("best_option_reward"),
    }))
}

fn pm((m, s): (f64, f64)) -> String {
    if m.is_finite() {
        format!("{m:.3} ± {s:.3}")
    } else {
        "—".into()
    }
}

/// Appends the section to `text` when `out` holds the width grid; nothing otherwise.
///
/// # Errors
/// A damaged results file of a finished width configuration.
pub fn section(text: &mut String, out: &Path) -> Result<()> {
    if !present(out) {
        return Ok(());
    }
    let mut rows = Vec::new();
    for cell in width_cells() {
        rows.extend(load(out, cell)?);
    }
    let _ = writeln!(
        text,
        "\n## The Gaussian Task's initial option width\n\n\
         `versatile reproduce gaussian-width`: K = {WIDTH_OPTIONS}, every initial option with the \
         standard deviation below (the default 0.5 is calibrated against the thesis's EM diversity \
         curve, fig. 5.10: a bit above 75 % for K = 10; the thesis shows the initial options only \
         in fig. 5.1). Final values over trials (mean ± std); the peak is the highest mean \
         diversity over the iterations (at the iteration in brackets, counted from 0); a mode \
         is held when a live option's mean is within {HELD_DISTANCE} of its centre.\n"
    );
    if rows.is_empty() {
        text.push_str("No configuration has finished.\n");
        return Ok(());
    }
    text.push_str(
        "| initial std | learner | trials | final diversity | peak diversity | modes held | best-option reward |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in &rows {
        let _ = writeln!(
            text,
            "| {} | {} | {} | {} | {:.3} ({}) | {} | {} |",
            r.cell.width,
            algo_name(r.cell.algo),
            r.trials,
            pm(r.final_diversity),
            r.peak_diversity,
            r.peak_iteration,
            pm(r.modes_held),
            pm(r.best_option_reward)
        );
    }
    Ok(())
}
