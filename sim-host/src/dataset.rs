//! Episode records and their safetensors files (readable by candle and numpy).
//!
//! One file holds N episodes of equal length T (the horizon), stacked:
//! `exo` f32 [N,T,19] (after each step), `exo_initial` f32 [N,19] (after reset),
//! `actions` f32 [N,T,7], `discrete_actions` u8 [N,T,7], `rewards` f32 [N,T], `progress` f32 [N,T],
//! `success` u8 [N,T], `fault_active` u8 [N,T], `tau_cmd` / `tau_applied` f32 [N,T,7],
//! `joint_pos` f32 [N,T,7], `seeds` u64 [N], `fault_start` i64 [N] (−1 = no fault),
//! `fault_joints` u8 [N,7] (1 = faulty; for a sensor fault, the joints carrying the faulty IMU
//! nodes), `fault_values` f32 [N,7] (stuck-at-constant torques, Nm; zero for other kinds).
//! A node dropped by a sensor fault reads NaN in `exo`.
//! The `__metadata__` map holds `task`, `format`, `config` (EnvConfig JSON), `config_hash`
//! and `episodes` (JSON list of {seed, fault: {kind, joints, start_step[, params]} | null};
//! `params` only for the kinds that have some, e.g. `{"gain": 0.5}`, so files of the paper's two
//! kinds are unchanged and older files read as before).
//! An episode's events (the realistic preset's protective stop) are in its entry as
//! `"events": [{"event": "protective_stop", "step", "substep", "joint", "velocity", "limit",
//! "reason": "joint_velocity_violation"}]`; the key is absent when there are none, so files of
//! the paper preset are unchanged and files written before events existed read with none.

use std::collections::HashMap;
use std::path::Path;

use safetensors::tensor::{Dtype, TensorView};
use serde::{Deserialize, Serialize};

use crate::env::{Env, EnvConfig, Step, ACTION_DIM};
use crate::fault::{FaultError, FaultSpec};
use crate::reflex::{EpisodeEvent, ProtectiveStop};
use crate::robot::N_JOINTS;
use crate::sensor::EXO_DIM;

/// Format tag written to the metadata.
pub const FORMAT: &str = "sim-host-episodes/1";

/// One recorded episode.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EpisodeRecord {
    /// Seed of the episode.
    pub seed: u64,
    /// Injected fault, if any.
    pub fault: Option<FaultSpec>,
    /// Stuck-at-constant torque per joint (Nm) once injected; zeros otherwise.
    pub fault_values: [f32; N_JOINTS],
    /// Exogenous observation after reset.
    pub exo_initial: [f32; EXO_DIM],
    /// Exogenous observation after each step.
    pub exo: Vec<[f32; EXO_DIM]>,
    /// Actions taken.
    pub actions: Vec<[f32; ACTION_DIM]>,
    /// Discretized torque directions (0 ccw, 1 none, 2 cw).
    pub discrete_actions: Vec<[u8; N_JOINTS]>,
    /// Rewards.
    pub rewards: Vec<f32>,
    /// Task progress after each step (hinge angle, rad, or cube height above rest, m).
    pub progress: Vec<f32>,
    /// Success flag after each step.
    pub success: Vec<bool>,
    /// Fault active during each step.
    pub fault_active: Vec<bool>,
    /// Mean commanded torques.
    pub tau_cmd: Vec<[f32; N_JOINTS]>,
    /// Mean applied torques.
    pub tau_applied: Vec<[f32; N_JOINTS]>,
    /// Joint angles after each step.
    pub joint_pos: Vec<[f32; N_JOINTS]>,
    /// What happened in the episode besides the steps: the protective stop, if the robot
    /// stopped itself (realistic preset).
    pub events: Vec<EpisodeEvent>,
}

impl EpisodeRecord {
    /// Number of steps.
    pub fn len(&self) -> usize {
        self.exo.len()
    }

    /// True if no step was recorded.
    pub fn is_empty(&self) -> bool {
        self.exo.is_empty()
    }

    /// Appends one step.
    pub fn push(&mut self, action: &[f32; ACTION_DIM], step: &Step, q: [f32; N_JOINTS]) {
        self.exo.push(step.info.exo);
        self.actions.push(*action);
        self.discrete_actions.push(step.info.discrete_action);
        self.rewards.push(step.reward);
        self.progress.push(step.info.progress);
        self.success.push(step.info.success);
        self.fault_active.push(step.info.fault_active);
        self.tau_cmd.push(step.info.tau_cmd);
        self.tau_applied.push(step.info.tau_applied);
        self.joint_pos.push(q);
    }

