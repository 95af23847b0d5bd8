//! The networks (a squashed-Gaussian actor, twin critics evaluated as one batched ensemble) and
//! a checkpointable Adam optimiser, on candle with autograd.

use candle_core::{DType, Device, Tensor, Var, D};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Result type of this module (candle errors).
pub type CResult<T> = candle_core::Result<T>;

/// Uniform(−1/√fan_in, 1/√fan_in) values (PyTorch's `nn.Linear` default init), from `rng`.
fn uniform_init(rng: &mut ChaCha8Rng, n: usize, fan_in: usize) -> Vec<f32> {
    let b = 1.0 / (fan_in as f32).sqrt();
    (0..n).map(|_| rng.random_range(-b..b)).collect()
}

/// A ReLU MLP of `k` independent members evaluated in one batched matmul:
/// input `[k, B, in]` (or `[B, in]`, broadcast to every member) → `[k, B, out]`.
/// `k = 1` is an ordinary MLP (the actor); `k = 2` the twin critics.
#[derive(Clone)]
pub struct EnsembleMlp {
    /// Weights `[k, in, out]` and biases `[k, 1, out]`, alternating, first layer first.
    pub params: Vec<Var>,
    /// Number of members.
    pub k: usize,
}

impl EnsembleMlp {
    /// A freshly initialised network with layer widths `dims` (input first, output last).
    pub fn new(k: usize, dims: &[usize], rng: &mut ChaCha8Rng, dev: &Device) -> CResult<Self> {
        let mut params = Vec::new();
        for w in dims.windows(2) {
            let (i, o) = (w[0], w[1]);
            let wt = Tensor::from_vec(uniform_init(rng, k * i * o, i), (k, i, o), dev)?;
            let bt = Tensor::from_vec(uniform_init(rng, k * o, i), (k, 1, o), dev)?;
            params.push(Var::from_tensor(&wt)?);
            params.push(Var::from_tensor(&bt)?);
        }
        Ok(EnsembleMlp { params, k })
    }

    /// The parameter tensors, optionally detached (no gradient flows into them).
    fn tensors(&self, detach: bool) -> Vec<Tensor> {
        self.params
            .iter()
            .map(|v| {
                if detach {
                    v.as_tensor().detach()
                } else {
                    v.as_tensor().clone()
                }
            })
            .collect()
    }

    /// Forward pass; with `detach_params` the weights are constants (gradients reach the input only).
    pub fn forward(&self, x: &Tensor, detach_params: bool) -> CResult<Tensor> {
        let p = self.tensors(detach_params);
        let mut h = if x.rank() == 2 {
            let (b, i) = x.dims2()?;
            x.unsqueeze(0)?.broadcast_as((self.k, b, i))?.contiguous()?
        } else {
            x.clone()
        };
        let n = p.len() / 2;
        for l in 0..n {
            h = h.matmul(&p[2 * l])?.broadcast_add(&p[2 * l + 1])?;
            if l + 1 < n {
                h = h.relu()?;
            }
        }
        Ok(h)
    }

    /// Copies `src`'s weights into `self` (same shapes).
    pub fn copy_from(&self, src: &EnsembleMlp) -> CResult<()> {
        for (d, s) in self.params.iter().zip(&src.params) {
            d.set(&s.as_tensor().detach().copy()?)?;
        }
        Ok(())
    }

    /// Polyak averaging: self ← (1 − τ)·self + τ·src.
    pub fn polyak_from(&self, src: &EnsembleMlp, tau: f64) -> CResult<()> {
        for (d, s) in self.params.iter().zip(&src.params) {
            let t = ((d.as_tensor().detach() * (1.0 - tau))? + (s.as_tensor().detach() * tau)?)?;
            d.set(&t.detach())?;
        }
        Ok(())
    }
}

/// Standard-normal samples (Box–Muller) from `rng`: exploration noise that a seed reproduces.
pub fn normal_vec(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = rng.random_range(f64::EPSILON..1.0);
        let u2: f64 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let th = std::f64::consts::TAU * u2;
        out.push((r * th.cos()) as f32);
        out.push((r * th.sin()) as f32);
    }
    out.truncate(n);
    out
}

/// The tanh-squashed Gaussian policy: an MLP obs → (μ, log σ), log σ squashed into
/// [log_std_min, log_std_max] by tanh (CleanRL), action = tanh(μ + σ·ε) in [−1, 1]ᵈ.
#[derive(Clone)]
pub struct Actor {
    /// The MLP (one member), output 2·act_dim: μ then the raw log σ.
    pub net: EnsembleMlp,
    /// Action dimension.
    pub act_dim: usize,
    /// log σ bounds.
    pub log_std_min: f32,
    /// Upper bound of log σ.
    pub log_std_max: f32,
}

