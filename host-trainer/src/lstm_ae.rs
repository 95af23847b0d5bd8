//! The LSTM autoencoder baseline (Eq. 9) on candle: a causal LSTM reads the episode's
//! standardised observations o_0 … o_{t−1} and a linear head reconstructs o_t; the per-step
//! error is e_t = ‖ô_t − o_t‖² / n_o. Step 0 is reconstructed from the zero state.
//!
//! Eq. 9 scores sigmoid(e_t), which rises with anomaly. `metrics` takes normality scores
//! (higher = normal, the sign fixed once), so [`LstmAe::episode_scores`] returns
//! 1 − sigmoid(e_t) = sigmoid(−e_t): the same ranking as Eq. 9, reversed once, never per result.
//!
//! The LSTM cell is written here (gates i, f, g, o as in `candle_nn::rnn::LSTM`) so its weights
//! can be initialised from a seeded generator; training is Adam on mini-batches of whole
//! episodes (padded and masked), early-stopped on validation episodes.

use candle_core::{DType, Device, Tensor, Var, D};
use candle_nn::{AdamW, Optimizer, ParamsAdamW};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::avril::Normaliser;
use crate::dataset::{Episode, OBS_DIM};

/// LSTM autoencoder hyper-parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LstmAeConfig {
    /// LSTM hidden width.
    pub hidden: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Episodes per mini-batch.
    pub batch_episodes: usize,
    /// Upper bound on epochs.
    pub max_epochs: usize,
    /// Epochs without validation improvement before stopping.
    pub patience: usize,
    /// Train on the first `n` steps of each episode only (`None`: whole episodes).
    pub train_steps: Option<usize>,
    /// Seed of the initialisation and the shuffles.
    pub seed: u64,
}

impl Default for LstmAeConfig {
    fn default() -> Self {
        Self {
            hidden: 64,
            learning_rate: 1e-3,
            batch_episodes: 16,
            max_epochs: 100,
            patience: 10,
            train_steps: None,
            seed: 0,
        }
    }
}

/// Why the LSTM autoencoder could not be trained.
#[derive(Debug, thiserror::Error)]
pub enum LstmAeError {
    /// Bad configuration or data.
    #[error("LSTM-AE: {0}")]
    Invalid(String),
    /// The loss became NaN or infinite.
    #[error("LSTM-AE: the loss diverged at epoch {0}")]
    Diverged(usize),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// A trained LSTM autoencoder with its input standardisation and loss curves.
#[derive(Debug, Clone)]
pub struct LstmAe {
    w_ih: Var,
    w_hh: Var,
    b: Var,
    w_out: Var,
    b_out: Var,
    hidden: usize,
    normaliser: Normaliser,
    /// Mean training loss per epoch.
    pub train_loss: Vec<f64>,
    /// Validation loss per epoch.
    pub val_loss: Vec<f64>,
    device: Device,
}

fn uniform(rng: &mut ChaCha8Rng, n: usize, bound: f32) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-bound..bound)).collect()
}

impl LstmAe {
    fn init(cfg: &LstmAeConfig, normaliser: Normaliser) -> candle_core::Result<Self> {
        let device = Device::Cpu;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let h = cfg.hidden;
        let k = 1.0 / (h as f32).sqrt();
        Ok(Self {
            w_ih: Var::from_vec(
                uniform(&mut rng, 4 * h * OBS_DIM, k),
                (4 * h, OBS_DIM),
                &device,
            )?,
            w_hh: Var::from_vec(uniform(&mut rng, 4 * h * h, k), (4 * h, h), &device)?,
            b: Var::zeros(4 * h, DType::F32, &device)?,
            w_out: Var::from_vec(uniform(&mut rng, OBS_DIM * h, k), (OBS_DIM, h), &device)?,
            b_out: Var::zeros(OBS_DIM, DType::F32, &device)?,
            hidden: h,
            normaliser,
            train_loss: Vec::new(),
            val_loss: Vec::new(),
            device,
        })
    }

    fn vars(&self) -> Vec<Var> {
        vec![
            self.w_ih.clone(),
            self.w_hh.clone(),
            self.b.clone(),
            self.w_out.clone(),
            self.b_out.clone(),
        ]
    }

