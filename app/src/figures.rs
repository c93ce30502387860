//! The thesis's §5 figures, rebuilt from a `reproduce` results directory: each configuration's
//! `metrics.csv`, `options.csv`, `policies.json`, `summary.json` and `run.json`.
//!
//! Curves are the mean over trials with a ±1 std band, as in the thesis. Files are named after
//! the figures they reproduce (`fig-5.4.svg`, …); with the `png` feature a PNG is written beside
//! each SVG.

use std::path::{Path, PathBuf};

use nalgebra::DVector;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::plot::{BarPlot, BarSeries, Color, Legend, LinePlot, LineSeries, Scale};
use crate::plot::{MarkerShape, Markers, Polyline, TrajectoryPlot};
pub use crate::results::{algo_name, curve, find, load_cells, task_value, CellData};
use versatile::experiment::records::{MetricsRow, OptionRow};
use versatile::experiment::RunConfig;
use versatile::math::mean_std;
use versatile::policy::MixedOptions;
use versatile::task::{GaussianTask, GaussianTaskConfig, ReachTask, ReachTaskConfig, Task};
use versatile::{Error, Result};

/// Every figure file stem, its task and what it shows (the thesis's caption, shortened), in the
/// thesis's order.
pub const CAPTIONS: [(&str, &str, &str); 19] = [
    ("fig-5.1", "gaussian", "The reward function with trial 0's 10 initial options."),
    ("fig-5.2", "gaussian", "HiREPS: options with non-zero probability over the iterations."),
    ("fig-5.3", "gaussian", "The reward function with trial 0's 20 initial options."),
    ("fig-5.4", "gaussian", "Normalised reward of the best option, K=10."),
    ("fig-5.5", "gaussian", "The Gaussian Task without the highest mode."),
    ("fig-5.6", "gaussian", "Best live option on the task without the highest mode, K=10."),
    ("fig-5.7", "gaussian", "The Gaussian Task without the two highest modes."),
    ("fig-5.8", "gaussian", "Best live option on the task without the two highest modes, K=10."),
    ("fig-5.9", "gaussian", "Diversity: non-EM with K=5, 10, 20 and HiREPS with K=20."),
    ("fig-5.10", "gaussian", "Diversity: EM with K=5, 10, 20."),
    ("fig-5.13a", "reach", "Best option's reward, K=2."),
    ("fig-5.13b", "reach", "Best option's reward, K=5."),
    ("fig-5.13c", "reach", "Best option's reward, K=10."),
    ("fig-5.13d", "reach", "Best option's reward, non-EM with K=2, 5, 10."),
    ("fig-5.14", "reach", "Leave-one-out diversity (final), learners × K."),
    ("fig-5.15", "reach", "HiREPS: options with non-zero probability."),
    ("fig-5.16", "reach", "Effective samples per option of the K=2 non-EM runs, and their sum."),
    ("fig-5.17", "reach", "Summed effective samples per learner and K."),
    ("fig-A.1", "reach", "Tip x(t), y(t) of 5 episodes per live option (trial 0) against the reaching points; rows HiREPS, EM, non-EM; columns K=2 x, y, K=5 x, y."),
];

fn series(name: String, (mean, std): (Vec<f64>, Vec<f64>), color: Color) -> LineSeries {
    let x: Vec<f64> = (0..mean.len()).map(|i| i as f64).collect();
    LineSeries::new(name, x, mean).std(std).color(color)
}

struct Writer<'a> {
    dir: &'a Path,
    written: Vec<PathBuf>,
}

impl Writer<'_> {
    fn svg(&mut self, name: &str, svg: &str) -> Result<()> {
        let path = self.dir.join(format!("{name}.svg"));
        // Atomic like every results file: a full disk must not leave a truncated figure.
        versatile::experiment::records::write_atomic(&path, svg.as_bytes())?;
        #[cfg(feature = "png")]
        crate::plot::svg_to_png(svg, self.dir.join(format!("{name}.png")))?;
        self.written.push(path);
        Ok(())
    }
}

