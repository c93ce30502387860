//! Grouped bar charts with error bars (thesis fig. 5.14: algorithms × number of options).

use std::path::Path;

use super::axis::{Axis, Bounds};
use super::color::Color;
use super::frame::{Frame, Labels, Legend, LegendEntry, LegendKey, XTicks};
use super::legend::{self, Ink, Rect};
use super::svg::{Stroke, Svg};
use super::write_file;
use versatile::Result;

/// Fraction of a category's width taken by its bars; the rest separates categories.
const GROUP_WIDTH: f64 = 0.8;
/// Width of an error bar's caps relative to its bar.
const CAP_FRACTION: f64 = 0.4;

/// One group member of a [`BarPlot`]: a mean (and optional std) per category.
///
/// A NaN or infinite mean leaves that bar out; a non-finite std leaves out only its error bar.
#[derive(Debug, Clone, PartialEq)]
pub struct BarSeries {
    name: String,
    color: Option<Color>,
    means: Vec<f64>,
    std: Option<Vec<f64>>,
}

impl BarSeries {
    /// A series named `name` with `means[i]` for category i.
    #[must_use]
    pub fn new(name: impl Into<String>, means: impl Into<Vec<f64>>) -> Self {
        Self {
            name: name.into(),
            color: None,
            means: means.into(),
            std: None,
        }
    }

    /// Error bars mean ± |std| per category.
    #[must_use]
    pub fn std(mut self, std: impl Into<Vec<f64>>) -> Self {
        self.std = Some(std.into());
        self
    }

    /// The bar colour; by default the series' position in the [`super::TAB10`] palette.
    #[must_use]
    pub fn color(mut self, color: Color) -> Self {
        self.color = Some(color);
        self
    }

    fn bar(&self, category: usize) -> Option<(f64, f64)> {
        let mean = *self.means.get(category)?;
        if !mean.is_finite() {
            return None;
        }
        let std = self
            .std
            .as_ref()
            .and_then(|s| s.get(category))
            .map_or(f64::NAN, |s| s.abs());
        Some((mean, std))
    }
}

/// One bar as drawn.
struct Bar {
    rect: Rect,
    color: Color,
    /// The error bar's lower and upper end.
    error: Option<((f64, f64), (f64, f64))>,
    /// Half the width of the error bar's caps.
    cap: f64,
}

/// A grouped bar chart: categories along x, one bar per series inside each category.
///
/// ```
/// use versatile_app::plot::{BarPlot, BarSeries};
/// let svg = BarPlot::new(["2 options", "5 options", "10 options"])
///     .y_label("reward with a point removed")
///     .series(BarSeries::new("HiREPS", vec![-3.0, -2.5, -2.0]).std(vec![0.3, 0.2, 0.4]))
///     .series(BarSeries::new("LHiREPS", vec![-2.0, -1.0, -0.5]).std(vec![0.2, 0.1, 0.1]))
///     .to_svg();
/// assert!(svg.contains("10 options"));
/// ```
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct BarPlot {
    title: String,
    x_label: String,
    y_label: String,
    y_range: Option<(f64, f64)>,
    size: (f64, f64),
    legend: Legend,
    categories: Vec<String>,
    series: Vec<BarSeries>,
}

