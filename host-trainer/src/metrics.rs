//! Evaluation metrics: the Mann–Whitney AUC, the 3-step window score r_a (Eq. 6) and AUC_a
//! (Eq. 7).
//!
//! **Sign, fixed once for every method:** a score is a *normality* score, higher = more normal
//! (R_AVRIL is one). Faults are the positive class and a lower score is more anomalous, so
//! AUC = P(s_normal > s_fault) + ½·P(s_normal = s_fault): 1 is perfect detection, 0.5 chance.
//! A method whose natural score rises with anomaly (a reconstruction error) must be negated
//! before it comes here; the metric is never flipped per result.
//!
//! **Steps:** per-step scores are indexed like `Episode::exo` (0-based). r_a at `t` is the mean
//! of steps t, t+1, t+2. AUC_a compares, for each injection step t in the given range, the
//! normal episodes' r_a at t with r_a at t of the faulty episodes whose `injection_step` is t.

use std::ops::RangeInclusive;

use serde::{Deserialize, Serialize};

use crate::csv_text::{self, Plain};
use crate::dataset::Episode;
use crate::stats;

/// The paper's detection window: 3 control steps.
pub const WINDOW: usize = 3;
/// The paper's latest injection step T.
pub const LATEST_INJECTION: u32 = 5;

/// Why a metric could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MetricError {
    /// One of the two score sets is empty.
    #[error("the {0} score set is empty")]
    Empty(&'static str),
    /// A score is NaN or infinite.
    #[error("a {0} score is not finite")]
    NonFinite(&'static str),
}

/// AUC = P(normal > fault) + ½ P(normal = fault), over all (normal, fault) pairs.
/// O((n + m) log(n + m)) by sorting; ties are handled exactly.
pub fn auc(normal: &[f64], faulty: &[f64]) -> Result<f64, MetricError> {
    if normal.is_empty() {
        return Err(MetricError::Empty("normal"));
    }
    if faulty.is_empty() {
        return Err(MetricError::Empty("faulty"));
    }
    if normal.iter().any(|v| !v.is_finite()) {
        return Err(MetricError::NonFinite("normal"));
    }
    if faulty.iter().any(|v| !v.is_finite()) {
        return Err(MetricError::NonFinite("faulty"));
    }
    let mut all: Vec<(f64, bool)> = normal
        .iter()
        .map(|&s| (s, true))
        .chain(faulty.iter().map(|&s| (s, false)))
        .collect();
    all.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut faults_below, mut wins) = (0u64, 0f64);
    let mut i = 0;
    while i < all.len() {
        let mut j = i;
        while j < all.len() && all[j].0 == all[i].0 {
            j += 1;
        }
        let group_normal = all[i..j].iter().filter(|e| e.1).count() as u64;
        let group_fault = (j - i) as u64 - group_normal;
        wins += (group_normal * faults_below) as f64 + 0.5 * (group_normal * group_fault) as f64;
        faults_below += group_fault;
        i = j;
    }
    Ok(wins / (normal.len() as f64 * faulty.len() as f64))
}

/// r_a at `t`: the mean of `per_step[t..t + window]`, or `None` if the episode is too short.
pub fn window_score(per_step: &[f64], t: usize, window: usize) -> Option<f64> {
    let w = per_step.get(t..t.checked_add(window)?)?;
    (window > 0).then(|| stats::mean(w))
}

/// r_a at every `t` with a full window (`len − window + 1` values).
pub fn window_scores(per_step: &[f64], window: usize) -> Vec<f64> {
    if window == 0 {
        return Vec::new();
    }
    per_step.windows(window).map(stats::mean).collect()
}

/// The per-step scores of one faulty episode with its injection step.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultyScores {
    /// `FaultInfo::injection_step`.
    pub injection_step: u32,
    /// Score per step, indexed like `Episode::exo`.
    pub scores: Vec<f64>,
}

/// Pairs faulty episodes with their per-step scores (`scores[i]` belongs to `episodes[i]`);
/// normal episodes in the list are skipped.
pub fn faulty_scores(episodes: &[Episode], scores: Vec<Vec<f64>>) -> Vec<FaultyScores> {
    episodes
        .iter()
        .zip(scores)
        .filter_map(|(e, s)| {
            e.fault.as_ref().map(|f| FaultyScores {
                injection_step: f.injection_step,
                scores: s,
            })
        })
        .collect()
}