/// A line figure of one column for the given (algo, K) cells; nothing if none of them ran.
#[allow(clippy::too_many_arguments)]
fn lines(
    w: &mut Writer<'_>,
    name: &str,
    title: &str,
    y: &str,
    cells: &[&CellData],
    column: fn(&MetricsRow) -> f64,
    label: fn(&CellData) -> String,
    scale: Scale,
) -> Result<()> {
    if cells.is_empty() {
        return Ok(());
    }
    let mut plot = LinePlot::new()
        .title(title)
        .x_label("iteration")
        .y_label(y)
        .y_scale(scale)
        .legend(Legend::Auto);
    let mut last = 0;
    for (i, c) in cells.iter().enumerate() {
        let (mean, std) = curve(&c.rows, column);
        last = last.max(mean.len().saturating_sub(1));
        plot = plot.series(series(label(c), (mean, std), Color::palette(i)));
    }
    // The x axis ends at the last iteration, not at the next round number after it.
    if last > 0 {
        plot = plot.x_range(0.0, last as f64);
    }
    w.svg(name, &plot.to_svg())
}

/// The reaching task's rewards climb from about −100,000 to a few hundred below 0: on a linear
/// axis the end of training, where the learners differ, is a flat line. Symmetric log with a
/// linear part of ±100 (our choice: below the final rewards, so every decade they pass through
/// gets the same room).
const REWARD_SCALE: Scale = Scale::SymLog { threshold: 100.0 };

fn by_algo(c: &CellData) -> String {
    algo_name(&c.algo).to_string()
}

fn by_k(c: &CellData) -> String {
    format!("{} K={}", algo_name(&c.algo), c.options)
}

fn pick<'a>(cells: &'a [CellData], task: &str, which: &[(&str, usize)]) -> Vec<&'a CellData> {
    which
        .iter()
        .filter_map(|(a, k)| find(cells, task, a, *k))
        .collect()
}

/// Writes every figure the results allow into `dir`; returns the SVG paths.
pub fn write_figures(cells: &[CellData], dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    // Figures of an earlier build of this directory must not outlive their data.
    for (stem, _, _) in CAPTIONS {
        for ext in ["svg", "png"] {
            let stale = dir.join(format!("{stem}.{ext}"));
            if stale.is_file() {
                std::fs::remove_file(&stale).map_err(|e| Error::io(&stale, e))?;
            }
        }
    }
    let mut w = Writer {
        dir,
        written: Vec::new(),
    };
    gaussian_figures(&mut w, cells)?;
    reach_figures(&mut w, cells)?;
    Ok(w.written)
}

fn gaussian_figures(w: &mut Writer<'_>, cells: &[CellData]) -> Result<()> {
    let g = "gaussian";
    let Some(any) = cells.iter().find(|c| c.task == g) else {
        return Ok(());
    };
    let task_config: GaussianTaskConfig =
        serde_json::from_value(any.task_config.clone()).map_err(|e| Error::Serialization {
            what: "gaussian task_config".into(),
            reason: e.to_string(),
        })?;
    let task = GaussianTask::new(task_config)?;
    let order = task.modes_by_height();
    for (name, k) in [("fig-5.1", 10), ("fig-5.3", 20)] {
        if let Some(c) = cells.iter().find(|c| c.task == g && c.options == k) {
            initial_options(w, name, &task, &c.config, k)?;
        }
    }
    reward_function(
        w,
        "fig-5.5",
        &task.without_modes(&order[..1])?,
        "without the highest mode",
    )?;
    reward_function(
        w,
        "fig-5.7",
        &task.without_modes(&order[..2])?,
        "without the two highest modes",
    )?;
    let hireps = pick(cells, g, &[("hireps", 5), ("hireps", 10), ("hireps", 20)]);
    lines(
        w,
        "fig-5.2",
        "HiREPS on the Gaussian Task: options with p(o) > 1e-10",
        "active options",
        &hireps,
        |r| r.active_options as f64,
        by_k,
        Scale::Linear,
    )?;
    let k10 = pick(
        cells,
        g,
        &[("hireps", 10), ("lhireps-em", 10), ("lhireps", 10)],
    );
    lines(
        w,
        "fig-5.4",
        "Gaussian Task, K=10: best option's normalised reward",
        "normalised reward",
        &k10,
        |r| r.best_option_reward,
        by_algo,
        Scale::Linear,
    )?;
    lines(
        w,
        "fig-5.6",
        "K=10: best live option without the highest mode",
        "normalised reward",
        &k10,
        |r| task_value(r, "best_option_reward_without_best_mode"),
        by_algo,
        Scale::Linear,
    )?;
    lines(
        w,
        "fig-5.8",
        "K=10: best live option without the two highest modes",
        "normalised reward",
        &k10,
        |r| task_value(r, "best_option_reward_without_two_best_modes"),
        by_algo,
        Scale::Linear,
    )?;
    let non_em = pick(
        cells,
        g,
        &[
            ("lhireps", 5),
            ("lhireps", 10),
            ("lhireps", 20),
            ("hireps", 20),
        ],
    );
    lines(
        w,
        "fig-5.9",
        "Diversity: LHiREPS non-EM and HiREPS K=20",
        "diversity",
        &non_em,
        |r| task_value(r, "diversity"),
        by_k,
        Scale::Linear,
    )?;
    let em = pick(
        cells,
        g,
        &[("lhireps-em", 5), ("lhireps-em", 10), ("lhireps-em", 20)],
    );
    lines(
        w,
        "fig-5.10",
        "Diversity: LHiREPS EM",
        "diversity",
        &em,
        |r| task_value(r, "diversity"),
        by_k,
        Scale::Linear,
    )
}

