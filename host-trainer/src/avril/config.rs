//! AVRIL's hyper-parameters as a serde/TOML configuration, with the paper's values as defaults
//! and its ambiguities exposed as options (see the crate README).

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;

/// The reward prior p(R), which also fixes the surrogate family q_φ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Prior {
    /// Beta(a, b) on [0, 1]; q_φ is Beta(α(o), β(o)). The results section uses Beta(5, 1.5) for
    /// Door and Beta(15, 1.5) for Lift, although Section III says "a ≤ b ≤ 1": the results win.
    Beta {
        /// a (α₀).
        a: f64,
        /// b (β₀).
        b: f64,
    },
    /// N(mean, sd²) on ℝ; q_φ is Normal(μ(o), e^{2s(o)}). The "no expert knowledge" ablation
    /// uses N(0, 1), AVRIL's original prior.
    Normal {
        /// Prior mean.
        mean: f64,
        /// Prior standard deviation.
        sd: f64,
    },
}

impl Prior {
    /// The Door task's prior, Beta(5, 1.5).
    pub const DOOR: Prior = Prior::Beta { a: 5.0, b: 1.5 };
    /// The Lift task's prior, Beta(15, 1.5).
    pub const LIFT: Prior = Prior::Beta { a: 15.0, b: 1.5 };
    /// The ablation's prior, N(0, 1).
    pub const STANDARD_NORMAL: Prior = Prior::Normal { mean: 0.0, sd: 1.0 };

    /// The prior's standard deviation (the natural scale of a reward difference).
    pub fn sd(&self) -> f64 {
        match *self {
            Prior::Beta { a, b } => ((a * b) / ((a + b).powi(2) * (a + b + 1.0))).sqrt(),
            Prior::Normal { sd, .. } => sd,
        }
    }

    /// The device-side output head this prior's encoder exports to.
    pub fn head(&self) -> detector_core::blob::OutputHead {
        match self {
            Prior::Beta { .. } => detector_core::blob::OutputHead::Beta,
            Prior::Normal { .. } => detector_core::blob::OutputHead::Normal,
        }
    }
}

/// What a step's normality score reads of the reward posterior q(R | o).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardReading {
    /// The posterior mean R_AVRIL(o) (the paper's Eq. 6). The default.
    #[default]
    Mean,
    /// The mean minus one posterior standard deviation: a reward both high and certain.
    MeanMinusSd,
    /// ln α − ln β, the logit of the Beta mean: Eq. 6's window then averages log-odds, unbounded
    /// like a log-density ratio, instead of rewards bounded in (0, 1). Beta posteriors only.
    LogOdds,
}

impl RewardReading {
    /// Serde's skip test: configs written before the reading existed serialise as they did.
    pub fn is_mean(&self) -> bool {
        *self == RewardReading::Mean
    }

    /// `Ok` if a device blob computes this reading (the blob's head gives the posterior mean
    /// only), else why not: a blob that silently scored another value would be miscalibrated.
    pub fn check_device(&self) -> Result<(), ConfigError> {
        match self {
            RewardReading::Mean => Ok(()),
            other => Err(ConfigError::NoDeviceForm(*other)),
        }
    }

    /// Whether a posterior of `prior`'s family has this reading (the log-odds needs a Beta).
    pub fn applies_to(&self, prior: &Prior) -> bool {
        *self != RewardReading::LogOdds || matches!(prior, Prior::Beta { .. })
    }

    /// The name used in configs and labels.
    pub fn name(&self) -> &'static str {
        match self {
            RewardReading::Mean => "mean",
            RewardReading::MeanMinusSd => "mean_minus_sd",
            RewardReading::LogOdds => "log_odds",
        }
    }
}

/// How the TD value d = Q(o,a) − γ·Q(o',a') ∈ ℝ is scored under a Beta posterior on (0, 1).
/// (A Normal posterior scores d directly.)
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TdMapping {
    /// x = sigmoid(d), scored as the density of d itself (logit-Beta: ln q(x) + ln x + ln(1−x)).
    /// Smooth, with gradient everywhere, bounded above for any α, β > 0, and ln x, ln(1 − x) are
    /// computed as −softplus(∓d), so no clamp is needed at the edges. The default.
    LogitBeta,
    /// x = sigmoid(d) scored by the Beta density ln q(x) alone (no Jacobian). Unbounded above
    /// when α < 1 or β < 1 (the Q net can chase x → 0 or 1); kept for the ablation.
    SigmoidBeta,
}

