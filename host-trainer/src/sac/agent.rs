//! The SAC learner: networks, optimisers, one gradient update, acting, checkpoint tensors.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use candle_core::{Device, Tensor, Var, D};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::buffer::Batch;
use super::config::SacConfig;
use super::io;
use super::nets::{normal_vec, Actor, Adam, EnsembleMlp};

/// Losses and temperature of one update (for logs).
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct UpdateStats {
    /// Critic loss (sum of both critics' MSE).
    pub critic_loss: f32,
    /// Actor loss.
    pub actor_loss: f32,
    /// Temperature α.
    pub alpha: f32,
    /// Mean Q of the batch.
    pub q_mean: f32,
    /// Behaviour-cloning MSE on the demonstration rows (0 without demonstrations).
    pub bc_mse: f32,
}

/// Soft Actor-Critic (Haarnoja et al. 2018, with the automatic temperature of the 2019 version).
pub struct Sac {
    /// Hyperparameters.
    pub cfg: SacConfig,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The policy.
    pub actor: Actor,
    /// Twin critics (an ensemble of 2) on concat(s, a).
    pub critic: EnsembleMlp,
    /// Polyak-averaged target critics.
    pub target: EnsembleMlp,
    /// log α.
    pub log_alpha: Var,
    /// Actor optimiser.
    pub actor_opt: Adam,
    /// Critic optimiser.
    pub critic_opt: Adam,
    /// Temperature optimiser.
    pub alpha_opt: Adam,
    /// Critic updates done.
    pub updates: u64,
    /// RNG of the policy noise inside updates.
    pub rng: ChaCha8Rng,
    dev: Device,
    target_entropy: f64,
}

/// A tensor from a flat row-major vector.
fn mat(v: &[f32], rows: usize, cols: usize, dev: &Device) -> Result<Tensor> {
    Ok(Tensor::from_slice(v, (rows, cols), dev)?)
}

fn scalar(t: &Tensor) -> f32 {
    t.to_scalar::<f32>().unwrap_or(f32::NAN)
}