/// The AUC at one injection step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AucAtStep {
    /// Injection step t.
    pub t: u32,
    /// AUC of normal r_a(o_t) against faulty-from-t r_a(o_t); `None` if a side is empty.
    pub auc: Option<f64>,
    /// Normal episodes long enough for the window at t.
    pub n_normal: usize,
    /// Faulty episodes injected at t and long enough for the window.
    pub n_faulty: usize,
}

/// AUC_a (Eq. 7) with its per-step parts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AucA {
    /// One entry per injection step of the range.
    pub per_step: Vec<AucAtStep>,
    /// Mean of the defined per-step AUCs.
    pub mean: f64,
}

/// AUC_a over injection steps `steps` (the paper: 1..=5) with windows of `window` steps.
/// Steps where either side is empty are reported with `auc: None` and left out of the mean;
/// if no step has both sides, the result is an error.
pub fn auc_a(
    normal: &[Vec<f64>],
    faulty: &[FaultyScores],
    steps: RangeInclusive<u32>,
    window: usize,
) -> Result<AucA, MetricError> {
    let mut per_step = Vec::new();
    for t in steps {
        let at = t as usize;
        let n: Vec<f64> = normal
            .iter()
            .filter_map(|s| window_score(s, at, window))
            .collect();
        let f: Vec<f64> = faulty
            .iter()
            .filter(|e| e.injection_step == t)
            .filter_map(|e| window_score(&e.scores, at, window))
            .collect();
        let value = match auc(&n, &f) {
            Ok(v) => Some(v),
            Err(MetricError::Empty(_)) => None,
            Err(e) => return Err(e),
        };
        per_step.push(AucAtStep {
            t,
            auc: value,
            n_normal: n.len(),
            n_faulty: f.len(),
        });
    }
    let defined: Vec<f64> = per_step.iter().filter_map(|s| s.auc).collect();
    if defined.is_empty() {
        return Err(MetricError::Empty(
            "faulty or normal (at every injection step)",
        ));
    }
    Ok(AucA {
        mean: stats::mean(&defined),
        per_step,
    })
}

