//! A minimal SVG writer: the handful of elements the plots use, with escaped text and
//! coordinates rounded to 0.01 px so that files stay small and diff-able.

use std::fmt::Write;

use super::color::Color;

/// Escapes the five XML special characters so that any label is valid inside text and
/// attribute values.
#[must_use]
pub fn escape_xml(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            // Control characters other than tab/newline are not allowed in XML 1.0 at all.
            c if c.is_control() && c != '\t' && c != '\n' => {}
            c => out.push(c),
        }
    }
    out
}

/// Horizontal anchoring of a text element.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Anchor {
    Start,
    Middle,
    End,
}

impl Anchor {
    fn as_str(self) -> &'static str {
        match self {
            Anchor::Start => "start",
            Anchor::Middle => "middle",
            Anchor::End => "end",
        }
    }
}

/// Stroke of a line-like element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Stroke {
    pub color: Color,
    pub width: f64,
    pub opacity: f64,
    pub dashed: bool,
}

impl Stroke {
    pub fn solid(color: Color, width: f64) -> Self {
        Self {
            color,
            width,
            opacity: 1.0,
            dashed: false,
        }
    }

    fn attributes(&self) -> String {
        let mut a = format!(
            r#"stroke="{}" stroke-width="{}""#,
            self.color.hex(),
            num(self.width)
        );
        if self.opacity < 1.0 {
            let _ = write!(a, r#" stroke-opacity="{}""#, num(self.opacity));
        }
        if self.dashed {
            a.push_str(r#" stroke-dasharray="6 4""#);
        }
        a
    }
}

/// An SVG document under construction.
pub(super) struct Svg {
    out: String,
}

/// A coordinate or length as SVG text: two decimals, no "-0", and non-finite values as 0 (the
/// plots filter those out before drawing; this is the last line of defence for valid XML).
pub(super) fn num(value: f64) -> String {
    if !value.is_finite() {
        return "0".into();
    }
    let rounded = (value * 100.0).round() / 100.0;
    if rounded == 0.0 {
        return "0".into();
    }
    let text = format!("{rounded:.2}");
    text.trim_end_matches('0').trim_end_matches('.').to_string()
}

impl Svg {
    /// A `width × height` document on a white background.
    pub fn new(width: f64, height: f64) -> Self {
        let mut out = String::with_capacity(16 * 1024);
        let _ = write!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" viewBox="0 0 {w} {h}" font-family="DejaVu Sans, Helvetica, Arial, sans-serif" font-size="12">"#,
            w = num(width),
            h = num(height)
        );
        out.push('\n');
        let mut svg = Self { out };
        svg.rect(0.0, 0.0, width, height, Color::rgb(255, 255, 255), 1.0);
        svg
    }

    /// The finished document.
    pub fn finish(mut self) -> String {
        self.out.push_str("</svg>\n");
        self.out
    }

    /// Opens a group clipped to the rectangle (the plot area), defining the clip path once.
    pub fn begin_clip(&mut self, id: &str, x: f64, y: f64, width: f64, height: f64) {
        let _ = writeln!(
            self.out,
            r#"<clipPath id="{id}"><rect x="{}" y="{}" width="{}" height="{}"/></clipPath><g clip-path="url(#{id})">"#,
            num(x),
            num(y),
            num(width),
            num(height)
        );
    }

    /// Closes a group opened by [`Svg::begin_clip`].
    pub fn end_group(&mut self) {
        self.out.push_str("</g>\n");
    }

    pub fn rect(&mut self, x: f64, y: f64, width: f64, height: f64, fill: Color, opacity: f64) {
        let _ = writeln!(
            self.out,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="{}"{}/>"#,
            num(x),
            num(y),
            num(width.max(0.0)),
            num(height.max(0.0)),
            fill.hex(),
            opacity_attribute("fill-opacity", opacity)
        );
    }

    pub fn outlined_rect(&mut self, x: f64, y: f64, width: f64, height: f64, stroke: Stroke) {
        let _ = writeln!(
            self.out,
            r#"<rect x="{}" y="{}" width="{}" height="{}" fill="none" {}/>"#,
            num(x),
            num(y),
            num(width.max(0.0)),
            num(height.max(0.0)),
            stroke.attributes()
        );
    }

    pub fn line(&mut self, (x1, y1): (f64, f64), (x2, y2): (f64, f64), stroke: Stroke) {
        let _ = writeln!(
            self.out,
            r#"<line x1="{}" y1="{}" x2="{}" y2="{}" {}/>"#,
            num(x1),
            num(y1),
            num(x2),
            num(y2),
            stroke.attributes()
        );
    }

    pub fn polyline(&mut self, points: &[(f64, f64)], stroke: Stroke) {
        let _ = writeln!(
            self.out,
            r#"<polyline points="{}" fill="none" {} stroke-linejoin="round" stroke-linecap="round"/>"#,
            point_list(points),
            stroke.attributes()
        );
    }

    pub fn polygon(&mut self, points: &[(f64, f64)], fill: Color, opacity: f64) {
        let _ = writeln!(
            self.out,
            r#"<polygon points="{}" fill="{}"{} stroke="none"/>"#,
            point_list(points),
            fill.hex(),
            opacity_attribute("fill-opacity", opacity)
        );
    }

    pub fn circle(
        &mut self,
        (x, y): (f64, f64),
        radius: f64,
        fill: Color,
        outline: Option<Stroke>,
    ) {
        let stroke = outline.map_or_else(|| r#"stroke="none""#.to_string(), |s| s.attributes());
        let _ = writeln!(
            self.out,
            r#"<circle cx="{}" cy="{}" r="{}" fill="{}" {stroke}/>"#,
            num(x),
            num(y),
            num(radius),
            fill.hex()
        );
    }

    /// Text at (x, y) (the baseline), optionally rotated by `rotation` degrees about that point.
    pub fn text(
        &mut self,
        (x, y): (f64, f64),
        text: &str,
        size: f64,
        anchor: Anchor,
        rotation: f64,
    ) {
        let transform = if rotation == 0.0 {
            String::new()
        } else {
            format!(
                r#" transform="rotate({} {} {})""#,
                num(rotation),
                num(x),
                num(y)
            )
        };
        let _ = writeln!(
            self.out,
            r#"<text x="{}" y="{}" font-size="{}" text-anchor="{}"{transform}>{}</text>"#,
            num(x),
            num(y),
            num(size),
            anchor.as_str(),
            escape_xml(text)
        );
    }
}

fn opacity_attribute(name: &str, opacity: f64) -> String {
    if opacity < 1.0 {
        format!(r#" {name}="{}""#, num(opacity.max(0.0)))
    } else {
        String::new()
    }
}

fn point_list(points: &[(f64, f64)]) -> String {
    let mut list = String::with_capacity(points.len() * 14);
    for (i, (x, y)) in points.iter().enumerate() {
        if i > 0 {
            list.push(' ');
        }
        let _ = write!(list, "{},{}", num(*x), num(*y));
    }
    list
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_markup_and_drops_control_characters() {
        assert_eq!(
            escape_xml(r#"a<b & "c" 'd'>"#),
            "a&lt;b &amp; &quot;c&quot; &apos;d&apos;&gt;"
        );
        assert_eq!(escape_xml("x\u{1}y"), "xy");
        assert_eq!(escape_xml("σ ± 1"), "σ ± 1");
    }

    #[test]
    fn numbers_are_short_and_finite() {
        assert_eq!(num(1.0), "1");
        assert_eq!(num(1.256), "1.26");
        assert_eq!(num(-0.001), "0");
        assert_eq!(num(f64::NAN), "0");
        assert_eq!(num(12.5), "12.5");
    }
}
