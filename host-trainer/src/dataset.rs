//! Episodes the detector learns from, their transitions, and their safetensors file format.
//!
//! An [`Episode`] is one run of the maneuver as the exogenous detector sees it: per control step
//! `t`, the observation `exo[t]` (19 values, [`detector_core::OBS_DIM`]) and the discretized
//! action `actions[t]` (per joint 0 = counter-clockwise, 1 = no torque, 2 = clockwise).
//! `exo[t]` is the observation in which `actions[t]` was taken. A fault injected at step `t`
//! (`FaultInfo::injection_step`, 0-based like sim-host's `start_step`) corrupts the torque of
//! `actions[t]` onwards, so `exo[t + 1]` is the first observation it can change.
//!
//! # File format (`*.safetensors`), version 1
//! Readable with `safetensors.numpy.load_file` plus the header's metadata:
//! - tensor `exo`: F32 `[S, 19]`, all episodes' observations concatenated in order;
//! - tensor `actions`: U8 `[S, 7]`, the same steps' actions;
//! - metadata `format` = `"host-trainer/episodes"`, `version` = `"1"`;
//! - metadata `episodes`: a JSON array, one object per episode in order:
//!   `{"len": T, "seed": u64, "success": bool, "fault": null | {"kind": "stuck_at_zero" |
//!   "stuck_at_constant", "joints": [u8], "injection_step": u32}}`; the `len`s sum to `S`;
//! - any other metadata key (task, config hash, …) is kept in [`EpisodeSet::attrs`].
//!
//! [`read_episodes`] is the single place to change when sim-host's writer settles its layout.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

/// Length of one exogenous observation.
pub const OBS_DIM: usize = detector_core::OBS_DIM;
/// Number of arm joints, each with one discretized action.
pub const N_JOINTS: usize = 7;
/// Discrete torque directions per joint: counter-clockwise, none, clockwise.
pub const N_DIRECTIONS: usize = 3;

const FORMAT: &str = "host-trainer/episodes";
const VERSION: &str = "1";

/// The two fault kinds of the paper.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The joints' torque commands become zero.
    StuckAtZero,
    /// The joints' torque commands stick at a random value.
    StuckAtConstant,
}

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

/// One recorded episode: exogenous observations, discretized actions, fault label, seed.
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
    /// The container is valid but its content breaks the format above.
    #[error("bad episode file: {0}")]
    Format(String),
    /// An episode is internally inconsistent.
    #[error("episode {index}: {reason}")]
    BadEpisode {
        /// Position in the set.
        index: usize,
        /// What is wrong.
        reason: String,
    },
}

/// A set of episodes with the file's free-form attributes (task, config hash, …).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct EpisodeSet {
    /// Metadata other than the format's own keys.
    pub attrs: BTreeMap<String, String>,
    /// The episodes, in file order.
    pub episodes: Vec<Episode>,
}

#[derive(Serialize, Deserialize)]
struct EpisodeMeta {
    len: usize,
    seed: u64,
    success: bool,
    fault: Option<FaultInfo>,
}

