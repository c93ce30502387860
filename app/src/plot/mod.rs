//! Dependency-free SVG figures for the thesis's plots: learning curves with ±std bands
//! ([`LinePlot`]), grouped bars with error bars ([`BarPlot`], fig. 5.14) and x–y drawings of
//! arm trajectories, poses, reaching points and densities ([`TrajectoryPlot`], figs. 5.1, 5.12).
//!
//! Every plot is a by-value builder; `to_svg` never panics: NaN and infinite values are skipped,
//! empty and constant data get a default or widened range, and all text is XML-escaped.
//!
//! # Why hand-written and not `plotters`
//!
//! Measured against plotters 0.3.7 with only its SVG backend (`default-features = false`,
//! features `svg_backend`, `line_series`, `area_series`, `point_series`, `histogram`), by
//! redrawing fig. 5.4 (linear) and fig. 5.13a (symlog) from the same `curve`s of the
//! 20-trial results (`results/repro-rapier-i9`) and rendering both versions with `rsvg-convert`:
//!
//! - **Code.** The two figures took 139 lines in plotters (blank and comment lines not counted),
//!   31 of them a symlog coordinate (plotters has linear and log axes, no symlog; a custom
//!   `Ranged` mapping the values and giving ticks at 0 and ±threshold × 10ᵏ) and the ±std band a
//!   `Polygon` of the upper edge and the reversed lower edge (its `AreaSeries` fills only down to
//!   a baseline). Here they take `lines` in `figures.rs` (34 lines) plus the share of this
//!   module they use (`line`, `axis`, `frame`, `legend`, `svg`, `color`: 1,193 lines without
//!   tests). Plotters is less code, but it does not draw the same figures:
//! - **Legend placement.** Plotters has nine fixed positions and explicit coordinates, default
//!   middle right, with no placement that avoids the data. In fig. 5.13a its default box covers
//!   339 points of the curves (sampled every 0.5 px) and 4,659 of its 7,560 pixels lie on ±std
//!   bands; in fig. 5.4 the default is clear but upper right covers 807 points. Each figure would
//!   need its corner chosen by hand, again whenever the data change; [`Legend::Auto`] picks the
//!   first clear corner (lower right in fig. 5.13a) and the tests assert that it covers no data.
//! - **NaN.** Plotters maps pixel coordinates to integers, and a NaN mean became a vertical
//!   spike to the bottom of the plot area; here a NaN splits the curve into a gap.
//! - **Axes.** Plotters' axis ends at the data's extent, not at a tick, and labels an `f64`
//!   iteration axis `10.0`, `20.0`; both need code of their own (here `axis`).
//! - **Size.** Fig. 5.4 is 22,706 bytes from plotters (default mesh with minor grid lines)
//!   against 12,213 here; fig. 5.13a 24,230 against 17,206.
//! - **Not reasons against it.** It adds 3 crates (`plotters`, `plotters-backend`,
//!   `plotters-svg`; `num-traits` is already a dependency) and 8.5 s to a release build on
//!   this 2-core machine. Its output was byte-identical over two runs, its text is XML-escaped,
//!   and without its `ttf` feature text is laid out by a fixed estimate (0.7 em per byte of
//!   UTF-8, so non-ASCII labels get wider boxes) that reads no font; fonts matter only when the
//!   SVG is rendered, as here (see `png`).
//! - **Bars and markers** (not redrawn): plotters has an `ErrorBar` element (feature
//!   `errorbar`) and circle, cross and triangle markers, but no grouped bars; fig. 5.14 would
//!   place each `Rectangle` itself.
//!
//! A replacement would keep the legend placement and the NaN splitting of this module on top of
//! plotters' pixel mapping, add the symlog coordinate and the tick rounding, and rewrite the
//! test helpers below for plotters' markup.

mod axis;
mod bar;
mod color;
mod frame;
mod legend;
mod line;
#[cfg(feature = "png")]
mod png;
mod svg;
mod trajectory;

use std::path::Path;

pub use axis::Scale;
pub use bar::{BarPlot, BarSeries};
pub use color::{Color, TAB10};
pub use frame::Legend;
pub use line::{LinePlot, LineSeries};
#[cfg(feature = "png")]
pub use png::{png_fonts_available, svg_to_png, svg_to_png_scaled, DEFAULT_PNG_SCALE};
pub use svg::escape_xml;
pub use trajectory::{MarkerShape, Markers, Polyline, TrajectoryPlot};

use versatile::{Error, Result};

/// Writes `contents` to `path`, naming the path in the error.
fn write_file(path: &Path, contents: &str) -> Result<()> {
    std::fs::write(path, contents).map_err(|source| Error::io(path, source))
}

