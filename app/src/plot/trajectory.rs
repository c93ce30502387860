//! 2-D x–y plots of polylines and markers: arm tip trajectories, arm poses drawn through their
//! link frames, reaching points, and curves such as the reward function with Gaussian option
//! densities of thesis fig. 5.1. Doubles as a scatter plot (markers only).

use std::path::Path;

use super::axis::{Axis, Bounds};
use super::color::Color;
use super::frame::{Frame, Labels, Legend, LegendEntry, LegendKey, XTicks};
use super::legend::{self, Ink};
use super::svg::{Stroke, Svg};
use super::write_file;
use versatile::Result;

/// A polyline through 2-D points, optionally with a marker on every vertex (e.g. the joints of
/// an arm pose) and optionally filled down to a baseline (e.g. a density curve).
///
/// Points with a NaN or infinite coordinate are skipped and break the line.
#[derive(Debug, Clone, PartialEq)]
pub struct Polyline {
    name: String,
    color: Option<Color>,
    points: Vec<(f64, f64)>,
    width: f64,
    opacity: f64,
    dashed: bool,
    vertex_radius: f64,
    fill: Option<(f64, f64)>,
}

impl Polyline {
    /// A polyline through `points`; `name` is shown in the legend unless empty.
    #[must_use]
    pub fn new(name: impl Into<String>, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        Self {
            name: name.into(),
            color: None,
            points: points.into_iter().collect(),
            width: 2.0,
            opacity: 1.0,
            dashed: false,
            vertex_radius: 0.0,
            fill: None,
        }
    }

    /// Line colour (default: the element's position in the palette).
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

    /// Stroke opacity in [0, 1], e.g. to draw many arm poses over each other.
    #[must_use]
    pub fn opacity(mut self, opacity: f64) -> Self {
        self.opacity = opacity.clamp(0.0, 1.0);
        self
    }

    /// Draws the line dashed.
    #[must_use]
    pub fn dashed(mut self) -> Self {
        self.dashed = true;
        self
    }

    /// A filled circle of `radius` px on every vertex.
    #[must_use]
    pub fn vertex_markers(mut self, radius: f64) -> Self {
        self.vertex_radius = radius;
        self
    }

    /// Fills the area between the line and the horizontal line y = `baseline` with the line's
    /// colour at `opacity`.
    #[must_use]
    pub fn fill_to(mut self, baseline: f64, opacity: f64) -> Self {
        self.fill = Some((baseline, opacity.clamp(0.0, 1.0)));
        self
    }

    fn segments(&self) -> Vec<&[(f64, f64)]> {
        self.points
            .split(|(x, y)| !(x.is_finite() && y.is_finite()))
            .filter(|s| !s.is_empty())
            .collect()
    }
}

/// Marker shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum MarkerShape {
    /// A filled circle (the default).
    #[default]
    Circle,
    /// A diagonal cross, e.g. for targets such as reaching points.
    Cross,
}

/// Unconnected markers (a scatter series).
#[derive(Debug, Clone, PartialEq)]
pub struct Markers {
    name: String,
    color: Option<Color>,
    points: Vec<(f64, f64)>,
    radius: f64,
    shape: MarkerShape,
}

impl Markers {
    /// Markers at `points`; `name` is shown in the legend unless empty. Non-finite points are skipped.
    #[must_use]
    pub fn new(name: impl Into<String>, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        Self {
            name: name.into(),
            color: None,
            points: points.into_iter().collect(),
            radius: 4.0,
            shape: MarkerShape::default(),
        }
    }

    /// Marker colour (default: the element's position in the palette).
    #[must_use]
    pub fn color(mut self, color: Color) -> Self {
        self.color = Some(color);
        self
    }

    /// Marker radius in px (default 4).
    #[must_use]
    pub fn radius(mut self, radius: f64) -> Self {
        self.radius = radius;
        self
    }

    /// Marker shape (default circle).
    #[must_use]
    pub fn shape(mut self, shape: MarkerShape) -> Self {
        self.shape = shape;
        self
    }

