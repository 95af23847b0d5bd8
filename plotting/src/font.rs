//! The font plotters draws text with. plotters ships none (its `ab_glyph` backend needs one
//! registered), so a figure's labels depend on a system TrueType font; without one, lines are
//! still drawn and the caller says why the text is missing.

use std::path::Path;

use plotters::style::FontStyle;

use crate::error::FontError;

/// Default font searched when none is given.
pub const DEFAULT_FONTS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
];

/// Registers a TrueType font as "sans-serif" (plotters needs one to draw text).
pub fn load_font(path: Option<&Path>) -> Result<(), FontError> {
    let candidates: Vec<&Path> = match path {
        Some(p) => vec![p],
        None => DEFAULT_FONTS.iter().map(Path::new).collect(),
    };
    for p in &candidates {
        if let Ok(bytes) = std::fs::read(p) {
            let leaked: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            return plotters::style::register_font("sans-serif", FontStyle::Normal, leaked)
                .map_err(|_| FontError::Unusable(p.to_path_buf()));
        }
    }
    Err(FontError::NotFound(
        candidates.iter().map(|p| p.to_path_buf()).collect(),
    ))
}
