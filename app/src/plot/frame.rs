//! The part every plot shares: the plot area inside the margins, data-to-pixel mapping, grid,
//! axes with tick labels, title, axis labels and the legend box.

use super::axis::Axis;
use super::color::Color;
use super::svg::{Anchor, Stroke, Svg};

/// Font size of tick labels and legend entries, in px.
pub(super) const SMALL_FONT: f64 = 11.0;
/// Font size of the axis labels.
const LABEL_FONT: f64 = 13.0;
/// Font size of the title.
const TITLE_FONT: f64 = 15.0;
/// Rough width of one character per px of font size; there is no font metrics without a font
/// library, and this over-estimates slightly for typical sans-serif labels.
const CHAR_WIDTH: f64 = 0.6;
const TICK_LENGTH: f64 = 5.0;
const GRID_COLOR: Color = Color::rgb(225, 225, 225);
const AXIS_COLOR: Color = Color::rgb(60, 60, 60);

/// Where a plot draws its legend (inside the plot area), or [`Legend::Hidden`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Legend {
    /// The first corner of the plot area (top right, top left, bottom right, bottom left) where
    /// the box hides no line, marker or bar, preferring the one that covers the least of the
    /// ±std bands; a column right of the plot area when every corner would hide data (the
    /// default).
    #[default]
    Auto,
    /// Upper right corner.
    TopRight,
    /// Upper left corner.
    TopLeft,
    /// Lower right corner.
    BottomRight,
    /// Lower left corner.
    BottomLeft,
    /// No legend.
    Hidden,
}

/// How a legend entry's key is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum LegendKey {
    Line { dashed: bool },
    Marker,
    Cross,
    Swatch,
}

/// One legend row.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct LegendEntry {
    pub name: String,
    pub color: Color,
    pub key: LegendKey,
}

/// Tick labels of the horizontal axis.
pub(super) enum XTicks<'a> {
    /// From the x axis.
    Numeric,
    /// Category names at pixel positions (bar plots).
    Categories(&'a [(f64, String)]),
}

/// Texts around the plot area.
pub(super) struct Labels<'a> {
    pub title: &'a str,
    pub x: &'a str,
    pub y: &'a str,
}

/// Text width estimate in px.
pub(super) fn text_width(text: &str, font_size: f64) -> f64 {
    text.chars().count() as f64 * font_size * CHAR_WIDTH
}

/// Plot area geometry and the two axes.
pub(super) struct Frame {
    pub width: f64,
    pub left: f64,
    pub top: f64,
    pub plot_width: f64,
    pub plot_height: f64,
    pub x: Axis,
    pub y: Axis,
}

impl Frame {
    /// Lays out a `width × height` figure with room for the labels that are non-empty.
    pub fn new(width: f64, height: f64, labels: &Labels<'_>, x: Axis, y: Axis) -> Self {
        let widest_tick = y
            .ticks
            .iter()
            .map(|&t| text_width(&y.label(t), SMALL_FONT))
            .fold(0.0, f64::max);
        let left = 12.0 + widest_tick + TICK_LENGTH + if labels.y.is_empty() { 0.0 } else { 22.0 };
        let top = if labels.title.is_empty() { 14.0 } else { 36.0 };
        let bottom = 12.0 + SMALL_FONT + TICK_LENGTH + if labels.x.is_empty() { 0.0 } else { 22.0 };
        let right = 18.0;
        Self {
            width,
            left,
            top,
            plot_width: (width - left - right).max(10.0),
            plot_height: (height - top - bottom).max(10.0),
            x,
            y,
        }
    }

    /// A frame of `width + column` × `height` px whose plot area leaves `column` px free on its
    /// right (for a legend column; 0 = no column).
    pub fn with_column(
        width: f64,
        height: f64,
        column: f64,
        labels: &Labels<'_>,
        x: Axis,
        y: Axis,
    ) -> Self {
        let mut frame = Self::new(width + column, height, labels, x, y);
        frame.plot_width = (frame.plot_width - column).max(10.0);
        frame
    }

