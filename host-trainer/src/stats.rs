//! Mean, variance and standard deviation of a slice, each named by its divisor: `population_*`
//! divides the squared deviations by n, `sample_*` by n − 1. For `f64` and `f32` (SAC's
//! returns) alike. [`ColumnMoments`]: the per-column mean and population variance of rows of
//! f32 values in one pass, what the AVRIL `Normaliser` and the baselines' `Standardiser` fit.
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

/// The median of `v`, sorting it in place (`total_cmp`); the mean of the middle two for an
/// even count, `None` for an empty slice.
pub fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    match v.len() {
        0 => None,
        n if n % 2 == 1 => Some(v[m]),
        _ => Some((v[m - 1] + v[m]) / 2.0),
    }
}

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

/// Per-column Σx and Σx² in f64 over rows of f32 values, added front to back: each column's
/// mean and population variance in one pass over the rows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ColumnMoments {
    sum: Vec<f64>,
    sq: Vec<f64>,
    rows: usize,
}

impl ColumnMoments {
    /// No rows yet: the first row pushed sets the width.
    pub fn new() -> Self {
        Self::default()
    }

    /// The moments of `rows`, pushed in order.
    pub fn from_rows<R: AsRef<[f32]>>(rows: impl IntoIterator<Item = R>) -> Self {
        let mut m = Self::new();
        for r in rows {
            m.push(r.as_ref());
        }
        m
    }

    /// Adds a row. The first row sets the width (an empty one: width 0); a longer row is cut
    /// to it, a shorter one adds to its own columns; every row counts in n.
    pub fn push(&mut self, row: &[f32]) {
        if self.rows == 0 {
            self.sum = vec![0.0; row.len()];
            self.sq = vec![0.0; row.len()];
        }
        self.rows += 1;
        for (i, &v) in row.iter().enumerate().take(self.sum.len()) {
            let x = f64::from(v);
            self.sum[i] += x;
            // powi(2) is x·x exactly for f64.
            self.sq[i] += x.squared();
        }
    }

    /// Columns (the first row's length; 0 before any row).
    pub fn width(&self) -> usize {
        self.sum.len()
    }

    /// Rows pushed.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Σx / n of each column (n at least 1).
    pub fn means(&self) -> Vec<f64> {
        let n = self.divisor();
        self.sum.iter().map(|s| s / n).collect()
    }

    /// Σx² / n − mean² of each column, at least 0 (the one-pass difference can round below
    /// zero on a constant column).
    pub fn population_variances(&self) -> Vec<f64> {
        let n = self.divisor();
        self.sum
            .iter()
            .zip(&self.sq)
            .map(|(s, q)| {
                let m = s / n;
                (q / n - m * m).max(0.0)
            })
            .collect()
    }

    /// n as f64, at least 1: no rows give means and variances of 0.
    fn divisor(&self) -> f64 {
        self.rows.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_by_hand() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut [-0.0, 0.0]), Some(0.0));
        assert_eq!(median(&mut []), None);
    }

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

    #[test]
    fn column_moments_are_the_one_pass_loop() {
        // The loop the fits used (the Standardiser's set the width at the first non-empty row,
        // the same for its rows of one width): longer rows cut, shorter ones add to their own
        // columns, every row counts.
        let rows: [&[f32]; 4] = [
            &[0.1, -2.5, 1.0],
            &[0.7, 1.25],
            &[0.3, 4.0, 1.000_000_1, 99.0],
            &[-1.5e3, 7.0e-4, 1.0],
        ];
        let (mut sum, mut sq) = (vec![0f64; 3], vec![0f64; 3]);
        for r in rows {
            for (i, &v) in r.iter().enumerate().take(3) {
                sum[i] += f64::from(v);
                sq[i] += f64::from(v) * f64::from(v);
            }
        }
        let m = ColumnMoments::from_rows(rows);
        assert_eq!((m.width(), m.rows()), (3, 4));
        let bits = |v: Vec<f64>| v.into_iter().map(f64::to_bits).collect::<Vec<_>>();
        let means: Vec<f64> = sum.iter().map(|s| s / 4.0).collect();
        let vars = sq
            .iter()
            .zip(&means)
            .map(|(q, m)| (q / 4.0 - m * m).max(0.0))
            .collect();
        assert_eq!(bits(m.means()), bits(means));
        assert_eq!(bits(m.population_variances()), bits(vars));
        // A constant column has variance 0; no rows, no columns.
        let c = ColumnMoments::from_rows([[2.5f32], [2.5], [2.5]]);
        assert_eq!(
            (c.means(), c.population_variances()),
            (vec![2.5], vec![0.0])
        );
        let none = ColumnMoments::from_rows(Vec::<Vec<f32>>::new());
        assert_eq!((none.width(), none.rows(), none.means()), (0, 0, vec![]));
    }
}