    /// Success at the last step.
    pub fn final_success(&self) -> bool {
        self.success.last().copied().unwrap_or(false)
    }

    /// The protective stop among the events, if the robot stopped itself.
    pub fn protective_stop(&self) -> Option<&ProtectiveStop> {
        self.events
            .iter()
            .map(|e| match e {
                EpisodeEvent::ProtectiveStop(s) => s,
            })
            .next()
    }
}

/// Runs a full episode with `policy` and records it.
pub fn record_episode(
    env: &mut Env,
    seed: u64,
    fault: Option<FaultSpec>,
    mut policy: impl FnMut(&Env) -> [f32; ACTION_DIM],
) -> Result<EpisodeRecord, FaultError> {
    env.reset_with_fault(seed, fault.clone())?;
    let mut rec = EpisodeRecord {
        seed,
        fault,
        exo_initial: env.exo(),
        ..Default::default()
    };
    loop {
        let a = policy(env);
        let s = env.step(&a);
        rec.push(&a, &s, env.joint_positions());
        if s.done {
            break;
        }
    }
    rec.fault_values = env.fault_values();
    rec.events = env
        .protective_stop()
        .map(|s| EpisodeEvent::ProtectiveStop(*s))
        .into_iter()
        .collect();
    Ok(rec)
}

/// Per-episode metadata entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Seed.
    pub seed: u64,
    /// Fault, if any.
    pub fault: Option<FaultSpec>,
    /// The episode's events (absent: none, as in every file written before events existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<EpisodeEvent>,
}

/// Errors of dataset I/O.
#[derive(Debug)]
pub enum DatasetError {
    /// Episodes of different lengths, or none.
    Shape(String),
    /// safetensors error.
    Safetensors(safetensors::SafeTensorError),
    /// File I/O.
    Io(std::io::Error),
    /// Metadata missing or malformed.
    Metadata(String),
}

impl std::fmt::Display for DatasetError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DatasetError::Shape(s) => write!(f, "bad episode shapes: {s}"),
            DatasetError::Safetensors(e) => write!(f, "safetensors: {e}"),
            DatasetError::Io(e) => write!(f, "io: {e}"),
            DatasetError::Metadata(s) => write!(f, "metadata: {s}"),
        }
    }
}

impl std::error::Error for DatasetError {}

impl From<safetensors::SafeTensorError> for DatasetError {
    fn from(e: safetensors::SafeTensorError) -> Self {
        DatasetError::Safetensors(e)
    }
}

impl From<std::io::Error> for DatasetError {
    fn from(e: std::io::Error) -> Self {
        DatasetError::Io(e)
    }
}

