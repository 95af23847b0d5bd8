//! The candidate grid: a candidate's settings ([`Choice`]), how it applies to the pipeline
//! configuration, its label, and every candidate of a method on a task ([`candidates`]), the
//! configured values first.

use serde::{Deserialize, Serialize};
use sim_host::Task;

use crate::avril::{Prior, RewardReading};
use crate::experiment::config::PipelineConfig;
use crate::experiment::evaluate::Method;
use crate::method::StateKind;
use crate::ocsvm::Gamma;

/// One candidate: the values it sets (`None`: the configured value stays).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    /// Input state.
    pub state: Option<StateKind>,
    /// AVRIL prior.
    pub prior: Option<Prior>,
    /// AVRIL contrast weight κ.
    pub contrast_weight: Option<f64>,
    /// AVRIL's smallest contrast scale (`Some(None)`: one scale, σ).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast_noise_min: Option<Option<f64>>,
    /// AVRIL's share of motion-shuffled contrast rows.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast_motion_shuffle: Option<f64>,
    /// AVRIL's reading of the reward posterior.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reading: Option<RewardReading>,
    /// AVRIL's hidden layer widths (the selection's width step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub avril_hidden: Option<Vec<usize>>,
    /// AVRIL's share of perturbed components per contrast row (the selection's second step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast_dim_share: Option<f64>,
    /// AVRIL's weight-average decay (the selection's second step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weight_average: Option<f64>,
    /// AVRIL's locally scaled contrast k (the selection's second step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast_local_k: Option<usize>,
    /// The r-th refit of a candidate at another seed (the second step's seed-averaged choice):
    /// it changes the fit's seed only, never the configuration the rounds run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_refit: Option<u32>,
    /// The mean score of this many fits at the candidate's seed and its refits' seeds (a
    /// measurement of the second step, never chosen: no device runs an ensemble).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed_ensemble: Option<u32>,
    /// k-NN k.
    pub k: Option<usize>,
    /// OC-SVM ν.
    pub nu: Option<f64>,
    /// RBF γ as a multiple of "scale".
    pub gamma_factor: Option<f64>,
    /// LSTM hidden width.
    pub lstm_hidden: Option<usize>,
}

impl Choice {
    /// `cfg` with this choice applied to `method` on `task`.
    pub fn apply(&self, cfg: &PipelineConfig, task: Task, method: Method) -> PipelineConfig {
        let mut c = cfg.clone();
        match method {
            Method::AvrilBeta | Method::AvrilNormal | Method::AvrilBetaPaper => {
                if let Some(s) = self.state {
                    c.avril.train.state = s;
                }
                if let Some(k) = self.contrast_weight {
                    c.avril.train.contrast_weight = k;
                }
                if let Some(m) = self.contrast_noise_min {
                    c.avril.train.contrast_noise_min = m;
                }
                if let Some(f) = self.contrast_motion_shuffle {
                    c.avril.train.contrast_motion_shuffle = f;
                }
                if let Some(r) = self.reading {
                    c.avril.train.reading = r;
                }
                if let Some(h) = &self.avril_hidden {
                    c.avril.train.hidden = h.clone();
                }
                if let Some(f) = self.contrast_dim_share {
                    c.avril.train.contrast_dim_share = f;
                }
                if let Some(d) = self.weight_average {
                    c.avril.train.weight_average = d;
                }
                if let Some(k) = self.contrast_local_k {
                    c.avril.train.contrast_local_k = k;
                }
                if let Some(p) = self.prior {
                    match (method, task) {
                        (Method::AvrilNormal, _) => c.avril.ablation_prior = p,
                        (_, Task::Door) => c.avril.door_prior = p,
                        (_, Task::Lift) => c.avril.lift_prior = p,
                    }
                }
            }
            Method::OcSvm | Method::OcSvmAbs | Method::OcSvmRbf => {
                let sec = if method == Method::OcSvmRbf {
                    &mut c.ocsvm_rbf
                } else {
                    &mut c.ocsvm
                };
                if let Some(s) = self.state {
                    sec.state = s;
                }
                if let Some(n) = self.nu {
                    sec.svm.nu = n;
                }
                if let Some(g) = self.gamma_factor {
                    sec.svm.gamma = if g == 1.0 {
                        Gamma::Scale
                    } else {
                        Gamma::ScaleTimes(g)
                    };
                }
            }
            Method::Knn => {
                if let Some(s) = self.state {
                    c.knn.state = s;
                }
                if let Some(k) = self.k {
                    c.knn.k = k;
                }
            }
            Method::Mahalanobis => {
                if let Some(s) = self.state {
                    c.mahalanobis.state = s;
                }
            }
            Method::LstmAe => {
                if let Some(h) = self.lstm_hidden {
                    c.lstm_ae.hidden = h;
                }
            }
        }
        c
    }

