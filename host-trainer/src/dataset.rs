//! Episodes the detector learns from, their transitions, and the episode files.
//!
//! **One format.** Episode files are sim-host's (`sim_host::dataset`, tag
//! `sim-host-episodes/1`: N episodes of equal length T stacked, `exo_initial` [N,19], `exo`
//! [N,T,19], `discrete_actions` u8 [N,T,7], rewards, torques, fault labels, and the metadata
//! `task`, `config`, `config_hash`, `episodes`, plus free-form attributes such as `controller`).
//! sim-host owns the layout and the only reader and writer; this module converts.
//!
//! An [`Episode`] is the detector's in-memory view of one `EpisodeRecord`: per control step
//! `t`, the observation `exo[t]` (19 values, [`detector_core::OBS_DIM`]) in which the
//! discretized action `actions[t]` (per joint 0 = counter-clockwise, 1 = no torque,
//! 2 = clockwise) was taken. So `exo[0]` is the record's `exo_initial` and `exo[t]` for
//! t ≥ 1 is the record's `exo[t − 1]` (the observation after step t − 1); the record's last
//! observation (after the final step, when no action follows) is not part of the view.
//! A fault injected at step `t` (`FaultInfo::injection_step` = sim-host's `start_step`)
//! corrupts the torque of `actions[t]` onwards, so `exo[t + 1]` is the first observation it can
//! change.

use std::collections::BTreeMap;
use std::path::Path;

use safetensors::tensor::SafeTensors;
use serde::{Deserialize, Serialize};
use sim_host::dataset::EpisodeRecord;
use sim_host::{EnvConfig, Task};

/// The two fault kinds of the paper (sim-host's type: one definition for the workspace).
pub use sim_host::FaultKind;

/// Length of one exogenous observation.
pub const OBS_DIM: usize = detector_core::OBS_DIM;
/// Number of arm joints, each with one discretized action.
pub const N_JOINTS: usize = 7;
/// Discrete torque directions per joint: counter-clockwise, none, clockwise.
pub const N_DIRECTIONS: usize = 3;

const _: () = assert!(OBS_DIM == sim_host::EXO_DIM);

/// Which fault an episode carries and from when.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultInfo {
    /// Fault kind.
    pub kind: FaultKind,
    /// Faulty joints, 0-based.
    pub joints: Vec<u8>,
    /// First control step (0-based index into the episode) whose torque is faulty.
    pub injection_step: u32,
}

/// One episode as the detector sees it: exogenous observations, discretized actions, fault
/// label, seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    /// Observation per control step.
    pub exo: Vec<[f32; OBS_DIM]>,
    /// Per-joint torque direction (0/1/2) per control step, same length as `exo`.
    pub actions: Vec<[u8; N_JOINTS]>,
    /// `None` for normal operation.
    pub fault: Option<FaultInfo>,
    /// Whether the task succeeded at the end of the episode.
    pub success: bool,
    /// Seed the simulator was reset with.
    pub seed: u64,
}

/// A pair of adjacent steps `(o_t, a_t, o_{t+1}, a_{t+1})`, AVRIL's unit of training data.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// o_t.
    pub obs: [f32; OBS_DIM],
    /// a_t.
    pub action: [u8; N_JOINTS],
    /// o_{t+1}.
    pub next_obs: [f32; OBS_DIM],
    /// a_{t+1}.
    pub next_action: [u8; N_JOINTS],
}

/// Why a set of episodes could not be read, written or used.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// File system error.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The safetensors container is malformed.
    #[error("not a valid safetensors file: {0}")]
    SafeTensors(#[from] safetensors::SafeTensorError),
    /// sim-host's reader or writer refused the file or the records.
    #[error("episode file: {0}")]
    Format(String),
    /// An episode is internally inconsistent.
    #[error("episode {index}: {reason}")]
    BadEpisode {
        /// Position in the set.
        index: usize,
        /// What is wrong.
        reason: EpisodeError,
    },
}

