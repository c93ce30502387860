//! The reaching task's arm figure (`arm.svg`): what a trained policy does on the arm.

use std::path::Path;

use nalgebra::DVector;

use crate::plot::{Color, Legend, MarkerShape, Markers, Polyline, TrajectoryPlot};
use versatile::policy::MixedOptions;
use versatile::task::reach::Obstacle;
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
    task_geometry(plot, task).write_svg(path)
}

/// Adds the task's via-points (crosses, one colour per step) and obstacles (grey outlines).
pub fn task_geometry(mut plot: TrajectoryPlot, task: &ReachTask) -> TrajectoryPlot {
    for (i, obstacle) in task.config().obstacles.iter().enumerate() {
        let name = if i == 0 { "obstacles" } else { "" };
        plot = plot.line(
            Polyline::new(name, obstacle_outline(obstacle))
                .color(Color::GREY)
                .width(2.0),
        );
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
    plot
}

/// A closed outline of an obstacle, as a polyline.
fn obstacle_outline(obstacle: &Obstacle) -> Vec<(f64, f64)> {
    const STEPS: usize = 48;
    let arc = |c: [f64; 2], r: f64, from: f64, to: f64| {
        (0..=STEPS / 2).map(move |i| {
            let t = from + (to - from) * i as f64 / (STEPS / 2) as f64;
            (c[0] + r * t.cos(), c[1] + r * t.sin())
        })
    };
    match *obstacle {
        Obstacle::Circle { center, radius } => (0..=STEPS)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / STEPS as f64;
                (center[0] + radius * t.cos(), center[1] + radius * t.sin())
            })
            .collect(),
        Obstacle::Box {
            center,
            half_extents: [hx, hy],
            angle,
        } => {
            let (sin, cos) = angle.sin_cos();
            [(-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy), (-hx, -hy)]
                .iter()
                .map(|&(x, y)| (center[0] + cos * x - sin * y, center[1] + sin * x + cos * y))
                .collect()
        }
        Obstacle::Capsule { a, b, radius } => {
            let heading = (b[1] - a[1]).atan2(b[0] - a[0]);
            let half = std::f64::consts::FRAC_PI_2;
            let mut points: Vec<(f64, f64)> = arc(b, radius, heading - half, heading + half)
                .chain(arc(a, radius, heading + half, heading + 3.0 * half))
                .collect();
            points.push(points[0]);
            points
        }
    }
}