fn reward_grid(task: &GaussianTask) -> (Vec<f64>, Vec<f64>) {
    let x: Vec<f64> = (0..=400)
        .map(|i| -11.0 + 22.0 * f64::from(i) / 400.0)
        .collect();
    let y = x.iter().map(|a| task.reward(*a)).collect();
    (x, y)
}

fn reward_function(w: &mut Writer<'_>, name: &str, task: &GaussianTask, what: &str) -> Result<()> {
    let (x, y) = reward_grid(task);
    let plot = LinePlot::new()
        .title(format!("The Gaussian Task {what}"))
        .x_label("a")
        .y_label("R(a)")
        .legend(Legend::Hidden)
        .series(
            LineSeries::new("reward", x, y)
                .color(Color::palette(0))
                .width(2.0),
        );
    w.svg(name, &plot.to_svg())
}

/// The reward function and trial 0's initial option densities (the run loop's seeding).
fn initial_options(
    w: &mut Writer<'_>,
    name: &str,
    task: &GaussianTask,
    config: &RunConfig,
    k: usize,
) -> Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    rng.set_stream(0);
    let policy = task.initial_policy(k, &mut rng)?;
    let (x, y) = reward_grid(task);
    let mut plot = LinePlot::new()
        .title(format!(
            "Reward function and the {k} initial options of trial 0"
        ))
        .x_label("a")
        .y_label("R(a), π(a|o)")
        .legend(Legend::Auto)
        .series(
            LineSeries::new("reward", x.clone(), y)
                .color(Color::palette(0))
                .width(2.5),
        );
    for (o, option) in policy.options().iter().enumerate() {
        let mean = option.bias()[0];
        let var = option.covariance()[(0, 0)];
        let density: Vec<f64> = x
            .iter()
            .map(|a| {
                (-(a - mean).powi(2) / (2.0 * var)).exp()
                    / (2.0 * std::f64::consts::PI * var).sqrt()
            })
            .collect();
        // One colour for all of them, so that the one legend entry describes every curve.
        let label = if o == 0 {
            format!("initial options π(a|o), {k} of them")
        } else {
            String::new()
        };
        plot = plot.series(
            LineSeries::new(label, x.clone(), density)
                .color(Color::palette(1))
                .width(1.0),
        );
    }
    w.svg(name, &plot.to_svg())
}

