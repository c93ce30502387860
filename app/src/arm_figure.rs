//! The reaching task's arm figure (`arm.svg`): what a trained policy does on the arm.

use std::path::Path;

use nalgebra::DVector;

use crate::plot::{Color, Legend, MarkerShape, Markers, Polyline, TrajectoryPlot};
use versatile::policy::MixedOptions;
use versatile::task::{ReachTask, Task};
use versatile::Result;

/// Writes the figure to `path`: the start poses at three contexts (the range's ends and middle),
/// each live option's mean tip path at those contexts in its own colour, and the via-points.
///
/// # Errors
/// A rollout that fails, or the file cannot be written.
pub fn write_arm_figure(task: &ReachTask, policy: &MixedOptions, path: &Path) -> Result<()> {
    let (lo, hi) = task.config().context_range;
    let contexts = [lo, 0.5 * (lo + hi), hi];
    let grid: Vec<[f64; 1]> = (0..=20)
        .map(|i| [lo + (hi - lo) * f64::from(i) / 20.0])
        .collect();
    let p = policy.option_probabilities(grid.iter().map(|s| &s[..]));
    let mut plot = TrajectoryPlot::new()
        .title(format!(
            "{} on {}: mean tip paths of the live options",
            "reaching task",
            task.chain().name()
        ))
        .x_label("x [m]")
        .y_label("y [m]")
        .equal_aspect(true)
        .legend(Legend::Auto);
    let chain = task.chain();
    for (i, &s) in contexts.iter().enumerate() {
        let q0 = task.start_pose(s);
        let mut points: Vec<(f64, f64)> =
            chain.body_poses(&q0)?.iter().map(|b| (b.x, b.y)).collect();
        let tip = chain.tip_position(&q0)?;
        points.push((tip[0], tip[1]));
        let name = if i == 0 { "start poses" } else { "" };
        plot = plot.line(
            Polyline::new(name, points)
                .color(Color::GREY)
                .opacity(0.7)
                .vertex_markers(3.0),
        );
    }
    let mut worker = task.worker()?;
    for (o, option) in policy.options().iter().enumerate() {
        if p[o] <= 1e-10 {
            continue;
        }
        for (i, &s) in contexts.iter().enumerate() {
            let mean = option.mean(&policy.option_features().of(&[s]));
            let rollout = task.rollout(&mut worker, &DVector::from_element(1, s), &mean)?;
            let name = if i == 1 {
                format!(
                    "option {o} (p {:.2}, R(s=0) {:.0})",
                    p[o], rollout.evaluation.reward
                )
            } else {
                String::new()
            };
            plot = plot.line(
                Polyline::new(name, rollout.tip.iter().map(|t| (t[0], t[1])))
                    .color(Color::palette(o))
                    .width(1.5),
            );
        }
    }
    for (i, via) in task.config().via_points.iter().enumerate() {
        plot = plot.markers(
            Markers::new(
                format!("P{}", via.step),
                via.points.iter().map(|p| (p[0], p[1])),
            )
            .color(if i == 0 {
                Color::BLACK
            } else {
                Color::palette(3)
            })
            .shape(MarkerShape::Cross)
            .radius(6.0),
        );
    }
    plot.write_svg(path)
}
