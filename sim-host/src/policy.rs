//! A trained SAC policy without candle: the actor MLP of a `sac-policy` safetensors file (as
//! host-trainer's `sac train` writes it) evaluated with plain f32 loops, acting with the
//! deterministic action tanh(μ) on the controller observation, as host-trainer's
//! `SacController` does. A forward pass of a 3-layer MLP is all `check` needs, which does not
//! justify linking a tensor library into the simulation crate.

use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};

use crate::env::{Env, ACTION_DIM, ROBOT_OBS_DIM};
use crate::error::{PolicyError, PolicyProblem as P};
use crate::tasks::Task;

/// `format` metadata of a policy file (host-trainer's `sac::POLICY_FORMAT`).
pub const POLICY_FORMAT: &str = "sac-policy";
/// `version` metadata of a policy file (host-trainer's `sac::POLICY_VERSION`).
pub const POLICY_VERSION: &str = "1";

/// Where the policy of `task` lives in a models folder: `DIR/<task>_policy.safetensors`, the
/// name host-trainer ships and looks for.
pub fn policy_path(dir: &Path, task: Task) -> PathBuf {
    dir.join(format!("{}_policy.safetensors", task.name()))
}

/// One affine layer: `out = x · w + b`, `w` row-major `[n_in, n_out]` as the file stores it.
#[derive(Clone, Debug)]
struct Dense {
    n_in: usize,
    n_out: usize,
    w: Vec<f32>,
    b: Vec<f32>,
}

impl Dense {
    /// `x · w + b` (the products summed first, the bias added last, as candle's matmul then
    /// broadcast add).
    fn apply(&self, x: &[f32]) -> Vec<f32> {
        let mut out = vec![0.0f32; self.n_out];
        for (xi, row) in x.iter().zip(self.w.chunks_exact(self.n_out)) {
            for (o, w) in out.iter_mut().zip(row) {
                *o += xi * w;
            }
        }
        for (o, b) in out.iter_mut().zip(&self.b) {
            *o += b;
        }
        out
    }
}

/// The actor of a SAC policy file: ReLU MLP obs → (μ, raw log σ), acting with tanh(μ).
#[derive(Clone, Debug)]
pub struct SacPolicy {
    layers: Vec<Dense>,
    task: Option<Task>,
    source: String,
}