/// What is inconsistent in an episode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EpisodeError {
    /// Observations and actions differ in number.
    #[error("{observations} observations but {actions} actions")]
    Lengths {
        /// Observations.
        observations: usize,
        /// Actions.
        actions: usize,
    },
    /// An action value outside 0..3 at this step.
    #[error("action at step {0} is outside 0..3")]
    Action(usize),
    /// A non-finite observation at this step.
    #[error("observation at step {0} is not finite")]
    NonFinite(usize),
    /// The faulty joints are not a non-empty subset of the arm's.
    #[error("faulty joints {0:?} not a non-empty subset of 0..7")]
    Joints(Vec<u8>),
}

impl From<sim_host::dataset::DatasetError> for DatasetError {
    fn from(e: sim_host::dataset::DatasetError) -> Self {
        DatasetError::Format(e.to_string())
    }
}

/// The content of one episode file: sim-host's records, the environment configuration and
/// the free-form attributes (controller, collection seed, …).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeSet {
    /// Metadata other than the format's own keys (`format`, `config`, `episodes`); `task` and
    /// `config_hash` are kept here when read.
    pub attrs: BTreeMap<String, String>,
    /// The environment configuration the episodes were recorded with.
    pub config: EnvConfig,
    /// The recorded episodes, in file order.
    pub records: Vec<EpisodeRecord>,
}

impl Default for EpisodeSet {
    fn default() -> Self {
        Self {
            attrs: BTreeMap::new(),
            config: EnvConfig::new(Task::Door),
            records: Vec::new(),
        }
    }
}

impl EpisodeSet {
    /// The detector's view of every record (see the module docs for the step alignment).
    pub fn episodes(&self) -> Vec<Episode> {
        self.records.iter().map(Episode::from_record).collect()
    }
}

impl From<&sim_host::FaultSpec> for FaultInfo {
    fn from(f: &sim_host::FaultSpec) -> Self {
        FaultInfo {
            kind: f.kind,
            joints: f.joints.iter().map(|&j| j.min(255) as u8).collect(),
            injection_step: f.start_step.min(u32::MAX as usize) as u32,
        }
    }
}

impl Episode {
    /// The detector's view of a sim-host record: `exo = [exo_initial, exo[0], …, exo[T−2]]`,
    /// `actions = discrete_actions`, the fault label and the final success flag.
    pub fn from_record(rec: &EpisodeRecord) -> Episode {
        let n = rec.exo.len().min(rec.discrete_actions.len());
        let exo = if n == 0 {
            Vec::new()
        } else {
            std::iter::once(rec.exo_initial)
                .chain(rec.exo[..n - 1].iter().copied())
                .collect()
        };
        Episode {
            exo,
            actions: rec.discrete_actions[..n].to_vec(),
            fault: rec.fault.as_ref().map(FaultInfo::from),
            success: rec.final_success(),
            seed: rec.seed,
        }
    }

    /// Number of control steps.
    pub fn len(&self) -> usize {
        self.exo.len()
    }

    /// Whether the episode has no step.
    pub fn is_empty(&self) -> bool {
        self.exo.is_empty()
    }

    /// Whether the episode is normal operation (no fault).
    pub fn is_normal(&self) -> bool {
        self.fault.is_none()
    }

    /// Checks equal lengths, actions in 0..3, finite observations, faulty joints in 0..7.
    pub fn validate(&self) -> Result<(), EpisodeError> {
        if self.exo.len() != self.actions.len() {
            return Err(EpisodeError::Lengths {
                observations: self.exo.len(),
                actions: self.actions.len(),
            });
        }
        if let Some(t) = self.actions.iter().position(|a| a.iter().any(|&d| d > 2)) {
            return Err(EpisodeError::Action(t));
        }
        if let Some(t) = self
            .exo
            .iter()
            .position(|o| o.iter().any(|v| !v.is_finite()))
        {
            return Err(EpisodeError::NonFinite(t));
        }
        if let Some(f) = &self.fault {
            if f.joints.is_empty() || f.joints.iter().any(|&j| usize::from(j) >= N_JOINTS) {
                return Err(EpisodeError::Joints(f.joints.clone()));
            }
        }
        Ok(())
    }

