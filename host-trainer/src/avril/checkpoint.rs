//! AVRIL checkpoints: both encoders, the normalisation and the configuration in one
//! safetensors file.
//!
//! Format version 1: F32 tensors `reward.{i}.weight` `[out, in]`, `reward.{i}.bias` `[out]`,
//! `q.{i}.weight`, `q.{i}.bias` (layer i from the input), `norm.mean` and `norm.std` `[d]`
//! (d = 19 for the observation, 38 for the Markov state; the config's `state` says which);
//! metadata `format` = `"host-trainer/avril"`, `version` = `"1"`, `config` = the
//! [`AvrilConfig`] as TOML (the seed included). Loading rebuilds the model from the config and
//! refuses any missing tensor or shape mismatch.

use std::collections::HashMap;
use std::path::Path;

use candle_core::Tensor;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use super::config::AvrilConfig;
use super::model::{AvrilModel, Normaliser};

const FORMAT: &str = "host-trainer/avril";
const VERSION: &str = "1";

/// Why a checkpoint could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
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
    /// The file is not an AVRIL checkpoint of this version, or its content is inconsistent.
    #[error("bad AVRIL checkpoint: {0}")]
    Format(String),
    /// The checkpoint's AVRIL configuration is refused.
    #[error("bad AVRIL checkpoint: {0}")]
    Config(crate::error::ConfigError),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

fn names(model: &AvrilModel) -> Vec<String> {
    let n_reward = model.reward_layer_count();
    let n_q = model.vars().len() / 2 - n_reward;
    let mut out = Vec::new();
    for (prefix, n) in [("reward", n_reward), ("q", n_q)] {
        for i in 0..n {
            out.push(format!("{prefix}.{i}.weight"));
            out.push(format!("{prefix}.{i}.bias"));
        }
    }
    out
}

fn f32_bytes(t: &Tensor) -> candle_core::Result<Vec<u8>> {
    Ok(t.flatten_all()?
        .to_vec1::<f32>()?
        .into_iter()
        .flat_map(f32::to_le_bytes)
        .collect())
}

/// The checkpoint's bytes.
pub fn to_bytes(model: &AvrilModel, cfg: &AvrilConfig) -> Result<Vec<u8>, CheckpointError> {
    let vars = model.vars();
    let mut data: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (name, v) in names(model).into_iter().zip(&vars) {
        data.push((
            name,
            v.as_tensor().dims().to_vec(),
            f32_bytes(v.as_tensor())?,
        ));
    }
    let norm = model.normaliser();
    let le = |a: &[f32]| a.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>();
    data.push(("norm.mean".into(), vec![norm.dim()], le(&norm.mean)));
    data.push(("norm.std".into(), vec![norm.dim()], le(&norm.std)));
    let views = data
        .iter()
        .map(|(n, shape, bytes)| {
            Ok((
                n.clone(),
                TensorView::new(Dtype::F32, shape.clone(), bytes)?,
            ))
        })
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let mut info = HashMap::new();
    info.insert("format".to_string(), FORMAT.to_string());
    info.insert("version".to_string(), VERSION.to_string());
    info.insert("config".to_string(), cfg.to_toml_string());
    Ok(sim_host::tensor_file::serialize(views, info)?)
}

