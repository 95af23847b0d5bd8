//! The pipeline configuration: collection, protocol, the four methods and the alarm study.
//! Two built-in profiles: `paper` (the paper's protocol: 1000 episodes per set, 20 rounds of
//! 500/500 with 100 validation episodes) and `quick` (the same protocol scaled down to fit a
//! few minutes on 2 cores). A TOML file given with `--config` is merged over the chosen
//! profile: any key it sets wins, every other key keeps the profile's value.

use serde::{Deserialize, Serialize};

use crate::avril::{AvrilConfig, Prior};
use crate::collect::ControllerKind;
use crate::error::ConfigError;
use crate::lstm_ae::LstmAeConfig;
use crate::method::knn::KnnConfig;
use crate::method::mahalanobis::MahalanobisConfig;
pub use crate::method::ocsvm::OcSvmSection;
use crate::method::Method;
use crate::ocsvm::{KernelKind, OcSvmConfig};

/// A built-in profile.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Profile {
    /// Scaled-down protocol (minutes).
    Quick,
    /// The paper's protocol.
    Paper,
}

/// Episode collection.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollectSection {
    /// Episodes per set (normal, each fault kind).
    pub episodes: usize,
    /// Controller; absent: `sac` when `models/<task>_policy.safetensors` exists, else scripted.
    pub controller: Option<ControllerKind>,
    /// Collection seed.
    pub seed: u64,
    /// Control steps per episode (absent: sim-host's 100).
    pub horizon: Option<usize>,
    /// Folder of the shipped policies.
    pub models_dir: String,
    /// Reuse episode files found in the run folder's `data/` instead of simulating again.
    pub reuse: bool,
    /// The exogenous sensor for training and evaluation alike: `clean` or `realistic` (noise,
    /// per-episode bias, CAN quantization).
    pub sensor: crate::collect::SensorProfile,
    /// sim-host's environment preset: `paper` (the paper's world) or `realistic` (the Panda's
    /// joint velocity limits enforced by a protective stop, a floor under the table). Not
    /// written when `paper`, so a paper-preset configuration prints (and resumes) as before.
    #[serde(skip_serializing_if = "sim_host::EnvPreset::is_paper")]
    pub env_preset: sim_host::EnvPreset,
    /// Fault kinds collected and evaluated, one faulty set each (sim-host's library, default
    /// parameters; `sensor_dropout` is the monitor's link check, not a reward's: refused).
    pub faults: Vec<sim_host::FaultKind>,
    /// The kinds choices may ever have been made looking at ("development" kinds: the paper's
    /// two, which this project's earlier work looked at); every other configured kind is
    /// reported only, and the report marks it. The selection sees no fault of either group.
    pub development_faults: Vec<sim_host::FaultKind>,
    /// Fault parameters for every faulty set, a value (`gain = 0.3`) or a range drawn per
    /// episode (`offset_nm = "2..8"`): `gain`, `offset_nm`, `period_steps`,
    /// `delay_physics_steps`, `viscous`, `coulomb_nm`, `drift_per_step`; unset: each kind's
    /// default. Each set field must be read by a configured kind.
    pub params: sim_host::ParamRanges,
}

impl Default for CollectSection {
    fn default() -> Self {
        Self {
            episodes: 1000,
            controller: None,
            seed: 0,
            horizon: None,
            models_dir: "models".into(),
            reuse: true,
            sensor: crate::collect::SensorProfile::Clean,
            env_preset: sim_host::EnvPreset::Paper,
            faults: crate::collect::FAULT_KINDS.to_vec(),
            development_faults: crate::collect::FAULT_KINDS.to_vec(),
            params: sim_host::ParamRanges::default(),
        }
    }
}

