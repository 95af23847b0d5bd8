//! The one progress-bar style every binary of the workspace draws (host-trainer's long loops,
//! sim-host's `run` and `check`, fuzz-campaign's targets): on stderr, a label, the bar, the
//! count in its unit, the time taken and left, and the loop's own message. stdout is never
//! touched, so a command's printed output is the same with or without a bar.

use indicatif::ProgressStyle;

/// The bar type, so that code passing a bar around names this crate rather than indicatif.
pub use indicatif::ProgressBar;

/// A bar of `len` `unit`s (e.g. `episodes`) labelled `label`; hidden unless `shown` (and, as
/// any indicatif bar, not drawn when stderr is not a terminal).
pub fn bar(len: u64, label: impl Into<String>, unit: &str, shown: bool) -> ProgressBar {
    if !shown {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(len);
    // The template is fixed text: it parses, and a bar without it still counts.
    if let Ok(style) = ProgressStyle::with_template(&template(unit)) {
        b.set_style(style);
    }
    b.set_prefix(label.into());
    b
}

/// The line every bar draws: label, bar, count in `unit`, time taken and left, message.
fn template(unit: &str) -> String {
    format!(
        "{{prefix:>22}} {{bar:30}} {{pos}}/{{len}} {unit} {{elapsed_precise}} eta {{eta}} {{msg}}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bar_counts_its_length_under_its_label_and_hides_when_asked() {
        let b = bar(12, "normal", "episodes", true);
        assert_eq!(b.length(), Some(12));
        assert_eq!(b.prefix(), "normal");
        b.inc(5);
        assert_eq!(b.position(), 5);
        assert!(bar(12, "normal", "episodes", false).is_hidden());
        // The fallback (an unstyled bar) is never taken for the units the workspace counts.
        for unit in ["episodes", "steps", "epochs", "trainings", "fits", "cases"] {
            assert!(
                ProgressStyle::with_template(&template(unit)).is_ok(),
                "{unit}"
            );
        }
    }
}