/// Everything AVRIL training reads; `Default` is the paper's Door setting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvrilConfig {
    /// Reward prior (and surrogate family).
    pub prior: Prior,
    /// Discount γ of the TD value Q(o,a) − γ·Q(o',a'). The paper gives no γ; it calls λ "AVRIL
    /// discount factor λ = 0.5", so the default reads 0.5 for both (the AVRIL reference code has 1).
    pub gamma: f64,
    /// Weight λ of the consistency term (Eq. 3), the Lagrange multiplier; 0.5 per the paper.
    pub lambda: f64,
    /// Inverse temperature ψ of the Boltzmann policy (Eq. 2); 1 per the paper.
    pub psi: f64,
    /// Target variance v of the batch's posterior means (Eq. 4); 0.01 per the paper.
    pub target_variance: f64,
    /// Weight of the variance regulariser (1 in Eq. 5; 0 switches it off for an ablation).
    pub variance_weight: f64,
    /// How the TD value is mapped into (0, 1) for a Beta posterior.
    pub td_mapping: TdMapping,
    /// Weight of the state-contrast term (beyond the paper; 0, the paper's loss, switches it
    /// off): the expert's observations should have a higher expected reward than the same
    /// observations perturbed off its support (see `loss`).
    pub contrast_weight: f64,
    /// Standard deviation of the contrast term's Gaussian perturbation, in normalised units.
    pub contrast_noise: f64,
    /// With a value σ_min < σ: every perturbed observation draws its own σ log-uniformly from
    /// [σ_min, σ] (several scales, so the reward falls off both next to and far from the
    /// expert's states); unset, every perturbation uses σ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contrast_noise_min: Option<f64>,
    /// Share of the contrast rows whose motion o_t − o_{t−1} is taken from another transition of
    /// the batch before the Gaussian perturbation (Markov state only; 0, the default, leaves every
    /// row's own motion): the reward learns which motions go with which states.
    #[serde(skip_serializing_if = "is_zero")]
    pub contrast_motion_shuffle: f64,
    /// Share s ∈ (0, 1] of the input components each contrast row perturbs: ⌈s·d⌉ of its d,
    /// drawn per row, the rest left at the expert's value (1, the default, perturbs all): the
    /// reward learns to fall off a deviation in a few channels, not only a global one.
    #[serde(skip_serializing_if = "is_one")]
    pub contrast_dim_share: f64,
    /// Decay d of a Polyak (exponential moving) average of the weights, updated after every
    /// optimizer step (w̄ ← d·w̄ + (1 − d)·w); validation, early stopping and the returned model
    /// use the average. 0, the default, trains and returns the raw weights.
    #[serde(skip_serializing_if = "is_zero")]
    pub weight_average: f64,
    /// k of the locally scaled contrast: each row's σ is multiplied by its distance to its k-th
    /// nearest training row over the median of that distance, clamped to
    /// [`LOCAL_SCALE_RANGE`], so the reward falls off at the data's local spacing (tight where
    /// episodes crowd, wide where they spread). 0, the default, scales every row alike.
    #[serde(skip_serializing_if = "is_zero_usize")]
    pub contrast_local_k: usize,
    /// What the per-step score reads of the posterior (not a training setting: the same fit
    /// serves every reading).
    #[serde(skip_serializing_if = "RewardReading::is_mean")]
    pub reading: RewardReading,
    /// The encoders' input: the observation (the paper) or the Markov state
    /// (o_t, o_t − o_{t−1}) (`method::state`).
    pub state: crate::method::StateKind,
    /// Hidden widths of both encoders (AVRIL: two layers of 64, ELU).
    pub hidden: Vec<usize>,
    /// Adam learning rate (AVRIL reference: 1e-4).
    pub learning_rate: f64,
    /// Decoupled weight decay (AdamW); 0 is plain Adam, as AVRIL.
    pub weight_decay: f64,
    /// Transitions per mini-batch (AVRIL reference: 64).
    pub batch_size: usize,
    /// Upper bound on epochs.
    pub max_epochs: usize,
    /// Epochs without a validation improvement before stopping ("training stops when the loss on
    /// the validation set stops decreasing").
    pub patience: usize,
    /// Smallest decrease of the validation loss that counts as an improvement.
    pub min_delta: f64,
    /// Seed of the weight initialisation and the batch shuffles.
    pub seed: u64,
    /// Show an indicatif progress bar (it stays hidden when stderr is not a terminal).
    pub progress: bool,
}