fn reach_figures(w: &mut Writer<'_>, cells: &[CellData]) -> Result<()> {
    let r = "reach";
    if !cells.iter().any(|c| c.task == r) {
        return Ok(());
    }
    let best = |row: &MetricsRow| row.best_option_reward;
    for (name, k) in [("fig-5.13a", 2), ("fig-5.13b", 5), ("fig-5.13c", 10)] {
        let c = pick(
            cells,
            r,
            &[("hireps", k), ("lhireps-em", k), ("lhireps", k)],
        );
        lines(
            w,
            name,
            &format!("Reaching, K={k}: best option's reward"),
            "reward",
            &c,
            best,
            by_algo,
            REWARD_SCALE,
        )?;
    }
    let non_em = pick(cells, r, &[("lhireps", 2), ("lhireps", 5), ("lhireps", 10)]);
    lines(
        w,
        "fig-5.13d",
        "Reaching, LHiREPS non-EM: best option's reward",
        "reward",
        &non_em,
        best,
        by_k,
        REWARD_SCALE,
    )?;
    loo_bars(w, cells)?;
    let hireps = pick(cells, r, &[("hireps", 2), ("hireps", 5), ("hireps", 10)]);
    lines(
        w,
        "fig-5.15",
        "HiREPS on the reaching task: options with p(o) > 1e-10",
        "active options",
        &hireps,
        |r| r.active_options as f64,
        by_k,
        Scale::Linear,
    )?;
    if let Some(c) = find(cells, r, "lhireps", 2).or_else(|| find(cells, r, "lhireps-em", 2)) {
        effective_per_option(w, c)?;
    }
    let all: Vec<&CellData> = cells.iter().filter(|c| c.task == r).collect();
    lines(
        w,
        "fig-5.17",
        "Reaching: Σ_o samples with q(o|s,a) > 1e-10",
        "effective samples",
        &all,
        |r| r.effective_samples as f64,
        by_k,
        Scale::Linear,
    )?;
    trajectories(w, cells)
}

/// Fig. 5.14: final leave-one-out diversity, grouped by learner, one bar per K.
fn loo_bars(w: &mut Writer<'_>, cells: &[CellData]) -> Result<()> {
    let colors = [
        Color::rgb(23, 190, 207),
        Color::rgb(44, 160, 44),
        Color::rgb(188, 189, 34),
    ];
    let mut plot = BarPlot::new(crate::grid::ALGOS.iter().map(|a| algo_name(a)))
        .title("Reaching: leave-one-out diversity (final)")
        .y_label("summed reward")
        .legend(Legend::Auto);
    let mut any = false;
    for (i, k) in crate::grid::REACH_OPTIONS.iter().enumerate() {
        let stat = |a: &str| {
            find(cells, "reach", a, *k)
                .and_then(|c| c.summary.final_metrics.get("leave_one_out_diversity"))
                .map_or((f64::NAN, f64::NAN), |s| (s.mean, s.std))
        };
        let (means, stds): (Vec<f64>, Vec<f64>) =
            crate::grid::ALGOS.iter().map(|a| stat(a)).unzip();
        any |= means.iter().any(|m| m.is_finite());
        plot = plot.series(
            BarSeries::new(format!("K={k}"), means)
                .std(stds)
                .color(colors[i]),
        );
    }
    if any {
        w.svg("fig-5.14", &plot.to_svg())?;
    }
    Ok(())
}

/// Fig. 5.16: effective samples of each option of a K=2 run (options ranked per trial by their
/// final effective samples, so that "option 1" is each trial's larger one) and their sum.
fn effective_per_option(w: &mut Writer<'_>, c: &CellData) -> Result<()> {
    let k = c.options;
    let iterations = c.config.iterations;
    let mut ranked: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); iterations]; k];
    for t in 0..c.config.trials {
        let rows: Vec<&OptionRow> = c.option_rows.iter().filter(|r| r.trial == t).collect();
        let last = |o: usize| {
            rows.iter()
                .find(|r| r.iteration + 1 == iterations && r.option == o)
                .map_or(0, |r| r.effective_samples)
        };
        let mut order: Vec<usize> = (0..k).collect();
        order.sort_by_key(|o| std::cmp::Reverse(last(*o)));
        for r in &rows {
            if let (Some(rank), true) = (
                order.iter().position(|o| *o == r.option),
                r.iteration < iterations,
            ) {
                ranked[rank][r.iteration].push(r.effective_samples as f64);
            }
        }
    }
    let mut plot = LinePlot::new()
        .title(format!(
            "{} K={k}: samples with q(o|s,a) > 1e-10",
            algo_name(&c.algo)
        ))
        .x_label("iteration")
        .y_label("effective samples")
        .legend(Legend::Auto);
    for (rank, values) in ranked.iter().enumerate() {
        let stats: (Vec<f64>, Vec<f64>) = values.iter().map(|v| mean_std(v)).unzip();
        plot = plot.series(series(
            format!("option {} (ranked)", rank + 1),
            stats,
            Color::palette([2, 0, 4, 5, 6, 7, 8, 9, 1, 3][rank % 10]),
        ));
    }
    plot = plot.series(series(
        "sum".into(),
        curve(&c.rows, |r| r.effective_samples as f64),
        Color::palette(3),
    ));
    w.svg("fig-5.16", &plot.to_svg())
}

