//! One module per subcommand; each has its clap arguments and a `run` function.
pub mod ablation;
pub mod collect;
pub mod export;
pub mod pipeline;
pub mod record;
pub mod sac;
pub mod status;
pub mod sweep;
pub mod upgrade;
pub mod visibility;

use host_trainer::error::ArgError;
/// A count that must be at least 1 (rounds, episodes, threads): sim-host's parser.
pub use sim_host::cli::at_least_one;

/// A rate strictly between 0 and 1 (NaN and infinities refused).
pub fn rate(s: &str) -> Result<f64, ArgError> {
    let v: f64 = s.parse()?;
    if v > 0.0 && v < 1.0 {
        Ok(v)
    } else {
        Err(ArgError::Rate(s.to_string()))
    }
}

/// An alarm window the device holds: 1 ..= `detector_core::capacity::MAX_WINDOW` steps.
pub fn window(s: &str) -> Result<u8, ArgError> {
    let max = detector_core::capacity::MAX_WINDOW;
    match s.parse::<usize>()? {
        w if (1..=max).contains(&w) => Ok(w as u8),
        window => Err(ArgError::Window { window, max }),
    }
}

/// A finite number > 0 (a duration, a budget).
pub fn positive_f64(s: &str) -> Result<f64, ArgError> {
    match s.parse::<f64>()? {
        v if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(ArgError::NotPositive(s.to_string())),
    }
}

/// A finite number (NaN and infinities refused).
pub fn finite_f32(s: &str) -> Result<f32, ArgError> {
    match s.parse::<f32>()? {
        v if v.is_finite() => Ok(v),
        _ => Err(ArgError::NotFinite(s.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_on_the_command_line_are_checked() {
        assert_eq!(at_least_one("3"), Ok(3));
        assert!(at_least_one("0").is_err() && at_least_one("-1").is_err());
        assert_eq!(rate("0.05"), Ok(0.05));
        for bad in ["NaN", "inf", "0", "1", "-0.1", "x"] {
            assert!(rate(bad).is_err(), "{bad}");
        }
        assert_eq!(window("3"), Ok(3));
        assert!(window("0").is_err() && window("99").is_err());
        assert_eq!(finite_f32("-0.5"), Ok(-0.5));
        assert!(finite_f32("NaN").is_err() && finite_f32("inf").is_err());
        assert_eq!(positive_f64("1.5"), Ok(1.5));
        assert!(positive_f64("0").is_err() && positive_f64("inf").is_err());
    }
}