    /// The episode's `len − 1` transitions `(o_t, a_t, o_{t+1}, a_{t+1})`.
    pub fn transitions(&self) -> impl Iterator<Item = Transition> + '_ {
        let n = self.exo.len().min(self.actions.len());
        (0..n.saturating_sub(1)).map(move |t| Transition {
            obs: self.exo[t],
            action: self.actions[t],
            next_obs: self.exo[t + 1],
            next_action: self.actions[t + 1],
        })
    }
}

/// All transitions of the given episodes, in episode then step order.
pub fn transitions(episodes: &[Episode]) -> Vec<Transition> {
    episodes.iter().flat_map(Episode::transitions).collect()
}

fn io_err(path: &Path, source: std::io::Error) -> DatasetError {
    DatasetError::Io {
        path: path.display().to_string(),
        source,
    }
}

/// Serialises a set to sim-host's file format (its writer), with `attrs` as extra metadata.
pub fn episodes_to_bytes(set: &EpisodeSet) -> Result<Vec<u8>, DatasetError> {
    let mut attrs = set.attrs.clone();
    // `task` and `config_hash` are rewritten by the writer from the config.
    attrs.remove("task");
    attrs.remove("config_hash");
    Ok(sim_host::dataset::episodes_to_bytes_with_attrs(
        &set.config,
        &set.records,
        &attrs,
    )?)
}

/// Parses a sim-host episode file (its reader); every episode's view is validated.
pub fn episodes_from_bytes(bytes: &[u8]) -> Result<EpisodeSet, DatasetError> {
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    let mut attrs: BTreeMap<String, String> = header
        .metadata()
        .clone()
        .unwrap_or_default()
        .into_iter()
        .collect();
    for key in ["format", "config", "episodes"] {
        attrs.remove(key);
    }
    let (config, records) = sim_host::dataset::read_episodes(bytes)?;
    for (index, rec) in records.iter().enumerate() {
        Episode::from_record(rec)
            .validate()
            .map_err(|reason| DatasetError::BadEpisode { index, reason })?;
    }
    Ok(EpisodeSet {
        attrs,
        config,
        records,
    })
}

/// Writes a set of episodes to a safetensors file (sim-host's format).
pub fn write_episodes(path: &Path, set: &EpisodeSet) -> Result<(), DatasetError> {
    let bytes = episodes_to_bytes(set)?;
    sim_host::atomic_file::write_atomic(path, bytes).map_err(|e| io_err(path, e))
}

