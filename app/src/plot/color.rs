//! Colours and the default palette.

/// An sRGB colour.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub struct Color {
    /// Red, 0–255.
    pub r: u8,
    /// Green, 0–255.
    pub g: u8,
    /// Blue, 0–255.
    pub b: u8,
}

impl Color {
    /// A colour from its red, green and blue components.
    #[must_use]
    pub const fn rgb(r: u8, g: u8, b: u8) -> Self {
        Self { r, g, b }
    }

    /// Black.
    pub const BLACK: Self = Self::rgb(0, 0, 0);
    /// Mid grey, for reference lines.
    pub const GREY: Self = Self::rgb(127, 127, 127);

    /// The colour as an SVG `#rrggbb` string.
    #[must_use]
    pub fn hex(&self) -> String {
        format!("#{:02x}{:02x}{:02x}", self.r, self.g, self.b)
    }

    /// Colour `index` of [`TAB10`], cycling, so series get distinct colours without bookkeeping.
    #[must_use]
    pub fn palette(index: usize) -> Self {
        TAB10[index % TAB10.len()]
    }
}

/// Matplotlib's `tab10` palette: ten colours that stay distinguishable in print and for most
/// colour-vision deficiencies, and match the look of the thesis's matplotlib figures.
pub const TAB10: [Color; 10] = [
    Color::rgb(0x1f, 0x77, 0xb4),
    Color::rgb(0xff, 0x7f, 0x0e),
    Color::rgb(0x2c, 0xa0, 0x2c),
    Color::rgb(0xd6, 0x27, 0x28),
    Color::rgb(0x94, 0x67, 0xbd),
    Color::rgb(0x8c, 0x56, 0x4b),
    Color::rgb(0xe3, 0x77, 0xc2),
    Color::rgb(0x7f, 0x7f, 0x7f),
    Color::rgb(0xbc, 0xbd, 0x22),
    Color::rgb(0x17, 0xbe, 0xcf),
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hex_and_cycling_palette() {
        assert_eq!(Color::palette(0).hex(), "#1f77b4");
        assert_eq!(Color::palette(13), TAB10[3]);
        assert_eq!(Color::rgb(255, 0, 10).hex(), "#ff000a");
    }
}
