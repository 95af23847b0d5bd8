//! The errors of the shared figure code: a font plotters cannot register, a drawing call that
//! failed on an SVG or bitmap backend.

use std::path::PathBuf;

use plotters::drawing::DrawingAreaErrorKind;

/// The error of a plotters call drawing into an SVG document or file.
pub type SvgAreaError = DrawingAreaErrorKind<std::io::Error>;
/// The error of a plotters call drawing into a bitmap (PNG) file.
pub type PngAreaError = DrawingAreaErrorKind<plotters_bitmap::BitMapBackendError>;

/// Why no TrueType font could be registered as plotters' "sans-serif".
#[derive(Clone, Debug, thiserror::Error)]
pub enum FontError {
    /// The file was read but plotters cannot use it.
    #[error("{} is not a usable TrueType font", .0.display())]
    Unusable(PathBuf),
    /// None of the candidate files could be read.
    #[error("no font found (tried {}); pass --font PATH to a .ttf file", joined(.0))]
    NotFound(Vec<PathBuf>),
}

fn joined(paths: &[PathBuf]) -> String {
    let shown: Vec<String> = paths.iter().map(|p| p.display().to_string()).collect();
    shown.join(", ")
}

/// A plotters drawing call failed (plotters' own message, unchanged).
#[derive(Debug, thiserror::Error)]
pub enum DrawError {
    /// On an SVG backend.
    #[error(transparent)]
    Svg(#[from] SvgAreaError),
    /// On a bitmap backend.
    #[error(transparent)]
    Png(#[from] PngAreaError),
}