impl Default for AvrilConfig {
    fn default() -> Self {
        Self {
            prior: Prior::DOOR,
            gamma: 0.5,
            lambda: 0.5,
            psi: 1.0,
            target_variance: 0.01,
            variance_weight: 1.0,
            td_mapping: TdMapping::LogitBeta,
            contrast_weight: 0.0,
            contrast_noise: 1.0,
            contrast_noise_min: None,
            contrast_motion_shuffle: 0.0,
            contrast_dim_share: 1.0,
            weight_average: 0.0,
            contrast_local_k: 0,
            reading: RewardReading::Mean,
            state: crate::method::StateKind::Observation,
            hidden: vec![64, 64],
            learning_rate: 1e-4,
            weight_decay: 0.0,
            batch_size: 64,
            max_epochs: 200,
            patience: 10,
            min_delta: 0.0,
            seed: 0,
            progress: true,
        }
    }
}

/// Serde's skip test for knobs whose 0 means "off": configs written before the knob existed
/// serialise as they did.
fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_zero_usize(x: &usize) -> bool {
    *x == 0
}

/// The clamp of the locally scaled contrast's factor (`contrast_local_k`): no row's σ shrinks
/// or grows by more than 10× (rule 14 in docs/detection.md, fixed before its run).
pub const LOCAL_SCALE_RANGE: (f32, f32) = (0.1, 10.0);

/// The same for knobs whose 1 means "as before".
fn is_one(x: &f64) -> bool {
    *x == 1.0
}

impl AvrilConfig {
    /// The Door task's defaults (prior Beta(5, 1.5)).
    pub fn door() -> Self {
        Self::default()
    }

    /// The Lift task's defaults (prior Beta(15, 1.5)).
    pub fn lift() -> Self {
        Self {
            prior: Prior::LIFT,
            ..Self::default()
        }
    }

