//! The training checkpoint (`checkpoint.safetensors` in the run folder): the agent's weights
//! and optimiser moments, the replay buffer and the [`TrainState`] with the RNG positions,
//! written with the learning curve (`curve.json`, `curve.svg`) every `checkpoint_every` steps.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};

use super::agent::Sac;
use super::buffer::ReplayBuffer;
use super::curve::plot_curve;
use super::io;
use super::train::TrainState;

pub(super) fn checkpoint_path(dir: &Path) -> PathBuf {
    dir.join("checkpoint.safetensors")
}

pub(super) fn save_checkpoint(
    dir: &Path,
    sac: &Sac,
    buf: &ReplayBuffer,
    st: &TrainState,
) -> Result<()> {
    let mut meta = sac.meta();
    meta.insert("format".into(), "sac-checkpoint".into());
    meta.insert("state".into(), serde_json::to_string(st)?);
    meta.insert("config".into(), sac.cfg.to_toml_string());
    meta.insert("buffer.len".into(), buf.len.to_string());
    meta.insert("buffer.pos".into(), buf.pos.to_string());
    let mut raw: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, t) in sac.named_tensors() {
        let v = t.flatten_all()?.to_vec1::<f32>()?;
        raw.push((name, t.dims().to_vec(), io::le_bytes(&v)));
    }
    let n = buf.len;
    for (name, dims, values) in [
        ("buffer.obs", vec![n, buf.obs_dim], &buf.obs),
        ("buffer.act", vec![n, buf.act_dim], &buf.act),
        ("buffer.rew", vec![n], &buf.rew),
        ("buffer.next_obs", vec![n, buf.obs_dim], &buf.next_obs),
        ("buffer.terminal", vec![n], &buf.terminal),
    ] {
        raw.push((name.into(), dims, io::le_bytes(values)));
    }
    io::save_raw(&checkpoint_path(dir), &raw, meta)?;
    sim_host::atomic_file::write_atomic(
        dir.join("curve.json"),
        serde_json::to_string_pretty(&(&st.curve, &st.evals))?,
    )?;
    if let Err(e) = plot_curve(&dir.join("curve.svg"), &sac.cfg, st) {
        eprintln!("warning: learning curve not drawn: {e}");
    }
    Ok(())
}

pub(super) fn load_checkpoint(
    dir: &Path,
    sac: &mut Sac,
    buf: &mut ReplayBuffer,
) -> Result<TrainState> {
    let p = checkpoint_path(dir);
    let (arrays, meta) = io::load(&p)?;
    let ctx = || format!("checkpoint {}", p.display());
    if meta.get("format").map(String::as_str) != Some("sac-checkpoint") {
        bail!("{} is not a SAC checkpoint", p.display());
    }
    sac.restore(&arrays, &meta).with_context(ctx)?;
    let len: usize = io::meta_get(&meta, "buffer.len")?
        .parse()
        .with_context(ctx)?;
    let pos: usize = io::meta_get(&meta, "buffer.pos")?
        .parse()
        .with_context(ctx)?;
    let get = |name: &str, shape: &[usize]| -> Result<Vec<f32>> {
        let (s, v) = arrays
            .get(name)
            .with_context(|| format!("{}: '{name}' missing", ctx()))?;
        if s != shape {
            bail!("{}: '{name}' has shape {s:?}, expected {shape:?}", ctx());
        }
        Ok(v.clone())
    };
    buf.obs = get("buffer.obs", &[len, buf.obs_dim])?;
    buf.act = get("buffer.act", &[len, buf.act_dim])?;
    buf.rew = get("buffer.rew", &[len])?;
    buf.next_obs = get("buffer.next_obs", &[len, buf.obs_dim])?;
    buf.terminal = get("buffer.terminal", &[len])?;
    buf.len = len;
    buf.pos = pos % buf.capacity;
    let st: TrainState = serde_json::from_str(io::meta_get(&meta, "state")?).with_context(ctx)?;
    Ok(st)
}

pub(super) fn parse_pos(s: &str) -> u128 {
    s.parse().unwrap_or(0)
}