impl SacPolicy {
    /// Reads the policy file at `path`; a missing, truncated or foreign file, or tensors of the
    /// wrong names or shapes, give an error naming the file and the problem.
    pub fn load(path: &Path) -> Result<Self, PolicyError> {
        let bytes = std::fs::read(path).map_err(|error| PolicyError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Self::from_bytes(&bytes, &path.display().to_string())
    }

    /// [`SacPolicy::load`] for a policy of `task`: also refuses a file recorded for another
    /// task or reading another observation length than the task's environment gives.
    pub fn load_for(path: &Path, task: Task) -> Result<Self, PolicyError> {
        let p = Self::load(path)?;
        if let Some(found) = p.task.filter(|t| *t != task) {
            return Err(PolicyError::WrongTask {
                file: p.source,
                found,
                want: task,
            });
        }
        let want = ROBOT_OBS_DIM + task.object_obs_dim();
        if p.obs_dim() != want {
            return Err(PolicyError::TaskObsDim {
                policy: p.obs_dim(),
                file: p.source,
                task,
                env: want,
            });
        }
        Ok(p)
    }

    /// Parses the bytes of a policy file; `source` names it in errors.
    pub fn from_bytes(bytes: &[u8], source: &str) -> Result<Self, PolicyError> {
        let bad = |problem: P| PolicyError::File {
            file: source.to_string(),
            problem,
        };
        let (_, header) =
            SafeTensors::read_metadata(bytes).map_err(|e| bad(P::NotSafetensors(e)))?;
        let meta = header.metadata().clone().unwrap_or_default();
        let get = |k: &str| meta.get(k).map(String::as_str);
        if get("format") != Some(POLICY_FORMAT) {
            return Err(bad(P::Format(get("format").map(str::to_string))));
        }
        if get("version") != Some(POLICY_VERSION) {
            return Err(bad(P::Version(get("version").map(str::to_string))));
        }
        let dim = |k: &str| -> Result<usize, PolicyError> {
            let v = get(k).ok_or_else(|| bad(P::MissingKey(k.to_string())))?;
            v.parse().map_err(|_| {
                bad(P::NotInteger {
                    key: k.to_string(),
                    value: v.to_string(),
                })
            })
        };
        let (obs_dim, act_dim) = (dim("obs_dim")?, dim("act_dim")?);
        if act_dim != ACTION_DIM {
            return Err(bad(P::ActDim(act_dim)));
        }
        let task = get("task")
            .map(|t| t.parse::<Task>().map_err(|e| bad(P::Task(e))))
            .transpose()?;
        let st = SafeTensors::deserialize(bytes).map_err(|e| bad(P::NotSafetensors(e)))?;
        // actor.0, actor.1, … alternate weights [1, in, out] and biases [1, 1, out].
        let n_params = (0..)
            .take_while(|i| st.tensor(&format!("actor.{i}")).is_ok())
            .count();
        if n_params == 0 || n_params % 2 == 1 {
            return Err(bad(P::ActorCount(n_params)));
        }
        let read = |name: &str| -> Result<(Vec<usize>, Vec<f32>), PolicyError> {
            match st.tensor(name).map(|v| v.dtype()) {
                Ok(Dtype::F32) => {}
                Ok(dtype) => {
                    return Err(bad(P::Dtype {
                        name: name.to_string(),
                        dtype,
                    }))
                }
                Err(error) => {
                    return Err(bad(P::Tensor {
                        name: name.to_string(),
                        error,
                    }))
                }
            }
            crate::dataset::read_f32(&st, name).map_err(|error| {
                bad(P::TensorData {
                    name: name.to_string(),
                    error,
                })
            })
        };
        let mut layers = Vec::with_capacity(n_params / 2);
        let mut n_in = obs_dim;
        for l in 0..n_params / 2 {
            let last = l + 1 == n_params / 2;
            let (wn, bn) = (format!("actor.{}", 2 * l), format!("actor.{}", 2 * l + 1));
            let (ws, w) = read(&wn)?;
            let n_out = match ws.as_slice() {
                [1, i, o] if *i == n_in && (!last || *o == 2 * act_dim) => *o,
                _ => {
                    let out = if last {
                        (2 * act_dim).to_string()
                    } else {
                        "H".into()
                    };
                    return Err(bad(P::WeightShape {
                        name: wn,
                        shape: ws,
                        n_in,
                        out,
                    }));
                }
            };
            let (bs, b) = read(&bn)?;
            if bs != [1, 1, n_out] {
                return Err(bad(P::BiasShape {
                    name: bn,
                    shape: bs,
                    n_out,
                }));
            }
            if let Some(name) = [(&wn, &w), (&bn, &b)]
                .into_iter()
                .find_map(|(n, v)| v.iter().any(|x| !x.is_finite()).then_some(n))
            {
                return Err(bad(P::NonFinite(name.clone())));
            }
            layers.push(Dense { n_in, n_out, w, b });
            n_in = n_out;
        }
        Ok(SacPolicy {
            layers,
            task,
            source: source.to_string(),
        })
    }

    /// Observation length the policy reads.
    pub fn obs_dim(&self) -> usize {
        self.layers.first().map_or(0, |l| l.n_in)
    }

    /// Hidden layer widths (`[128, 128]` for the shipped policies).
    pub fn hidden(&self) -> Vec<usize> {
        let n = self.layers.len().saturating_sub(1);
        self.layers[..n].iter().map(|l| l.n_out).collect()
    }

    /// The task recorded in the file's metadata, if any.
    pub fn task(&self) -> Option<Task> {
        self.task
    }

    /// Where the policy was read from (its path, for messages and reports).
    pub fn source(&self) -> &str {
        &self.source
    }

    /// The deterministic action tanh(μ) for the controller observation `obs`, clamped to
    /// [−1, 1] as host-trainer's SAC controller hands it to the env; an observation of another
    /// length is an error.
    pub fn mean_action(&self, obs: &[f32]) -> Result<[f32; ACTION_DIM], PolicyError> {
        if obs.len() != self.obs_dim() {
            return Err(PolicyError::ObsLen {
                file: self.source.clone(),
                got: obs.len(),
                want: self.obs_dim(),
            });
        }
        let mut h = obs.to_vec();
        for (l, layer) in self.layers.iter().enumerate() {
            h = layer.apply(&h);
            if l + 1 < self.layers.len() {
                h.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        // h = (μ, raw log σ); the deterministic action uses μ alone.
        Ok(std::array::from_fn(|i| h[i].tanh().clamp(-1.0, 1.0)))
    }

    /// The action for the current state of `env` (its controller observation).
    pub fn act(&self, env: &Env) -> Result<[f32; ACTION_DIM], PolicyError> {
        self.mean_action(&env.observation())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::tensor::TensorView;
    use std::collections::HashMap;

    /// A policy file holding `tensors` (name, shape; small deterministic values) with the
    /// metadata host-trainer writes.
    fn file_with(tensors: &[(String, Vec<usize>)], obs_dim: usize, task: &str) -> Vec<u8> {
        let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
            .iter()
            .map(|(n, s)| {
                let len: usize = s.iter().product();
                let fan_in = s[1] as f32;
                let v = (0..len).flat_map(|k| (((k % 7) as f32 - 3.0) / fan_in).to_le_bytes());
                (n.clone(), s.clone(), v.collect())
            })
            .collect();
        let views: Vec<(String, TensorView<'_>)> = data
            .iter()
            .map(|(n, s, b)| {
                (
                    n.clone(),
                    TensorView::new(Dtype::F32, s.clone(), b).unwrap(),
                )
            })
            .collect();
        let meta: HashMap<String, String> = [
            ("format", POLICY_FORMAT.to_string()),
            ("version", POLICY_VERSION.to_string()),
            ("task", task.to_string()),
            ("act_dim", "7".to_string()),
            ("obs_dim", obs_dim.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        safetensors::serialize(views, Some(meta)).unwrap()
    }

    /// The tensors of an MLP with layer widths `dims` (observation first, 2 × 7 last).
    fn mlp(dims: &[usize]) -> Vec<(String, Vec<usize>)> {
        dims.windows(2)
            .enumerate()
            .flat_map(|(l, w)| {
                [
                    (format!("actor.{}", 2 * l), vec![1, w[0], w[1]]),
                    (format!("actor.{}", 2 * l + 1), vec![1, 1, w[1]]),
                ]
            })
            .collect()
    }

    #[test]
    fn a_policy_file_loads_and_acts_within_bounds() {
        let bytes = file_with(&mlp(&[42, 16, 16, 14]), 42, "lift");
        let p = SacPolicy::from_bytes(&bytes, "t").unwrap();
        assert_eq!(
            (p.obs_dim(), p.hidden(), p.task()),
            (42, vec![16, 16], Some(Task::Lift))
        );
        let a = p.mean_action(&[0.3; 42]).unwrap();
        assert!(a.iter().all(|v| v.is_finite() && v.abs() <= 1.0), "{a:?}");
        let e = p.mean_action(&[0.0; 47]).unwrap_err().to_string();
        assert!(e.contains("47 values") && e.contains("expects 42"), "{e}");
    }

    #[test]
    fn a_truncated_file_is_refused() {
        let bytes = file_with(&mlp(&[42, 16, 14]), 42, "lift");
        for cut in [0, 7, 40, bytes.len() / 2, bytes.len() - 1] {
            let e = SacPolicy::from_bytes(&bytes[..cut], "cut.safetensors")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("cut.safetensors") && e.contains("not a valid safetensors"),
                "{e}"
            );
        }
    }

    #[test]
    fn wrong_shapes_names_and_metadata_are_refused() {
        let with_shape = |k: usize, shape: Vec<usize>| {
            let mut t = mlp(&[42, 16, 14]);
            t[k].1 = shape;
            t
        };
        let cases = [
            // the second layer reads 12 values but the first writes 16
            (
                with_shape(2, vec![1, 12, 14]),
                42,
                "'actor.2' has shape [1, 12, 14], expected [1, 16, 14]",
            ),
            // a bias of the wrong width
            (
                with_shape(1, vec![1, 1, 15]),
                42,
                "'actor.1' has shape [1, 1, 15], expected [1, 1, 16]",
            ),
            // a last layer that is not 2 × 7 wide
            (
                mlp(&[42, 16, 10]),
                42,
                "'actor.2' has shape [1, 16, 10], expected [1, 16, 14]",
            ),
            // metadata obs_dim disagreeing with the first layer
            (
                mlp(&[42, 16, 14]),
                40,
                "'actor.0' has shape [1, 42, 16], expected [1, 40, H]",
            ),
            // a weight without its bias
            (
                mlp(&[42, 16, 14])[..3].to_vec(),
                42,
                "found 3 actor tensors",
            ),
            // no actor tensors at all (a dataset file, say)
            (Vec::new(), 42, "found 0 actor tensors"),
        ];
        for (tensors, obs_dim, want) in cases {
            let e = SacPolicy::from_bytes(&file_with(&tensors, obs_dim, "lift"), "x")
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{e}");
        }
        // another format
        let good = file_with(&mlp(&[42, 16, 14]), 42, "lift");
        let mut foreign = good.clone();
        let at = foreign
            .windows(10)
            .position(|w| w == b"sac-policy")
            .unwrap();
        foreign[at + 9] = b'z'; // same length: the header stays well formed
        let e = SacPolicy::from_bytes(&foreign, "x")
            .unwrap_err()
            .to_string();
        assert!(e.contains("metadata 'format'"), "{e}");
        // a policy of the other task, and a missing file
        let dir = std::env::temp_dir().join(format!("sac-policy-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = policy_path(&dir, Task::Door);
        std::fs::write(&path, &good).unwrap();
        let e = SacPolicy::load_for(&path, Task::Door)
            .unwrap_err()
            .to_string();
        assert!(e.contains("a policy for lift, not door"), "{e}");
        std::fs::remove_file(&path).unwrap();
        let e = SacPolicy::load_for(&path, Task::Door)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("cannot read") && e.contains("door_policy.safetensors"),
            "{e}"
        );
        let _ = std::fs::remove_dir(&dir);
    }

    #[test]
    fn the_shipped_policies_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
        for task in Task::ALL {
            let p = SacPolicy::load_for(&policy_path(&dir, task), task).unwrap();
            assert_eq!((p.hidden(), p.task()), (vec![128, 128], Some(task)));
        }
    }
}