    fn finite_points(&self) -> impl Iterator<Item = (f64, f64)> + '_ {
        self.points
            .iter()
            .copied()
            .filter(|(x, y)| x.is_finite() && y.is_finite())
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Element {
    Line(Polyline),
    Markers(Markers),
}

/// An x–y plot of [`Polyline`]s and [`Markers`], drawn in the order they were added, with an
/// optional equal aspect ratio (one metre is as long along x as along y).
///
/// ```
/// use versatile_app::plot::{Markers, MarkerShape, Polyline, TrajectoryPlot};
/// let svg = TrajectoryPlot::new()
///     .equal_aspect(true)
///     .line(Polyline::new("pose", [(0.0, 0.0), (1.0, 0.0), (1.5, 0.8)]).vertex_markers(3.0))
///     .markers(Markers::new("reaching points", [(2.5, 1.0), (2.5, -1.0)]).shape(MarkerShape::Cross))
///     .to_svg();
/// assert!(svg.contains("reaching points"));
/// ```
#[derive(Debug, Clone, PartialEq)]
#[must_use]
pub struct TrajectoryPlot {
    title: String,
    x_label: String,
    y_label: String,
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
    equal_aspect: bool,
    size: (f64, f64),
    legend: Legend,
    elements: Vec<Element>,
}

impl Default for TrajectoryPlot {
    fn default() -> Self {
        Self::new()
    }
}

impl TrajectoryPlot {
    /// An empty 640 × 480 px plot.
    pub fn new() -> Self {
        Self {
            title: String::new(),
            x_label: String::new(),
            y_label: String::new(),
            x_range: None,
            y_range: None,
            equal_aspect: false,
            size: (640.0, 480.0),
            legend: Legend::default(),
            elements: Vec::new(),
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

    /// Fixes the horizontal range (with [`TrajectoryPlot::equal_aspect`] it may still widen).
    pub fn x_range(mut self, min: f64, max: f64) -> Self {
        self.x_range = Some((min, max));
        self
    }

    /// Fixes the vertical range (with [`TrajectoryPlot::equal_aspect`] it may still widen).
    pub fn y_range(mut self, min: f64, max: f64) -> Self {
        self.y_range = Some((min, max));
        self
    }

    /// Same scale on both axes, so that shapes (arm poses, circles) are not distorted.
    pub fn equal_aspect(mut self, equal: bool) -> Self {
        self.equal_aspect = equal;
        self
    }

    /// Figure size in px.
    pub fn size(mut self, width: f64, height: f64) -> Self {
        self.size = (width, height);
        self
    }

    /// Legend placement (default [`Legend::Auto`]: where it hides nothing drawn).
    pub fn legend(mut self, legend: Legend) -> Self {
        self.legend = legend;
        self
    }

    /// Adds a polyline.
    pub fn line(mut self, line: Polyline) -> Self {
        self.elements.push(Element::Line(line));
        self
    }

    /// Adds a set of markers.
    pub fn markers(mut self, markers: Markers) -> Self {
        self.elements.push(Element::Markers(markers));
        self
    }

    /// The figure as an SVG document.
    #[must_use]
    pub fn to_svg(&self) -> String {
        let labels = Labels {
            title: &self.title,
            x: &self.x_label,
            y: &self.y_label,
        };
        let colors: Vec<Color> = self
            .elements
            .iter()
            .enumerate()
            .map(|(i, element)| {
                match element {
                    Element::Line(line) => line.color,
                    Element::Markers(markers) => markers.color,
                }
                .unwrap_or_else(|| Color::palette(i))
            })
            .collect();
        let entries: Vec<LegendEntry> = self
            .elements
            .iter()
            .zip(&colors)
            .filter_map(|(element, &color)| match element {
                Element::Line(line) => (!line.name.is_empty()).then(|| LegendEntry {
                    name: line.name.clone(),
                    color,
                    key: LegendKey::Line {
                        dashed: line.dashed,
                    },
                }),
                Element::Markers(markers) => (!markers.name.is_empty()).then(|| LegendEntry {
                    name: markers.name.clone(),
                    color,
                    key: match markers.shape {
                        MarkerShape::Circle => LegendKey::Marker,
                        MarkerShape::Cross => LegendKey::Cross,
                    },
                }),
            })
            .collect();
        let legend::Layout {
            frame,
            legend: legend_box,
            width,
        } = legend::lay_out(
            &entries,
            self.legend,
            self.size.0,
            |extra| self.layout(&labels, extra),
            |frame| self.ink(frame),
        );
        let mut svg = Svg::new(width, self.size.1);
        frame.draw_axes(&mut svg, &labels, XTicks::Numeric);
        frame.begin_plot_area(&mut svg);
        for (element, &color) in self.elements.iter().zip(&colors) {
            match element {
                Element::Line(line) => draw_polyline(&mut svg, &frame, line, color),
                Element::Markers(markers) => draw_markers(&mut svg, &frame, markers, color),
            }
        }
        svg.end_group();
        if let Some(rect) = legend_box {
            legend::draw(&mut svg, &entries, rect);
        }
        svg.finish()
    }

    /// Lines, vertex markers, markers and filled areas in `frame`'s pixels.
    fn ink(&self, frame: &Frame) -> Ink {
        let mut ink = Ink::default();
        for element in &self.elements {
            match element {
                Element::Line(line) => {
                    for segment in line.segments() {
                        let points: Vec<(f64, f64)> =
                            segment.iter().map(|&(x, y)| frame.point(x, y)).collect();
                        ink.polyline(&points, line.width.max(line.vertex_radius * 2.0));
                        if let (Some((baseline, _)), Some(first), Some(last)) =
                            (line.fill, segment.first(), segment.last())
                        {
                            let mut area = points.clone();
                            area.push(frame.point(last.0, baseline));
                            area.push(frame.point(first.0, baseline));
                            ink.area(&area);
                        }
                    }
                }
                Element::Markers(markers) => {
                    for (x, y) in markers.finite_points() {
                        ink.dot(frame.point(x, y), markers.radius);
                    }
                }
            }
        }
        ink
    }

    /// Writes [`TrajectoryPlot::to_svg`] to `path`.
    pub fn write_svg(&self, path: impl AsRef<Path>) -> Result<()> {
        write_file(path.as_ref(), &self.to_svg())
    }

    /// The frame of a document `extra` px wider than the plot's size, the extra px free right
    /// of the plot area.
    fn layout(&self, labels: &Labels<'_>, extra: f64) -> Frame {
        let (mut xb, mut yb) = (Bounds::default(), Bounds::default());
        for element in &self.elements {
            let points: Vec<(f64, f64)> = match element {
                Element::Line(line) => line.segments().concat(),
                Element::Markers(markers) => markers.finite_points().collect(),
            };
            for (x, y) in points {
                xb.include(x);
                yb.include(y);
            }
            if let Element::Line(Polyline {
                fill: Some((baseline, _)),
                ..
            }) = element
            {
                yb.include(*baseline);
            }
        }
        let x_axis = self
            .x_range
            .map_or_else(|| Axis::auto(xb), |(a, b)| Axis::exact(a, b));
        let y_axis = self
            .y_range
            .map_or_else(|| Axis::auto(yb), |(a, b)| Axis::exact(a, b));
        let (width, height) = self.size;
        let frame = Frame::with_column(width, height, extra, labels, x_axis, y_axis);
        if !self.equal_aspect {
            return frame;
        }
        // Widen the axis that has more pixels per unit until both have the fewer, keeping it
        // centred; a second layout then absorbs the change of tick-label margins.
        let (sx, sy) = frame.scales();
        let scale = sx.min(sy);
        let widen = |axis: &Axis, pixels: f64| {
            let centre = 0.5 * (axis.min + axis.max);
            let half = 0.5 * pixels / scale;
            Axis::exact(centre - half, centre + half)
        };
        let x_axis = widen(&frame.x, frame.plot_width);
        let y_axis = widen(&frame.y, frame.plot_height);
        let mut frame = Frame::with_column(width, height, extra, labels, x_axis, y_axis);
        frame.equalise_scales();
        frame
    }
}

fn draw_polyline(svg: &mut Svg, frame: &Frame, line: &Polyline, color: Color) {
    let stroke = Stroke {
        color,
        width: line.width,
        opacity: line.opacity,
        dashed: line.dashed,
    };
    for segment in line.segments() {
        let points: Vec<(f64, f64)> = segment.iter().map(|&(x, y)| frame.point(x, y)).collect();
        if let (Some((baseline, opacity)), Some(first), Some(last)) =
            (line.fill, segment.first(), segment.last())
        {
            let mut area = points.clone();
            area.push(frame.point(last.0, baseline));
            area.push(frame.point(first.0, baseline));
            svg.polygon(&area, color, opacity);
        }
        if points.len() > 1 {
            svg.polyline(&points, stroke);
        }
        let radius = if points.len() == 1 {
            line.vertex_radius.max(line.width)
        } else {
            line.vertex_radius
        };
        if radius > 0.0 {
            for &p in &points {
                svg.circle(p, radius, color, None);
            }
        }
    }
}

fn draw_markers(svg: &mut Svg, frame: &Frame, markers: &Markers, color: Color) {
    let r = markers.radius;
    for (x, y) in markers.finite_points() {
        let (px, py) = frame.point(x, y);
        match markers.shape {
            MarkerShape::Circle => {
                svg.circle((px, py), r, color, Some(Stroke::solid(Color::BLACK, 0.6)))
            }
            MarkerShape::Cross => {
                let stroke = Stroke::solid(color, 2.5);
                svg.line((px - r, py - r), (px + r, py + r), stroke);
                svg.line((px - r, py + r), (px + r, py - r), stroke);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{assert_legend_clear, assert_well_formed};
    use super::*;

    #[test]
    fn lines_markers_and_legend() {
        let svg = TrajectoryPlot::new()
            .line(Polyline::new("tip", [(0.0, 3.0), (1.0, 2.0), (2.5, 1.0)]))
            .line(Polyline::new("", [(0.0, 0.0), (1.0, 0.0)]).vertex_markers(3.0))
            .markers(
                Markers::new("P50", [(-1.0, 2.0), (0.0, 2.5), (1.0, 2.0)])
                    .shape(MarkerShape::Cross),
            )
            .to_svg();
        assert_well_formed(&svg);
        assert!(svg.contains(">tip<") && svg.contains(">P50<"));
        assert_eq!(svg.matches("<polyline").count(), 2);
        // Two vertex markers on the unnamed pose; the crosses (and their legend key) are lines.
        assert_eq!(svg.matches("<circle").count(), 2);
    }

    /// Like the reach example's arm figure: start poses folded at the lower left, tip paths
    /// sweeping right, reaching points on the right.
    fn arm_like(legend: Legend) -> TrajectoryPlot {
        let mut plot = TrajectoryPlot::new()
            .equal_aspect(true)
            .legend(legend)
            .x_label("x [m]")
            .y_label("y [m]");
        for (i, angle) in [-2.6_f64, -2.9, -3.1].iter().enumerate() {
            let joints: Vec<(f64, f64)> = (0..4)
                .map(|j| {
                    let r = f64::from(j);
                    (r * angle.cos(), r * angle.sin() * 0.5)
                })
                .collect();
            let name = if i == 0 { "start poses" } else { "" };
            plot = plot.line(Polyline::new(name, joints).vertex_markers(3.0));
        }
        for o in 0..3 {
            let path: Vec<(f64, f64)> = (0..=50)
                .map(|t| {
                    let s = f64::from(t) / 50.0;
                    (
                        -2.8 + 5.3 * s,
                        -1.0 + (2.5 + f64::from(o) * 0.5) * (s * 3.0).sin(),
                    )
                })
                .collect();
            plot = plot.line(Polyline::new(format!("option {o}"), path));
        }
        plot.markers(
            Markers::new("P50", [(0.0, 2.5), (0.0, 2.0), (1.0, 2.5)]).shape(MarkerShape::Cross),
        )
        .markers(Markers::new("P100", [(2.5, 1.0), (2.5, -1.0)]).shape(MarkerShape::Cross))
    }

    #[test]
    fn the_automatic_legend_hides_no_pose_path_or_point() {
        let svg = arm_like(Legend::Auto).to_svg();
        assert_well_formed(&svg);
        assert_legend_clear(&svg);
        let fixed = arm_like(Legend::BottomLeft).to_svg();
        assert!(
            std::panic::catch_unwind(|| assert_legend_clear(&fixed)).is_err(),
            "the bottom left corner covers the start poses"
        );
    }

    #[test]
    fn equal_aspect_gives_equal_scales() {
        let plot = TrajectoryPlot::new()
            .size(800.0, 300.0)
            .equal_aspect(true)
            .line(Polyline::new(
                "square",
                [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0), (0.0, 0.0)],
            ));
        let labels = Labels {
            title: "",
            x: "",
            y: "",
        };
        let frame = plot.layout(&labels, 0.0);
        let (sx, sy) = frame.scales();
        assert!((sx - sy).abs() < 1e-9 * sx, "{sx} vs {sy}");
        assert!(
            frame.x.min <= 0.0 && frame.x.max >= 1.0 && frame.y.min <= 0.0 && frame.y.max >= 1.0
        );
        assert_well_formed(&plot.to_svg());
    }

    #[test]
    fn fill_to_baseline_draws_an_area() {
        let density: Vec<(f64, f64)> = (0..50)
            .map(|i| {
                let x = -5.0 + 0.2 * i as f64;
                (x, (-x * x / 2.0).exp())
            })
            .collect();
        let svg = TrajectoryPlot::new()
            .line(Polyline::new("option 1", density).fill_to(0.0, 0.3))
            .to_svg();
        assert_eq!(svg.matches("<polygon").count(), 1);
    }

    #[test]
    fn nan_points_and_empty_plots_do_not_panic() {
        let svg = TrajectoryPlot::new()
            .equal_aspect(true)
            .line(Polyline::new(
                "broken",
                [
                    (0.0, 0.0),
                    (f64::NAN, 1.0),
                    (1.0, 1.0),
                    (2.0, f64::INFINITY),
                ],
            ))
            .markers(Markers::new("m", [(f64::NAN, 0.0)]))
            .to_svg();
        assert_well_formed(&svg);
        assert!(!svg.contains("NaN"));
        for plot in [
            TrajectoryPlot::new(),
            TrajectoryPlot::new().equal_aspect(true),
            TrajectoryPlot::new()
                .markers(Markers::new("one", [(2.0, 2.0)]))
                .equal_aspect(true),
            TrajectoryPlot::new().line(Polyline::new("flat", [(0.0, 1.0), (5.0, 1.0)])),
        ] {
            assert_well_formed(&plot.to_svg());
        }
    }
}