/// The evaluation protocol.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ProtocolSection {
    /// Rounds with distinct seeds (the paper: 20).
    pub rounds: usize,
    /// Index of the first round this run evaluates: a run can be one slice of the protocol
    /// (rounds `first_round..first_round + rounds`), and `host-trainer merge` joins slices into
    /// the run a single invocation would have produced.
    pub first_round: usize,
    /// Seed of round 0; round r uses `seed + r`.
    pub seed: u64,
    /// Normal episodes for training + validation per round (the paper: 500).
    pub train_episodes: usize,
    /// Of those, validation episodes (the paper: 100); OC-SVM trains on all of them.
    pub val_episodes: usize,
    /// Held-out normal episodes for evaluation per round (the paper: the other 500).
    pub eval_episodes: usize,
    /// Window of r_a (Eq. 6): 3.
    pub window: usize,
    /// Latest injection step T of AUC_a (Eq. 7): 5.
    pub latest_injection: u32,
    /// Worker threads for the (task, method) trainings of a round.
    pub threads: usize,
    /// Per-window scores saved for windows starting at t < this (0: all windows).
    pub save_windows: usize,
    /// The methods evaluated, in table order (keys of `Method`).
    pub methods: Vec<Method>,
}

impl Default for ProtocolSection {
    fn default() -> Self {
        Self {
            rounds: 20,
            first_round: 0,
            seed: 0,
            train_episodes: 500,
            val_episodes: 100,
            eval_episodes: 500,
            window: crate::metrics::WINDOW,
            latest_injection: crate::metrics::LATEST_INJECTION,
            threads: crate::collect::default_threads(),
            save_windows: 16,
            methods: Method::ALL.to_vec(),
        }
    }
}

/// AVRIL: one training configuration, the per-task Beta priors and the ablation prior.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AvrilSection {
    /// Training configuration (its `prior` and `seed` are set per task and round).
    pub train: AvrilConfig,
    /// Door prior (the paper: Beta(5, 1.5)).
    pub door_prior: Prior,
    /// Lift prior (the paper: Beta(15, 1.5)).
    pub lift_prior: Prior,
    /// The "no expert knowledge" ablation prior (the paper: N(0, 1)).
    pub ablation_prior: Prior,
}

impl Default for AvrilSection {
    fn default() -> Self {
        Self {
            // The pipeline's AVRIL adds the state-contrast term (beyond the paper, κ = 1 and
            // σ = 1, the unit values); the method `avril_beta_paper` runs the paper's loss.
            train: AvrilConfig {
                progress: false,
                contrast_weight: 1.0,
                contrast_noise: 1.0,
                ..AvrilConfig::default()
            },
            door_prior: Prior::DOOR,
            lift_prior: Prior::LIFT,
            ablation_prior: Prior::STANDARD_NORMAL,
        }
    }
}

/// The alarm study (beyond the paper).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlarmSection {
    /// Target false-alarm rate per judged window on normal validation data.
    pub false_alarm_rate: f64,
    /// Detection horizon in control steps (the paper's goal: 3).
    pub horizon: usize,
}

impl Default for AlarmSection {
    fn default() -> Self {
        Self {
            false_alarm_rate: 0.05,
            horizon: 3,
        }
    }
}

