//! The One-class SVM baseline (Schölkopf et al.), solved as libsvm does: the dual
//! min ½ αᵀKα s.t. 0 ≤ αᵢ ≤ 1, Σαᵢ = ν·l, by SMO with second-order working-set selection
//! (Fan, Chen & Lin 2005), no shrinking, kernel rows computed on demand with a bounded cache.
//! The decision function is f(x) = Σᵢ αᵢ K(xᵢ, x) − ρ, scikit-learn's `decision_function`
//! (checked against it in `tests/ocsvm_sklearn.rs`).
//!
//! Kernels: polynomial K(x, y) = (γ·xᵀy + c₀)^d, degree 5 in the paper, or RBF
//! K(x, y) = exp(−γ‖x − y‖²), scikit-learn's default. γ = "scale" is scikit-learn's
//! 1 / (n_features · Var(X)); the paper states neither γ nor c₀. The episode-level detector
//! (standardised states, subsampling, the two readings of Eq. 8) is `method::ocsvm`.
//!
//! Scores (Eq. 8): the signed distance to the hyperplane is f(x) / ‖W‖ with ‖W‖² = αᵀKα; it is
//! positive inside the normal region. [`OneClassSvm::score`] = sigmoid(f(x) / ‖W‖) is the
//! normality score given to `metrics` (higher = more normal, the fixed sign). Eq. 8 prints
//! |f(x)| / ‖W‖, which ranks deep-inside points with far outliers; it is kept as
//! [`OneClassSvm::paper_score`] for the record.
//!
//! With c₀ = 0 the odd-degree kernel makes f grow like ‖x‖⁵ along the data's mean direction, so
//! inputs should be standardised (zero mean) before fitting; the caller chooses.

use serde::{Deserialize, Serialize};

/// How γ of the polynomial kernel is chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Gamma {
    /// scikit-learn's "scale": 1 / (n_features · Var(X)) over all training values.
    Scale,
    /// A fixed value.
    Value(f64),
    /// A multiple of "scale" (for a grid around the library default).
    ScaleTimes(f64),
}

/// The kernel family.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum KernelKind {
    /// K(x, y) = (γ·xᵀy + c₀)^d, the paper's (degree 5).
    #[default]
    Poly,
    /// K(x, y) = exp(−γ‖x − y‖²), scikit-learn's default.
    Rbf,
}

/// One-class SVM hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OcSvmConfig {
    /// Kernel family (`degree` and `coef0` apply to `poly` only).
    pub kernel: KernelKind,
    /// ν ∈ (0, 1]: upper bound on the fraction of outliers, lower bound on support vectors.
    pub nu: f64,
    /// Polynomial degree (the paper: 5).
    pub degree: i32,
    /// γ.
    pub gamma: Gamma,
    /// c₀ (scikit-learn's default 0).
    pub coef0: f64,
    /// Stopping tolerance on the maximal KKT violation (libsvm's ε; scikit-learn 1e-3).
    pub tol: f64,
    /// Iteration cap; `None` = libsvm's max(10⁷, 100·l).
    pub max_iter: Option<usize>,
    /// Kernel row cache size in MiB.
    pub cache_mib: usize,
}

impl Default for OcSvmConfig {
    fn default() -> Self {
        Self {
            kernel: KernelKind::Poly,
            nu: 0.5,
            degree: 5,
            gamma: Gamma::Scale,
            coef0: 0.0,
            tol: 1e-3,
            max_iter: None,
            cache_mib: 200,
        }
    }
}

/// Why the SVM could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OcSvmError {
    /// No training point.
    #[error("no training data")]
    Empty,
    /// Points of different lengths.
    #[error("training point {index} has {found} values, the first has {expected}")]
    Ragged {
        /// Which point.
        index: usize,
        /// The first point's length.
        expected: usize,
        /// This point's length.
        found: usize,
    },
    /// A NaN or infinite value.
    #[error("training point {0} has a non-finite value")]
    NonFinite(usize),
    /// A hyper-parameter out of its domain.
    #[error("one-class SVM config: {0}")]
    Config(String),
}