    /// Per-step squared errors `[B, T]` of standardised sequences `x` `[B, T, 19]`.
    fn errors(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let (b, t, _) = x.dims3()?;
        let mut h = Tensor::zeros((b, self.hidden), DType::F32, &self.device)?;
        let mut c = h.clone();
        let mut preds = Vec::with_capacity(t);
        for step in 0..t {
            // Predict o_step from the state after o_0 … o_{step−1}.
            preds.push(
                h.matmul(&self.w_out.as_tensor().t()?)?
                    .broadcast_add(self.b_out.as_tensor())?,
            );
            if step + 1 == t {
                break;
            }
            let xt = x.narrow(1, step, 1)?.squeeze(1)?;
            let gates = (xt.matmul(&self.w_ih.as_tensor().t()?)?
                + h.matmul(&self.w_hh.as_tensor().t()?)?)?
            .broadcast_add(self.b.as_tensor())?;
            let g = gates.chunk(4, 1)?;
            let (i, f) = (
                candle_nn::ops::sigmoid(&g[0])?,
                candle_nn::ops::sigmoid(&g[1])?,
            );
            let (cell, o) = (g[2].tanh()?, candle_nn::ops::sigmoid(&g[3])?);
            c = ((f * &c)? + (i * cell)?)?;
            h = (o * c.tanh()?)?;
        }
        let pred = Tensor::stack(&preds, 1)?;
        (pred - x)?.sqr()?.mean(D::Minus1)
    }

    /// Standardised, zero-padded sequences `[B, T, 19]` and their mask `[B, T]`.
    fn pack(
        &self,
        eps: &[&Episode],
        limit: Option<usize>,
    ) -> candle_core::Result<(Tensor, Tensor)> {
        let len = |e: &Episode| limit.map_or(e.len(), |n| e.len().min(n));
        let t = eps.iter().map(|e| len(e)).max().unwrap_or(0).max(1);
        let mut x = vec![0f32; eps.len() * t * OBS_DIM];
        let mut m = vec![0f32; eps.len() * t];
        for (k, e) in eps.iter().enumerate() {
            for (s, o) in e.exo.iter().take(len(e)).enumerate() {
                let z = self.normaliser.apply(o);
                x[(k * t + s) * OBS_DIM..(k * t + s + 1) * OBS_DIM].copy_from_slice(&z);
                m[k * t + s] = 1.0;
            }
        }
        Ok((
            Tensor::from_vec(x, (eps.len(), t, OBS_DIM), &self.device)?,
            Tensor::from_vec(m, (eps.len(), t), &self.device)?,
        ))
    }

    fn masked_loss(
        &self,
        eps: &[&Episode],
        limit: Option<usize>,
    ) -> candle_core::Result<(Tensor, f64)> {
        let (x, mask) = self.pack(eps, limit)?;
        let n: f64 = mask.sum_all()?.to_scalar::<f32>()?.into();
        let loss = ((self.errors(&x)? * mask)?.sum_all()? / n.max(1.0))?;
        Ok((loss, n))
    }