/// Places equally sized SVG panels on a grid in one document (clip ids made unique).
#[must_use]
pub fn compose(panels: &[String], columns: usize, width: f64, height: f64) -> String {
    let columns = columns.max(1);
    let rows = panels.len().div_ceil(columns);
    let mut out = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}">"#,
        w = width * columns as f64,
        h = height * rows as f64
    );
    out.push('\n');
    for (i, p) in panels.iter().enumerate() {
        let (x, y) = ((i % columns) as f64 * width, (i / columns) as f64 * height);
        let panel = p
            .replacen(
                r#"<svg xmlns="http://www.w3.org/2000/svg" "#,
                &format!(r#"<svg x="{x}" y="{y}" "#),
                1,
            )
            .replace("plot-area", &format!("plot-area-{i}"));
        out.push_str(&panel);
    }
    out.push_str("</svg>\n");
    out
}

/// Fig. A.1: tip x(t) and y(t) of 5 sampled episodes per live option against the reaching
/// points, trial 0 of each learner with K=2 and K=5.
fn trajectories(w: &mut Writer<'_>, cells: &[CellData]) -> Result<()> {
    let (pw, ph) = (420.0, 300.0);
    let mut panels = Vec::new();
    for algo in crate::grid::ALGOS {
        for k in [2, 5] {
            let Some(c) = find(cells, "reach", algo, k) else {
                continue;
            };
            let Some(policy) = c.policies.first() else {
                continue;
            };
            let task_config: ReachTaskConfig = serde_json::from_value(c.task_config.clone())
                .map_err(|e| Error::Serialization {
                    what: "reach task_config".into(),
                    reason: e.to_string(),
                })?;
            let task = ReachTask::new(task_config)?;
            panels.extend(tip_panels(
                &task,
                policy,
                &format!("{} K={k}", algo_name(algo)),
                c.config.seed,
            )?);
        }
    }
    if panels.is_empty() {
        return Ok(());
    }
    let panels: Vec<String> = panels
        .into_iter()
        .map(|p| p.size(pw, ph).to_svg())
        .collect();
    w.svg("fig-A.1", &compose(&panels, 4, pw, ph))
}

fn tip_panels(
    task: &ReachTask,
    policy: &MixedOptions,
    label: &str,
    seed: u64,
) -> Result<[TrajectoryPlot; 2]> {
    let (lo, hi) = task.config().context_range;
    let grid: Vec<[f64; 1]> = (0..=20)
        .map(|i| [lo + (hi - lo) * f64::from(i) / 20.0])
        .collect();
    let p = policy.option_probabilities(grid.iter().map(|s| &s[..]));
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(u64::MAX);
    let mut worker = task.worker()?;
    let mut plots = ["x", "y"].map(|axis| {
        TrajectoryPlot::new()
            .title(format!("{label}: tip {axis}(t)"))
            .x_label("time step")
            .y_label(format!("{axis} [m]"))
            .legend(Legend::Hidden)
    });
    for (o, option) in policy.options().iter().enumerate() {
        if p[o] <= 1e-10 {
            continue;
        }
        for _ in 0..5 {
            let s = task.sample_context(&mut rng);
            let a = option.sample(&policy.option_features().of(s.as_slice()), &mut rng);
            let tip = task
                .rollout(&mut worker, &s, &DVector::from_vec(a.as_slice().to_vec()))?
                .tip;
            for (axis, plot) in plots.iter_mut().enumerate() {
                let line =
                    Polyline::new("", tip.iter().enumerate().map(|(t, q)| (t as f64, q[axis])))
                        .color(Color::palette(o))
                        .opacity(0.8);
                *plot = std::mem::take(plot).line(line);
            }
        }
    }
    for via in &task.config().via_points {
        for (axis, plot) in plots.iter_mut().enumerate() {
            let points = via.points.iter().map(|q| (via.step as f64, q[axis]));
            *plot = std::mem::take(plot).markers(
                Markers::new("", points)
                    .color(Color::BLACK)
                    .shape(MarkerShape::Circle)
                    .radius(4.0),
            );
        }
    }
    Ok(plots)
}
