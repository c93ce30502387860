//! Line plots of mean curves with optional ±std bands (learning curves, thesis figs 5.3–5.17).

use std::path::Path;

use super::axis::{Axis, Bounds, Scale};
use super::color::Color;
use super::frame::{Frame, Labels, Legend, LegendEntry, LegendKey, XTicks};
use super::legend::{self, Ink};
use super::svg::{Stroke, Svg};
use super::write_file;
use versatile::Result;

/// An unbroken part of a series: (x, mean, std) per point.
type Piece = Vec<(f64, f64, f64)>;

/// Opacity of a ±std band: light enough that overlapping bands and their lines stay readable.
const BAND_OPACITY: f64 = 0.2;

/// One curve of a [`LinePlot`]: x values, mean values and optionally a standard deviation.
///
/// Points whose x, mean (or, for the band, std) is NaN or infinite are skipped, and the curve is
/// broken there rather than bridged. If the vectors differ in length the extra entries are ignored.
#[derive(Debug, Clone, PartialEq)]
pub struct LineSeries {
    name: String,
    color: Option<Color>,
    x: Vec<f64>,
    mean: Vec<f64>,
    std: Option<Vec<f64>>,
    width: f64,
    dashed: bool,
}

impl LineSeries {
    /// A series named `name` (shown in the legend) through the points (xᵢ, meanᵢ).
    #[must_use]
    pub fn new(name: impl Into<String>, x: impl Into<Vec<f64>>, mean: impl Into<Vec<f64>>) -> Self {
        Self {
            name: name.into(),
            color: None,
            x: x.into(),
            mean: mean.into(),
            std: None,
            width: 2.0,
            dashed: false,
        }
    }

    /// A series whose x values are 0, 1, 2, … (e.g. iterations).
    #[must_use]
    pub fn indexed(name: impl Into<String>, mean: impl Into<Vec<f64>>) -> Self {
        let mean = mean.into();
        let x: Vec<f64> = (0..mean.len()).map(|i| i as f64).collect();
        Self::new(name, x, mean)
    }

    /// Draws a translucent band mean ± std (the absolute value of each entry).
    #[must_use]
    pub fn std(mut self, std: impl Into<Vec<f64>>) -> Self {
        self.std = Some(std.into());
        self
    }

    /// The line colour; by default the series' position in the [`super::TAB10`] palette.
    #[must_use]
    pub fn color(mut self, color: Color) -> Self {
        self.color = Some(color);
        self
    }

    /// Line width in px (default 2).
    #[must_use]
    pub fn width(mut self, width: f64) -> Self {
        self.width = width;
        self
    }

    /// Draws the line dashed.
    #[must_use]
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }

    /// The legend name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Points (x, mean, std) with a finite x and mean, split where a point is missing.
    fn segments(&self) -> Vec<Vec<(f64, f64, f64)>> {
        let mut segments = vec![Vec::new()];
        for (i, (&x, &mean)) in self.x.iter().zip(&self.mean).enumerate() {
            let std = self
                .std
                .as_ref()
                .map_or(f64::NAN, |s| s.get(i).map_or(f64::NAN, |v| v.abs()));
            if x.is_finite() && mean.is_finite() {
                if let Some(segment) = segments.last_mut() {
                    segment.push((x, mean, std));
                }
            } else if segments.last().is_some_and(|s| !s.is_empty()) {
                segments.push(Vec::new());
            }
        }
        segments.retain(|s| !s.is_empty());
        segments
    }
}

/// A line plot: title, axis labels, any number of [`LineSeries`], grid and legend.
///
/// ```
/// use versatile_app::plot::{LinePlot, LineSeries};
/// let svg = LinePlot::new()
///     .title("Gaussian Task")
///     .x_label("iteration")
///     .y_label("normalised reward")
///     .series(LineSeries::indexed("LHiREPS", vec![0.2, 0.6, 0.9]).std(vec![0.1, 0.05, 0.02]))
///     .to_svg();
/// assert!(svg.contains("LHiREPS"));
/// ```
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct LinePlot {
    title: String,
    x_label: String,
    y_label: String,
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
    y_scale: Scale,
    size: (f64, f64),
    legend: Legend,
    series: Vec<LineSeries>,
}

impl Default for LinePlot {
    fn default() -> Self {
        Self::new()
    }
}

impl LinePlot {
    /// An empty 640 × 400 px plot.
    pub fn new() -> Self {
        Self {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            x_range: None,
            y_range: None,
            y_scale: Scale::Linear,
            size: (640.0, 400.0),
            legend: Legend::default(),
            series: Vec::new(),
        }
    }