    /// Trains on normal episodes, early-stopping on `val`; keeps the best validation weights.
    pub fn train(
        cfg: &LstmAeConfig,
        train: &[Episode],
        val: &[Episode],
    ) -> Result<Self, LstmAeError> {
        if cfg.hidden == 0 || cfg.batch_episodes == 0 || cfg.max_epochs == 0 {
            return Err(LstmAeError::Invalid(
                "hidden, batch_episodes and max_epochs must be ≥ 1".into(),
            ));
        }
        if !(cfg.learning_rate > 0.0 && cfg.learning_rate.is_finite()) {
            return Err(LstmAeError::Invalid(format!(
                "learning_rate {}",
                cfg.learning_rate
            )));
        }
        if train.is_empty() || val.is_empty() {
            return Err(LstmAeError::Invalid(
                "training and validation sets must be non-empty".into(),
            ));
        }
        if train
            .iter()
            .chain(val)
            .any(|e| !e.is_normal() || e.is_empty())
        {
            return Err(LstmAeError::Invalid(
                "episodes must be normal and non-empty".into(),
            ));
        }
        let norm = Normaliser::fit(train.iter().flat_map(|e| e.exo.iter()));
        let mut model = Self::init(cfg, norm)?;
        let mut opt = AdamW::new(
            model.vars(),
            ParamsAdamW {
                lr: cfg.learning_rate,
                weight_decay: 0.0,
                ..ParamsAdamW::default()
            },
        )?;
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x4c53_544d);
        let mut order: Vec<usize> = (0..train.len()).collect();
        let val_refs: Vec<&Episode> = val.iter().collect();
        let snapshot = |m: &Self| -> candle_core::Result<Vec<Tensor>> {
            m.vars().iter().map(|v| v.as_tensor().copy()).collect()
        };
        let mut best = (f64::INFINITY, snapshot(&model)?);
        let mut since_best = 0;
        for epoch in 1..=cfg.max_epochs {
            order.shuffle(&mut rng);
            let (mut acc, mut n) = (0.0, 0.0);
            for chunk in order.chunks(cfg.batch_episodes) {
                let eps: Vec<&Episode> = chunk.iter().map(|&i| &train[i]).collect();
                let (loss, count) = model.masked_loss(&eps, cfg.train_steps)?;
                let v: f64 = loss.to_scalar::<f32>()?.into();
                if !v.is_finite() {
                    return Err(LstmAeError::Diverged(epoch));
                }
                opt.backward_step(&loss)?;
                acc += v * count;
                n += count;
            }
            model.train_loss.push(acc / n.max(1.0));
            let mut vacc = 0.0;
            let mut vn = 0.0;
            for chunk in val_refs.chunks(cfg.batch_episodes) {
                let (loss, count) = model.masked_loss(chunk, cfg.train_steps)?;
                vacc += f64::from(loss.to_scalar::<f32>()?) * count;
                vn += count;
            }
            let v = vacc / vn.max(1.0);
            model.val_loss.push(v);
            if v < best.0 {
                best = (v, snapshot(&model)?);
                since_best = 0;
            } else {
                since_best += 1;
                if since_best >= cfg.patience {
                    break;
                }
            }
        }
        for (var, t) in model.vars().iter().zip(&best.1) {
            var.set(t)?;
        }
        Ok(model)
    }

    /// Reconstruction error e_t = ‖ô_t − o_t‖² / n_o at every step of an episode.
    pub fn episode_errors(&self, episode: &Episode) -> candle_core::Result<Vec<f64>> {
        self.prefix_errors(episode, usize::MAX)
    }

    /// e_t at each of the first `steps` steps of an episode: the LSTM is causal and runs one
    /// step at a time, so these are the first `steps` of [`LstmAe::episode_errors`] exactly.
    pub fn prefix_errors(&self, episode: &Episode, steps: usize) -> candle_core::Result<Vec<f64>> {
        if episode.is_empty() || steps == 0 {
            return Ok(Vec::new());
        }
        let (x, _) = self.pack(&[episode], Some(steps))?;
        let e: Vec<f32> = self.errors(&x)?.squeeze(0)?.to_vec1()?;
        Ok(e.into_iter().map(f64::from).collect())
    }

    /// Normality score 1 − sigmoid(e_t) per step (Eq. 9 reversed once; see the module docs).
    pub fn episode_scores(&self, episode: &Episode) -> candle_core::Result<Vec<f64>> {
        Ok(self
            .episode_errors(episode)?
            .into_iter()
            .map(|e| 1.0 / (1.0 + e.exp()))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::metrics::{auc_a, faulty_scores, LATEST_INJECTION, WINDOW};
    use crate::synthetic::SyntheticTask;

    fn quick() -> LstmAeConfig {
        LstmAeConfig {
            hidden: 16,
            max_epochs: 25,
            learning_rate: 1e-2,
            batch_episodes: 8,
            seed: 1,
            ..LstmAeConfig::default()
        }
    }

    #[test]
    fn learns_and_detects_synthetic_drift() {
        let task = SyntheticTask::default();
        let normal = task.normal(40, 0);
        let m = LstmAe::train(&quick(), &normal[..24], &normal[24..32]).unwrap();
        assert!(m.val_loss.iter().cloned().fold(f64::INFINITY, f64::min) < m.val_loss[0]);
        assert!(m.train_loss.last().unwrap() < &m.train_loss[0]);
        let eval: Vec<Vec<f64>> = normal[32..]
            .iter()
            .map(|e| m.episode_scores(e).unwrap())
            .collect();
        let faulty = task.faulty(4, 1..=LATEST_INJECTION, 900);
        let traces = faulty
            .iter()
            .map(|e| m.episode_scores(e).unwrap())
            .collect();
        let r = auc_a(
            &eval,
            &faulty_scores(&faulty, traces),
            1..=LATEST_INJECTION,
            WINDOW,
        )
        .unwrap();
        eprintln!("LSTM-AE synthetic AUC_a {:.3}", r.mean);
        assert!(r.mean > 0.5, "{r:?}");
    }

    #[test]
    fn prediction_is_causal_and_seeded() {
        let task = SyntheticTask::default();
        let normal = task.normal(6, 0);
        let cfg = LstmAeConfig {
            max_epochs: 2,
            ..quick()
        };
        let a = LstmAe::train(&cfg, &normal[..4], &normal[4..]).unwrap();
        let b = LstmAe::train(&cfg, &normal[..4], &normal[4..]).unwrap();
        assert_eq!(a.val_loss, b.val_loss);
        // Changing o_5 changes the error at step 5 (it is the target) but none before it.
        let mut ep = normal[0].clone();
        let before = a.episode_errors(&ep).unwrap();
        ep.exo[5][0] += 3.0;
        let after = a.episode_errors(&ep).unwrap();
        assert_eq!(before[..5], after[..5]);
        assert_ne!(before[5], after[5]);
        assert_ne!(before[6], after[6]);
        let scores = a.episode_scores(&ep).unwrap();
        assert!(scores.iter().all(|s| *s > 0.0 && *s <= 0.5));
    }

    #[test]
    fn refuses_faulty_or_empty_sets() {
        let task = SyntheticTask::default();
        let faulty = task.faulty(1, 1..=1, 0);
        let normal = task.normal(2, 0);
        assert!(LstmAe::train(&quick(), &faulty, &normal).is_err());
        assert!(LstmAe::train(&quick(), &normal, &[]).is_err());
    }
}
