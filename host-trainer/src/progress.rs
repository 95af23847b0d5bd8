//! The one progress-bar style of host-trainer's long loops (collection, SAC's steps, AVRIL's
//! epochs, the pipeline's, the sweep's and the ablation's trainings): on stderr, a label, the
//! bar, the count in its unit, the time taken and left, and the loop's own message.

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `len` `unit`s (e.g. `episodes`) labelled `label`; hidden unless `shown`.
pub fn bar(len: u64, label: impl Into<String>, unit: &str, shown: bool) -> ProgressBar {
    if !shown {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    let template = format!(
        "{{prefix:>22}} {{bar:30}} {{pos}}/{{len}} {unit} {{elapsed_precise}} eta {{eta}} {{msg}}"
    );
    // The template is fixed text: it parses, and a bar without it still counts.
    if let Ok(style) = ProgressStyle::with_template(&template) {
        b.set_style(style);
    }
    b.set_prefix(label.into());
    b
}