/// FNV-1a 64-bit hash (stable across runs and platforms), used for the config hash.
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= *b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn f32_bytes(v: impl IntoIterator<Item = f32>) -> Vec<u8> {
    v.into_iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Metadata keys the format owns; [`episodes_to_bytes_with_attrs`] refuses them as attributes.
pub const RESERVED_KEYS: [&str; 5] = ["format", "task", "config", "config_hash", "episodes"];

/// Serializes episodes (equal lengths) to safetensors bytes.
pub fn episodes_to_bytes(cfg: &EnvConfig, eps: &[EpisodeRecord]) -> Result<Vec<u8>, DatasetError> {
    episodes_to_bytes_with_attrs(cfg, eps, &std::collections::BTreeMap::new())
}

/// As [`episodes_to_bytes`], with extra free-form metadata entries (controller, collection
/// seed, …) next to the format's own keys. An empty list gives a valid file of N = 0 episodes
/// with T = `cfg.horizon`.
pub fn episodes_to_bytes_with_attrs(
    cfg: &EnvConfig,
    eps: &[EpisodeRecord],
    attrs: &std::collections::BTreeMap<String, String>,
) -> Result<Vec<u8>, DatasetError> {
    if let Some(k) = attrs.keys().find(|k| RESERVED_KEYS.contains(&k.as_str())) {
        return Err(DatasetError::Metadata(format!(
            "attribute '{k}' is reserved by the format"
        )));
    }
    let n = eps.len();
    let t = eps.first().map_or(cfg.horizon, |e| e.len());
    if t == 0 || eps.iter().any(|e| e.len() != t) {
        return Err(DatasetError::Shape(format!(
            "all episodes need the same non-zero length, first has {t}"
        )));
    }
    let mut bufs: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    let mut add = |name: &str, dtype: Dtype, shape: Vec<usize>, data: Vec<u8>| {
        bufs.push((name.to_string(), dtype, shape, data));
    };
    add(
        "exo",
        Dtype::F32,
        vec![n, t, EXO_DIM],
        f32_bytes(eps.iter().flat_map(|e| e.exo.iter().flatten().copied())),
    );
    add(
        "exo_initial",
        Dtype::F32,
        vec![n, EXO_DIM],
        f32_bytes(eps.iter().flat_map(|e| e.exo_initial)),
    );
    add(
        "actions",
        Dtype::F32,
        vec![n, t, ACTION_DIM],
        f32_bytes(eps.iter().flat_map(|e| e.actions.iter().flatten().copied())),
    );
    add(
        "discrete_actions",
        Dtype::U8,
        vec![n, t, N_JOINTS],
        eps.iter()
            .flat_map(|e| e.discrete_actions.iter().flatten().copied())
            .collect(),
    );
    add(
        "rewards",
        Dtype::F32,
        vec![n, t],
        f32_bytes(eps.iter().flat_map(|e| e.rewards.iter().copied())),
    );
    add(
        "progress",
        Dtype::F32,
        vec![n, t],
        f32_bytes(eps.iter().flat_map(|e| e.progress.iter().copied())),
    );
    add(
        "success",
        Dtype::U8,
        vec![n, t],
        eps.iter()
            .flat_map(|e| e.success.iter().map(|b| *b as u8))
            .collect(),
    );
    add(
        "fault_active",
        Dtype::U8,
        vec![n, t],
        eps.iter()
            .flat_map(|e| e.fault_active.iter().map(|b| *b as u8))
            .collect(),
    );
    add(
        "tau_cmd",
        Dtype::F32,
        vec![n, t, N_JOINTS],
        f32_bytes(eps.iter().flat_map(|e| e.tau_cmd.iter().flatten().copied())),
    );
    add(
        "tau_applied",
        Dtype::F32,
        vec![n, t, N_JOINTS],
        f32_bytes(
            eps.iter()
                .flat_map(|e| e.tau_applied.iter().flatten().copied()),
        ),
    );
    add(
        "joint_pos",
        Dtype::F32,
        vec![n, t, N_JOINTS],
        f32_bytes(
            eps.iter()
                .flat_map(|e| e.joint_pos.iter().flatten().copied()),
        ),
    );
    add(
        "seeds",
        Dtype::U64,
        vec![n],
        eps.iter().flat_map(|e| e.seed.to_le_bytes()).collect(),
    );
    add(
        "fault_start",
        Dtype::I64,
        vec![n],
        eps.iter()
            .flat_map(|e| {
                e.fault
                    .as_ref()
                    .map_or(-1i64, |f| f.start_step as i64)
                    .to_le_bytes()
            })
            .collect(),
    );
    add(
        "fault_joints",
        Dtype::U8,
        vec![n, N_JOINTS],
        eps.iter()
            .flat_map(|e| {
                let mut m = [0u8; N_JOINTS];
                if let Some(f) = &e.fault {
                    for &j in &f.joints {
                        if j < N_JOINTS {
                            m[j] = 1;
                        }
                    }
                }
                m
            })
            .collect(),
    );
    add(
        "fault_values",
        Dtype::F32,
        vec![n, N_JOINTS],
        f32_bytes(eps.iter().flat_map(|e| e.fault_values)),
    );

    let cfg_json = serde_json::to_string(cfg).map_err(|e| DatasetError::Metadata(e.to_string()))?;
    let metas: Vec<EpisodeMeta> = eps
        .iter()
        .map(|e| EpisodeMeta {
            seed: e.seed,
            fault: e.fault.clone(),
            events: e.events.clone(),
        })
        .collect();
    let mut meta: HashMap<String, String> =
        attrs.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    meta.insert("format".to_string(), FORMAT.to_string());
    meta.insert("task".to_string(), cfg.task.name().to_string());
    meta.insert(
        "config_hash".to_string(),
        format!("{:016x}", fnv1a64(cfg_json.as_bytes())),
    );
    meta.insert("config".to_string(), cfg_json);
    meta.insert(
        "episodes".to_string(),
        serde_json::to_string(&metas).map_err(|e| DatasetError::Metadata(e.to_string()))?,
    );
    let views: Vec<(String, TensorView<'_>)> = bufs
        .iter()
        .map(|(name, dt, shape, data)| {
            TensorView::new(*dt, shape.clone(), data).map(|v| (name.clone(), v))
        })
        .collect::<Result<_, _>>()?;
    Ok(crate::tensor_file::serialize(views, meta)?)
}

/// Writes episodes to a safetensors file (see the module docs for the layout).
pub fn write_episodes(
    path: &Path,
    cfg: &EnvConfig,
    eps: &[EpisodeRecord],
) -> Result<(), DatasetError> {
    let bytes = episodes_to_bytes(cfg, eps)?;
    crate::atomic_file::write_atomic(path, bytes)?;
    Ok(())
}

pub(crate) fn read_f32(
    st: &safetensors::SafeTensors<'_>,
    name: &str,
) -> Result<(Vec<usize>, Vec<f32>), DatasetError> {
    let v = st.tensor(name)?;
    if v.dtype() != Dtype::F32 {
        return Err(DatasetError::Shape(format!("{name} is not f32")));
    }
    let data = v
        .data()
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((v.shape().to_vec(), data))
}

fn read_u8(st: &safetensors::SafeTensors<'_>, name: &str) -> Result<Vec<u8>, DatasetError> {
    let v = st.tensor(name)?;
    if v.dtype() != Dtype::U8 {
        return Err(DatasetError::Shape(format!("{name} is not u8")));
    }
    Ok(v.data().to_vec())
}

fn rows<const K: usize>(v: &[f32]) -> Vec<[f32; K]> {
    v.chunks_exact(K)
        .map(|c| std::array::from_fn(|i| c[i]))
        .collect()
}

/// Reads a file written by [`write_episodes`]: the config and the episodes (the main fields).
pub fn read_episodes(bytes: &[u8]) -> Result<(EnvConfig, Vec<EpisodeRecord>), DatasetError> {
    let (_, header) = safetensors::SafeTensors::read_metadata(bytes)?;
    let meta = header
        .metadata()
        .clone()
        .ok_or_else(|| DatasetError::Metadata("no metadata".into()))?;
    if meta.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(DatasetError::Metadata(format!("format is not {FORMAT}")));
    }
    let cfg: EnvConfig = serde_json::from_str(
        meta.get("config")
            .ok_or_else(|| DatasetError::Metadata("no config".into()))?,
    )
    .map_err(|e| DatasetError::Metadata(e.to_string()))?;
    let metas: Vec<EpisodeMeta> = serde_json::from_str(
        meta.get("episodes")
            .ok_or_else(|| DatasetError::Metadata("no episodes".into()))?,
    )
    .map_err(|e| DatasetError::Metadata(e.to_string()))?;
    let st = safetensors::SafeTensors::deserialize(bytes)?;
    let (shape, exo) = read_f32(&st, "exo")?;
    let (n, t) = match shape.as_slice() {
        [n, t, d] if *d == EXO_DIM && *n == metas.len() => (*n, *t),
        other => return Err(DatasetError::Shape(format!("exo shape {other:?}"))),
    };
    let (_, exo0) = read_f32(&st, "exo_initial")?;
    let (_, actions) = read_f32(&st, "actions")?;
    let (_, rewards) = read_f32(&st, "rewards")?;
    let (_, progress) = read_f32(&st, "progress")?;
    let (_, qpos) = read_f32(&st, "joint_pos")?;
    let (_, tau_cmd) = read_f32(&st, "tau_cmd")?;
    let (_, tau_app) = read_f32(&st, "tau_applied")?;
    let (_, fvals) = read_f32(&st, "fault_values")?;
    let disc = read_u8(&st, "discrete_actions")?;
    let succ = read_u8(&st, "success")?;
    let fact = read_u8(&st, "fault_active")?;
    let sizes_ok = exo0.len() == n * EXO_DIM
        && actions.len() == n * t * ACTION_DIM
        && rewards.len() == n * t
        && progress.len() == n * t
        && qpos.len() == n * t * N_JOINTS
        && tau_cmd.len() == n * t * N_JOINTS
        && tau_app.len() == n * t * N_JOINTS
        && fvals.len() == n * N_JOINTS
        && disc.len() == n * t * N_JOINTS
        && succ.len() == n * t
        && fact.len() == n * t;
    if !sizes_ok {
        return Err(DatasetError::Shape(
            "tensor sizes disagree with exo [N,T,19]".into(),
        ));
    }
    let mut out = Vec::with_capacity(n);
    for (i, m) in metas.into_iter().enumerate() {
        let s = |len: usize| i * t * len..(i + 1) * t * len;
        out.push(EpisodeRecord {
            seed: m.seed,
            fault: m.fault,
            fault_values: std::array::from_fn(|k| fvals[i * N_JOINTS + k]),
            exo_initial: std::array::from_fn(|k| exo0[i * EXO_DIM + k]),
            exo: rows::<EXO_DIM>(&exo[s(EXO_DIM)]),
            actions: rows::<ACTION_DIM>(&actions[s(ACTION_DIM)]),
            discrete_actions: disc[s(N_JOINTS)]
                .chunks_exact(N_JOINTS)
                .map(|c| std::array::from_fn(|k| c[k]))
                .collect(),
            rewards: rewards[s(1)].to_vec(),
            progress: progress[s(1)].to_vec(),
            success: succ[s(1)].iter().map(|v| *v != 0).collect(),
            fault_active: fact[s(1)].iter().map(|v| *v != 0).collect(),
            tau_cmd: rows::<N_JOINTS>(&tau_cmd[s(N_JOINTS)]),
            tau_applied: rows::<N_JOINTS>(&tau_app[s(N_JOINTS)]),
            joint_pos: rows::<N_JOINTS>(&qpos[s(N_JOINTS)]),
            events: m.events,
        });
    }
    Ok((cfg, out))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fault::FaultKind;
    use crate::tasks::Task;

    #[test]
    fn roundtrip_short_episodes() {
        let mut cfg = EnvConfig::new(Task::Lift);
        cfg.horizon = 3;
        let mut env = Env::new(cfg.clone()).unwrap();
        let a =
            record_episode(&mut env, 5, None, |_| [0.2, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]).unwrap();
        let fault = FaultSpec::new(FaultKind::StuckAtConstant, vec![0, 4], 1);
        let mut b = record_episode(&mut env, 6, Some(fault), |_| [0.0; 7]).unwrap();
        assert!(b.fault_values[0] != 0.0 && b.fault_values[4] != 0.0);
        assert!(
            a.events.is_empty() && b.events.is_empty(),
            "paper preset: no stop"
        );
        // an event survives the file (the realistic preset records them)
        b.events.push(EpisodeEvent::ProtectiveStop(ProtectiveStop {
            step: 1,
            substep: 3,
            joint: 4,
            velocity: -2.8,
            limit: 2.61,
            reason: crate::reflex::StopReason::JointVelocityViolation,
        }));
        let bytes = episodes_to_bytes(&cfg, &[a.clone(), b.clone()]).unwrap();
        // The same episodes, the same bytes (the metadata map is written in sorted order).
        for _ in 0..4 {
            assert_eq!(
                episodes_to_bytes(&cfg, &[a.clone(), b.clone()]).unwrap(),
                bytes
            );
        }
        let (cfg2, eps) = read_episodes(&bytes).unwrap();
        assert_eq!(cfg2, cfg);
        assert_eq!(eps, vec![a, b]);
        // ragged input is refused
        let mut c = eps[0].clone();
        c.exo.pop();
        assert!(episodes_to_bytes(&cfg, &[eps[0].clone(), c]).is_err());
        assert!(read_episodes(&bytes[..bytes.len() / 2]).is_err());
        // extra attributes are stored; reserved ones refused; an empty set is a valid file
        let mut attrs = std::collections::BTreeMap::new();
        attrs.insert("controller".to_string(), "scripted".to_string());
        let bytes = episodes_to_bytes_with_attrs(&cfg, &eps, &attrs).unwrap();
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        assert_eq!(
            header.metadata().as_ref().unwrap()["controller"],
            "scripted"
        );
        attrs.insert("task".to_string(), "x".to_string());
        assert!(episodes_to_bytes_with_attrs(&cfg, &eps, &attrs).is_err());
        let empty = episodes_to_bytes(&cfg, &[]).unwrap();
        assert!(read_episodes(&empty).unwrap().1.is_empty());
    }

    /// Episode lists written before events existed (no `events` key) read with none, and an
    /// episode without events writes no key, so paper-preset files are unchanged.
    #[test]
    fn episode_entries_without_events_are_the_old_ones() {
        let old = r#"[{"seed":3,"fault":null},{"seed":4,"fault":{"kind":"stuck_at_zero","joints":[1],"start_step":3}}]"#;
        let metas: Vec<EpisodeMeta> = serde_json::from_str(old).unwrap();
        assert!(metas.iter().all(|m| m.events.is_empty()));
        assert_eq!(serde_json::to_string(&metas).unwrap(), old);
        let cfg = EnvConfig::new(Task::Door);
        let json = serde_json::to_string(&cfg).unwrap();
        assert!(!json.contains("preset"), "{json}");
        let realistic = EnvConfig::with_preset(Task::Door, crate::EnvPreset::Realistic);
        let json = serde_json::to_string(&realistic).unwrap();
        assert!(json.contains(r#""preset":"realistic""#), "{json}");
        assert_eq!(serde_json::from_str::<EnvConfig>(&json).unwrap(), realistic);
    }
}