impl Sac {
    /// Fresh networks for the given dimensions, initialised from `cfg.seed`.
    pub fn new(cfg: &SacConfig, obs_dim: usize, act_dim: usize) -> Result<Self> {
        cfg.validate().map_err(anyhow::Error::msg)?;
        let dev = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5ac0_0001);
        let mut adims = vec![obs_dim];
        adims.extend(&cfg.hidden);
        adims.push(2 * act_dim);
        let mut cdims = vec![obs_dim + act_dim];
        cdims.extend(&cfg.hidden);
        cdims.push(1);
        let actor = Actor {
            net: EnsembleMlp::new(1, &adims, &mut rng, &dev)?,
            act_dim,
            log_std_min: cfg.log_std_min,
            log_std_max: cfg.log_std_max,
        };
        let critic = EnsembleMlp::new(2, &cdims, &mut rng, &dev)?;
        let target = EnsembleMlp::new(2, &cdims, &mut rng, &dev)?;
        target.copy_from(&critic)?;
        let log_alpha = Var::from_tensor(&Tensor::new(&[cfg.init_alpha.ln() as f32], &dev)?)?;
        let actor_opt = Adam::new(&actor.net.params, cfg.actor_lr)?;
        let critic_opt = Adam::new(&critic.params, cfg.critic_lr)?;
        let alpha_opt = Adam::new(std::slice::from_ref(&log_alpha), cfg.alpha_lr)?;
        Ok(Sac {
            cfg: cfg.clone(),
            obs_dim,
            act_dim,
            actor,
            critic,
            target,
            log_alpha,
            actor_opt,
            critic_opt,
            alpha_opt,
            updates: 0,
            rng: ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5ac0_0002),
            dev,
            target_entropy: cfg.target_entropy.unwrap_or(-(act_dim as f64)),
        })
    }

    /// Current α.
    pub fn alpha(&self) -> f32 {
        self.log_alpha
            .as_tensor()
            .to_vec1::<f32>()
            .map(|v| v[0].exp())
            .unwrap_or(f32::NAN)
    }

    fn noise(&mut self, rows: usize) -> Result<Tensor> {
        let n = normal_vec(&mut self.rng, rows * self.act_dim);
        mat(&n, rows, self.act_dim, &self.dev)
    }

    /// The policy's action for one observation: tanh(μ) when `deterministic`, else a sample
    /// with noise from `rng`.
    pub fn act(&self, obs: &[f32], deterministic: bool, rng: &mut ChaCha8Rng) -> Result<Vec<f32>> {
        let o = mat(obs, 1, self.obs_dim, &self.dev)?;
        let a = if deterministic {
            self.actor.mean_action_const(&o)?
        } else {
            let eps = mat(&normal_vec(rng, self.act_dim), 1, self.act_dim, &self.dev)?;
            self.actor.sample_opt(&o, &eps, true)?.0
        };
        Ok(a.flatten_all()?.to_vec1::<f32>()?)
    }

    /// min over the twin critics of `net` at (obs, act): `[B, 1]`.
    fn min_q(net: &EnsembleMlp, obs: &Tensor, act: &Tensor, detach: bool) -> Result<Tensor> {
        let x = Tensor::cat(&[obs, act], D::Minus1)?;
        let q = net.forward(&x, detach)?; // [2, B, 1]
        Ok(q.get(0)?.minimum(&q.get(1)?)?)
    }

    /// One SAC gradient update on `b`: critics, then (every `policy_frequency`) actor and α,
    /// then the Polyak update of the targets.
    pub fn update(&mut self, b: &Batch) -> Result<UpdateStats> {
        let (n, od, ad) = (b.n, self.obs_dim, self.act_dim);
        let obs = mat(&b.obs, n, od, &self.dev)?;
        let act = mat(&b.act, n, ad, &self.dev)?;
        let next_obs = mat(&b.next_obs, n, od, &self.dev)?;
        let rew = mat(&b.rew, n, 1, &self.dev)?;
        let not_done = mat(
            &b.terminal.iter().map(|t| 1.0 - t).collect::<Vec<_>>(),
            n,
            1,
            &self.dev,
        )?;
        let alpha = self.alpha() as f64;
        // Soft Bellman target, no gradient.
        let eps = self.noise(n)?;
        let (na, nlogp) = self.actor.sample_opt(&next_obs, &eps, true)?;
        let q_next = Self::min_q(&self.target, &next_obs, &na.detach(), true)?;
        let v_next = (q_next - (nlogp.detach() * alpha)?)?;
        let y = (rew + (not_done.mul(&v_next)? * self.cfg.gamma as f64)?)?.detach();
        // Critic loss: MSE of both critics against y.
        let x = Tensor::cat(&[&obs, &act], D::Minus1)?;
        let q = self.critic.forward(&x, false)?; // [2, n, 1]
        let critic_loss = (q.broadcast_sub(&y.unsqueeze(0)?)?.sqr()?.mean_all()? * 2.0)?;
        self.critic_opt
            .backward_step(&self.critic.params, &critic_loss)?;
        let mut st = UpdateStats {
            critic_loss: scalar(&critic_loss),
            alpha: alpha as f32,
            q_mean: scalar(&q.mean_all()?),
            ..Default::default()
        };
        self.updates += 1;
        if self.updates % self.cfg.policy_frequency as u64 == 0 {
            for _ in 0..self.cfg.policy_frequency {
                st = self.actor_alpha_step(&obs, Some((&act, b)), st)?;
            }
        }
        self.target.polyak_from(&self.critic, self.cfg.tau as f64)?;
        Ok(st)
    }

    fn actor_alpha_step(
        &mut self,
        obs: &Tensor,
        demo: Option<(&Tensor, &Batch)>,
        mut st: UpdateStats,
    ) -> Result<UpdateStats> {
        let n = obs.dims2()?.0;
        let alpha = self.alpha() as f64;
        let eps = self.noise(n)?;
        let (pi, logp) = self.actor.sample(obs, &eps)?;
        // Actor gradients only: the critic weights are constants here.
        let qpi = Self::min_q(&self.critic, obs, &pi, true)?;
        let sac_term = ((logp.clone() * alpha)? - &qpi)?.mean_all()?;
        let n_demo: f32 = demo.map(|(_, b)| b.demo.iter().sum()).unwrap_or(0.0);
        let loss = if self.cfg.bc_weight > 0.0 && n_demo > 0.0 {
            let (act, b) = demo.expect("n_demo > 0 implies a batch");
            let mask = mat(&b.demo, n, 1, &self.dev)?;
            let mean = self.actor.mean_action(obs)?;
            let se = (mean - act)?.sqr()?.sum_keepdim(D::Minus1)?.mul(&mask)?;
            let bc = (se.sum_all()? / n_demo as f64)?;
            st.bc_mse = scalar(&bc) / self.act_dim as f32;
            let qscale = scalar(&qpi.abs()?.mean_all()?).max(1e-3) as f64;
            ((sac_term / qscale)? + (bc * self.cfg.bc_weight as f64)?)?
        } else {
            sac_term
        };
        self.actor_opt
            .backward_step(&self.actor.net.params, &loss)?;
        st.actor_loss = scalar(&loss);
        if self.cfg.autotune {
            let m = logp.detach().mean_all()?.to_scalar::<f32>()? as f64 + self.target_entropy;
            let a_loss = (self.log_alpha.as_tensor() * (-m))?.sum_all()?;
            self.alpha_opt
                .backward_step(std::slice::from_ref(&self.log_alpha), &a_loss)?;
        }
        Ok(st)
    }

    /// One behaviour-cloning step (MSE of tanh(μ) to the batch actions), for pre-training on
    /// demonstrations. Returns the per-dimension MSE.
    pub fn bc_step(&mut self, b: &Batch) -> Result<f32> {
        let obs = mat(&b.obs, b.n, self.obs_dim, &self.dev)?;
        let act = mat(&b.act, b.n, self.act_dim, &self.dev)?;
        let mean = self.actor.mean_action(&obs)?;
        let loss = (mean - act)?.sqr()?.mean_all()?;
        self.actor_opt
            .backward_step(&self.actor.net.params, &loss)?;
        Ok(scalar(&loss))
    }

    /// The learnable tensors by checkpoint prefix, in the order checkpoints list them.
    fn nets(&self) -> [(&'static str, &[Var]); 4] {
        [
            ("actor", &self.actor.net.params),
            ("critic", &self.critic.params),
            ("target", &self.target.params),
            ("log_alpha", std::slice::from_ref(&self.log_alpha)),
        ]
    }

    /// Every learnable and optimiser tensor, by name (for checkpoints).
    pub fn named_tensors(&self) -> Vec<(String, Tensor)> {
        let mut v = Vec::new();
        for (name, ps) in self.nets() {
            for (i, p) in ps.iter().enumerate() {
                v.push((format!("{name}.{i}"), p.as_tensor().clone()));
            }
        }
        for (name, o) in [
            ("actor", &self.actor_opt),
            ("critic", &self.critic_opt),
            ("alpha", &self.alpha_opt),
        ] {
            for (i, (m, s)) in o.m.iter().zip(&o.v).enumerate() {
                v.push((format!("adam.{name}.m.{i}"), m.clone()));
                v.push((format!("adam.{name}.v.{i}"), s.clone()));
            }
        }
        v
    }

    /// Scalar state for the checkpoint metadata.
    pub fn meta(&self) -> HashMap<String, String> {
        let mut m = HashMap::new();
        m.insert("updates".into(), self.updates.to_string());
        m.insert("adam.actor.t".into(), self.actor_opt.t.to_string());
        m.insert("adam.critic.t".into(), self.critic_opt.t.to_string());
        m.insert("adam.alpha.t".into(), self.alpha_opt.t.to_string());
        m.insert("rng.word_pos".into(), self.rng.get_word_pos().to_string());
        m
    }

    /// Restores everything [`Sac::named_tensors`] and [`Sac::meta`] wrote.
    pub fn restore(&mut self, arrays: &io::Arrays, meta: &HashMap<String, String>) -> Result<()> {
        let dev = self.dev.clone();
        for (name, ps) in self.nets() {
            for (i, p) in ps.iter().enumerate() {
                p.set(&io::take(arrays, &format!("{name}.{i}"), p.dims(), &dev)?)?;
            }
        }
        let parse = |k: &str| -> Result<u128> {
            io::meta_get(meta, k)?
                .parse::<u128>()
                .with_context(|| format!("metadata '{k}' is not an integer"))
        };
        for (name, o) in [
            ("actor", &mut self.actor_opt),
            ("critic", &mut self.critic_opt),
            ("alpha", &mut self.alpha_opt),
        ] {
            for i in 0..o.m.len() {
                let dims = o.m[i].dims().to_vec();
                o.m[i] = io::take(arrays, &format!("adam.{name}.m.{i}"), &dims, &dev)?;
                o.v[i] = io::take(arrays, &format!("adam.{name}.v.{i}"), &dims, &dev)?;
            }
            o.t = parse(&format!("adam.{name}.t"))? as u64;
        }
        self.updates = parse("updates")? as u64;
        self.rng.set_word_pos(parse("rng.word_pos")?);
        Ok(())
    }

    /// Writes the policy alone (actor weights and the metadata a [`super::SacController`]
    /// needs) to `path`.
    pub fn save_policy(&self, path: &Path, extra: HashMap<String, String>) -> Result<()> {
        let mut meta = extra;
        meta.insert("format".into(), super::POLICY_FORMAT.into());
        meta.insert("version".into(), super::POLICY_VERSION.into());
        meta.insert("obs_dim".into(), self.obs_dim.to_string());
        meta.insert("act_dim".into(), self.act_dim.to_string());
        meta.insert("config".into(), self.cfg.to_toml_string());
        let t: Vec<(String, Tensor)> = self
            .actor
            .net
            .params
            .iter()
            .enumerate()
            .map(|(i, p)| (format!("actor.{i}"), p.as_tensor().clone()))
            .collect();
        io::save(path, &t, meta)
    }

    /// Loads a policy written by [`Sac::save_policy`] (critics stay freshly initialised).
    pub fn load_policy(path: &Path) -> Result<(Sac, HashMap<String, String>)> {
        let (arrays, meta) = io::load(path)?;
        let ctx = || format!("policy file {}", path.display());
        if meta.get("format").map(String::as_str) != Some(super::POLICY_FORMAT) {
            bail!(
                "{}: metadata 'format' is {:?}, expected {:?}",
                ctx(),
                meta.get("format"),
                super::POLICY_FORMAT
            );
        }
        if meta.get("version").map(String::as_str) != Some(super::POLICY_VERSION) {
            bail!("{}: unsupported version {:?}", ctx(), meta.get("version"));
        }
        let cfg = SacConfig::from_toml_str(io::meta_get(&meta, "config").with_context(ctx)?)
            .map_err(anyhow::Error::msg)
            .with_context(ctx)?;
        let dim = |k: &str| -> Result<usize> {
            io::meta_get(&meta, k)?
                .parse()
                .with_context(|| format!("metadata '{k}' is not an integer"))
        };
        let (od, ad) = (
            dim("obs_dim").with_context(ctx)?,
            dim("act_dim").with_context(ctx)?,
        );
        let sac = Sac::new(&cfg, od, ad).with_context(ctx)?;
        for (i, p) in sac.actor.net.params.iter().enumerate() {
            p.set(
                &io::take(&arrays, &format!("actor.{i}"), p.dims(), &sac.dev).with_context(ctx)?,
            )?;
        }
        Ok((sac, meta))
    }
}
