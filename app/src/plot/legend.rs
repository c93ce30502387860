//! The legend box: its size, where it goes, and drawing it.
//!
//! [`Legend::Auto`] places the box in the first corner of the plot area where it covers no
//! plotted line, marker or bar (and, among those, the least of the ±std bands and filled
//! areas); when every corner would hide data it goes into a column right of the plot area.

use super::color::Color;
use super::frame::{text_width, Frame, Legend, LegendEntry, LegendKey, SMALL_FONT};
use super::svg::{Stroke, Svg};

const ROW: f64 = SMALL_FONT + 6.0;
const KEY_WIDTH: f64 = 22.0;
/// Distance of the box from the plot area's edges.
const MARGIN: f64 = 8.0;
/// Corners in the order [`Legend::Auto`] tries them.
const CORNERS: [Legend; 4] = [
    Legend::TopRight,
    Legend::TopLeft,
    Legend::BottomRight,
    Legend::BottomLeft,
];

/// An axis-aligned rectangle in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Rect {
    pub x: f64,
    pub y: f64,
    pub width: f64,
    pub height: f64,
}

impl Rect {
    fn right(&self) -> f64 {
        self.x + self.width
    }

    fn bottom(&self) -> f64 {
        self.y + self.height
    }

    fn grown(&self, by: f64) -> Self {
        Self {
            x: self.x - by,
            y: self.y - by,
            width: self.width + 2.0 * by,
            height: self.height + 2.0 * by,
        }
    }

    fn contains(&self, (x, y): (f64, f64)) -> bool {
        (self.x..=self.right()).contains(&x) && (self.y..=self.bottom()).contains(&y)
    }

    pub fn intersects(&self, other: &Self) -> bool {
        self.x <= other.right()
            && other.x <= self.right()
            && self.y <= other.bottom()
            && other.y <= self.bottom()
    }

