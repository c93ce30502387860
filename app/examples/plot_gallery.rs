//! Writes one of each plot kind to a folder (default `target/plot-gallery`), as SVG and, with
//! `--features png`, as PNG: `cargo run --example plot_gallery --features png -- out/`.
//!
//! The arm figure rolls a DMP (the reaching task's, docs/defaults.md) out on the planar 3-link arm with 1 m links, so it is
//! also a visual check of the DMP module.

use std::path::PathBuf;

use versatile::dmp::{Dmp, DmpConfig};
use versatile_app::plot::{
    BarPlot, BarSeries, Color, Legend, LinePlot, LineSeries, MarkerShape, Markers, Polyline,
    TrajectoryPlot,
};

fn main() -> versatile::Result<()> {
    let dir = std::env::args()
        .nth(1)
        .map_or_else(|| PathBuf::from("target/plot-gallery"), PathBuf::from);
    std::fs::create_dir_all(&dir).map_err(|source| versatile::Error::io(&dir, source))?;
    let figures = [
        ("reward_and_options", reward_and_options()),
        ("learning_curves", learning_curves()),
        ("diversity_bars", diversity_bars()),
        ("arm", arm()?),
    ];
    for (name, svg) in figures {
        let svg_path = dir.join(format!("{name}.svg"));
        std::fs::write(&svg_path, &svg)
            .map_err(|source| versatile::Error::io(&svg_path, source))?;
        #[cfg(feature = "png")]
        versatile_app::plot::svg_to_png(&svg, dir.join(format!("{name}.png")))?;
        println!("wrote {}", svg_path.display());
    }
    Ok(())
}

/// Thesis fig. 5.1: the Gaussian Task's reward function with three option densities.
fn reward_and_options() -> String {
    let mu = [-7.5, -4.5, -1.5, 1.5, 4.5, 7.5];
    let h = [0.6, 0.8, 0.5, 1.0, 0.4, 0.7];
    let xs: Vec<f64> = (0..=400).map(|i| -10.0 + 0.05 * i as f64).collect();
    let reward = xs.iter().map(|&a| {
        (
            a,
            mu.iter()
                .zip(h)
                .map(|(m, h)| h * (-(a - m).powi(2) / 2.0).exp())
                .sum(),
        )
    });
    let mut plot = TrajectoryPlot::new()
        .title("Gaussian Task: reward and options")
        .x_label("action a")
        .y_label("R(a), π(a|o)")
        .legend(Legend::TopLeft)
        .line(Polyline::new("R(a)", reward).color(Color::BLACK));
    for (i, (mean, std)) in [(1.4, 0.6), (-4.6, 0.8), (7.0, 1.2)]
        .into_iter()
        .enumerate()
    {
        let density = xs.iter().map(|&a| {
            let z = (a - mean) / std;
            (
                a,
                (-z * z / 2.0).exp() / (std * (2.0 * std::f64::consts::PI).sqrt()),
            )
        });
        plot = plot.line(
            Polyline::new(format!("option {}", i + 1), density)
                .color(Color::palette(i + 1))
                .fill_to(0.0, 0.25),
        );
    }
    plot.to_svg()
}

fn learning_curves() -> String {
    let curve = |rate: f64, top: f64| -> (Vec<f64>, Vec<f64>) {
        (0..70)
            .map(|i| {
                let t = i as f64;
                (
                    top * (1.0 - (-rate * t).exp()),
                    0.15 * (-0.05 * t).exp() + 0.02,
                )
            })
            .unzip()
    };
    let (reps, reps_std) = curve(0.15, 0.62);
    let (lhireps, lhireps_std) = curve(0.08, 0.97);
    let mut gappy = reps.clone();
    gappy[30] = f64::NAN;
    LinePlot::new()
        .title("Gaussian Task (20 trials, mean ± std)")
        .x_label("iteration")
        .y_label("normalised reward")
        .y_range(0.0, 1.1)
        .legend(Legend::BottomRight)
        .series(LineSeries::indexed("REPS", reps).std(reps_std))
        .series(LineSeries::indexed("LHiREPS", lhireps).std(lhireps_std))
        .series(
            LineSeries::indexed("with a NaN at 30", gappy)
                .dashed()
                .width(1.0),
        )
        .to_svg()
}

fn diversity_bars() -> String {
    BarPlot::new(["2", "5", "10", "20"])
        .title("Reward with one time-50 point removed")
        .x_label("number of options")
        .y_label("summed reward")
        .legend(Legend::BottomLeft)
        .series(
            BarSeries::new("HiREPS", vec![-900.0, -700.0, -650.0, -640.0])
                .std(vec![120.0, 90.0, 80.0, 60.0]),
        )
        .series(
            BarSeries::new("LHiREPS", vec![-800.0, -400.0, -250.0, -200.0])
                .std(vec![100.0, 70.0, 40.0, 30.0]),
        )
        .to_svg()
}

/// Link-frame positions of a planar arm with unit links at joint angles `q`.
fn link_frames(q: &[f64]) -> Vec<(f64, f64)> {
    let (mut x, mut y, mut angle) = (0.0, 0.0, 0.0);
    let mut frames = vec![(x, y)];
    for &qi in q {
        angle += qi;
        x += angle.cos();
        y += angle.sin();
        frames.push((x, y));
    }
    frames
}

fn arm() -> versatile::Result<String> {
    let dmp = Dmp::new(3, DmpConfig::default())?;
    let y0 = [std::f64::consts::PI + 0.2, 0.0, 0.0];
    let goal = [0.0; 3];
    // Hand-picked weights that swing the arm over the top.
    let weights = [
        -600.0, -300.0, -100.0, 0.0, 0.0, 200.0, 400.0, 0.0, -300.0, -200.0, 300.0, 0.0, -200.0,
        0.0, 0.0,
    ];
    let trajectory = dmp.rollout(&y0, &goal, &weights)?;
    let tip: Vec<(f64, f64)> = (0..trajectory.steps())
        .filter_map(|k| trajectory.positions_at(k))
        .map(|q| *link_frames(q).last().unwrap_or(&(0.0, 0.0)))
        .collect();
    let mut plot = TrajectoryPlot::new()
        .title("DMP rollout on the 3-link arm")
        .x_label("x [m]")
        .y_label("y [m]")
        .equal_aspect(true)
        .line(Polyline::new("tip", tip).color(Color::palette(0)));
    for k in (0..trajectory.steps()).step_by(25) {
        if let Some(q) = trajectory.positions_at(k) {
            let pose = Polyline::new("", link_frames(q))
                .color(Color::GREY)
                .opacity(0.6)
                .vertex_markers(3.0);
            plot = plot.line(pose);
        }
    }
    let last = Polyline::new("final pose", link_frames(trajectory.final_positions()))
        .color(Color::BLACK)
        .vertex_markers(3.0);
    Ok(plot
        .line(last)
        .markers(
            Markers::new("P50", [(-1.0, 2.0), (0.0, 2.5), (1.0, 2.0)])
                .color(Color::palette(3))
                .shape(MarkerShape::Cross),
        )
        .markers(
            Markers::new("P100", [(2.5, 1.0), (2.5, -1.0)])
                .color(Color::palette(2))
                .shape(MarkerShape::Cross),
        )
        .to_svg())
}