/// Rebuilds a model and its configuration from checkpoint bytes.
pub fn from_bytes(bytes: &[u8]) -> Result<(AvrilModel, AvrilConfig), CheckpointError> {
    let (_, header) = SafeTensors::read_metadata(bytes)?;
    let info = header.metadata().clone().unwrap_or_default();
    if info.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(CheckpointError::Format(format!(
            "metadata 'format' is {:?}, expected \"{FORMAT}\"",
            info.get("format")
        )));
    }
    if info.get("version").map(String::as_str) != Some(VERSION) {
        return Err(CheckpointError::Format(format!(
            "unsupported version {:?}, this reader knows \"{VERSION}\"",
            info.get("version")
        )));
    }
    let cfg = AvrilConfig::from_toml_str(
        info.get("config")
            .ok_or_else(|| CheckpointError::Format("metadata 'config' is missing".into()))?,
    )
    .map_err(CheckpointError::Config)?;
    let st = SafeTensors::deserialize(bytes)?;
    let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>, CheckpointError> {
        let t = st
            .tensor(name)
            .map_err(|_| CheckpointError::Format(format!("tensor '{name}' is missing")))?;
        if t.dtype() != Dtype::F32 || t.shape() != shape {
            return Err(CheckpointError::Format(format!(
                "tensor '{name}' is {:?} {:?}, the config implies F32 {shape:?}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok(t.data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect())
    };
    let d = cfg.state.dim();
    let norm = Normaliser {
        mean: read("norm.mean", &[d])?,
        std: read("norm.std", &[d])?,
    };
    if norm.std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(CheckpointError::Format(
            "norm.std must be finite and > 0".into(),
        ));
    }
    let model = AvrilModel::new(&cfg, norm)?;
    for (name, var) in names(&model).iter().zip(model.vars()) {
        let shape = var.as_tensor().dims().to_vec();
        let values = read(name, &shape)?;
        var.set(&Tensor::from_vec(values, shape, model.device())?)?;
    }
    Ok((model, cfg))
}

/// Writes a checkpoint file.
pub fn save(path: &Path, model: &AvrilModel, cfg: &AvrilConfig) -> Result<(), CheckpointError> {
    let bytes = to_bytes(model, cfg)?;
    sim_host::atomic_file::write_atomic(path, bytes).map_err(|source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Reads a checkpoint file.
pub fn load(path: &Path) -> Result<(AvrilModel, AvrilConfig), CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.display().to_string(),
        source,
    })?;
    from_bytes(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Crafted sizes: a header length of 2⁶⁴ − 1, and a tensor whose shape claims 2⁴⁰ values
    /// over 4 bytes of data, are refused with an error, never an abort or a huge allocation.
    #[test]
    fn crafted_sizes_are_refused() {
        let mut huge_header = u64::MAX.to_le_bytes().to_vec();
        huge_header.extend_from_slice(b"{}");
        assert!(from_bytes(&huge_header).is_err());
        let header = br#"{"__metadata__":{"format":"host-trainer/avril","version":"1"},"norm.mean":{"dtype":"F32","shape":[1099511627776],"data_offsets":[0,4]}}"#;
        let mut crafted = (header.len() as u64).to_le_bytes().to_vec();
        crafted.extend_from_slice(header);
        crafted.extend_from_slice(&[0u8; 4]);
        assert!(from_bytes(&crafted).is_err());
        assert!(crate::dataset::episodes_from_bytes(&crafted).is_err());
        assert!(crate::dataset::episodes_from_bytes(&huge_header).is_err());
    }
    use crate::avril::Prior;

    use crate::dataset::OBS_DIM;

    fn obs(n: usize) -> Vec<[f32; OBS_DIM]> {
        (0..n)
            .map(|k| std::array::from_fn(|i| ((k * 13 + i * 7) % 17) as f32 * 0.2 - 1.0))
            .collect()
    }

    #[test]
    fn roundtrip_restores_the_same_model() {
        let cfg = AvrilConfig {
            prior: Prior::LIFT,
            seed: 77,
            hidden: vec![32, 16],
            ..AvrilConfig::default()
        };
        let model = AvrilModel::new(&cfg, Normaliser::fit(obs(50))).unwrap();
        let bytes = to_bytes(&model, &cfg).unwrap();
        let (back, back_cfg) = from_bytes(&bytes).unwrap();
        assert_eq!(back_cfg, cfg);
        assert_eq!(back.normaliser(), model.normaliser());
        assert_eq!(
            back.export_float_mlp().unwrap(),
            model.export_float_mlp().unwrap()
        );
        let probe = obs(8);
        let q = |m: &AvrilModel| -> Vec<f32> {
            let x = m.observations_tensor(&probe).unwrap();
            m.q_values(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap()
        };
        assert_eq!(q(&back), q(&model));
    }

    #[test]
    fn refuses_foreign_or_damaged_files() {
        let cfg = AvrilConfig::default();
        let model = AvrilModel::new(&cfg, Normaliser::fit(obs(5))).unwrap();
        let bytes = to_bytes(&model, &cfg).unwrap();
        assert!(from_bytes(&bytes[..bytes.len() / 2]).is_err());
        // An episode file is not a checkpoint.
        let eps = crate::dataset::episodes_to_bytes(&Default::default()).unwrap();
        let err = from_bytes(&eps).unwrap_err();
        assert!(err.to_string().contains("format"), "{err}");
        // A config with other widths than the stored tensors.
        let other = AvrilConfig {
            hidden: vec![32, 32],
            ..cfg
        };
        let (_, header) = SafeTensors::read_metadata(&bytes).unwrap();
        let mut info = header.metadata().clone().unwrap();
        info.insert("config".into(), other.to_toml_string());
        let st = SafeTensors::deserialize(&bytes).unwrap();
        let views: Vec<(String, TensorView<'_>)> = st.tensors();
        let forged = safetensors::serialize(views, Some(info)).unwrap();
        let err = from_bytes(&forged).unwrap_err();
        assert!(err.to_string().contains("config implies"), "{err}");
        let err = load(Path::new("/nonexistent/avril.safetensors")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent"), "{err}");
    }
}