impl Episode {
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
    pub fn validate(&self) -> Result<(), String> {
        if self.exo.len() != self.actions.len() {
            return Err(format!(
                "{} observations but {} actions",
                self.exo.len(),
                self.actions.len()
            ));
        }
        if let Some(t) = self.actions.iter().position(|a| a.iter().any(|&d| d > 2)) {
            return Err(format!("action at step {t} is outside 0..3"));
        }
        if let Some(t) = self
            .exo
            .iter()
            .position(|o| o.iter().any(|v| !v.is_finite()))
        {
            return Err(format!("observation at step {t} is not finite"));
        }
        if let Some(f) = &self.fault {
            if f.joints.is_empty() || f.joints.iter().any(|&j| usize::from(j) >= N_JOINTS) {
                return Err(format!(
                    "faulty joints {:?} not a non-empty subset of 0..7",
                    f.joints
                ));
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

/// Serialises a set of episodes to the bytes of the format above (every episode validated).
pub fn episodes_to_bytes(set: &EpisodeSet) -> Result<Vec<u8>, DatasetError> {
    let mut meta = Vec::with_capacity(set.episodes.len());
    let mut exo: Vec<u8> = Vec::new();
    let mut actions: Vec<u8> = Vec::new();
    for (index, ep) in set.episodes.iter().enumerate() {
        ep.validate()
            .map_err(|reason| DatasetError::BadEpisode { index, reason })?;
        meta.push(EpisodeMeta {
            len: ep.len(),
            seed: ep.seed,
            success: ep.success,
            fault: ep.fault.clone(),
        });
        exo.extend(ep.exo.iter().flatten().flat_map(|v| v.to_le_bytes()));
        actions.extend(ep.actions.iter().flatten());
    }
    let steps: usize = meta.iter().map(|m| m.len).sum();
    let mut info: HashMap<String, String> = set
        .attrs
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    for key in ["format", "version", "episodes"] {
        if info.contains_key(key) {
            return Err(DatasetError::Format(format!(
                "attribute '{key}' is reserved by the format"
            )));
        }
    }
    info.insert("format".into(), FORMAT.into());
    info.insert("version".into(), VERSION.into());
    info.insert(
        "episodes".into(),
        serde_json::to_string(&meta).map_err(|e| DatasetError::Format(e.to_string()))?,
    );
    let tensors = [
        (
            "exo",
            TensorView::new(Dtype::F32, vec![steps, OBS_DIM], &exo)?,
        ),
        (
            "actions",
            TensorView::new(Dtype::U8, vec![steps, N_JOINTS], &actions)?,
        ),
    ];
    Ok(safetensors::serialize(tensors, Some(info))?)
}

/// Parses the bytes of the format above; every episode is validated.
pub fn episodes_from_bytes(bytes: &[u8]) -> Result<EpisodeSet, DatasetError> {
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    let mut info = header.metadata().clone().unwrap_or_default();
    match info.remove("format").as_deref() {
        Some(FORMAT) => {}
        other => {
            return Err(DatasetError::Format(format!(
                "metadata 'format' is {other:?}, expected \"{FORMAT}\""
            )))
        }
    }
    match info.remove("version").as_deref() {
        Some(VERSION) => {}
        other => {
            return Err(DatasetError::Format(format!(
                "unsupported version {other:?}, this reader knows \"{VERSION}\""
            )))
        }
    }
    let meta: Vec<EpisodeMeta> = serde_json::from_str(
        &info
            .remove("episodes")
            .ok_or_else(|| DatasetError::Format("metadata 'episodes' is missing".into()))?,
    )
    .map_err(|e| DatasetError::Format(format!("metadata 'episodes': {e}")))?;
    let tensors = SafeTensors::deserialize(bytes)?;
    let exo = tensors.tensor("exo")?;
    let actions = tensors.tensor("actions")?;
    let steps: usize = meta.iter().map(|m| m.len).sum();
    check_tensor(&exo, "exo", Dtype::F32, [steps, OBS_DIM])?;
    check_tensor(&actions, "actions", Dtype::U8, [steps, N_JOINTS])?;
    let mut exo_rows = exo.data().chunks_exact(4 * OBS_DIM).map(|row| {
        let mut o = [0.0f32; OBS_DIM];
        for (v, b) in o.iter_mut().zip(row.chunks_exact(4)) {
            *v = f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        }
        o
    });
    let mut act_rows = actions.data().chunks_exact(N_JOINTS).map(|row| {
        let mut a = [0u8; N_JOINTS];
        a.copy_from_slice(row);
        a
    });
    let mut episodes = Vec::with_capacity(meta.len());
    for (index, m) in meta.into_iter().enumerate() {
        let ep = Episode {
            exo: exo_rows.by_ref().take(m.len).collect(),
            actions: act_rows.by_ref().take(m.len).collect(),
            fault: m.fault,
            success: m.success,
            seed: m.seed,
        };
        ep.validate()
            .map_err(|reason| DatasetError::BadEpisode { index, reason })?;
        episodes.push(ep);
    }
    Ok(EpisodeSet {
        attrs: info.into_iter().collect(),
        episodes,
    })
}

fn check_tensor(
    t: &TensorView<'_>,
    name: &str,
    dtype: Dtype,
    shape: [usize; 2],
) -> Result<(), DatasetError> {
    if t.dtype() != dtype || t.shape() != shape {
        return Err(DatasetError::Format(format!(
            "tensor '{name}' is {:?} {:?}, the metadata implies {dtype:?} {shape:?}",
            t.dtype(),
            t.shape()
        )));
    }
    Ok(())
}

/// Writes a set of episodes to a safetensors file.
pub fn write_episodes(path: &Path, set: &EpisodeSet) -> Result<(), DatasetError> {
    let bytes = episodes_to_bytes(set)?;
    std::fs::write(path, bytes).map_err(|e| io_err(path, e))
}

/// Reads a set of episodes from a safetensors file.
pub fn read_episodes(path: &Path) -> Result<EpisodeSet, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| io_err(path, e))?;
    episodes_from_bytes(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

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

    fn sample_set() -> EpisodeSet {
        let mut attrs = BTreeMap::new();
        attrs.insert("task".to_string(), "door".to_string());
        EpisodeSet {
            attrs,
            episodes: vec![
                episode(4, 10, None),
                episode(
                    6,
                    11,
                    Some(FaultInfo {
                        kind: FaultKind::StuckAtConstant,
                        joints: vec![0, 5],
                        injection_step: 3,
                    }),
                ),
                episode(0, 12, None),
            ],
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
        let set = sample_set();
        assert_eq!(transitions(&set.episodes).len(), 3 + 5);
    }

    #[test]
    fn roundtrip_keeps_everything() {
        let set = sample_set();
        let bytes = episodes_to_bytes(&set).unwrap();
        let back = episodes_from_bytes(&bytes).unwrap();
        assert_eq!(back, set);
        let dir = std::env::temp_dir().join(format!("ht-dataset-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("eps.safetensors");
        write_episodes(&path, &set).unwrap();
        assert_eq!(read_episodes(&path).unwrap(), set);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn metadata_is_plain_json() {
        let bytes = episodes_to_bytes(&sample_set()).unwrap();
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let info = header.metadata().clone().unwrap();
        let v: serde_json::Value = serde_json::from_str(&info["episodes"]).unwrap();
        assert_eq!(v[1]["fault"]["kind"], "stuck_at_constant");
        assert_eq!(v[1]["fault"]["injection_step"], 3);
        assert_eq!(v[0]["fault"], serde_json::Value::Null);
        assert_eq!(info["task"], "door");
    }

    #[test]
    fn refuses_bad_input() {
        let mut bad = sample_set();
        bad.episodes[0].actions[1][2] = 3;
        assert!(matches!(
            episodes_to_bytes(&bad),
            Err(DatasetError::BadEpisode { index: 0, .. })
        ));
        let mut bad = sample_set();
        bad.episodes[1].exo.pop();
        assert!(episodes_to_bytes(&bad).is_err());
        let mut bad = sample_set();
        bad.attrs.insert("version".into(), "9".into());
        assert!(matches!(
            episodes_to_bytes(&bad),
            Err(DatasetError::Format(_))
        ));

        let bytes = episodes_to_bytes(&sample_set()).unwrap();
        assert!(episodes_from_bytes(&bytes[..bytes.len() - 3]).is_err());
        assert!(episodes_from_bytes(b"garbage").is_err());
        // A well-formed container whose metadata lengths disagree with the tensors.
        let exo = vec![0u8; 4 * OBS_DIM];
        let act = vec![1u8; N_JOINTS];
        let mut info = HashMap::new();
        info.insert("format".to_string(), FORMAT.to_string());
        info.insert("version".to_string(), VERSION.to_string());
        info.insert(
            "episodes".to_string(),
            r#"[{"len":2,"seed":0,"success":true,"fault":null}]"#.to_string(),
        );
        let tensors = [
            (
                "exo",
                TensorView::new(Dtype::F32, vec![1, OBS_DIM], &exo).unwrap(),
            ),
            (
                "actions",
                TensorView::new(Dtype::U8, vec![1, N_JOINTS], &act).unwrap(),
            ),
        ];
        let bytes = safetensors::serialize(tensors, Some(info)).unwrap();
        let err = episodes_from_bytes(&bytes).unwrap_err();
        assert!(err.to_string().contains("metadata implies"), "{err}");
        let missing = read_episodes(Path::new("/nonexistent/eps.safetensors")).unwrap_err();
        assert!(missing.to_string().contains("/nonexistent"), "{missing}");
    }
}