impl BarPlot {
    /// A 640 × 400 px chart with these category names along x.
    pub fn new<S: Into<String>>(categories: impl IntoIterator<Item = S>) -> Self {
        Self {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            y_range: None,
            size: (640.0, 400.0),
            legend: Legend::default(),
            categories: categories.into_iter().map(Into::into).collect(),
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

    /// Fixes the vertical range (by default it spans 0 and every bar with its error bar).
    pub fn y_range(mut self, min: f64, max: f64) -> Self {
        self.y_range = Some((min, max));
        self
    }

    /// Figure size in px.
    pub fn size(mut self, width: f64, height: f64) -> Self {
        self.size = (width, height);
        self
    }

    /// Legend placement (default [`Legend::Auto`]: where it hides no bar).
    pub fn legend(mut self, legend: Legend) -> Self {
        self.legend = legend;
        self
    }

    /// Adds a series (one bar per category).
    pub fn series(mut self, series: BarSeries) -> Self {
        self.series.push(series);
        self
    }

    /// The figure as an SVG document.
    #[must_use]
    pub fn to_svg(&self) -> String {
        let categories = self.categories.len();
        let mut yb = Bounds::default();
        // Bars grow from 0, so 0 is always on the axis.
        yb.include(0.0);
        for series in &self.series {
            for (mean, std) in (0..categories).filter_map(|c| series.bar(c)) {
                yb.include(mean);
                if std.is_finite() {
                    yb.include(mean - std);
                    yb.include(mean + std);
                }
            }
        }
        let x_axis = Axis::exact(0.0, categories.max(1) as f64);
        let y_axis = self
            .y_range
            .map_or_else(|| Axis::auto(yb), |(a, b)| Axis::exact(a, b));
        let labels = Labels {
            title: &self.title,
            x: &self.x_label,
            y: &self.y_label,
        };
        let entries: Vec<LegendEntry> = self
            .series
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.name.is_empty())
            .map(|(i, s)| LegendEntry {
                name: s.name.clone(),
                color: s.color.unwrap_or_else(|| Color::palette(i)),
                key: LegendKey::Swatch,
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
        } = legend::lay_out(&entries, self.legend, self.size.0, layout, |frame| {
            let mut ink = Ink::default();
            for bar in self.bars(frame) {
                ink.rect(bar.rect);
                if let Some((low, high)) = bar.error {
                    ink.polyline(&[low, high], 2.0 * bar.cap);
                }
            }
            ink
        });
        let mut svg = Svg::new(width, self.size.1);
        let ticks: Vec<(f64, String)> = self
            .categories
            .iter()
            .enumerate()
            .map(|(i, name)| (frame.px(i as f64 + 0.5), name.clone()))
            .collect();
        frame.draw_axes(&mut svg, &labels, XTicks::Categories(&ticks));

        frame.begin_plot_area(&mut svg);
        for bar in self.bars(&frame) {
            let r = bar.rect;
            svg.rect(r.x, r.y, r.width, r.height, bar.color, 0.9);
            if let Some(((centre, low), (_, high))) = bar.error {
                let stroke = Stroke::solid(Color::BLACK, 1.2);
                svg.line((centre, low), (centre, high), stroke);
                svg.line((centre - bar.cap, low), (centre + bar.cap, low), stroke);
                svg.line((centre - bar.cap, high), (centre + bar.cap, high), stroke);
            }
        }
        svg.end_group();
        let baseline = frame.py(0.0);
        svg.line(
            (frame.left, baseline),
            (frame.left + frame.plot_width, baseline),
            Stroke::solid(Color::GREY, 1.0),
        );
        if let Some(rect) = legend_box {
            legend::draw(&mut svg, &entries, rect);
        }
        svg.finish()
    }

    /// Every bar in `frame`'s pixels, with its error bar (bottom and top end) if any.
    fn bars(&self, frame: &Frame) -> Vec<Bar> {
        let bar_width = GROUP_WIDTH / self.series.len().max(1) as f64;
        let baseline = frame.py(0.0);
        let mut bars = Vec::new();
        for (s, series) in self.series.iter().enumerate() {
            let color = series.color.unwrap_or_else(|| Color::palette(s));
            for c in 0..self.categories.len() {
                let Some((mean, std)) = series.bar(c) else {
                    continue;
                };
                let left = c as f64 + 0.5 * (1.0 - GROUP_WIDTH) + s as f64 * bar_width;
                let (x0, x1) = (frame.px(left), frame.px(left + bar_width));
                let top = frame.py(mean);
                let centre = 0.5 * (x0 + x1);
                bars.push(Bar {
                    rect: Rect {
                        x: x0,
                        y: top.min(baseline),
                        width: x1 - x0,
                        height: (top - baseline).abs(),
                    },
                    color,
                    error: (std.is_finite() && std > 0.0).then(|| {
                        (
                            (centre, frame.py(mean - std)),
                            (centre, frame.py(mean + std)),
                        )
                    }),
                    cap: 0.5 * CAP_FRACTION * (x1 - x0),
                });
            }
        }
        bars
    }

    /// Writes [`BarPlot::to_svg`] to `path`.
    pub fn write_svg(&self, path: impl AsRef<Path>) -> Result<()> {
        write_file(path.as_ref(), &self.to_svg())
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::assert_well_formed;
    use super::*;

    fn bars(svg: &str) -> usize {
        // The background and the legend box are rects too; bars have fill-opacity 0.9.
        svg.matches(r#"fill-opacity="0.9""#).count()
    }

    #[test]
    fn one_bar_per_series_and_category_with_error_bars() {
        let svg = BarPlot::new(["K = 2", "K = 5"])
            .title("Fig 5.14")
            .series(BarSeries::new("HiREPS", vec![-3.0, -2.0]).std(vec![0.5, 0.5]))
            .series(BarSeries::new("LHiREPS", vec![-1.0, -0.5]))
            .to_svg();
        assert_well_formed(&svg);
        assert_eq!(bars(&svg), 4);
        assert!(svg.contains("HiREPS") && svg.contains("LHiREPS") && svg.contains("K = 5"));
        // Two error bars of three lines each, black.
        assert_eq!(svg.matches(r##"stroke="#000000""##).count(), 6);
    }

    #[test]
    fn nan_short_and_empty_inputs_are_skipped() {
        let svg = BarPlot::new(["a", "b", "c"])
            .series(BarSeries::new("s", vec![1.0, f64::NAN]).std(vec![f64::NAN]))
            .to_svg();
        assert_well_formed(&svg);
        assert_eq!(bars(&svg), 1);
        assert!(!svg.contains("NaN"));
        assert_well_formed(&BarPlot::new(Vec::<String>::new()).to_svg());
        assert_well_formed(
            &BarPlot::new(["only"])
                .series(BarSeries::new("zero", vec![0.0]))
                .to_svg(),
        );
    }
}