/// Everything `pipeline` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// The profile these values started from.
    pub profile: Profile,
    /// Collection.
    pub collect: CollectSection,
    /// Protocol.
    pub protocol: ProtocolSection,
    /// AVRIL.
    pub avril: AvrilSection,
    /// OC-SVM, polynomial kernel (the paper's baseline; both readings of Eq. 8).
    pub ocsvm: OcSvmSection,
    /// OC-SVM, RBF kernel.
    pub ocsvm_rbf: OcSvmSection,
    /// k-NN distance.
    pub knn: KnnConfig,
    /// Mahalanobis distance, Ledoit–Wolf covariance.
    pub mahalanobis: MahalanobisConfig,
    /// LSTM-AE.
    pub lstm_ae: LstmAeConfig,
    /// Model selection on normal episodes only (`experiment::selection`).
    pub selection: super::selection::SelectionSection,
    /// Alarm study.
    pub alarm: AlarmSection,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl PipelineConfig {
    /// The paper's protocol.
    pub fn paper() -> Self {
        Self {
            profile: Profile::Paper,
            collect: CollectSection::default(),
            protocol: ProtocolSection::default(),
            avril: AvrilSection::default(),
            ocsvm: OcSvmSection::default(),
            ocsvm_rbf: OcSvmSection {
                // scikit-learn's `OneClassSVM()` as its users start: RBF, γ "scale", ν 0.5.
                svm: OcSvmConfig {
                    kernel: KernelKind::Rbf,
                    nu: 0.5,
                    ..OcSvmConfig::default()
                },
                ..OcSvmSection::default()
            },
            knn: KnnConfig::default(),
            mahalanobis: MahalanobisConfig::default(),
            lstm_ae: LstmAeConfig::default(),
            selection: super::selection::SelectionSection::default(),
            alarm: AlarmSection::default(),
        }
    }

    /// The protocol scaled down: 100 episodes per set, 3 rounds of 50 (10 validation) / 50,
    /// shorter trainings (AVRIL: lr 1e-3, batch 128, ≤ 40 epochs, patience 5; LSTM-AE ≤ 30
    /// epochs, patience 5; OC-SVM on 1500 observations).
    pub fn quick() -> Self {
        let mut c = Self::paper();
        c.profile = Profile::Quick;
        c.collect.episodes = 100;
        c.protocol.rounds = 3;
        c.protocol.train_episodes = 50;
        c.protocol.val_episodes = 10;
        c.protocol.eval_episodes = 50;
        c.protocol.save_windows = 0;
        c.avril.train.max_epochs = 40;
        c.avril.train.patience = 5;
        c.avril.train.batch_size = 128;
        c.avril.train.learning_rate = 1e-3;
        c.ocsvm.max_points = 1500;
        c.ocsvm_rbf.max_points = 1500;
        c.lstm_ae.max_epochs = 30;
        c.lstm_ae.patience = 5;
        c.selection.holdout_episodes = 10;
        c
    }

    /// The built-in profile.
    pub fn profile(p: Profile) -> Self {
        match p {
            Profile::Quick => Self::quick(),
            Profile::Paper => Self::paper(),
        }
    }

    /// The input of AVRIL and every per-step baseline (the LSTM-AE reads sequences already).
    pub fn set_state(&mut self, state: crate::method::StateKind) {
        self.avril.train.state = state;
        self.ocsvm.state = state;
        self.ocsvm_rbf.state = state;
        self.knn.state = state;
        self.mahalanobis.state = state;
    }

    /// `base` with the keys of the TOML `text` merged over it (tables merge key by key).
    pub fn merge_toml(base: &Self, text: &str) -> Result<Self, ConfigError> {
        let over: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::parse("config", e))?;
        let mut value = toml::Value::try_from(base)?;
        merge(&mut value, toml::Value::Table(over));
        let cfg: Self = value
            .try_into()
            .map_err(|e| ConfigError::parse("config", e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The configuration as TOML.
    pub fn to_toml_string(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_else(|e| format!("# not serialisable: {e}\n"))
    }

    /// Checks the protocol fits the data and every section is in its domain.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let p = &self.protocol;
        if self.collect.episodes == 0 {
            return Err(ConfigError::domain("collect.episodes must be at least 1"));
        }
        if p.rounds == 0 || p.threads == 0 || p.window == 0 {
            return Err(ConfigError::domain(
                "protocol.rounds, threads and window must be at least 1",
            ));
        }
        if p.val_episodes == 0 || p.val_episodes >= p.train_episodes {
            return Err(ConfigError::domain(format!(
                "protocol.val_episodes ({}) must be in 1..train_episodes ({})",
                p.val_episodes, p.train_episodes
            )));
        }
        if p.eval_episodes == 0 || p.train_episodes + p.eval_episodes > self.collect.episodes {
            return Err(ConfigError::domain(format!(
                "train_episodes + eval_episodes ({} + {}) exceed the {} normal episodes",
                p.train_episodes, p.eval_episodes, self.collect.episodes
            )));
        }
        if p.latest_injection == 0 {
            return Err(ConfigError::domain(
                "protocol.latest_injection must be at least 1",
            ));
        }
        let faults = &self.collect.faults;
        if faults.is_empty() {
            return Err(ConfigError::domain(
                "collect.faults must name at least one fault kind",
            ));
        }
        if let Some(k) = faults
            .iter()
            .find(|&&k| k == sim_host::FaultKind::SensorDropout)
        {
            return Err(ConfigError::domain(format!(
                "collect.faults: {} leaves a node silent: the monitor reports it as degraded \
                 (its link check), there is no reward to score",
                k.name()
            )));
        }
        for (key, list) in [
            ("faults", faults),
            ("development_faults", &self.collect.development_faults),
        ] {
            if let Some((i, k)) = list
                .iter()
                .enumerate()
                .find(|(i, k)| list[..*i].contains(k))
            {
                return Err(ConfigError::domain(format!(
                    "collect.{key} lists {} twice (entry {})",
                    k.name(),
                    i + 1
                )));
            }
        }
        let params = &self.collect.params;
        for &k in faults {
            params
                .check(k)
                .map_err(|e| ConfigError::domain(format!("collect.params ({}): {e}", k.name())))?;
        }
        let unread = faults
            .iter()
            .map(|&k| params.unused_by(k))
            .reduce(|a, b| a.into_iter().filter(|n| b.contains(n)).collect())
            .unwrap_or_default();
        if !unread.is_empty() {
            return Err(ConfigError::domain(format!(
                "collect.params: no configured fault kind reads {}",
                unread.join(", ")
            )));
        }
        if !(self.alarm.false_alarm_rate > 0.0 && self.alarm.false_alarm_rate < 1.0) {
            return Err(ConfigError::domain(
                "alarm.false_alarm_rate must be in (0, 1)",
            ));
        }
        if self.alarm.horizon == 0 {
            return Err(ConfigError::domain("alarm.horizon must be at least 1"));
        }
        if self.ocsvm.max_points < 2 || self.ocsvm_rbf.max_points < 2 {
            return Err(ConfigError::domain(
                "ocsvm.max_points and ocsvm_rbf.max_points must be at least 2",
            ));
        }
        if self.knn.k == 0 {
            return Err(ConfigError::domain("knn.k must be at least 1"));
        }
        self.selection.validate()?;
        if self.selection.enabled
            && self.selection.holdout_episodes + 2 > p.train_episodes - p.val_episodes
        {
            return Err(ConfigError::domain(format!(
                "selection.holdout_episodes ({}) must leave at least 2 of the {} training episodes",
                self.selection.holdout_episodes,
                p.train_episodes - p.val_episodes
            )));
        }
        if p.methods.is_empty() {
            return Err(ConfigError::domain(
                "protocol.methods must name at least one method",
            ));
        }
        for prior in [
            self.avril.door_prior,
            self.avril.lift_prior,
            self.avril.ablation_prior,
        ] {
            AvrilConfig {
                prior,
                ..self.avril.train.clone()
            }
            .validate()?;
        }
        Ok(())
    }
}

pub(crate) fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profiles_are_valid_and_roundtrip() {
        for p in [Profile::Quick, Profile::Paper] {
            let c = PipelineConfig::profile(p);
            c.validate().unwrap();
            let back = PipelineConfig::merge_toml(&c, &c.to_toml_string()).unwrap();
            assert_eq!(back, c);
        }
        let paper = PipelineConfig::paper();
        assert_eq!(paper.collect.episodes, 1000);
        assert_eq!(paper.protocol.rounds, 20);
        assert_eq!(
            (paper.protocol.train_episodes, paper.protocol.val_episodes),
            (500, 100)
        );
    }

    #[test]
    fn merge_overrides_only_given_keys() {
        let c = PipelineConfig::merge_toml(
            &PipelineConfig::quick(),
            "[protocol]\nrounds = 2\n[avril.train]\nlambda = 1.0\n",
        )
        .unwrap();
        assert_eq!(c.protocol.rounds, 2);
        assert_eq!(c.avril.train.lambda, 1.0);
        assert_eq!(c.protocol.train_episodes, 50);
        assert!(PipelineConfig::merge_toml(&c, "[protocol]\nbogus = 1\n").is_err());
        assert!(PipelineConfig::merge_toml(&c, "[protocol]\neval_episodes = 500\n").is_err());
        assert!(PipelineConfig::merge_toml(&c, "not toml [").is_err());
    }

    #[test]
    fn the_env_preset_is_configurable_and_paper_by_default() {
        let base = PipelineConfig::profile(Profile::Quick);
        assert_eq!(base.collect.env_preset, sim_host::EnvPreset::Paper);
        // the paper preset writes no key: configurations print (and resume) as before
        assert!(!base.to_toml_string().contains("env_preset"));
        let c =
            PipelineConfig::merge_toml(&base, "[collect]\nenv_preset = \"realistic\"\n").unwrap();
        assert_eq!(c.collect.env_preset, sim_host::EnvPreset::Realistic);
        let back = PipelineConfig::merge_toml(&base, &c.to_toml_string()).unwrap();
        assert_eq!(back, c);
        assert!(PipelineConfig::merge_toml(&base, "[collect]\nenv_preset = \"mars\"\n").is_err());
    }

    #[test]
    fn fault_kinds_are_checked() {
        let base = PipelineConfig::profile(Profile::Quick);
        assert_eq!(base.collect.faults, crate::collect::FAULT_KINDS.to_vec());
        for (toml, why) in [
            ("[collect]\nfaults = []\n", "at least one"),
            ("[collect]\nfaults = [\"sensor_dropout\"]\n", "degraded"),
            (
                "[collect]\nfaults = [\"torque_offset\", \"torque_offset\"]\n",
                "twice",
            ),
            (
                "[collect]\ndevelopment_faults = [\"stuck_at_zero\", \"stuck_at_zero\"]\n",
                "development_faults lists",
            ),
        ] {
            let err = PipelineConfig::merge_toml(&base, toml)
                .and_then(|c| c.validate())
                .unwrap_err()
                .to_string();
            assert!(err.contains(why), "{toml}: {err}");
        }
        assert!(PipelineConfig::merge_toml(&base, "[collect]\nfaults = [\"bogus\"]\n").is_err());
    }

    #[test]
    fn fault_parameters_come_from_the_config() {
        let base = PipelineConfig::profile(Profile::Quick);
        let c = PipelineConfig::merge_toml(
            &base,
            "[collect]\nfaults = [\"torque_offset\", \"partial_torque_loss\"]\n\
             [collect.params]\noffset_nm = \"2..8\"\ngain = 0.3\n",
        )
        .unwrap();
        let p = &c.collect.params;
        assert_eq!(
            (p.offset_nm.unwrap().lo, p.offset_nm.unwrap().hi),
            (2.0, 8.0)
        );
        assert_eq!((p.gain.unwrap().lo, p.gain.unwrap().hi), (0.3, 0.3));
        // Written out and read back (`--print-config`), the values stay.
        let back = PipelineConfig::merge_toml(&base, &c.to_toml_string()).unwrap();
        assert_eq!(back.collect.params, c.collect.params);
        for (toml, why) in [
            (
                "[collect]\nfaults = [\"partial_torque_loss\"]\nparams = { gain = 1.5 }\n",
                "collect.params (partial_torque_loss)",
            ),
            (
                "[collect]\nparams = { gain = 0.5 }\n",
                "no configured fault kind reads gain",
            ),
            (
                "[collect]\nparams = { gain = \"0.8..0.2\" }\n",
                "empty range",
            ),
            ("[collect]\nparams = { bogus = 1 }\n", "bogus"),
        ] {
            let err = PipelineConfig::merge_toml(&base, toml)
                .and_then(|c| c.validate())
                .unwrap_err()
                .to_string();
            assert!(err.contains(why), "{toml}: {err}");
        }
    }

    #[test]
    fn the_fault_library_config_names_every_scorable_kind() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let text = std::fs::read_to_string(dir.join("pipeline-fault-library.toml")).unwrap();
        let c =
            PipelineConfig::merge_toml(&PipelineConfig::profile(Profile::Quick), &text).unwrap();
        c.validate().unwrap();
        let want: Vec<sim_host::FaultKind> = sim_host::FaultKind::ALL
            .into_iter()
            .filter(|&k| k != sim_host::FaultKind::SensorDropout)
            .collect();
        assert_eq!(c.collect.faults, want);
        assert_eq!(
            c.collect.development_faults,
            crate::collect::FAULT_KINDS.to_vec(),
            "the seven new kinds are reported only"
        );
    }

    #[test]
    fn shipped_configs_parse() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        for (file, profile) in [
            ("pipeline.toml", Profile::Paper),
            ("pipeline-quick.toml", Profile::Quick),
        ] {
            let text = std::fs::read_to_string(dir.join(file)).unwrap();
            let base = PipelineConfig::profile(profile);
            let c = PipelineConfig::merge_toml(&base, &text).unwrap();
            assert_eq!(c, base, "{file} is not the {profile:?} profile written out");
        }
    }
}
