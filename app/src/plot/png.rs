//! PNG output through `resvg` (pure Rust: usvg parses, tiny-skia rasterises), behind the `png`
//! cargo feature so that the default build stays free of it.
//!
//! Text needs a font: the system's fonts are loaded once (fontdb scans the usual font
//! directories). The SVGs ask for "DejaVu Sans, Helvetica, Arial, sans-serif". On a machine with
//! no fonts at all the figure still renders, but without any text (resvg skips glyphs it
//! cannot find); install e.g. Debian's `fonts-dejavu-core` to get labels.

use std::path::Path;
use std::sync::{Arc, OnceLock};

use resvg::{tiny_skia, usvg};

use versatile::{Error, Result};

/// Pixel density of [`svg_to_png`] relative to the SVG's px: 2 keeps lines and text sharp on
/// high-density screens and in print.
pub const DEFAULT_PNG_SCALE: f32 = 2.0;

/// The system fonts, loaded on first use (scanning font directories takes tens of ms).
fn system_fonts() -> Arc<usvg::fontdb::Database> {
    static FONTS: OnceLock<Arc<usvg::fontdb::Database>> = OnceLock::new();
    FONTS
        .get_or_init(|| {
            let mut db = usvg::fontdb::Database::new();
            db.load_system_fonts();
            // Generic "sans-serif" defaults to Arial in fontdb; prefer what Linux usually has.
            if db
                .faces()
                .any(|f| f.families.iter().any(|(name, _)| name == "DejaVu Sans"))
            {
                db.set_sans_serif_family("DejaVu Sans");
            }
            Arc::new(db)
        })
        .clone()
}

/// Whether any font was found for text (without one, PNGs have no labels).
#[must_use]
pub fn png_fonts_available() -> bool {
    !system_fonts().is_empty()
}

/// Renders an SVG document (e.g. [`super::LinePlot::to_svg`]) to a PNG file at
/// [`DEFAULT_PNG_SCALE`] pixels per SVG px.
pub fn svg_to_png(svg: &str, path: impl AsRef<Path>) -> Result<()> {
    svg_to_png_scaled(svg, path, DEFAULT_PNG_SCALE)
}

/// [`svg_to_png`] with `scale` pixels per SVG px (must be positive and finite).
pub fn svg_to_png_scaled(svg: &str, path: impl AsRef<Path>, scale: f32) -> Result<()> {
    let path = path.as_ref();
    let fail = |reason: String| Error::PlotRender {
        path: path.to_path_buf(),
        reason,
    };
    if !(scale.is_finite() && scale > 0.0) {
        return Err(fail(format!(
            "scale must be positive and finite, got {scale}"
        )));
    }
    let options = usvg::Options {
        fontdb: system_fonts(),
        ..usvg::Options::default()
    };
    let tree =
        usvg::Tree::from_str(svg, &options).map_err(|e| fail(format!("invalid SVG: {e}")))?;
    let size = tree.size();
    let (width, height) = (
        (size.width() * scale).ceil(),
        (size.height() * scale).ceil(),
    );
    let mut pixmap = (width >= 1.0 && height >= 1.0)
        .then(|| tiny_skia::Pixmap::new(width as u32, height as u32))
        .flatten()
        .ok_or_else(|| fail(format!("cannot allocate a {width} × {height} image")))?;
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    let png = pixmap
        .encode_png()
        .map_err(|e| fail(format!("PNG encoding failed: {e}")))?;
    std::fs::write(path, png).map_err(|source| Error::io(path, source))
}

#[cfg(test)]
mod tests {
    use super::super::{LinePlot, LineSeries};
    use super::*;

    #[test]
    fn renders_a_plot_to_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("plot.png");
        let svg = LinePlot::new()
            .title("t")
            .series(LineSeries::indexed("a", vec![1.0, 3.0, 2.0]).std(vec![0.5; 3]))
            .size(200.0, 100.0)
            .to_svg();
        svg_to_png_scaled(&svg, &path, 1.0).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        // Width and height in the IHDR chunk.
        assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 200);
        assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 100);
    }

    #[test]
    fn bad_input_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.png");
        assert!(matches!(
            svg_to_png("not svg", &path),
            Err(Error::PlotRender { .. })
        ));
        let svg = LinePlot::new().to_svg();
        assert!(svg_to_png_scaled(&svg, &path, 0.0).is_err());
        assert!(svg_to_png_scaled(&svg, &path, f32::NAN).is_err());
    }
}
