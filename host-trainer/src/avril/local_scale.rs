//! The locally scaled contrast (`contrast_local_k`): a factor per transition that multiplies
//! its contrast σ, so the reward falls off at the normal data's own spacing around each state.
//!
//! A row's factor is its distance to its k-th nearest training row (normalised state, the row
//! itself left out) over the median of that distance across the training rows, clamped to
//! [`LOCAL_SCALE_RANGE`]. Where the episodes crowd (the first steps of a maneuver, which start
//! alike) the contrast is tight, where they spread it is wide. Only normal training rows are
//! read; validation rows are measured against the same training rows.

use super::config::LOCAL_SCALE_RANGE;
use crate::method::knn::KthNeighbour;
use crate::method::MethodError;

/// The training rows indexed, with the median k-th-neighbour distance that sets factor 1.
pub struct LocalScale {
    index: KthNeighbour,
    k: usize,
    median: f64,
}

/// `rows` (`dim` wide, f32) as f64 points.
fn points(rows: &[f32], dim: usize) -> Vec<Vec<f64>> {
    rows.chunks(dim)
        .map(|r| r.iter().map(|&v| f64::from(v)).collect())
        .collect()
}

impl LocalScale {
    /// Indexes the training `rows` (`dim` wide) and returns the scale with each row's factor.
    pub fn fit(rows: &[f32], dim: usize, k: usize) -> Result<(Self, Vec<f32>), MethodError> {
        let pts = points(rows, dim);
        // Each training row finds itself first, so its k-th other row is the (k + 1)-th.
        let index = KthNeighbour::fit(pts.clone(), k + 1)?;
        let dist: Vec<f64> = (pts.iter())
            .map(|p| index.nth_distance(p, k + 1))
            .collect::<Result<_, _>>()?;
        let mut sorted = dist.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let scale = Self { index, k, median };
        let factors = dist.iter().map(|&d| scale.factor(d)).collect();
        Ok((scale, factors))
    }

    /// The factors of rows that are not training rows (`dim` wide): their k-th nearest
    /// training row.
    pub fn factors(&self, rows: &[f32], dim: usize) -> Result<Vec<f32>, MethodError> {
        (points(rows, dim).iter())
            .map(|p| Ok(self.factor(self.index.nth_distance(p, self.k)?)))
            .collect()
    }

    /// Distance over the median, clamped; 1 when the median is 0 (more than half the rows
    /// repeat another: no spacing to scale by).
    fn factor(&self, d: f64) -> f32 {
        if self.median > 0.0 {
            ((d / self.median) as f32).clamp(LOCAL_SCALE_RANGE.0, LOCAL_SCALE_RANGE.1)
        } else {
            1.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crowded_rows_get_a_tight_contrast_and_sparse_ones_a_wide_one() {
        // On a line: five rows 0.01 apart, then five rows 1 apart.
        let rows: Vec<f32> = [0.0, 0.01, 0.02, 0.03, 0.04, 1.0, 2.0, 3.0, 4.0, 5.0]
            .iter()
            .map(|&v| v as f32)
            .collect();
        let (scale, f) = LocalScale::fit(&rows, 1, 1).unwrap();
        // Nearest other row: 0.01 for the crowd, 0.96 for 1.0, 1 for the rest; median 0.96.
        assert!((f[0] - 0.1).abs() < 1e-6, "clamped below: {f:?}");
        assert_eq!(f[5], 1.0);
        assert!((f[9] - 1.0 / 0.96).abs() < 1e-6, "{f:?}");
        // Rows outside the training set are measured against it (their 1st neighbour).
        let other = scale.factors(&[0.005, 40.0], 1).unwrap();
        assert!((other[0] - 0.1).abs() < 1e-6);
        assert_eq!(other[1], LOCAL_SCALE_RANGE.1, "clamped above");
    }

    #[test]
    fn repeated_rows_fall_back_to_factor_one_and_too_few_rows_are_refused() {
        let rows = [0.5f32; 8];
        let (_, f) = LocalScale::fit(&rows, 2, 1).unwrap();
        assert_eq!(f, vec![1.0; 4]);
        assert!(LocalScale::fit(&[0.0, 1.0], 1, 2).is_err());
    }
}
