//! safetensors reading and writing of named f32 tensors with string metadata (atomic writes).

use std::collections::HashMap;
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use candle_core::{Device, Tensor};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

/// Named f32 arrays read from a file: name → (shape, values).
pub type Arrays = HashMap<String, (Vec<usize>, Vec<f32>)>;

/// Writes `tensors` (all f32) and `meta` to `path` through a temporary file and a rename, so a
/// crash never leaves a half-written file under the final name.
pub fn save(
    path: &Path,
    tensors: &[(String, Tensor)],
    meta: HashMap<String, String>,
) -> Result<()> {
    let mut data: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let v = t.flatten_all()?.to_vec1::<f32>()?;
        data.push((
            name.clone(),
            t.dims().to_vec(),
            v.into_iter().flat_map(f32::to_le_bytes).collect(),
        ));
    }
    save_raw(path, &data, meta)
}

/// Writes raw little-endian f32 bytes `(name, shape, bytes)`.
pub fn save_raw(
    path: &Path,
    data: &[(String, Vec<usize>, Vec<u8>)],
    meta: HashMap<String, String>,
) -> Result<()> {
    let views = data
        .iter()
        .map(|(n, s, b)| Ok((n.clone(), TensorView::new(Dtype::F32, s.clone(), b)?)))
        .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
    let bytes = sim_host::tensor_file::serialize(views, meta)?;
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    sim_host::atomic_file::write_atomic(path, &bytes)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// f32 slice as little-endian bytes.
pub fn le_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Reads every f32 tensor and the metadata of a safetensors file.
pub fn load(path: &Path) -> Result<(Arrays, HashMap<String, String>)> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let st = SafeTensors::deserialize(&bytes)
        .with_context(|| format!("{} is not a valid safetensors file", path.display()))?;
    let (_, header) = SafeTensors::read_metadata(&bytes)?;
    let meta = header.metadata().clone().unwrap_or_default();
    let mut out = HashMap::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            bail!(
                "{}: tensor '{name}' is {:?}, expected F32",
                path.display(),
                view.dtype()
            );
        }
        let v: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        out.insert(name, (view.shape().to_vec(), v));
    }
    Ok((out, meta))
}

/// Takes tensor `name` with the expected `shape` out of `arrays`, as a candle tensor.
pub fn take(arrays: &Arrays, name: &str, shape: &[usize], dev: &Device) -> Result<Tensor> {
    let (s, v) = arrays
        .get(name)
        .ok_or_else(|| anyhow!("tensor '{name}' is missing"))?;
    if s != shape {
        bail!("tensor '{name}' has shape {s:?}, expected {shape:?}");
    }
    Ok(Tensor::from_vec(v.clone(), shape, dev)?)
}

/// A metadata value, or a clear error.
pub fn meta_get<'a>(meta: &'a HashMap<String, String>, key: &str) -> Result<&'a str> {
    meta.get(key)
        .map(String::as_str)
        .ok_or_else(|| anyhow!("metadata '{key}' is missing"))
}