    /// A short label, e.g. `state=observation_delta k=5`.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if let Some(s) = self.state {
            parts.push(format!("state={}", s.name()));
        }
        match self.prior {
            Some(Prior::Beta { a, b }) => parts.push(format!("prior=Beta({a}, {b})")),
            Some(Prior::Normal { mean, sd }) => parts.push(format!("prior=N({mean}, {sd}²)")),
            None => {}
        }
        if let Some(k) = self.contrast_weight {
            parts.push(format!("κ={k}"));
        }
        if let Some(Some(m)) = self.contrast_noise_min {
            parts.push(format!("σ∈[{m}, max]"));
        }
        if let Some(f) = self.contrast_motion_shuffle {
            parts.push(format!("motion-shuffle={f}"));
        }
        if let Some(r) = self.reading {
            parts.push(format!("reading={}", r.name()));
        }
        if let Some(h) = &self.avril_hidden {
            let widths: Vec<String> = h.iter().map(usize::to_string).collect();
            parts.push(format!("width={}", widths.join("×")));
        }
        if let Some(f) = self.contrast_dim_share {
            parts.push(format!("dim-share={f}"));
        }
        if let Some(d) = self.weight_average {
            parts.push(format!("weight-average={d}"));
        }
        if let Some(k) = self.contrast_local_k {
            parts.push(format!("local-k={k}"));
        }
        if let Some(r) = self.seed_refit {
            parts.push(format!("seed-refit={r}"));
        }
        if let Some(n) = self.seed_ensemble {
            parts.push(format!("seed-ensemble={n}"));
        }
        if let Some(k) = self.k {
            parts.push(format!("k={k}"));
        }
        if let Some(n) = self.nu {
            parts.push(format!("ν={n}"));
        }
        if let Some(g) = self.gamma_factor {
            parts.push(format!("γ={g}×scale"));
        }
        if let Some(h) = self.lstm_hidden {
            parts.push(format!("hidden={h}"));
        }
        if parts.is_empty() {
            "configured".into()
        } else {
            parts.join(" ")
        }
    }
}

/// `first` then the values of `grid` that differ from it.
fn first_then<T: PartialEq + Copy>(first: T, grid: &[T]) -> Vec<T> {
    let mut v = vec![first];
    for &g in grid {
        if !v.contains(&g) {
            v.push(g);
        }
    }
    v
}