/// A fitted one-class SVM: its support vectors, their coefficients and ρ.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OneClassSvm {
    /// Kernel family.
    #[serde(default)]
    pub kernel: KernelKind,
    /// Support vectors (αᵢ > 0).
    pub support: Vec<Vec<f64>>,
    /// Their dual coefficients αᵢ.
    pub alpha: Vec<f64>,
    /// Offset ρ of the decision function.
    pub rho: f64,
    /// γ actually used.
    pub gamma: f64,
    /// Degree.
    pub degree: i32,
    /// c₀.
    pub coef0: f64,
    /// ‖W‖ = √(αᵀKα).
    pub w_norm: f64,
    /// SMO iterations run.
    pub iterations: usize,
    /// Whether the KKT tolerance was reached within the iteration cap.
    pub converged: bool,
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// K(a, b) of a kernel family.
fn kernel_value(
    kind: KernelKind,
    gamma: f64,
    coef0: f64,
    degree: i32,
    a: &[f64],
    b: &[f64],
) -> f64 {
    match kind {
        KernelKind::Poly => (gamma * dot(a, b) + coef0).powi(degree),
        KernelKind::Rbf => {
            let d2: f64 = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
            (-gamma * d2).exp()
        }
    }
}

struct Kernel<'a> {
    x: &'a [Vec<f64>],
    kind: KernelKind,
    gamma: f64,
    coef0: f64,
    degree: i32,
    rows: Vec<Option<Vec<f64>>>,
    order: std::collections::VecDeque<usize>,
    capacity: usize,
}

impl<'a> Kernel<'a> {
    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        kernel_value(self.kind, self.gamma, self.coef0, self.degree, a, b)
    }

    fn row(&mut self, i: usize) -> &[f64] {
        if self.rows[i].is_none() {
            if self.order.len() >= self.capacity {
                if let Some(old) = self.order.pop_front() {
                    self.rows[old] = None;
                }
            }
            let xi = &self.x[i];
            let r = self.x.iter().map(|xj| self.eval(xi, xj)).collect();
            self.rows[i] = Some(r);
            self.order.push_back(i);
        }
        self.rows[i].as_deref().unwrap_or(&[])
    }
}

