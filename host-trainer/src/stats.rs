//! Mean, variance and standard deviation of a slice, each named by its divisor: `population_*`
//! divides the squared deviations by n, `sample_*` by n − 1. For `f64` and `f32` (SAC's
//! returns) alike.
//!
//! Every sum runs front to back (`Iterator::sum`) and every deviation is squared with
//! `powi(2)`, so a value is bit for bit what the hand-written loops it replaces gave.

use std::iter::Sum;
use std::ops::{Div, Sub};

/// A float type the helpers work on.
pub trait Real: Copy + Sum + Sub<Output = Self> + Div<Output = Self> {
    /// `n` as this type (the divisor).
    fn count(n: usize) -> Self;
    /// `self²`, as `powi(2)`.
    fn squared(self) -> Self;
    /// The square root.
    fn root(self) -> Self;
    /// Zero.
    const ZERO: Self;
}

macro_rules! real {
    ($t:ty) => {
        impl Real for $t {
            fn count(n: usize) -> Self {
                n as $t
            }
            fn squared(self) -> Self {
                self.powi(2)
            }
            fn root(self) -> Self {
                self.sqrt()
            }
            const ZERO: Self = 0.0;
        }
    };
}
real!(f64);
real!(f32);

/// Σx / n; the divisor is at least 1, so an empty slice has mean 0 (as Σ of nothing).
pub fn mean<T: Real>(v: &[T]) -> T {
    v.iter().copied().sum::<T>() / T::count(v.len().max(1))
}

/// Σ(x − mean)² / n (the divisor at least 1).
pub fn population_variance<T: Real>(v: &[T]) -> T {
    let m = mean(v);
    v.iter().map(|&x| (x - m).squared()).sum::<T>() / T::count(v.len().max(1))
}

/// √[`population_variance`].
pub fn population_std<T: Real>(v: &[T]) -> T {
    population_variance(v).root()
}

/// Σ(x − mean)² / (n − 1); 0 for fewer than two values.
pub fn sample_variance<T: Real>(v: &[T]) -> T {
    if v.len() < 2 {
        return T::ZERO;
    }
    let m = mean(v);
    v.iter().map(|&x| (x - m).squared()).sum::<T>() / T::count(v.len() - 1)
}

/// √[`sample_variance`].
pub fn sample_std<T: Real>(v: &[T]) -> T {
    sample_variance(v).root()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn divisors_are_the_names() {
        let v = [1.0, 2.0, 4.0];
        assert_eq!(mean(&v), 7.0 / 3.0);
        let ss: f64 = v.iter().map(|x| (x - 7.0 / 3.0f64).powi(2)).sum();
        assert_eq!(population_variance(&v), ss / 3.0);
        assert_eq!(sample_variance(&v), ss / 2.0);
        assert_eq!(sample_std(&v), (ss / 2.0).sqrt());
        assert_eq!(population_std(&[2.0f32, 4.0]), 1.0);
        assert_eq!(
            (mean::<f64>(&[]), population_variance::<f64>(&[])),
            (0.0, 0.0)
        );
        assert_eq!(sample_variance(&[5.0]), 0.0);
    }
}