    /// Whether the segment a–b passes through the rectangle (Liang–Barsky clipping).
    pub fn meets_segment(&self, a: (f64, f64), b: (f64, f64)) -> bool {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
        for (p, q) in [
            (-dx, a.0 - self.x),
            (dx, self.right() - a.0),
            (-dy, a.1 - self.y),
            (dy, self.bottom() - a.1),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return false;
                }
            } else {
                let t = q / p;
                if p < 0.0 {
                    t0 = t0.max(t);
                } else {
                    t1 = t1.min(t);
                }
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

/// A pixel position.
type Point = (f64, f64);

/// What a plot draws inside its plot area, in pixels: what a legend must not cover (`lines`,
/// `dots`, `boxes`) and what it should rather not cover (`areas`: outlines of bands and fills).
#[derive(Debug, Clone, Default)]
pub(super) struct Ink {
    /// Segments with their width.
    lines: Vec<(Point, Point, f64)>,
    /// Centres with their radius.
    dots: Vec<(Point, f64)>,
    boxes: Vec<Rect>,
    areas: Vec<(Point, Point)>,
}

impl Ink {
    /// A polyline of `width` px.
    pub fn polyline(&mut self, points: &[(f64, f64)], width: f64) {
        if let [single] = points {
            self.dot(*single, width);
        }
        for pair in points.windows(2) {
            self.lines.push((pair[0], pair[1], width));
        }
    }

    /// A marker of `radius` px.
    pub fn dot(&mut self, centre: (f64, f64), radius: f64) {
        self.dots.push((centre, radius));
    }

    /// A filled rectangle (a bar).
    pub fn rect(&mut self, rect: Rect) {
        self.boxes.push(rect);
    }

    /// The outline of a translucent area (a ±std band, a filled density).
    pub fn area(&mut self, outline: &[(f64, f64)]) {
        for pair in outline.windows(2) {
            self.areas.push((pair[0], pair[1]));
        }
        if let (Some(first), Some(last)) = (outline.first(), outline.last()) {
            self.areas.push((*last, *first));
        }
    }

    /// How many lines, markers and bars `rect` covers.
    pub fn hits(&self, rect: &Rect) -> usize {
        let lines = self
            .lines
            .iter()
            .filter(|(a, b, w)| rect.grown(0.5 * w).meets_segment(*a, *b))
            .count();
        let dots = self
            .dots
            .iter()
            .filter(|(c, r)| rect.grown(*r).contains(*c))
            .count();
        lines + dots + self.boxes.iter().filter(|b| rect.intersects(b)).count()
    }

    /// How many pieces of band and fill outlines `rect` covers.
    fn area_hits(&self, rect: &Rect) -> usize {
        self.areas
            .iter()
            .filter(|(a, b)| rect.meets_segment(*a, *b))
            .count()
    }
}

/// Width and height of the legend box for `entries`.
pub(super) fn size(entries: &[LegendEntry]) -> (f64, f64) {
    let text = entries
        .iter()
        .map(|e| text_width(&e.name, SMALL_FONT))
        .fold(0.0, f64::max);
    (KEY_WIDTH + text + 18.0, ROW * entries.len() as f64 + 8.0)
}

/// The box of `size` in one corner of `frame`'s plot area.
pub(super) fn corner(frame: &Frame, (width, height): (f64, f64), corner: Legend) -> Rect {
    let x = match corner {
        Legend::TopLeft | Legend::BottomLeft => frame.left + MARGIN,
        _ => frame.left + frame.plot_width - MARGIN - width,
    };
    let y = match corner {
        Legend::BottomLeft | Legend::BottomRight => frame.top + frame.plot_height - MARGIN - height,
        _ => frame.top + MARGIN,
    };
    Rect {
        x,
        y,
        width,
        height,
    }
}

/// Width a legend column right of the plot area takes.
pub(super) fn column_width(size: (f64, f64)) -> f64 {
    size.0 + 2.0 * MARGIN
}

/// Where the legend goes: the first free corner for [`Legend::Auto`] (`None` when every corner
/// would hide data: the caller then lays out a legend column), the corner asked for otherwise.
pub(super) fn place(
    frame: &Frame,
    entries: &[LegendEntry],
    position: Legend,
    ink: &Ink,
) -> Option<Rect> {
    let size = size(entries);
    if position != Legend::Auto {
        return Some(corner(frame, size, position));
    }
    CORNERS
        .iter()
        .map(|c| corner(frame, size, *c))
        .filter(|rect| rect.height <= frame.plot_height && rect.width <= frame.plot_width)
        .filter(|rect| ink.hits(rect) == 0)
        .enumerate()
        // Fewest band edges covered; ties keep the corners' order.
        .min_by_key(|(i, rect)| (ink.area_hits(rect), *i))
        .map(|(_, rect)| rect)
}

/// The box right of `frame`'s plot area (in the column the layout reserved for it).
pub(super) fn beside(frame: &Frame, entries: &[LegendEntry]) -> Rect {
    let (width, height) = size(entries);
    Rect {
        x: frame.left + frame.plot_width + MARGIN,
        y: frame.top,
        width,
        height,
    }
}

/// Draws the box and its entries.
pub(super) fn draw(svg: &mut Svg, entries: &[LegendEntry], rect: Rect) {
    let Rect {
        x,
        y,
        width,
        height,
    } = rect;
    svg.rect(x, y, width, height, Color::rgb(255, 255, 255), 0.85);
    svg.outlined_rect(
        x,
        y,
        width,
        height,
        Stroke::solid(Color::rgb(190, 190, 190), 1.0),
    );
    for (i, entry) in entries.iter().enumerate() {
        let centre_y = y + 4.0 + ROW * (i as f64 + 0.5);
        let key_x = x + 6.0;
        match entry.key {
            LegendKey::Line { dashed } => {
                let stroke = Stroke {
                    dashed,
                    ..Stroke::solid(entry.color, 2.0)
                };
                svg.line(
                    (key_x, centre_y),
                    (key_x + KEY_WIDTH - 4.0, centre_y),
                    stroke,
                );
            }
            LegendKey::Marker => svg.circle(
                (key_x + KEY_WIDTH / 2.0 - 2.0, centre_y),
                4.0,
                entry.color,
                None,
            ),
            LegendKey::Cross => {
                let (cx, r) = (key_x + KEY_WIDTH / 2.0 - 2.0, 4.0);
                let stroke = Stroke::solid(entry.color, 2.5);
                svg.line((cx - r, centre_y - r), (cx + r, centre_y + r), stroke);
                svg.line((cx - r, centre_y + r), (cx + r, centre_y - r), stroke);
            }
            LegendKey::Swatch => svg.rect(
                key_x,
                centre_y - 5.0,
                KEY_WIDTH - 4.0,
                10.0,
                entry.color,
                1.0,
            ),
        }
        let text_at = (key_x + KEY_WIDTH + 2.0, centre_y + 4.0);
        svg.text(
            text_at,
            &entry.name,
            SMALL_FONT,
            super::svg::Anchor::Start,
            0.0,
        );
    }
}

/// A plot's layout with its legend.
pub(super) struct Layout {
    /// The frame to draw with.
    pub frame: Frame,
    /// The legend's box (`None`: no legend).
    pub legend: Option<Rect>,
    /// The document's width: the plot's, plus a legend column when no corner was free.
    pub width: f64,
}

/// Lays a plot of `width` px out with its legend: `layout(extra)` builds the frame of a
/// document `extra` px wider whose plot area keeps its size (the extra px are a column right
/// of it), `ink(frame)` says what the plot draws. A legend that fits in no corner gets that
/// column, so that it neither hides data nor squeezes the plot.
pub(super) fn lay_out<L, I>(
    entries: &[LegendEntry],
    position: Legend,
    width: f64,
    layout: L,
    ink: I,
) -> Layout
where
    L: Fn(f64) -> Frame,
    I: Fn(&Frame) -> Ink,
{
    let frame = layout(0.0);
    if entries.is_empty() || position == Legend::Hidden {
        return Layout {
            frame,
            legend: None,
            width,
        };
    }
    if let Some(rect) = place(&frame, entries, position, &ink(&frame)) {
        return Layout {
            frame,
            legend: Some(rect),
            width,
        };
    }
    let extra = column_width(size(entries));
    let frame = layout(extra);
    let rect = beside(&frame, entries);
    Layout {
        frame,
        legend: Some(rect),
        width: width + extra,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_meet_a_rectangle_only_when_they_pass_through_it() {
        let r = Rect {
            x: 10.0,
            y: 10.0,
            width: 10.0,
            height: 10.0,
        };
        assert!(r.meets_segment((0.0, 15.0), (30.0, 15.0)), "crosses");
        assert!(r.meets_segment((12.0, 12.0), (13.0, 13.0)), "inside");
        assert!(!r.meets_segment((0.0, 0.0), (30.0, 5.0)), "above");
        assert!(!r.meets_segment((0.0, 0.0), (9.0, 30.0)), "left, diagonal");
        assert!(
            r.meets_segment((0.0, 0.0), (30.0, 30.0)),
            "diagonal through"
        );
        assert!(
            !r.meets_segment((0.0, 25.0), (25.0, 50.0)),
            "below the corner"
        );
        assert!(
            r.meets_segment((15.0, 0.0), (15.0, 10.0)),
            "touches the edge"
        );
    }
}