    /// Parses and validates a TOML configuration; missing keys take the defaults.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        let cfg: Self = toml::from_str(text).map_err(|e| ConfigError::parse("AVRIL config", e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Reads, parses and validates a TOML configuration file.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_toml_str(&text).map_err(|e| e.in_file(path))
    }

    /// The configuration as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise config: {e}\n"))
    }

    /// Checks every value is in its domain, naming the first that is not.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigError::domain(format!(
                    "AVRIL config: {name} must be finite and > 0, got {v}"
                )))
            }
        };
        let non_negative = |name: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(ConfigError::domain(format!(
                    "AVRIL config: {name} must be finite and ≥ 0, got {v}"
                )))
            }
        };
        match self.prior {
            Prior::Beta { a, b } => {
                positive("prior.a", a)?;
                positive("prior.b", b)?;
            }
            Prior::Normal { mean, sd } => {
                if !mean.is_finite() {
                    return Err(ConfigError::domain(format!(
                        "AVRIL config: prior.mean must be finite, got {mean}"
                    )));
                }
                positive("prior.sd", sd)?;
            }
        }
        if !self.reading.applies_to(&self.prior) {
            return Err(ConfigError::domain(format!(
                "AVRIL config: reading = \"{}\" needs a Beta prior (a Normal posterior has no \
                 log-odds)",
                self.reading.name()
            )));
        }
        non_negative("gamma", self.gamma)?;
        non_negative("lambda", self.lambda)?;
        positive("psi", self.psi)?;
        non_negative("target_variance", self.target_variance)?;
        non_negative("variance_weight", self.variance_weight)?;
        non_negative("contrast_weight", self.contrast_weight)?;
        positive("contrast_noise", self.contrast_noise)?;
        if let Some(m) = self.contrast_noise_min {
            if !(m > 0.0 && m < self.contrast_noise) {
                return Err(ConfigError::domain(format!(
                    "AVRIL config: contrast_noise_min must be in (0, contrast_noise = {}), got {m}",
                    self.contrast_noise
                )));
            }
        }
        let f = self.contrast_motion_shuffle;
        if !(0.0..=1.0).contains(&f) {
            return Err(ConfigError::domain(format!(
                "AVRIL config: contrast_motion_shuffle must be in [0, 1], got {f}"
            )));
        }
        if f > 0.0 && self.state != crate::method::StateKind::ObservationDelta {
            return Err(ConfigError::domain(format!(
                "AVRIL config: contrast_motion_shuffle = {f} needs state = \"observation_delta\" \
                 (the observation alone has no motion to shuffle)"
            )));
        }
        let s = self.contrast_dim_share;
        if !(s > 0.0 && s <= 1.0) {
            return Err(ConfigError::domain(format!(
                "AVRIL config: contrast_dim_share must be in (0, 1], got {s}"
            )));
        }
        let d = self.weight_average;
        if !(0.0..1.0).contains(&d) {
            return Err(ConfigError::domain(format!(
                "AVRIL config: weight_average must be in [0, 1), got {d}"
            )));
        }
        positive("learning_rate", self.learning_rate)?;
        non_negative("weight_decay", self.weight_decay)?;
        non_negative("min_delta", self.min_delta)?;
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(ConfigError::domain(format!(
                "AVRIL config: hidden must list ≥ 1 non-zero widths, got {:?}",
                self.hidden
            )));
        }
        if let Some(w) = self
            .hidden
            .iter()
            .find(|&&w| w > detector_core::capacity::MAX_LAYER_WIDTH)
        {
            return Err(ConfigError::domain(format!(
                "AVRIL config: hidden width {w} exceeds the device's MAX_LAYER_WIDTH {}",
                detector_core::capacity::MAX_LAYER_WIDTH
            )));
        }
        if self.hidden.len() + 1 > detector_core::capacity::MAX_LAYERS {
            return Err(ConfigError::domain(format!(
                "AVRIL config: {} hidden layers exceed the device's MAX_LAYERS {} (with the output)",
                self.hidden.len(),
                detector_core::capacity::MAX_LAYERS
            )));
        }
        if self.batch_size < 2 {
            return Err(ConfigError::domain(
                "AVRIL config: batch_size must be ≥ 2 (the regulariser needs a variance)",
            ));
        }
        if self.max_epochs == 0 {
            return Err(ConfigError::domain("AVRIL config: max_epochs must be ≥ 1"));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers() {
        let c = AvrilConfig::default();
        assert_eq!(c.prior, Prior::Beta { a: 5.0, b: 1.5 });
        assert_eq!(
            (c.gamma, c.lambda, c.psi, c.target_variance),
            (0.5, 0.5, 1.0, 0.01)
        );
        assert_eq!((c.learning_rate, c.batch_size), (1e-4, 64));
        assert_eq!(c.hidden, vec![64, 64]);
        assert_eq!(AvrilConfig::lift().prior, Prior::Beta { a: 15.0, b: 1.5 });
        c.validate().unwrap();
    }

    #[test]
    fn toml_roundtrip_and_partial_files() {
        let c = AvrilConfig {
            prior: Prior::STANDARD_NORMAL,
            td_mapping: TdMapping::SigmoidBeta,
            seed: 42,
            ..AvrilConfig::default()
        };
        let text = c.to_toml_string();
        assert_eq!(AvrilConfig::from_toml_str(&text).unwrap(), c);
        let partial = "gamma = 1.0\n[prior]\nkind = \"beta\"\na = 15.0\nb = 1.5\n";
        let p = AvrilConfig::from_toml_str(partial).unwrap();
        assert_eq!(p.prior, Prior::LIFT);
        assert_eq!(p.gamma, 1.0);
        assert_eq!(p.lambda, 0.5);
    }

    #[test]
    fn bad_configs_are_refused_with_the_field_named() {
        let err = AvrilConfig::from_toml_str("lambda = -1.0")
            .unwrap_err()
            .to_string();
        assert!(err.contains("lambda"), "{err}");
        let err = AvrilConfig::from_toml_str("[prior]\nkind = \"beta\"\na = 0.0\nb = 1.0")
            .unwrap_err()
            .to_string();
        assert!(err.contains("prior.a"), "{err}");
        let err = AvrilConfig::from_toml_str("batch_size = 1")
            .unwrap_err()
            .to_string();
        assert!(err.contains("batch_size"), "{err}");
        let err = AvrilConfig::from_toml_str("lamda = 0.5")
            .unwrap_err()
            .to_string();
        assert!(err.contains("lamda"), "{err}");
        let err = AvrilConfig::from_toml_file(std::path::Path::new("/nonexistent/avril.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/avril.toml"), "{err}");
        let err = AvrilConfig::from_toml_str("hidden = [64, 4096]")
            .unwrap_err()
            .to_string();
        assert!(err.contains("MAX_LAYER_WIDTH"), "{err}");
    }
}