#[cfg(test)]
pub(super) mod tests {
    /// Checks that `svg` is one `<svg>` element whose tags are balanced and properly nested,
    /// whose attribute values are quoted, and whose text has no raw `<` or `&` other than
    /// entities: enough to catch broken markup without an XML parser dependency.
    pub fn assert_well_formed(svg: &str) {
        assert!(svg.starts_with("<svg "), "must start with <svg");
        assert!(svg.trim_end().ends_with("</svg>"), "must end with </svg>");
        let mut stack: Vec<&str> = Vec::new();
        let mut rest = svg;
        while let Some(open) = rest.find('<') {
            check_text(&rest[..open]);
            let close = rest[open..].find('>').expect("unterminated tag") + open;
            let tag = &rest[open + 1..close];
            assert!(!tag.contains('<'), "`<` inside tag {tag}");
            assert_eq!(
                tag.matches('"').count() % 2,
                0,
                "unbalanced quotes in {tag}"
            );
            if let Some(name) = tag.strip_prefix('/') {
                assert_eq!(stack.pop(), Some(name), "mismatched </{name}>");
            } else if !tag.ends_with('/') {
                let name = tag.split_whitespace().next().expect("empty tag");
                stack.push(name);
            }
            rest = &rest[close + 1..];
        }
        check_text(rest);
        assert!(stack.is_empty(), "unclosed elements {stack:?}");
        assert!(
            !svg.contains("NaN") && !svg.contains("inf\""),
            "non-finite number in SVG"
        );
    }

    fn attribute(tag: &str, name: &str) -> Option<f64> {
        let start = tag.find(&format!(" {name}=\""))? + name.len() + 3;
        let end = start + tag[start..].find('"')?;
        tag[start..end].parse().ok()
    }

    /// The legend box of a plot's SVG (its white, 85 % opaque background), as x, y, w, h.
    pub fn legend_box(svg: &str) -> Option<(f64, f64, f64, f64)> {
        let tag = svg
            .lines()
            .find(|l| l.starts_with("<rect") && l.contains(r#"fill-opacity="0.85""#))?;
        Some((
            attribute(tag, "x")?,
            attribute(tag, "y")?,
            attribute(tag, "width")?,
            attribute(tag, "height")?,
        ))
    }

    /// Every polyline vertex, every point 0.5 px apart along its segments, and every circle
    /// centre drawn before the legend: the plotted data, in pixels.
    pub fn plotted_points(svg: &str) -> Vec<(f64, f64)> {
        let mut points = Vec::new();
        for line in svg
            .lines()
            .take_while(|l| !l.contains(r#"fill-opacity="0.85""#))
        {
            if let Some(rest) = line.strip_prefix(r#"<polyline points=""#) {
                let list = &rest[..rest.find('"').unwrap_or(0)];
                let vertices: Vec<(f64, f64)> = list
                    .split(' ')
                    .filter_map(|p| {
                        let (x, y) = p.split_once(',')?;
                        Some((x.parse().ok()?, y.parse().ok()?))
                    })
                    .collect();
                for pair in vertices.windows(2) {
                    let ((x0, y0), (x1, y1)) = (pair[0], pair[1]);
                    let steps = (2.0 * (x1 - x0).hypot(y1 - y0)).ceil().max(1.0) as usize;
                    for i in 0..=steps {
                        let t = i as f64 / steps as f64;
                        points.push((x0 + t * (x1 - x0), y0 + t * (y1 - y0)));
                    }
                }
            } else if line.starts_with("<circle") {
                if let (Some(x), Some(y)) = (attribute(line, "cx"), attribute(line, "cy")) {
                    points.push((x, y));
                }
            }
        }
        points
    }

    /// Asserts that the SVG has a legend and that it covers no plotted point.
    pub fn assert_legend_clear(svg: &str) {
        let (x, y, w, h) = legend_box(svg).expect("a legend");
        let covered: Vec<_> = plotted_points(svg)
            .into_iter()
            .filter(|(px, py)| (x..=x + w).contains(px) && (y..=y + h).contains(py))
            .collect();
        assert!(
            covered.is_empty(),
            "the legend ({x}, {y}, {w} × {h}) covers {} plotted points, e.g. {:?}",
            covered.len(),
            &covered[..covered.len().min(3)]
        );
    }

    fn check_text(text: &str) {
        for (i, _) in text.match_indices('&') {
            let entity = &text[i..];
            let known = ["&amp;", "&lt;", "&gt;", "&quot;", "&apos;"];
            assert!(
                known.iter().any(|e| entity.starts_with(e)),
                "raw & in text {text}"
            );
        }
        assert!(!text.contains('>'), "raw > in text {text}");
    }

    #[test]
    fn checker_rejects_broken_markup() {
        for bad in [
            "<svg a=\"1\"><g></svg>",
            "<svg><text>a & b</text></svg>",
            "<svg><a></b></svg>",
        ] {
            assert!(
                std::panic::catch_unwind(|| assert_well_formed(bad)).is_err(),
                "{bad}"
            );
        }
        assert_well_formed("<svg x=\"1\"><g><rect/></g><text>a &amp; b</text></svg>");
    }
}