    /// Pixel x of data x.
    pub fn px(&self, x: f64) -> f64 {
        self.left + self.x.fraction(x) * self.plot_width
    }

    /// Pixel y of data y (SVG y grows downwards).
    pub fn py(&self, y: f64) -> f64 {
        self.top + (1.0 - self.y.fraction(y)) * self.plot_height
    }

    /// Pixel position of a data point.
    pub fn point(&self, x: f64, y: f64) -> (f64, f64) {
        (self.px(x), self.py(y))
    }

    /// Pixels per data unit along x and y.
    pub fn scales(&self) -> (f64, f64) {
        (
            self.plot_width / (self.x.max - self.x.min),
            self.plot_height / (self.y.max - self.y.min),
        )
    }

    /// Shrinks the plot area along one direction (keeping it centred) so that one data unit is
    /// the same number of pixels along both axes.
    pub fn equalise_scales(&mut self) {
        let (sx, sy) = self.scales();
        if !(sx.is_finite() && sy.is_finite() && sx > 0.0 && sy > 0.0) {
            return;
        }
        if sx > sy {
            let new_width = self.plot_width * sy / sx;
            self.left += 0.5 * (self.plot_width - new_width);
            self.plot_width = new_width;
        } else {
            let new_height = self.plot_height * sx / sy;
            self.top += 0.5 * (self.plot_height - new_height);
            self.plot_height = new_height;
        }
    }

    /// Grid lines, the axes box, ticks with labels, title and axis labels.
    pub fn draw_axes(&self, svg: &mut Svg, labels: &Labels<'_>, x_ticks: XTicks<'_>) {
        let (left, top) = (self.left, self.top);
        let (right, bottom) = (left + self.plot_width, top + self.plot_height);
        let grid = Stroke::solid(GRID_COLOR, 1.0);
        let tick = Stroke::solid(AXIS_COLOR, 1.0);
        for &t in &self.y.ticks {
            let y = self.py(t);
            svg.line((left, y), (right, y), grid);
            svg.line((left - TICK_LENGTH, y), (left, y), tick);
            let label = self.y.label(t);
            svg.text(
                (left - TICK_LENGTH - 3.0, y + 4.0),
                &label,
                SMALL_FONT,
                Anchor::End,
                0.0,
            );
        }
        let label_y = bottom + TICK_LENGTH + SMALL_FONT + 2.0;
        match x_ticks {
            XTicks::Numeric => {
                for &t in &self.x.ticks {
                    let x = self.px(t);
                    svg.line((x, top), (x, bottom), grid);
                    svg.line((x, bottom), (x, bottom + TICK_LENGTH), tick);
                    svg.text(
                        (x, label_y),
                        &self.x.label(t),
                        SMALL_FONT,
                        Anchor::Middle,
                        0.0,
                    );
                }
            }
            XTicks::Categories(categories) => {
                for (x, name) in categories {
                    svg.line((*x, bottom), (*x, bottom + TICK_LENGTH), tick);
                    svg.text((*x, label_y), name, SMALL_FONT, Anchor::Middle, 0.0);
                }
            }
        }
        svg.outlined_rect(left, top, self.plot_width, self.plot_height, tick);
        if !labels.title.is_empty() {
            svg.text(
                (self.width / 2.0, 24.0),
                labels.title,
                TITLE_FONT,
                Anchor::Middle,
                0.0,
            );
        }
        if !labels.x.is_empty() {
            let x = left + self.plot_width / 2.0;
            svg.text(
                (x, label_y + LABEL_FONT + 8.0),
                labels.x,
                LABEL_FONT,
                Anchor::Middle,
                0.0,
            );
        }
        if !labels.y.is_empty() {
            let (x, y) = (14.0, top + self.plot_height / 2.0);
            svg.text((x, y), labels.y, LABEL_FONT, Anchor::Middle, -90.0);
        }
    }

    /// Opens a group that clips its content to the plot area.
    pub fn begin_plot_area(&self, svg: &mut Svg) {
        svg.begin_clip(
            "plot-area",
            self.left,
            self.top,
            self.plot_width,
            self.plot_height,
        );
    }
}