/// Every window score as CSV, so anyone can recompute the AUCs:
/// `method,set,episode,injection_step,t,r_a` with `set` = `normal` | `faulty`, `episode` the
/// index in its list, `injection_step` empty for normal episodes, `t` the window's first step.
pub fn windows_csv(
    method: &str,
    normal: &[Vec<f64>],
    faulty: &[FaultyScores],
    window: usize,
) -> String {
    let method = method.replace([',', '\n', '"'], "_");
    let mut rows = Vec::new();
    for (e, s) in normal.iter().enumerate() {
        for (t, &r) in window_scores(s, window).iter().enumerate() {
            rows.push((&method, "normal", e, None, t, Plain(r)));
        }
    }
    for (e, f) in faulty.iter().enumerate() {
        for (t, &r) in window_scores(&f.scores, window).iter().enumerate() {
            rows.push((&method, "faulty", e, Some(f.injection_step), t, Plain(r)));
        }
    }
    let header = ["method", "set", "episode", "injection_step", "t", "r_a"];
    csv_text::to_string(header, rows)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute_force(normal: &[f64], faulty: &[f64]) -> f64 {
        let mut s = 0.0;
        for n in normal {
            for f in faulty {
                s += if n > f {
                    1.0
                } else if n == f {
                    0.5
                } else {
                    0.0
                };
            }
        }
        s / (normal.len() * faulty.len()) as f64
    }

    #[test]
    fn hand_computed_cases() {
        assert_eq!(auc(&[0.3; 4], &[0.3; 7]).unwrap(), 0.5);
        assert_eq!(auc(&[0.9, 0.8, 0.7], &[0.1, 0.2]).unwrap(), 1.0);
        assert_eq!(auc(&[0.1, 0.2], &[0.9, 0.8, 0.7]).unwrap(), 0.0);
        // 0.9 and 0.8 beat all three faults (6 pairs); 0.5 loses to 0.7, ties 0.5, beats 0.1:
        // (6 + 0.5 + 1) / 9.
        let v = auc(&[0.9, 0.8, 0.5], &[0.7, 0.5, 0.1]).unwrap();
        assert!((v - 7.5 / 9.0).abs() < 1e-15, "{v}");
        // One pair, one tie.
        assert_eq!(auc(&[1.0], &[1.0]).unwrap(), 0.5);
    }

    #[test]
    fn matches_brute_force_with_many_ties() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..50 {
            let n: Vec<f64> = (0..rng.random_range(1..40))
                .map(|_| f64::from(rng.random_range(0..6u8)))
                .collect();
            let f: Vec<f64> = (0..rng.random_range(1..40))
                .map(|_| {
                    f64::from(rng.random_range(0..6u8)) - 0.5 * f64::from(rng.random_range(0..2u8))
                })
                .collect();
            assert!((auc(&n, &f).unwrap() - brute_force(&n, &f)).abs() < 1e-12);
        }
    }

    #[test]
    fn refuses_empty_and_non_finite() {
        assert_eq!(auc(&[], &[1.0]), Err(MetricError::Empty("normal")));
        assert_eq!(auc(&[1.0], &[]), Err(MetricError::Empty("faulty")));
        assert_eq!(
            auc(&[f64::NAN], &[1.0]),
            Err(MetricError::NonFinite("normal"))
        );
        assert_eq!(
            auc(&[1.0], &[f64::INFINITY]),
            Err(MetricError::NonFinite("faulty"))
        );
    }

    #[test]
    fn window_score_is_eq6() {
        let s = [1.0, 2.0, 3.0, 4.0, 5.0];
        assert_eq!(window_score(&s, 0, 3), Some(2.0));
        assert_eq!(window_score(&s, 2, 3), Some(4.0));
        assert_eq!(window_score(&s, 3, 3), None);
        assert_eq!(window_score(&s, usize::MAX, 3), None);
        assert_eq!(window_score(&s, 0, 0), None);
        assert_eq!(window_scores(&s, 3), vec![2.0, 3.0, 4.0]);
        assert!(window_scores(&s, 6).is_empty());
    }

    #[test]
    fn windows_csv_recomputes_the_auc() {
        let normal = vec![vec![0.9, 0.8, 0.9, 0.7], vec![0.6, 0.9, 0.8]];
        let faulty = vec![FaultyScores {
            injection_step: 1,
            scores: vec![0.9, 0.2, 0.3, 0.1],
        }];
        let csv = windows_csv("avril,beta", &normal, &faulty, WINDOW);
        let rows: Vec<Vec<&str>> = csv
            .lines()
            .skip(1)
            .map(|l| l.split(',').collect())
            .collect();
        assert_eq!(rows.len(), 2 + 1 + 2);
        assert!(rows.iter().all(|r| r.len() == 6 && r[0] == "avril_beta"));
        // The rows at t = 1 give back AUC_a at t = 1.
        let at = |set: &str| -> Vec<f64> {
            rows.iter()
                .filter(|r| r[1] == set && r[4] == "1")
                .map(|r| r[5].parse().unwrap())
                .collect()
        };
        let direct = auc_a(&normal, &faulty, 1..=1, WINDOW).unwrap().mean;
        assert_eq!(auc(&at("normal"), &at("faulty")).unwrap(), direct);
    }

    #[test]
    fn auc_a_groups_faults_by_injection_step() {
        // Normal episodes score 1 everywhere. Faulty episodes score 0 from their injection
        // step on, except those injected at 2, which a 3-step window cannot tell apart
        // (their drop comes after the window): AUC is 1 at t = 1, 3 and 0.5 at t = 2.
        let normal = vec![vec![1.0; 10]; 4];
        let faulty_at = |t: u32, drop_from: usize| FaultyScores {
            injection_step: t,
            scores: (0..10)
                .map(|i| if i >= drop_from { 0.0 } else { 1.0 })
                .collect(),
        };
        let faulty = vec![
            faulty_at(1, 1),
            faulty_at(1, 2),
            faulty_at(2, 5),
            faulty_at(3, 3),
        ];
        let r = auc_a(&normal, &faulty, 1..=4, WINDOW).unwrap();
        let per: Vec<_> = r
            .per_step
            .iter()
            .map(|s| (s.t, s.auc, s.n_faulty))
            .collect();
        assert_eq!(
            per,
            vec![
                (1, Some(1.0), 2),
                (2, Some(0.5), 1),
                (3, Some(1.0), 1),
                (4, None, 0)
            ]
        );
        assert!((r.mean - 2.5 / 3.0).abs() < 1e-15);
        assert_eq!(r.per_step[0].n_normal, 4);
        // Windows that do not fit an episode are skipped, not padded.
        let short = vec![FaultyScores {
            injection_step: 1,
            scores: vec![0.0; 3],
        }];
        let err = auc_a(&normal, &short, 1..=1, WINDOW).unwrap_err();
        assert!(matches!(err, MetricError::Empty(_)));
    }
}