impl Actor {
    /// (μ, log σ), each `[B, act_dim]`.
    pub fn dist(&self, obs: &Tensor) -> CResult<(Tensor, Tensor)> {
        self.dist_opt(obs, false)
    }

    /// (μ, log σ); with `constant` the weights are detached (no graph is built for them).
    pub fn dist_opt(&self, obs: &Tensor, constant: bool) -> CResult<(Tensor, Tensor)> {
        let out = self.net.forward(obs, constant)?.squeeze(0)?;
        let mu = out.narrow(D::Minus1, 0, self.act_dim)?;
        let raw = out.narrow(D::Minus1, self.act_dim, self.act_dim)?;
        let (lo, hi) = (self.log_std_min as f64, self.log_std_max as f64);
        let log_std = ((raw.tanh()? + 1.0)? * (0.5 * (hi - lo)))?.affine(1.0, lo)?;
        Ok((mu, log_std))
    }

    /// Deterministic action tanh(μ) `[B, act_dim]`.
    pub fn mean_action(&self, obs: &Tensor) -> CResult<Tensor> {
        self.dist(obs)?.0.tanh()
    }

    /// tanh(μ) without building a graph for the weights.
    pub fn mean_action_const(&self, obs: &Tensor) -> CResult<Tensor> {
        self.dist_opt(obs, true)?.0.tanh()
    }

    /// A reparameterised sample and its log-density `([B, act_dim], [B, 1])`, noise `eps` `[B, act_dim]`.
    pub fn sample(&self, obs: &Tensor, eps: &Tensor) -> CResult<(Tensor, Tensor)> {
        self.sample_opt(obs, eps, false)
    }

    /// [`Actor::sample`], with detached weights when `constant` (targets, acting).
    pub fn sample_opt(
        &self,
        obs: &Tensor,
        eps: &Tensor,
        constant: bool,
    ) -> CResult<(Tensor, Tensor)> {
        let (mu, log_std) = self.dist_opt(obs, constant)?;
        let u = (mu + log_std.exp()?.mul(eps)?)?;
        let a = u.tanh()?;
        let half_ln_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        let gauss = ((eps.sqr()? * -0.5)? - &log_std)?.affine(1.0, -half_ln_2pi)?;
        let squash = ((a.sqr()? * -1.0)? + (1.0 + 1e-6))?.log()?;
        let logp = (gauss - squash)?.sum_keepdim(D::Minus1)?;
        Ok((a, logp))
    }
}

/// Adam (Kingma & Ba; β = 0.9, 0.999, ε = 1e-8, no weight decay, as PyTorch's default) whose
/// moments are plain tensors, so that a checkpoint can store and restore them.
pub struct Adam {
    /// Learning rate.
    pub lr: f64,
    /// Update count.
    pub t: u64,
    /// First moments, one per parameter.
    pub m: Vec<Tensor>,
    /// Second moments.
    pub v: Vec<Tensor>,
}

impl Adam {
    /// Zero moments for `params`.
    pub fn new(params: &[Var], lr: f64) -> CResult<Self> {
        let z = |p: &Var| Tensor::zeros(p.shape(), DType::F32, p.device());
        Ok(Adam {
            lr,
            t: 0,
            m: params.iter().map(z).collect::<CResult<_>>()?,
            v: params.iter().map(z).collect::<CResult<_>>()?,
        })
    }

    /// One step on `params` with the gradients of `loss` (parameters without gradient are skipped).
    pub fn backward_step(&mut self, params: &[Var], loss: &Tensor) -> CResult<()> {
        let grads = loss.backward()?;
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-8f64);
        self.t += 1;
        let c1 = 1.0 - b1.powf(self.t as f64);
        let c2 = 1.0 - b2.powf(self.t as f64);
        for (i, p) in params.iter().enumerate() {
            let Some(g) = grads.get(p.as_tensor()) else {
                continue;
            };
            // Gradients may carry an op graph; the moments must not keep it alive.
            let g = g.detach();
            let m = ((&self.m[i] * b1)? + (&g * (1.0 - b1))?)?.detach();
            let v = ((&self.v[i] * b2)? + (g.sqr()? * (1.0 - b2))?)?.detach();
            let step = ((&m * (self.lr / c1))? / ((&v * (1.0 / c2))?.sqrt()? + eps)?)?;
            p.set(&(p.as_tensor().detach() - step)?.detach())?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }
}