    /// Title above the plot.
    pub fn title(mut self, title: impl Into<String>) -> Self {
        self.title = title.into();
        self
    }

    /// Label of the horizontal axis.
    pub fn x_label(mut self, label: impl Into<String>) -> Self {
        self.x_label = label.into();
        self
    }

    /// Label of the vertical axis.
    pub fn y_label(mut self, label: impl Into<String>) -> Self {
        self.y_label = label.into();
        self
    }

    /// Fixes the horizontal range instead of fitting the data.
    pub fn x_range(mut self, min: f64, max: f64) -> Self {
        self.x_range = Some((min, max));
        self
    }

    /// Fixes the vertical range instead of fitting the data (curves are clipped to it).
    pub fn y_range(mut self, min: f64, max: f64) -> Self {
        self.y_range = Some((min, max));
        self
    }

    /// The vertical axis's scale (default linear), e.g. [`Scale::SymLog`] for rewards that
    /// span several decades.
    pub fn y_scale(mut self, scale: Scale) -> Self {
        self.y_scale = scale;
        self
    }

    /// Figure size in px (default 640 × 400).
    pub fn size(mut self, width: f64, height: f64) -> Self {
        self.size = (width, height);
        self
    }

    /// Legend placement (default [`Legend::Auto`]: where it hides no curve).
    pub fn legend(mut self, legend: Legend) -> Self {
        self.legend = legend;
        self
    }

    /// Adds a series.
    pub fn series(mut self, series: LineSeries) -> Self {
        self.series.push(series);
        self
    }

    /// The figure as an SVG document.
    #[must_use]
    pub fn to_svg(&self) -> String {
        let segments: Vec<_> = self.series.iter().map(LineSeries::segments).collect();
        let (mut xb, mut yb) = (Bounds::default(), Bounds::default());
        for &(x, mean, std) in segments.iter().flatten().flatten() {
            xb.include(x);
            yb.include(mean);
            if std.is_finite() {
                yb.include(mean - std);
                yb.include(mean + std);
            }
        }
        let x_axis = self
            .x_range
            .map_or_else(|| Axis::auto(xb), |(a, b)| Axis::exact(a, b));
        let y_axis = Axis::with_scale(yb, self.y_range, self.y_scale);
        let labels = Labels {
            title: &self.title,
            x: &self.x_label,
            y: &self.y_label,
        };
        let colors: Vec<Color> = (0..self.series.len()).map(|i| self.color_of(i)).collect();
        let entries: Vec<LegendEntry> = self
            .series
            .iter()
            .zip(&colors)
            .filter(|(s, _)| !s.name.is_empty())
            .map(|(s, &color)| LegendEntry {
                name: s.name.clone(),
                color,
                key: LegendKey::Line { dashed: s.dashed },
            })
            .collect();
        let layout = |extra: f64| {
            Frame::with_column(
                self.size.0,
                self.size.1,
                extra,
                &labels,
                x_axis.clone(),
                y_axis.clone(),
            )
        };
        let legend::Layout {
            frame,
            legend: legend_box,
            width,
        } = legend::lay_out(&entries, self.legend, self.size.0, layout, |f| {
            self.ink(f, &segments)
        });
        let mut svg = Svg::new(width, self.size.1);
        frame.draw_axes(&mut svg, &labels, XTicks::Numeric);

        frame.begin_plot_area(&mut svg);
        // Bands first, so that no band covers another series' line.
        for (pieces, &color) in segments.iter().zip(&colors) {
            for outline in bands(&frame, pieces) {
                svg.polygon(&outline, color, BAND_OPACITY);
            }
        }
        for ((series, pieces), &color) in self.series.iter().zip(&segments).zip(&colors) {
            let stroke = Stroke {
                dashed: series.dashed,
                ..Stroke::solid(color, series.width)
            };
            for piece in pieces {
                let points: Vec<(f64, f64)> =
                    piece.iter().map(|&(x, m, _)| frame.point(x, m)).collect();
                if let [single] = points[..] {
                    // A lone point between gaps would be invisible as a polyline.
                    svg.circle(single, series.width.max(1.5), color, None);
                } else {
                    svg.polyline(&points, stroke);
                }
            }
        }
        svg.end_group();
        if let Some(rect) = legend_box {
            legend::draw(&mut svg, &entries, rect);
        }
        svg.finish()
    }

