//! What every figure of the project shares, so that sim-host (episode plots) and host-trainer
//! (loss curves, the paper's figures, the quantization report) draw alike without one reaching
//! into the other:
//! - [`font`]: the TrueType font plotters needs before it can draw any text;
//! - [`error`]: why a font or a drawing call failed;
//! - [`lines`]: a line chart of named series against their index, as SVG text or a PNG file.
//!
//! ```
//! use plotting::{line_plot_svg, Series};
//!
//! let svg = line_plot_svg("loss", "epoch", "loss", &[Series { name: "train", values: &[3.0, 2.0, 1.5] }]);
//! assert!(svg.starts_with("<svg"));
//! ```

pub mod error;
pub mod font;
pub mod lines;

pub use error::{DrawError, FontError, PngAreaError, SvgAreaError};
pub use font::{load_font, DEFAULT_FONTS};
pub use lines::{line_plot_png, line_plot_svg, Series, DATA_STROKE, PALETTE};
