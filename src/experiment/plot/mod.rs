//! Dependency-free SVG figures for the thesis's plots: learning curves with ±std bands
//! ([`LinePlot`]), grouped bars with error bars ([`BarPlot`], fig. 5.14) and x–y drawings of
//! arm trajectories, poses, reaching points and densities ([`TrajectoryPlot`], figs. 5.1, 5.12).
//!
//! Every plot is a by-value builder; `to_svg` never panics: NaN and infinite values are skipped,
//! empty and constant data get a default or widened range, and all text is XML-escaped.

mod axis;
mod bar;
mod color;
mod frame;
mod line;
#[cfg(feature = "png")]
mod png;
mod svg;
mod trajectory;

use std::path::Path;

pub use bar::{BarPlot, BarSeries};
pub use color::{Color, TAB10};
pub use frame::Legend;
pub use line::{LinePlot, LineSeries};
#[cfg(feature = "png")]
pub use png::{png_fonts_available, svg_to_png, svg_to_png_scaled, DEFAULT_PNG_SCALE};
pub use svg::escape_xml;
pub use trajectory::{MarkerShape, Markers, Polyline, TrajectoryPlot};

use crate::{Error, Result};

/// Writes `contents` to `path`, naming the path in the error.
fn write_file(path: &Path, contents: &str) -> Result<()> {
    std::fs::write(path, contents).map_err(|source| Error::PlotWrite {
        path: path.to_path_buf(),
        source,
    })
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