/// Reads a set of episodes from a safetensors file (sim-host's format).
pub fn read_episodes(path: &Path) -> Result<EpisodeSet, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    episodes_from_bytes(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;
    use sim_host::dataset::record_episode;
    use sim_host::{Env, FaultSpec};

    fn episode(len: usize, seed: u64, fault: Option<FaultInfo>) -> Episode {
        Episode {
            exo: (0..len)
                .map(|t| std::array::from_fn(|i| (seed as f32) + t as f32 * 0.5 + i as f32 * 0.01))
                .collect(),
            actions: (0..len)
                .map(|t| std::array::from_fn(|j| ((t + j) % 3) as u8))
                .collect(),
            fault,
            success: seed % 2 == 0,
            seed,
        }
    }

    /// Two short simulated Lift episodes (horizon 4), the second with a fault.
    fn sample_set() -> EpisodeSet {
        let mut config = EnvConfig::new(Task::Lift);
        config.horizon = 4;
        let mut env = Env::new(config.clone()).unwrap();
        let a =
            record_episode(&mut env, 10, None, |_| [0.3, 0.0, -0.2, 0.0, 0.0, 0.0, 1.0]).unwrap();
        let fault = FaultSpec::new(FaultKind::StuckAtConstant, vec![0, 5], 2);
        let b = record_episode(&mut env, 11, Some(fault), |_| {
            [0.0, 0.4, 0.0, 0.0, 0.0, 0.0, 1.0]
        })
        .unwrap();
        let mut attrs = BTreeMap::new();
        attrs.insert("controller".to_string(), "test".to_string());
        EpisodeSet {
            attrs,
            config,
            records: vec![a, b],
        }
    }

    #[test]
    fn transitions_pair_adjacent_steps() {
        let ep = episode(4, 1, None);
        let ts: Vec<_> = ep.transitions().collect();
        assert_eq!(ts.len(), 3);
        for (t, tr) in ts.iter().enumerate() {
            assert_eq!(tr.obs, ep.exo[t]);
            assert_eq!(tr.action, ep.actions[t]);
            assert_eq!(tr.next_obs, ep.exo[t + 1]);
            assert_eq!(tr.next_action, ep.actions[t + 1]);
        }
        assert_eq!(episode(1, 1, None).transitions().count(), 0);
        assert_eq!(episode(0, 1, None).transitions().count(), 0);
        assert_eq!(
            transitions(&[episode(4, 1, None), episode(6, 2, None)]).len(),
            3 + 5
        );
    }

    #[test]
    fn view_aligns_observations_with_the_actions_taken_in_them() {
        let set = sample_set();
        let eps = set.episodes();
        for (rec, ep) in set.records.iter().zip(&eps) {
            assert_eq!(ep.len(), rec.len());
            assert_eq!(ep.exo[0], rec.exo_initial);
            for t in 1..ep.len() {
                assert_eq!(ep.exo[t], rec.exo[t - 1]);
            }
            assert_eq!(ep.actions, rec.discrete_actions);
            assert_eq!(ep.seed, rec.seed);
            assert_eq!(ep.success, rec.final_success());
            assert!(ep.validate().is_ok());
        }
        assert!(eps[0].is_normal());
        let f = eps[1].fault.as_ref().unwrap();
        assert_eq!(f.kind, FaultKind::StuckAtConstant);
        assert_eq!(f.joints, vec![0, 5]);
        assert_eq!(f.injection_step, 2);
    }

    #[test]
    fn roundtrip_keeps_everything() {
        let set = sample_set();
        let bytes = episodes_to_bytes(&set).unwrap();
        let back = episodes_from_bytes(&bytes).unwrap();
        assert_eq!(back.records, set.records);
        assert_eq!(back.config, set.config);
        assert_eq!(back.attrs["controller"], "test");
        assert_eq!(back.attrs["task"], "lift");
        assert!(back.attrs.contains_key("config_hash"));
        let dir = std::env::temp_dir().join(format!("ht-dataset-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("eps.safetensors");
        write_episodes(&path, &set).unwrap();
        let again = read_episodes(&path).unwrap();
        assert_eq!(again.episodes(), set.episodes());
        // Writing what was read gives the same records again.
        assert_eq!(
            episodes_from_bytes(&episodes_to_bytes(&again).unwrap())
                .unwrap()
                .records,
            set.records
        );
        std::fs::remove_dir_all(&dir).unwrap();
        // An empty set is a valid file.
        let empty = episodes_to_bytes(&EpisodeSet::default()).unwrap();
        assert!(episodes_from_bytes(&empty).unwrap().records.is_empty());
    }

    #[test]
    fn refuses_bad_input() {
        let mut bad = sample_set();
        bad.records[1].exo.pop();
        assert!(episodes_to_bytes(&bad).is_err());
        let mut bad = sample_set();
        bad.attrs.insert("episodes".into(), "[]".into());
        assert!(matches!(
            episodes_to_bytes(&bad),
            Err(DatasetError::Format(_))
        ));
        let mut bad = sample_set();
        bad.records[0].discrete_actions[1][2] = 3;
        let bytes = episodes_to_bytes(&bad).unwrap();
        assert!(matches!(
            episodes_from_bytes(&bytes),
            Err(DatasetError::BadEpisode { index: 0, .. })
        ));
        let mut e = episode(3, 0, None);
        e.exo[1][0] = f32::NAN;
        assert!(e.validate().is_err());

        let bytes = episodes_to_bytes(&sample_set()).unwrap();
        assert!(episodes_from_bytes(&bytes[..bytes.len() - 3]).is_err());
        assert!(episodes_from_bytes(b"garbage").is_err());
        let missing = read_episodes(Path::new("/nonexistent/eps.safetensors")).unwrap_err();
        assert!(missing.to_string().contains("/nonexistent"), "{missing}");
    }
}