/// Every candidate of `method` on `task`, the configured values first. AVRIL with the paper's
/// loss is the paper's method as printed: it has one candidate.
pub fn candidates(cfg: &PipelineConfig, task: Task, method: Method) -> Vec<Choice> {
    let g = &cfg.selection;
    let mut out = Vec::new();
    let states = |configured: StateKind| first_then(configured, &g.states);
    match method {
        Method::AvrilBetaPaper => out.push(Choice::default()),
        Method::AvrilBeta | Method::AvrilNormal => {
            let a = &cfg.avril;
            let priors: Vec<Prior> = if method == Method::AvrilNormal {
                vec![a.ablation_prior]
            } else {
                let own = if task == Task::Door {
                    a.door_prior
                } else {
                    a.lift_prior
                };
                let grid: Vec<Prior> = g
                    .avril_beta_priors
                    .iter()
                    .map(|&(a, b)| Prior::Beta { a, b })
                    .collect();
                first_then(own, &grid)
            };
            // The configured scale(s) first; grid values at or above σ are not multi-scale.
            let grid: Vec<Option<f64>> = g
                .avril_contrast_noise_min
                .iter()
                .filter(|&&m| m < a.train.contrast_noise)
                .map(|&m| Some(m))
                .collect();
            let scales = first_then(a.train.contrast_noise_min, &grid);
            for s in states(a.train.state) {
                // Only the Markov state has a motion to shuffle.
                let shuffles = if s == StateKind::ObservationDelta {
                    first_then(
                        a.train.contrast_motion_shuffle,
                        &g.avril_contrast_motion_shuffle,
                    )
                } else {
                    vec![0.0]
                };
                for &p in &priors {
                    for k in first_then(a.train.contrast_weight, &g.avril_contrast_weights) {
                        for m in &scales {
                            for &f in &shuffles {
                                for r in first_then(a.train.reading, &g.avril_readings)
                                    .into_iter()
                                    .filter(|r| r.applies_to(&p))
                                {
                                    out.push(Choice {
                                        state: Some(s),
                                        prior: (method == Method::AvrilBeta).then_some(p),
                                        contrast_weight: Some(k),
                                        contrast_noise_min: (*m != a.train.contrast_noise_min)
                                            .then_some(*m),
                                        contrast_motion_shuffle: (f
                                            != a.train.contrast_motion_shuffle)
                                            .then_some(f),
                                        reading: (r != a.train.reading).then_some(r),
                                        ..Choice::default()
                                    });
                                }
                            }
                        }
                    }
                }
            }
        }
        Method::OcSvm | Method::OcSvmAbs | Method::OcSvmRbf => {
            let sec = if method == Method::OcSvmRbf {
                &cfg.ocsvm_rbf
            } else {
                &cfg.ocsvm
            };
            let gammas: Vec<Option<f64>> = if method == Method::OcSvmRbf {
                let configured = match sec.svm.gamma {
                    Gamma::ScaleTimes(f) => f,
                    _ => 1.0,
                };
                first_then(configured, &g.ocsvm_rbf_gamma_factor)
                    .into_iter()
                    .map(Some)
                    .collect()
            } else {
                vec![None]
            };
            for s in states(sec.state) {
                for n in first_then(sec.svm.nu, &g.ocsvm_nu) {
                    for &gf in &gammas {
                        out.push(Choice {
                            state: Some(s),
                            nu: Some(n),
                            gamma_factor: gf,
                            ..Choice::default()
                        });
                    }
                }
            }
        }
        Method::Knn => {
            for s in states(cfg.knn.state) {
                for k in first_then(cfg.knn.k, &g.knn_k) {
                    out.push(Choice {
                        state: Some(s),
                        k: Some(k),
                        ..Choice::default()
                    });
                }
            }
        }
        Method::Mahalanobis => {
            for s in states(cfg.mahalanobis.state) {
                out.push(Choice {
                    state: Some(s),
                    ..Choice::default()
                });
            }
        }
        Method::LstmAe => {
            for h in first_then(cfg.lstm_ae.hidden, &g.lstm_hidden) {
                out.push(Choice {
                    lstm_hidden: Some(h),
                    ..Choice::default()
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::evaluate::avril_config;

    #[test]
    fn grids_list_the_configured_value_first_and_choices_apply() {
        let cfg = PipelineConfig::quick();
        for m in Method::ALL {
            let c = candidates(&cfg, Task::Door, m);
            assert!(!c.is_empty(), "{m:?}");
            // The first candidate is the configuration as given.
            let first = c[0].apply(&cfg, Task::Door, m);
            assert_eq!(
                detection_label(&first, m),
                detection_label(&cfg, m),
                "{m:?}: {}",
                c[0].label()
            );
        }
        assert_eq!(
            candidates(&cfg, Task::Door, Method::AvrilBetaPaper).len(),
            1
        );
        assert_eq!(candidates(&cfg, Task::Door, Method::Knn).len(), 3 * 3);
        let k1 = Choice {
            k: Some(1),
            state: Some(StateKind::ObservationDelta),
            ..Choice::default()
        };
        let c = k1.apply(&cfg, Task::Door, Method::Knn);
        assert_eq!((c.knn.k, c.knn.state), (1, StateKind::ObservationDelta));
        assert_eq!(k1.label(), "state=observation_delta k=1");
        let p = Choice {
            prior: Some(Prior::Beta { a: 1.0, b: 1.0 }),
            ..Choice::default()
        };
        assert_eq!(
            p.apply(&cfg, Task::Lift, Method::AvrilBeta)
                .avril
                .lift_prior,
            Prior::Beta { a: 1.0, b: 1.0 }
        );
    }

    #[test]
    fn motion_shuffle_candidates_are_markov_state_only_and_every_one_validates() {
        let mut cfg = PipelineConfig::quick();
        let before = candidates(&cfg, Task::Door, Method::AvrilBeta);
        cfg.selection.avril_contrast_motion_shuffle = vec![0.5];
        let after = candidates(&cfg, Task::Door, Method::AvrilBeta);
        let markov = before
            .iter()
            .filter(|c| c.state == Some(StateKind::ObservationDelta))
            .count();
        assert_eq!(after.len(), before.len() + markov);
        for c in &after {
            let applied = c.apply(&cfg, Task::Door, Method::AvrilBeta);
            applied.avril.train.validate().unwrap();
            if c.contrast_motion_shuffle.is_some() {
                assert_eq!(c.state, Some(StateKind::ObservationDelta));
                assert_eq!(applied.avril.train.contrast_motion_shuffle, 0.5);
                assert!(c.label().ends_with("motion-shuffle=0.5"), "{}", c.label());
            }
        }
    }

    #[test]
    fn log_odds_candidates_are_beta_prior_only_and_every_one_validates() {
        use crate::avril::RewardReading;
        let mut cfg = PipelineConfig::quick();
        let before = |m| candidates(&cfg, Task::Lift, m).len();
        let (beta, normal) = (before(Method::AvrilBeta), before(Method::AvrilNormal));
        cfg.selection.avril_readings = vec![RewardReading::Mean, RewardReading::LogOdds];
        let after = candidates(&cfg, Task::Lift, Method::AvrilBeta);
        assert_eq!(after.len(), 2 * beta);
        // AVRIL N(0, 1)'s posterior has no log-odds: its grid is unchanged.
        assert_eq!(
            candidates(&cfg, Task::Lift, Method::AvrilNormal).len(),
            normal
        );
        for c in &after {
            let applied = c.apply(&cfg, Task::Lift, Method::AvrilBeta);
            let a = avril_config(&applied, Task::Lift, Method::AvrilBeta, 0);
            a.validate().unwrap();
            if c.reading == Some(RewardReading::LogOdds) {
                assert_eq!(a.reading, RewardReading::LogOdds);
                assert!(c.label().ends_with("reading=log_odds"), "{}", c.label());
            }
        }
        // Configured on a Normal prior by hand, it is refused by name.
        let mut normal = avril_config(&cfg, Task::Lift, Method::AvrilNormal, 0);
        normal.reading = RewardReading::LogOdds;
        let err = normal.validate().unwrap_err().to_string();
        assert!(
            err.contains("log_odds") && err.contains("Beta prior"),
            "{err}"
        );
    }

    /// The settings a method reads, as text (to compare configurations per method).
    fn detection_label(cfg: &PipelineConfig, m: Method) -> String {
        match m {
            Method::AvrilBeta | Method::AvrilNormal | Method::AvrilBetaPaper => {
                format!("{:?}", avril_config(cfg, Task::Door, m, 0))
            }
            Method::OcSvm | Method::OcSvmAbs => format!("{:?}", cfg.ocsvm),
            Method::OcSvmRbf => format!("{:?}", cfg.ocsvm_rbf),
            Method::Knn => format!("{:?}", cfg.knn),
            Method::Mahalanobis => format!("{:?}", cfg.mahalanobis),
            Method::LstmAe => format!("{:?}", cfg.lstm_ae),
        }
    }
}
