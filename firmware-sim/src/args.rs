//! The command line's number parsers (an alarm threshold, a sensor rate) and why they refuse
//! a value.

use crate::bench::MAX_RATE_FPS;

/// A command-line number the option does not accept.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ArgError {
    /// Not a number at all.
    #[error("{0:?} is not a number")]
    NotANumber(String),
    /// NaN or ±∞.
    #[error("{0} is not a finite number")]
    NotFinite(String),
    /// Not a finite rate above 0.
    #[error("{0} is not a finite rate above 0 frames/s")]
    Rate(String),
    /// Above the bench's limit.
    #[error("{0} frames/s is above the bench's limit of {MAX_RATE_FPS} frames/s")]
    RateTooHigh(String),
}

/// A finite f32 (an alarm threshold): NaN and ±∞ are refused.
pub fn finite_f32(s: &str) -> Result<f32, ArgError> {
    let v: f32 = s
        .trim()
        .parse()
        .map_err(|_| ArgError::NotANumber(s.to_string()))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ArgError::NotFinite(s.to_string()))
    }
}

/// A sensor rate in frames/s: finite, > 0, at most [`MAX_RATE_FPS`].
pub fn rate(s: &str) -> Result<f64, ArgError> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| ArgError::NotANumber(s.to_string()))?;
    if !v.is_finite() || v <= 0.0 {
        return Err(ArgError::Rate(s.to_string()));
    }
    if v > MAX_RATE_FPS {
        return Err(ArgError::RateTooHigh(s.to_string()));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_keep_their_messages() {
        assert_eq!(finite_f32(" -0.5 "), Ok(-0.5));
        assert_eq!(rate("100"), Ok(100.0));
        let refused = [
            (finite_f32("x").err(), "\"x\" is not a number"),
            (finite_f32("inf").err(), "inf is not a finite number"),
            (rate("0").err(), "0 is not a finite rate above 0 frames/s"),
            (
                rate("2e7").err(),
                "2e7 frames/s is above the bench's limit of 10000000 frames/s",
            ),
        ];
        for (err, text) in refused {
            assert_eq!(err.map(|e| e.to_string()).as_deref(), Some(text));
        }
    }
}