    /// The curves and bands in `frame`'s pixels.
    fn ink(&self, frame: &Frame, segments: &[Vec<Piece>]) -> Ink {
        let mut ink = Ink::default();
        for (series, pieces) in self.series.iter().zip(segments) {
            for piece in pieces {
                let points: Vec<(f64, f64)> =
                    piece.iter().map(|&(x, m, _)| frame.point(x, m)).collect();
                ink.polyline(&points, series.width.max(1.5));
            }
            for outline in bands(frame, pieces) {
                ink.area(&outline);
            }
        }
        ink
    }

    /// Writes [`LinePlot::to_svg`] to `path`.
    pub fn write_svg(&self, path: impl AsRef<Path>) -> Result<()> {
        write_file(path.as_ref(), &self.to_svg())
    }

    fn color_of(&self, index: usize) -> Color {
        self.series[index]
            .color
            .unwrap_or_else(|| Color::palette(index))
    }
}

/// The outlines of the ±std bands of a series' pieces, in `frame`'s pixels.
fn bands(frame: &Frame, pieces: &[Piece]) -> Vec<Vec<(f64, f64)>> {
    pieces
        .iter()
        // A band needs two points to have an area.
        .flat_map(|piece| piece.split(|p| !p.2.is_finite()).filter(|b| b.len() >= 2))
        .map(|band| {
            let upper = band.iter().map(|&(x, m, s)| frame.point(x, m + s));
            let lower = band.iter().rev().map(|&(x, m, s)| frame.point(x, m - s));
            upper.chain(lower).collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::tests::{assert_legend_clear, assert_well_formed};
    use super::*;

    #[test]
    fn series_names_and_bands_appear() {
        let svg = LinePlot::new()
            .title("learning <curves> & more")
            .series(LineSeries::indexed("REPS", vec![1.0, 2.0, 3.0]).std(vec![0.5, 0.5, 0.5]))
            .series(LineSeries::indexed("HiREPS", vec![2.0, 1.0, 0.0]))
            .to_svg();
        assert_well_formed(&svg);
        assert!(svg.contains(">REPS<") && svg.contains(">HiREPS<"));
        assert!(svg.contains("learning &lt;curves&gt; &amp; more"));
        assert_eq!(
            svg.matches("<polygon").count(),
            1,
            "one band, for the series with std"
        );
        assert!(svg.contains(&format!("fill-opacity=\"{BAND_OPACITY}\"")));
    }

    #[test]
    fn nan_points_are_skipped_and_break_the_line() {
        let mean = vec![1.0, 2.0, f64::NAN, 4.0, 5.0, f64::INFINITY];
        let svg = LinePlot::new()
            .series(LineSeries::indexed("gappy", mean))
            .to_svg();
        assert_well_formed(&svg);
        assert!(!svg.contains("NaN") && !svg.contains("inf"));
        assert_eq!(svg.matches("<polyline").count(), 2);
        let with_std = LinePlot::new()
            .series(LineSeries::indexed("s", vec![1.0; 6]).std(vec![
                0.1,
                0.1,
                f64::NAN,
                0.1,
                0.1,
                0.1,
            ]))
            .series(LineSeries::indexed("t", vec![1.0; 3]).std(vec![0.1, f64::NAN, 0.1]))
            .to_svg();
        assert_well_formed(&with_std);
        // A std-less point splits the band; pieces of a single point have no area and are dropped.
        assert_eq!(with_std.matches("<polygon").count(), 2);
    }

    #[test]
    fn empty_constant_and_mismatched_series_do_not_panic() {
        for plot in [
            LinePlot::new(),
            LinePlot::new().series(LineSeries::indexed("empty", Vec::<f64>::new())),
            LinePlot::new().series(LineSeries::indexed("nan", vec![f64::NAN; 3])),
            LinePlot::new().series(LineSeries::indexed("constant", vec![-7.0; 10])),
            LinePlot::new().series(
                LineSeries::new("short x", vec![0.0, 1.0], vec![1.0, 2.0, 3.0]).std(vec![1.0]),
            ),
            LinePlot::new().series(LineSeries::indexed("point", vec![3.0])),
            LinePlot::new().y_range(1.0, 1.0).size(0.0, 0.0),
        ] {
            assert_well_formed(&plot.to_svg());
        }
    }

    #[test]
    fn fixed_range_and_ticks() {
        let svg = LinePlot::new()
            .y_range(0.0, 1.0)
            .series(LineSeries::indexed("a", vec![0.5, 2.0]))
            .to_svg();
        assert!(svg.contains(">0.2<") && svg.contains(">1.0<"));
        assert!(svg.contains("clip-path"));
    }

    /// Like fig. 5.9: three curves level off high, a fourth drops to the bottom right, where
    /// a fixed bottom-right legend used to hide it.
    fn diversity_like() -> LinePlot {
        let rise = |peak: f64| -> Vec<f64> {
            (0..70)
                .map(|i| peak * (1.0 - (-f64::from(i) / 3.0).exp()) + 0.4)
                .collect()
        };
        let drop: Vec<f64> = (0..70).map(|i| if i < 6 { 0.6 } else { 0.17 }).collect();
        LinePlot::new()
            .series(LineSeries::indexed("LHiREPS non-EM K=5", rise(0.05)).std(vec![0.05; 70]))
            .series(LineSeries::indexed("LHiREPS non-EM K=10", rise(0.2)).std(vec![0.05; 70]))
            .series(LineSeries::indexed("LHiREPS non-EM K=20", rise(0.2)))
            .series(LineSeries::indexed("HiREPS K=20", drop))
    }

    #[test]
    fn the_automatic_legend_hides_no_curve() {
        let svg = diversity_like().to_svg();
        assert_well_formed(&svg);
        assert_legend_clear(&svg);
        // Asked for explicitly, the bottom right corner is still honoured (and hides the drop).
        let fixed = diversity_like().legend(Legend::BottomRight).to_svg();
        assert!(std::panic::catch_unwind(|| assert_legend_clear(&fixed)).is_err());
    }

    #[test]
    fn a_legend_with_no_free_corner_goes_beside_the_plot() {
        // A curve through every corner of the plot area.
        let zigzag: Vec<f64> = (0..41)
            .map(|i| if i % 40 == 0 { 1.0 } else { 0.0 })
            .collect();
        let corners: Vec<f64> = (0..41).map(|i| f64::from(i % 2)).collect();
        let svg = LinePlot::new()
            .series(LineSeries::indexed("zigzag", zigzag))
            .series(LineSeries::indexed("every corner", corners))
            .to_svg();
        assert_legend_clear(&svg);
        let (x, ..) = super::super::tests::legend_box(&svg).expect("legend");
        let right_of_data = super::super::tests::plotted_points(&svg)
            .iter()
            .all(|(px, _)| *px < x);
        assert!(right_of_data, "the legend column is right of the data");
        assert!(
            svg.starts_with(r#"<svg xmlns="http://www.w3.org/2000/svg" width="7"#),
            "the document widens for the column instead of squeezing the plot"
        );
    }

    #[test]
    fn symlog_keeps_the_end_of_a_reward_curve_readable() {
        let reward: Vec<f64> = (0..100)
            .map(|i| -100_000.0 * (-f64::from(i) / 3.0).exp() - 400.0)
            .collect();
        // Pixel height of the second curve (the end of training: −400 … −697).
        let height_of_end = |plot: LinePlot| {
            let svg = plot.to_svg();
            let line = svg
                .lines()
                .filter(|l| l.starts_with("<polyline"))
                .nth(1)
                .expect("two curves")
                .to_string();
            let ys: Vec<f64> = line
                .split('"')
                .nth(1)
                .expect("points")
                .split(' ')
                .filter_map(|p| p.split_once(',')?.1.parse().ok())
                .collect();
            let top = ys.iter().copied().fold(f64::INFINITY, f64::min);
            let bottom = ys.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (svg, bottom - top)
        };
        let spread: Vec<f64> = (0..100).map(|i| -400.0 - 3.0 * f64::from(i)).collect();
        let curves = |scale: Scale| {
            LinePlot::new()
                .y_scale(scale)
                .series(LineSeries::indexed("reward", reward.clone()))
                .series(LineSeries::indexed("", spread.clone()))
                .legend(Legend::Hidden)
        };
        let (_, linear) = height_of_end(curves(Scale::Linear));
        let (svg, symlog) = height_of_end(curves(Scale::SymLog { threshold: 100.0 }));
        assert_well_formed(&svg);
        assert!(
            svg.contains(">-1e5<") && svg.contains(">-1000<"),
            "decade ticks"
        );
        assert!(
            symlog > 10.0 * linear,
            "the last 300 reward units take {symlog:.1} px on symlog, {linear:.1} px linear"
        );
    }

    #[test]
    fn writes_a_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("curve.svg");
        let plot = LinePlot::new().series(LineSeries::indexed("a", vec![1.0, 2.0]));
        plot.write_svg(&path).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), plot.to_svg());
        assert!(plot
            .write_svg(dir.path().join("missing/dir/x.svg"))
            .is_err());
    }
}