impl OneClassSvm {
    /// Fits the SVM to `x` (rows of equal length).
    pub fn fit(cfg: &OcSvmConfig, x: &[Vec<f64>]) -> Result<Self, OcSvmError> {
        if !(cfg.nu > 0.0 && cfg.nu <= 1.0) {
            return Err(OcSvmError::Config(format!(
                "nu must be in (0, 1], got {}",
                cfg.nu
            )));
        }
        if cfg.degree < 1 || !cfg.coef0.is_finite() || cfg.tol.is_nan() || cfg.tol <= 0.0 {
            return Err(OcSvmError::Config(format!(
                "degree ≥ 1, finite coef0 and tol > 0 required (got {}, {}, {})",
                cfg.degree, cfg.coef0, cfg.tol
            )));
        }
        let l = x.len();
        let dim = x.first().ok_or(OcSvmError::Empty)?.len();
        for (index, row) in x.iter().enumerate() {
            if row.len() != dim {
                return Err(OcSvmError::Ragged {
                    index,
                    expected: dim,
                    found: row.len(),
                });
            }
            if row.iter().any(|v| !v.is_finite()) {
                return Err(OcSvmError::NonFinite(index));
            }
        }
        let gamma = match cfg.gamma {
            Gamma::Value(g) if g.is_finite() && g > 0.0 => g,
            Gamma::Value(g) => {
                return Err(OcSvmError::Config(format!("gamma must be > 0, got {g}")))
            }
            Gamma::Scale | Gamma::ScaleTimes(_) => {
                // Over every value of every point, as scikit-learn's `X.var()`; the rows all
                // have `dim` values, so the divisor is l·dim.
                let all: Vec<f64> = x.iter().flatten().copied().collect();
                let var = crate::stats::population_variance(&all);
                let scale = if var > 0.0 {
                    1.0 / (dim.max(1) as f64 * var)
                } else {
                    1.0
                };
                match cfg.gamma {
                    Gamma::ScaleTimes(f) if f.is_finite() && f > 0.0 => f * scale,
                    Gamma::ScaleTimes(f) => {
                        return Err(OcSvmError::Config(format!(
                            "gamma factor must be > 0, got {f}"
                        )))
                    }
                    _ => scale,
                }
            }
        };
        let capacity = (cfg.cache_mib * (1 << 20) / (8 * l).max(1)).max(2);
        let mut k = Kernel {
            x,
            kind: cfg.kernel,
            gamma,
            coef0: cfg.coef0,
            degree: cfg.degree,
            rows: vec![None; l],
            order: Default::default(),
            capacity,
        };
        let qd: Vec<f64> = x.iter().map(|xi| k.eval(xi, xi)).collect();

        // libsvm's start: the first ⌊ν·l⌋ at the bound, the next takes the remainder.
        let mut alpha = vec![0.0; l];
        let total = cfg.nu * l as f64;
        let n_full = (total as usize).min(l);
        alpha[..n_full].iter_mut().for_each(|a| *a = 1.0);
        if n_full < l {
            alpha[n_full] = total - n_full as f64;
        }
        let mut grad = vec![0.0; l];
        for (i, &ai) in alpha.iter().enumerate() {
            if ai > 0.0 {
                for (g, q) in grad.iter_mut().zip(k.row(i)) {
                    *g += ai * q;
                }
            }
        }

        let max_iter = cfg.max_iter.unwrap_or_else(|| (100 * l).max(10_000_000));
        const TAU: f64 = 1e-12;
        let mut iterations = 0;
        let mut converged = false;
        while iterations < max_iter {
            // i: the most violating index that can grow; j: second-order choice that can shrink.
            let mut gmax = f64::NEG_INFINITY;
            let mut i_sel = usize::MAX;
            for t in 0..l {
                if alpha[t] < 1.0 && -grad[t] >= gmax {
                    gmax = -grad[t];
                    i_sel = t;
                }
            }
            let mut gmax2 = f64::NEG_INFINITY;
            let mut j_sel = usize::MAX;
            let mut obj_min = f64::INFINITY;
            if i_sel != usize::MAX {
                let qi = k.row(i_sel).to_vec();
                for t in 0..l {
                    if alpha[t] > 0.0 {
                        gmax2 = gmax2.max(grad[t]);
                        let diff = gmax + grad[t];
                        if diff > 0.0 {
                            let quad = qd[i_sel] + qd[t] - 2.0 * qi[t];
                            let obj = -(diff * diff) / if quad > 0.0 { quad } else { TAU };
                            if obj <= obj_min {
                                obj_min = obj;
                                j_sel = t;
                            }
                        }
                    }
                }
            }
            if gmax + gmax2 < cfg.tol || j_sel == usize::MAX {
                converged = true;
                break;
            }
            iterations += 1;
            let (i, j) = (i_sel, j_sel);
            let qi = k.row(i).to_vec();
            let qj = k.row(j).to_vec();
            let (old_i, old_j) = (alpha[i], alpha[j]);
            let quad = (qd[i] + qd[j] - 2.0 * qi[j]).max(TAU);
            let delta = (grad[i] - grad[j]) / quad;
            let sum = old_i + old_j;
            let (mut ai, mut aj) = (old_i - delta, old_j + delta);
            if sum > 1.0 {
                if ai > 1.0 {
                    ai = 1.0;
                    aj = sum - 1.0;
                }
            } else if aj < 0.0 {
                aj = 0.0;
                ai = sum;
            }
            if sum > 1.0 {
                if aj > 1.0 {
                    aj = 1.0;
                    ai = sum - 1.0;
                }
            } else if ai < 0.0 {
                ai = 0.0;
                aj = sum;
            }
            alpha[i] = ai;
            alpha[j] = aj;
            let (di, dj) = (ai - old_i, aj - old_j);
            for t in 0..l {
                grad[t] += qi[t] * di + qj[t] * dj;
            }
        }

        // ρ: the mean gradient over free α, else the middle of the bounds (libsvm).
        let (mut ub, mut lb, mut sum_free, mut n_free) =
            (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
        for t in 0..l {
            if alpha[t] >= 1.0 {
                lb = lb.max(grad[t]);
            } else if alpha[t] <= 0.0 {
                ub = ub.min(grad[t]);
            } else {
                n_free += 1;
                sum_free += grad[t];
            }
        }
        let rho = if n_free > 0 {
            sum_free / n_free as f64
        } else {
            (ub + lb) / 2.0
        };
        // ‖W‖² = αᵀKα = Σ αᵢ (Kα)ᵢ, and Kα is the gradient.
        let w_norm = alpha
            .iter()
            .zip(&grad)
            .map(|(a, g)| a * g)
            .sum::<f64>()
            .max(0.0)
            .sqrt();
        let (support, alpha): (Vec<Vec<f64>>, Vec<f64>) = x
            .iter()
            .zip(&alpha)
            .filter(|(_, a)| **a > 0.0)
            .map(|(xi, a)| (xi.clone(), *a))
            .unzip();
        Ok(Self {
            kernel: cfg.kernel,
            support,
            alpha,
            rho,
            gamma,
            degree: cfg.degree,
            coef0: cfg.coef0,
            w_norm,
            iterations,
            converged,
        })
    }

    /// f(x) = Σᵢ αᵢ K(xᵢ, x) − ρ (scikit-learn's `decision_function`); > 0 inside.
    pub fn decision(&self, x: &[f64]) -> f64 {
        self.support
            .iter()
            .zip(&self.alpha)
            .map(|(s, a)| a * kernel_value(self.kernel, self.gamma, self.coef0, self.degree, s, x))
            .sum::<f64>()
            - self.rho
    }

    /// Signed distance f(x) / ‖W‖ to the hyperplane in feature space (positive inside).
    pub fn signed_distance(&self, x: &[f64]) -> f64 {
        self.decision(x) / self.w_norm.max(f64::MIN_POSITIVE)
    }

    /// The normality score for `metrics`: sigmoid of the signed distance (higher = normal).
    pub fn score(&self, x: &[f64]) -> f64 {
        sigmoid(self.signed_distance(x))
    }

    /// Eq. 8 as printed: sigmoid(|f(x)| / ‖W‖) (not a normality score; see the module docs).
    pub fn paper_score(&self, x: &[f64]) -> f64 {
        sigmoid(self.signed_distance(x).abs())
    }
}

fn sigmoid(z: f64) -> f64 {
    1.0 / (1.0 + (-z).exp())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn blob(n: usize, dim: usize, seed: u64, spread: f64) -> Vec<Vec<f64>> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                (0..dim)
                    .map(|_| 1.0 + spread * rng.random_range(-1.0..1.0))
                    .collect()
            })
            .collect()
    }

    #[test]
    fn kkt_conditions_hold_at_the_solution() {
        let x = blob(80, 3, 1, 0.5);
        let cfg = OcSvmConfig {
            nu: 0.2,
            coef0: 1.0,
            tol: 1e-6,
            ..OcSvmConfig::default()
        };
        let m = OneClassSvm::fit(&cfg, &x).unwrap();
        assert!(m.converged);
        // Σα = ν·l, 0 < α ≤ 1 on the support.
        let sum: f64 = m.alpha.iter().sum();
        assert!((sum - 0.2 * 80.0).abs() < 1e-9, "{sum}");
        assert!(m.alpha.iter().all(|a| *a > 0.0 && *a <= 1.0 + 1e-12));
        // ν bounds: at least ν·l support vectors, at most ν·l (+ tolerance) points outside.
        assert!(m.support.len() as f64 >= 0.2 * 80.0 - 1e-9);
        let outside = x.iter().filter(|p| m.decision(p) < -1e-4).count();
        assert!(outside as f64 <= 0.2 * 80.0 + 1.0, "{outside} outside");
        // Free support vectors sit on the hyperplane.
        for (s, a) in m.support.iter().zip(&m.alpha) {
            if *a < 1.0 - 1e-9 {
                assert!(m.decision(s).abs() < 1e-4, "free SV at {}", m.decision(s));
            }
        }
    }

    #[test]
    fn far_points_score_lower_than_typical_ones() {
        let x = blob(100, 4, 2, 0.3);
        let m = OneClassSvm::fit(&OcSvmConfig::default(), &x).unwrap();
        let centre = vec![1.0; 4];
        // Opposite to the data's mean direction. (With c₀ = 0 the degree-5 kernel is odd and
        // grows with ‖x‖: a point far out *along* the mean direction can score as more normal
        // than the centre, one reason to standardise inputs before this baseline.)
        let far = vec![-2.0, -3.0, -2.5, -2.0];
        assert!(m.score(&centre) > m.score(&far));
        assert!(m.signed_distance(&far) < 0.0);
        assert!(m.paper_score(&far) >= 0.5);
    }

    #[test]
    fn refuses_bad_input() {
        let cfg = OcSvmConfig::default();
        assert_eq!(OneClassSvm::fit(&cfg, &[]), Err(OcSvmError::Empty));
        let ragged = vec![vec![1.0, 2.0], vec![1.0]];
        assert!(matches!(
            OneClassSvm::fit(&cfg, &ragged),
            Err(OcSvmError::Ragged { index: 1, .. })
        ));
        let nan = vec![vec![1.0], vec![f64::NAN]];
        assert_eq!(OneClassSvm::fit(&cfg, &nan), Err(OcSvmError::NonFinite(1)));
        let bad = OcSvmConfig {
            nu: 1.5,
            ..OcSvmConfig::default()
        };
        assert!(matches!(
            OneClassSvm::fit(&bad, &[vec![1.0]]),
            Err(OcSvmError::Config(_))
        ));
    }

    #[test]
    fn a_tiny_cache_gives_the_same_solution() {
        let x = blob(60, 5, 3, 0.4);
        let big = OneClassSvm::fit(&OcSvmConfig::default(), &x).unwrap();
        let small = OneClassSvm::fit(
            &OcSvmConfig {
                cache_mib: 0,
                ..OcSvmConfig::default()
            },
            &x,
        )
        .unwrap();
        assert_eq!(big, small);
    }
}
