//! AVRIL training: Adam on shuffled mini-batches of normal transitions, early stopping on a
//! validation split, the best-validation weights kept, and the loss history returned.

use candle_core::{Device, Tensor};
use candle_nn::ParamsAdamW;
use rand::seq::SliceRandom;
use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal, StandardNormal};
use serde::{Deserialize, Serialize};

use super::average::WeightAverage;
use super::config::AvrilConfig;
use super::local_scale::LocalScale;
use super::loss::{avril_loss, Batch, LossValues};
use super::model::{AvrilModel, Normaliser};
use super::optim::FusedAdamW;
use crate::csv_text::{self, Plain};
use crate::dataset::{transitions, Episode, N_JOINTS};
use crate::method::StateKind;

/// Why training could not run or finish.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The configuration is invalid.
    #[error(transparent)]
    Config(#[from] crate::error::ConfigError),
    /// A faulty episode was passed: AVRIL learns from normal operation only.
    #[error(
        "{set} episode {index} carries a fault: training and validation use normal episodes only"
    )]
    FaultyEpisode {
        /// "training" or "validation".
        set: &'static str,
        /// Position in that set.
        index: usize,
    },
    /// An episode fails validation.
    #[error("{set} episode {index}: {reason}")]
    BadEpisode {
        /// "training" or "validation".
        set: &'static str,
        /// Position in that set.
        index: usize,
        /// What is wrong.
        reason: crate::dataset::EpisodeError,
    },
    /// A split has fewer than two transitions.
    #[error("the {0} set has fewer than 2 transitions")]
    TooFewTransitions(&'static str),
    /// The loss became NaN or infinite.
    #[error("the loss diverged (non-finite) at epoch {epoch}")]
    Diverged {
        /// 1-based epoch.
        epoch: usize,
    },
    /// The locally scaled contrast's neighbour index could not be built or queried.
    #[error("the locally scaled contrast: {0}")]
    LocalScale(Box<crate::method::MethodError>),
    /// A tensor operation failed.
    #[error("candle: {0}")]
    Candle(#[from] candle_core::Error),
}

/// Per-epoch mean loss terms on the training and validation sets.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LossHistory {
    /// Validation loss of the freshly initialised model (epoch 0).
    pub initial_val: LossValues,
    /// Mean training loss over each epoch's batches.
    pub train: Vec<LossValues>,
    /// Validation loss after each epoch.
    pub val: Vec<LossValues>,
}

impl LossHistory {
    /// CSV with one row per epoch (epoch 0 = the initial validation loss, train columns empty):
    /// `epoch,train_total,train_behaviour,train_kl,train_consistency,train_variance,val_…`.
    pub fn to_csv(&self) -> String {
        let terms = [
            "total",
            "behaviour",
            "kl",
            "consistency",
            "variance",
            "contrast",
        ];
        let header = std::iter::once("epoch".to_string())
            .chain(terms.map(|t| format!("train_{t}")))
            .chain(terms.map(|t| format!("val_{t}")));
        let cols = |v: &LossValues| {
            [
                v.total,
                v.behaviour,
                v.kl,
                v.consistency,
                v.variance,
                v.contrast,
            ]
            .map(Plain)
        };
        let first = (0, [None; 6], cols(&self.initial_val));
        let epochs = self.train.iter().zip(&self.val).enumerate();
        let rows = std::iter::once(first)
            .chain(epochs.map(|(e, (t, v))| (e + 1, cols(t).map(Some), cols(v))));
        csv_text::to_string(header, rows)
    }

    /// An SVG plot of the total training and validation loss per epoch.
    pub fn to_svg(&self, title: &str) -> String {
        let train: Vec<f64> = std::iter::once(f64::NAN)
            .chain(self.train.iter().map(|v| v.total))
            .collect();
        let val: Vec<f64> = std::iter::once(self.initial_val.total)
            .chain(self.val.iter().map(|v| v.total))
            .collect();
        plotting::line_plot_svg(
            title,
            "epoch",
            "loss",
            &[
                plotting::Series {
                    name: "train",
                    values: &train,
                },
                plotting::Series {
                    name: "validation",
                    values: &val,
                },
            ],
        )
    }
}

/// A trained model with how its training went.
#[derive(Debug, Clone)]
pub struct TrainOutcome {
    /// The model with the weights of the best validation epoch.
    pub model: AvrilModel,
    /// Loss curves.
    pub history: LossHistory,
    /// 1-based epoch whose weights were kept (0: none improved on the initial weights).
    pub best_epoch: usize,
    /// Whether patience ran out before `max_epochs`.
    pub stopped_early: bool,
    /// The seed used (from the config), recorded with the result.
    pub seed: u64,
}

/// Transitions (s_t, a_t, s_{t+1}, a_{t+1}) flattened into host arrays, states already
/// normalised (s = the observation or the Markov state of `method::state`).
struct Flat {
    dim: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<u32>,
    next_actions: Vec<u32>,
    /// Each transition's contrast-σ factor (`contrast_local_k`; `None`: 1 for all).
    local: Option<Vec<f32>>,
}

impl Flat {
    fn new(episodes: &[Episode], kind: StateKind, norm: &Normaliser) -> Self {
        let mut f = Flat {
            dim: kind.dim(),
            obs: Vec::new(),
            next_obs: Vec::new(),
            actions: Vec::new(),
            next_actions: Vec::new(),
            local: None,
        };
        for ep in episodes {
            let states: Vec<Vec<f32>> = kind.states(ep).iter().map(|s| norm.apply(s)).collect();
            let n = states.len().min(ep.actions.len());
            for t in 0..n.saturating_sub(1) {
                f.obs.extend_from_slice(&states[t]);
                f.next_obs.extend_from_slice(&states[t + 1]);
                f.actions
                    .extend(ep.actions[t].iter().map(|&a| u32::from(a)));
                f.next_actions
                    .extend(ep.actions[t + 1].iter().map(|&a| u32::from(a)));
            }
        }
        f
    }

    fn len(&self) -> usize {
        self.actions.len() / N_JOINTS
    }

    /// The transitions `idx` as a batch; with `noise` = (rng, scales) also their off-support
    /// versions for the state-contrast term (`Flat::perturbed`).
    fn batch(
        &self,
        idx: &[usize],
        device: &Device,
        noise: Option<(&mut ChaCha8Rng, NoiseScales)>,
    ) -> candle_core::Result<Batch> {
        fn rows<T: Copy>(idx: &[usize], src: &[T], w: usize) -> Vec<T> {
            let mut out = Vec::with_capacity(idx.len() * w);
            for &i in idx {
                out.extend_from_slice(&src[i * w..(i + 1) * w]);
            }
            out
        }
        let n = idx.len();
        let d = self.dim;
        let obs = rows(idx, &self.obs, d);
        let perturbed = match noise {
            Some((rng, scales)) => {
                let local: Option<Vec<f32>> =
                    (self.local.as_ref()).map(|l| idx.iter().map(|&i| l[i]).collect());
                Some(self.perturbed(&obs, local.as_deref(), rng, scales, device)?)
            }
            None => None,
        };
        Ok(Batch {
            obs: Tensor::from_vec(obs, (n, d), device)?,
            next_obs: Tensor::from_vec(rows(idx, &self.next_obs, d), (n, d), device)?,
            actions: Tensor::from_vec(rows(idx, &self.actions, N_JOINTS), (n, N_JOINTS), device)?,
            next_actions: Tensor::from_vec(
                rows(idx, &self.next_actions, N_JOINTS),
                (n, N_JOINTS),
                device,
            )?,
            perturbed,
        })
    }

    /// The contrast term's off-support states: each row of `obs` (a batch, `dim` wide),
    /// first with its motion swapped for another row's (share `scales.motion_shuffle`, Markov
    /// state only), then perturbed by N(0, σ²) per component, σ times the row's `local` factor
    /// when there is one.
    fn perturbed(
        &self,
        obs: &[f32],
        local: Option<&[f32]>,
        rng: &mut ChaCha8Rng,
        scales: NoiseScales,
        device: &Device,
    ) -> candle_core::Result<Tensor> {
        let d = self.dim;
        let n = obs.len() / d;
        let mut obs = obs.to_vec();
        if scales.motion_shuffle > 0.0 && n >= 2 {
            // The motion half of the Markov state (o_t, o_t − o_{t−1}); a row takes the motion
            // of a different row, drawn before this loop changes any, so no motion is a copy
            // of an already shuffled one.
            let half = d / 2;
            let source = obs.clone();
            for i in 0..n {
                let u: f32 = rng.random();
                if u >= scales.motion_shuffle {
                    continue;
                }
                let mut j = rng.random_range(0..n - 1);
                if j >= i {
                    j += 1;
                }
                obs[i * d + half..(i + 1) * d].copy_from_slice(&source[j * d + half..(j + 1) * d]);
            }
        }
        // Factor 1 leaves σ's bits as they are (x · 1 = x), so no factor is the unscaled noise.
        let factor = |row: usize| local.map_or(1.0, |l| l[row]);
        if scales.dim_share < 1.0 {
            return Tensor::from_vec(
                sparse_perturbation(&obs, d, rng, scales, &factor),
                (n, d),
                device,
            );
        }
        let p: Vec<f32> = match scales.min {
            None if local.is_some() => {
                let mut p = Vec::with_capacity(obs.len());
                for (r, row) in obs.chunks(d).enumerate() {
                    let sd = scales.max * factor(r);
                    p.extend(row.iter().map(|&x| {
                        let e: f32 = StandardNormal.sample(&mut *rng);
                        x + sd * e
                    }));
                }
                p
            }
            None => {
                let normal = Normal::new(0.0f32, scales.max).map_err(candle_core::Error::wrap)?;
                obs.iter().map(|&x| x + normal.sample(&mut *rng)).collect()
            }
            Some(min) => {
                // One σ per observation, log-uniform on [min, max]: each row is a sample at
                // one scale, so every scale pushes the reward down around the expert's states.
                let ratio = scales.max / min;
                let mut p = Vec::with_capacity(obs.len());
                for (r, row) in obs.chunks(d).enumerate() {
                    let u: f32 = rng.random();
                    let sd = min * ratio.powf(u) * factor(r);
                    p.extend(row.iter().map(|&x| {
                        let e: f32 = StandardNormal.sample(&mut *rng);
                        x + sd * e
                    }));
                }
                p
            }
        };
        Tensor::from_vec(p, (n, d), device)
    }
}

/// [`Flat::perturbed`]'s noise when only a share of each row's components is perturbed: per
/// row of `obs` (`d` wide), its σ (as the dense noise draws it, times the row's `factor`),
/// then ⌈share·d⌉ distinct components, each moved by σ·N(0, 1); the others keep their value.
fn sparse_perturbation(
    obs: &[f32],
    d: usize,
    rng: &mut ChaCha8Rng,
    scales: NoiseScales,
    factor: &dyn Fn(usize) -> f32,
) -> Vec<f32> {
    let m = ((scales.dim_share * d as f64).ceil() as usize).clamp(1, d);
    let mut p = obs.to_vec();
    for (r, row) in p.chunks_mut(d).enumerate() {
        let sd = match scales.min {
            None => scales.max,
            Some(min) => {
                let u: f32 = rng.random();
                min * (scales.max / min).powf(u)
            }
        } * factor(r);
        for j in rand::seq::index::sample(&mut *rng, d, m) {
            let e: f32 = StandardNormal.sample(&mut *rng);
            row[j] += sd * e;
        }
    }
    p
}

/// The contrast perturbation's standard deviation: `max`, or log-uniform on [`min`, `max`].
#[derive(Debug, Clone, Copy)]
struct NoiseScales {
    max: f32,
    min: Option<f32>,
    /// Share of rows whose motion comes from another row (`contrast_motion_shuffle`).
    motion_shuffle: f32,
    /// Share of each row's components perturbed (`contrast_dim_share`; 1: all, dense noise).
    dim_share: f64,
}

impl NoiseScales {
    fn of(cfg: &AvrilConfig) -> Self {
        Self {
            max: cfg.contrast_noise as f32,
            min: cfg.contrast_noise_min.map(|m| m as f32),
            motion_shuffle: cfg.contrast_motion_shuffle as f32,
            dim_share: cfg.contrast_dim_share,
        }
    }
}

/// Index chunks of `batch_size`; a last chunk of a single transition is dropped (no variance).
fn chunks(order: &[usize], batch_size: usize) -> impl Iterator<Item = &[usize]> {
    order.chunks(batch_size).filter(|c| c.len() >= 2)
}

fn check_set(set: &'static str, episodes: &[Episode]) -> Result<(), TrainError> {
    for (index, ep) in episodes.iter().enumerate() {
        if !ep.is_normal() {
            return Err(TrainError::FaultyEpisode { set, index });
        }
        ep.validate()
            .map_err(|reason| TrainError::BadEpisode { set, index, reason })?;
    }
    Ok(())
}

/// The validation set as batches in a fixed order, built once: the same perturbations at every
/// evaluation, so validation losses compare across epochs.
fn validation_batches(
    data: &Flat,
    order: &[usize],
    cfg: &AvrilConfig,
    device: &Device,
) -> candle_core::Result<Vec<Batch>> {
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x7661_6c5f_6e6f_6973);
    chunks(order, cfg.batch_size)
        .map(|idx| {
            let noise = (cfg.contrast_weight > 0.0).then_some((&mut rng, NoiseScales::of(cfg)));
            data.batch(idx, device, noise)
        })
        .collect()
}

/// Mean loss over the validation batches (no gradient step).
fn evaluate(
    model: &AvrilModel,
    batches: &[Batch],
    cfg: &AvrilConfig,
) -> Result<LossValues, TrainError> {
    let mut acc = LossValues::default();
    let mut n = 0usize;
    for batch in batches {
        let rows = batch.obs.dim(0)?;
        let terms = avril_loss(model, batch, cfg)?;
        acc = acc.add_scaled(&terms.values, rows as f64);
        n += rows;
    }
    Ok(LossValues::default().add_scaled(&acc, 1.0 / n.max(1) as f64))
}

/// Splits episodes into (training, validation) with `n_val` validation episodes, shuffled by
/// `seed` (the paper: 100 of 500).
pub fn split_train_val(
    episodes: &[Episode],
    n_val: usize,
    seed: u64,
) -> (Vec<Episode>, Vec<Episode>) {
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let n_val = n_val.min(episodes.len());
    let val = order[..n_val]
        .iter()
        .map(|&i| episodes[i].clone())
        .collect();
    let train = order[n_val..]
        .iter()
        .map(|&i| episodes[i].clone())
        .collect();
    (train, val)
}

/// One optimizer step on a loss (`FusedAdamW`, or candle's AdamW in the tests).
trait Step: Sized {
    fn make(vars: Vec<candle_core::Var>, params: ParamsAdamW) -> candle_core::Result<Self>;
    fn backward_step(&mut self, loss: &Tensor) -> candle_core::Result<()>;
}

impl Step for FusedAdamW {
    fn make(vars: Vec<candle_core::Var>, params: ParamsAdamW) -> candle_core::Result<Self> {
        FusedAdamW::new(vars, params)
    }

    fn backward_step(&mut self, loss: &Tensor) -> candle_core::Result<()> {
        FusedAdamW::backward_step(self, loss)
    }
}

/// Trains AVRIL on normal training episodes, early-stopping on the validation episodes.
/// The normalisation is fitted on the training observations only.
pub fn train_avril(
    cfg: &AvrilConfig,
    train: &[Episode],
    val: &[Episode],
) -> Result<TrainOutcome, TrainError> {
    train_with::<FusedAdamW>(cfg, train, val)
}

fn train_with<O: Step>(
    cfg: &AvrilConfig,
    train: &[Episode],
    val: &[Episode],
) -> Result<TrainOutcome, TrainError> {
    cfg.validate().map_err(TrainError::Config)?;
    check_set("training", train)?;
    check_set("validation", val)?;
    let (train_t, val_t) = (transitions(train), transitions(val));
    if train_t.len() < 2 {
        return Err(TrainError::TooFewTransitions("training"));
    }
    if val_t.len() < 2 {
        return Err(TrainError::TooFewTransitions("validation"));
    }
    let norm = Normaliser::fit(train.iter().flat_map(|e| cfg.state.states(e)));
    let model = AvrilModel::new(cfg, norm.clone())?;
    let (mut train_f, mut val_f) = (
        Flat::new(train, cfg.state, &norm),
        Flat::new(val, cfg.state, &norm),
    );
    if cfg.contrast_local_k > 0 && cfg.contrast_weight > 0.0 {
        let boxed = |e| TrainError::LocalScale(Box::new(e));
        let (scale, factors) =
            LocalScale::fit(&train_f.obs, train_f.dim, cfg.contrast_local_k).map_err(boxed)?;
        val_f.local = Some(scale.factors(&val_f.obs, val_f.dim).map_err(boxed)?);
        train_f.local = Some(factors);
    }

    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5348_5546_464c_4553);
    // One fixed shuffle of the validation set, so its batches' variances are comparable.
    let mut val_order: Vec<usize> = (0..val_f.len()).collect();
    val_order.shuffle(&mut rng);
    let mut order: Vec<usize> = (0..train_f.len()).collect();
    let mut noise_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x636f_6e74_7261_7374);

    let val_batches = validation_batches(&val_f, &val_order, cfg, model.device())?;
    let mut opt = O::make(
        model.vars(),
        ParamsAdamW {
            lr: cfg.learning_rate,
            weight_decay: cfg.weight_decay,
            ..ParamsAdamW::default()
        },
    )?;
    let mut history = LossHistory {
        initial_val: evaluate(&model, &val_batches, cfg)?,
        ..LossHistory::default()
    };
    let mut best = (history.initial_val.total, 0usize, model.snapshot()?);
    let mut average = (cfg.weight_average > 0.0)
        .then(|| WeightAverage::new(&model, cfg.weight_average))
        .transpose()?;
    let mut since_best = 0usize;
    let mut stopped_early = false;

    let bar = progress::bar(cfg.max_epochs as u64, "AVRIL", "epochs", cfg.progress);

    for epoch in 1..=cfg.max_epochs {
        order.shuffle(&mut rng);
        let mut acc = LossValues::default();
        let mut n = 0usize;
        for idx in chunks(&order, cfg.batch_size) {
            let noise =
                (cfg.contrast_weight > 0.0).then_some((&mut noise_rng, NoiseScales::of(cfg)));
            let terms = avril_loss(&model, &train_f.batch(idx, model.device(), noise)?, cfg)?;
            if !terms.values.total.is_finite() {
                return Err(TrainError::Diverged { epoch });
            }
            opt.backward_step(&terms.total)?;
            if let Some(a) = &mut average {
                a.update(&model)?;
            }
            acc = acc.add_scaled(&terms.values, idx.len() as f64);
            n += idx.len();
        }
        history
            .train
            .push(LossValues::default().add_scaled(&acc, 1.0 / n.max(1) as f64));
        // With a weight average, validation (and the best snapshot) reads the average; the
        // next epoch trains on from the raw weights.
        if let Some(a) = &mut average {
            a.swap(&model)?;
        }
        let v = evaluate(&model, &val_batches, cfg)?;
        if !v.total.is_finite() {
            return Err(TrainError::Diverged { epoch });
        }
        let improved = v.total < best.0 - cfg.min_delta;
        if improved {
            best = (v.total, epoch, model.snapshot()?);
        }
        if let Some(a) = &mut average {
            a.swap(&model)?;
        }
        history.val.push(v);
        bar.set_message(format!(
            "val {:.4} (best {:.4})",
            v.total,
            best.0.min(v.total)
        ));
        bar.inc(1);
        if improved {
            since_best = 0;
        } else {
            since_best += 1;
            if since_best >= cfg.patience {
                stopped_early = epoch < cfg.max_epochs;
                break;
            }
        }
    }
    bar.finish_and_clear();
    model.restore(&best.2)?;
    Ok(TrainOutcome {
        model,
        history,
        best_epoch: best.1,
        stopped_early,
        seed: cfg.seed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::{FaultInfo, FaultKind};

    fn episode(seed: u64, len: usize) -> Episode {
        Episode {
            exo: (0..len)
                .map(|t| {
                    std::array::from_fn(|i| {
                        ((t as f32 * 0.2 + i as f32) + seed as f32 * 0.01).sin()
                    })
                })
                .collect(),
            actions: (0..len)
                .map(|t| std::array::from_fn(|j| if (t / 3 + j) % 2 == 0 { 0 } else { 2 }))
                .collect(),
            fault: None,
            success: true,
            seed,
        }
    }

    /// Rows of a 2-row-wide fake Markov state: row i is (i, i, 100 + i, 100 + i).
    fn markov_flat(n: usize) -> (Flat, Vec<f32>) {
        let obs: Vec<f32> = (0..n)
            .flat_map(|i| {
                let i = i as f32;
                [i, i, 100.0 + i, 100.0 + i]
            })
            .collect();
        let flat = Flat {
            dim: 4,
            obs: obs.clone(),
            next_obs: obs.clone(),
            actions: Vec::new(),
            next_actions: Vec::new(),
            local: None,
        };
        (flat, obs)
    }

    /// `flat`'s contrast rows for `obs` under `scales`, from a generator seeded with `seed`.
    fn perturb(flat: &Flat, obs: &[f32], seed: u64, scales: NoiseScales) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        flat.perturbed(obs, None, &mut rng, scales, &Device::Cpu)
            .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
            .unwrap()
    }

    #[test]
    fn local_factors_scale_each_rows_noise_and_factor_one_is_the_unscaled_noise() {
        let (flat, obs) = markov_flat(8);
        let run = |local: Option<&[f32]>, min: Option<f32>, dim_share: f64| {
            let scales = NoiseScales {
                max: 0.5,
                min,
                motion_shuffle: 0.0,
                dim_share,
            };
            let mut rng = ChaCha8Rng::seed_from_u64(11);
            flat.perturbed(&obs, local, &mut rng, scales, &Device::Cpu)
                .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
                .unwrap()
        };
        let ones = [1.0f32; 8];
        let twos = [2.0f32; 8];
        for (min, share) in [(None, 1.0), (Some(0.05), 1.0), (Some(0.05), 0.5)] {
            let plain = run(None, min, share);
            assert_eq!(run(Some(&ones), min, share), plain, "{min:?} {share}");
            let doubled = run(Some(&twos), min, share);
            for ((p, d), x) in plain.iter().zip(&doubled).zip(&obs) {
                let (a, b) = (p - x, d - x);
                assert!((b - 2.0 * a).abs() <= 1e-4 * (1.0 + a.abs()), "{a} {b}");
            }
            assert_ne!(doubled, plain);
        }
    }

    #[test]
    fn motion_shuffle_keeps_the_state_and_takes_another_rows_motion() {
        let (flat, obs) = markov_flat(16);
        let scales = NoiseScales {
            max: 1e-6,
            min: None,
            motion_shuffle: 1.0,
            dim_share: 1.0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = flat
            .perturbed(&obs, None, &mut rng, scales, &Device::Cpu)
            .and_then(|t| t.flatten_all()?.to_vec1::<f32>())
            .unwrap();
        for (i, row) in p.chunks(4).enumerate() {
            let own = i as f32;
            assert!((row[0] - own).abs() < 1e-3 && (row[1] - own).abs() < 1e-3);
            let m = row[2] - 100.0;
            assert!(
                (m.round() - m).abs() < 1e-3,
                "motion of a real row: {row:?}"
            );
            assert!((m - own).abs() > 0.5, "row {i} kept its own motion");
            assert!(
                (row[3] - row[2]).abs() < 1e-3,
                "motion taken whole from one row"
            );
        }
        // Share 0 draws nothing more than the Gaussian noise: the old stream exactly.
        let off = NoiseScales {
            motion_shuffle: 0.0,
            ..scales
        };
        let a = perturb(&flat, &obs, 9, off);
        let normal = Normal::new(0.0f32, 1e-6).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let b: Vec<f32> = obs.iter().map(|&x| x + normal.sample(&mut rng)).collect();
        assert_eq!(a, b);
    }

    #[test]
    fn a_dim_share_perturbs_that_many_components_of_each_row() {
        let (flat, obs) = markov_flat(32);
        let scales = NoiseScales {
            max: 1.0,
            min: Some(0.1),
            motion_shuffle: 0.0,
            dim_share: 0.3,
        };
        let p = perturb(&flat, &obs, 5, scales);
        let mut hit = [0usize; 4];
        for (row, orig) in p.chunks(4).zip(obs.chunks(4)) {
            let moved: Vec<usize> = (0..4).filter(|&j| row[j] != orig[j]).collect();
            // ⌈0.3 · 4⌉ = 2 components, the others exactly the expert's.
            assert_eq!(moved.len(), 2, "{row:?} against {orig:?}");
            for j in moved {
                hit[j] += 1;
            }
        }
        assert!(hit.iter().all(|&h| h > 0), "every component drawn: {hit:?}");
        assert_eq!(p, perturb(&flat, &obs, 5, scales), "seeded");
        // Share 1 is the dense noise: every component moves.
        let dense = NoiseScales {
            dim_share: 1.0,
            ..scales
        };
        let a = perturb(&flat, &obs, 5, dense);
        assert!(a.iter().zip(&obs).all(|(x, o)| x != o));
    }

    #[test]
    fn a_dim_share_outside_0_to_1_is_refused() {
        for share in [0.0, -0.5, 1.5, f64::NAN] {
            let cfg = AvrilConfig {
                contrast_dim_share: share,
                ..AvrilConfig::default()
            };
            let e = cfg.validate().unwrap_err().to_string();
            assert!(e.contains("contrast_dim_share"), "{share}: {e}");
        }
        let sel = crate::experiment::selection::SelectionSection {
            avril_contrast_dim_share: vec![0.1, 0.0],
            ..Default::default()
        };
        let e = sel.validate().unwrap_err().to_string();
        assert!(e.contains("avril_contrast_dim_share"), "{e}");
    }

    #[test]
    fn motion_shuffle_needs_the_markov_state() {
        let cfg = AvrilConfig {
            contrast_motion_shuffle: 0.5,
            ..AvrilConfig::default()
        };
        assert!(cfg
            .validate()
            .unwrap_err()
            .to_string()
            .contains("observation_delta"));
        let cfg = AvrilConfig {
            state: crate::method::StateKind::ObservationDelta,
            ..cfg
        };
        assert!(cfg.validate().is_ok());
        let cfg = AvrilConfig {
            contrast_motion_shuffle: 1.5,
            ..cfg
        };
        assert!(cfg.validate().unwrap_err().to_string().contains("[0, 1]"));
    }

    fn quick_cfg() -> AvrilConfig {
        AvrilConfig {
            max_epochs: 3,
            progress: false,
            learning_rate: 1e-3,
            ..AvrilConfig::default()
        }
    }

    #[test]
    fn refuses_faulty_and_tiny_sets() {
        let mut faulty = episode(1, 10);
        faulty.fault = Some(FaultInfo {
            kind: FaultKind::StuckAtZero,
            joints: vec![2],
            injection_step: 1,
        });
        let good = vec![episode(0, 10)];
        let err = train_avril(&quick_cfg(), &[faulty.clone()], &good).unwrap_err();
        assert!(matches!(
            err,
            TrainError::FaultyEpisode {
                set: "training",
                index: 0
            }
        ));
        let err = train_avril(&quick_cfg(), &good, &[faulty]).unwrap_err();
        assert!(matches!(
            err,
            TrainError::FaultyEpisode {
                set: "validation",
                ..
            }
        ));
        let err = train_avril(&quick_cfg(), &good, &[episode(2, 2)]).unwrap_err();
        assert!(matches!(err, TrainError::TooFewTransitions("validation")));
        let bad = AvrilConfig {
            psi: 0.0,
            ..quick_cfg()
        };
        assert!(matches!(
            train_avril(&bad, &good, &good),
            Err(TrainError::Config(_))
        ));
    }

    #[test]
    fn a_weight_average_validates_and_returns_the_averaged_weights() {
        let eps: Vec<Episode> = (0..6).map(|s| episode(s, 20)).collect();
        let (tr, va) = split_train_val(&eps, 2, 9);
        let raw = train_avril(&quick_cfg(), &tr, &va).unwrap();
        let cfg = AvrilConfig {
            weight_average: 0.9,
            ..quick_cfg()
        };
        let avg = train_avril(&cfg, &tr, &va).unwrap();
        // The same raw trajectory (same seeds, same batches): the training losses agree, the
        // validation losses (read at the average) and the returned weights do not.
        assert_eq!(avg.history.train, raw.history.train);
        assert_eq!(avg.history.initial_val, raw.history.initial_val);
        assert_ne!(avg.history.val, raw.history.val);
        assert_ne!(
            avg.model.export_float_mlp().unwrap(),
            raw.model.export_float_mlp().unwrap()
        );
        // The kept weights are the average at the best validation epoch.
        let best = (avg.history.val.iter())
            .map(|v| v.total)
            .fold(avg.history.initial_val.total, f64::min);
        let kept = match avg.best_epoch {
            0 => avg.history.initial_val.total,
            e => avg.history.val[e - 1].total,
        };
        assert_eq!(kept, best);
        for d in [-0.1, 1.0, f64::NAN] {
            let bad = AvrilConfig {
                weight_average: d,
                ..quick_cfg()
            };
            assert!(matches!(
                train_avril(&bad, &tr, &va),
                Err(TrainError::Config(_))
            ));
        }
    }

    #[test]
    fn a_locally_scaled_contrast_trains_another_model_and_too_large_a_k_is_refused() {
        let eps: Vec<Episode> = (0..6).map(|s| episode(s, 20)).collect();
        let (tr, va) = split_train_val(&eps, 2, 9);
        let contrast = AvrilConfig {
            contrast_weight: 1.0,
            ..quick_cfg()
        };
        let plain = train_avril(&contrast, &tr, &va).unwrap();
        let cfg = AvrilConfig {
            contrast_local_k: 3,
            ..contrast.clone()
        };
        let local = train_avril(&cfg, &tr, &va).unwrap();
        // Same batches, other contrast rows: the contrast term and the weights differ.
        assert_ne!(local.history.initial_val, plain.history.initial_val);
        assert_ne!(
            local.model.export_float_mlp().unwrap(),
            plain.model.export_float_mlp().unwrap()
        );
        // Reproducible, like every training.
        let again = train_avril(&cfg, &tr, &va).unwrap();
        assert_eq!(again.history.val, local.history.val);
        // More neighbours than training transitions: a named error, not a panic.
        let huge = AvrilConfig {
            contrast_local_k: 10_000,
            ..contrast
        };
        let err = train_avril(&huge, &tr, &va).unwrap_err();
        assert!(matches!(err, TrainError::LocalScale(_)), "{err}");
    }

    #[test]
    fn same_seed_same_model_and_history() {
        let eps: Vec<Episode> = (0..6).map(|s| episode(s, 20)).collect();
        let (tr, va) = split_train_val(&eps, 2, 9);
        assert_eq!((tr.len(), va.len()), (4, 2));
        let a = train_avril(&quick_cfg(), &tr, &va).unwrap();
        let b = train_avril(&quick_cfg(), &tr, &va).unwrap();
        assert_eq!(a.history, b.history);
        assert_eq!(a.history.train.len(), 3);
        assert_eq!(
            a.model.export_float_mlp().unwrap(),
            b.model.export_float_mlp().unwrap()
        );
        assert_eq!(a.seed, 0);
        let csv = a.history.to_csv();
        assert_eq!(csv.lines().count(), 1 + 1 + 3);
        assert!(csv.lines().all(|l| l.split(',').count() == 13));
        // Two data lines and their two legend samples.
        let svg = a.history.to_svg("loss");
        assert_eq!(svg.matches(plotting::DATA_STROKE).count(), 4, "{svg}");
        // The kept weights are those of the best validation epoch.
        let best = a
            .history
            .val
            .iter()
            .map(|v| v.total)
            .fold(a.history.initial_val.total, f64::min);
        let kept = if a.best_epoch == 0 {
            a.history.initial_val.total
        } else {
            a.history.val[a.best_epoch - 1].total
        };
        assert_eq!(kept, best);
    }

    impl Step for candle_nn::AdamW {
        fn make(vars: Vec<candle_core::Var>, params: ParamsAdamW) -> candle_core::Result<Self> {
            <candle_nn::AdamW as candle_nn::Optimizer>::new(vars, params)
        }

        fn backward_step(&mut self, loss: &Tensor) -> candle_core::Result<()> {
            candle_nn::Optimizer::backward_step(self, loss)
        }
    }

    #[test]
    fn fused_adamw_trains_the_same_model_as_candles() {
        let eps: Vec<Episode> = (0..6).map(|s| episode(s, 20)).collect();
        for cfg in [
            quick_cfg(),
            AvrilConfig {
                state: StateKind::ObservationDelta2,
                prior: crate::avril::Prior::Normal { mean: 0.0, sd: 1.0 },
                contrast_weight: 10.0,
                contrast_noise_min: Some(0.03),
                weight_decay: 0.01,
                batch_size: 16,
                ..quick_cfg()
            },
        ] {
            let a = train_with::<FusedAdamW>(&cfg, &eps[..4], &eps[4..]).unwrap();
            let b = train_with::<candle_nn::AdamW>(&cfg, &eps[..4], &eps[4..]).unwrap();
            assert_eq!(a.history, b.history);
            assert_eq!(a.best_epoch, b.best_epoch);
            let (fa, fb) = (
                a.model.export_float_mlp().unwrap(),
                b.model.export_float_mlp().unwrap(),
            );
            assert_eq!(fa, fb);
            let rewards = |o: &TrainOutcome| -> Vec<u64> {
                o.model
                    .reward_trace(&eps[5])
                    .unwrap()
                    .into_iter()
                    .map(f64::to_bits)
                    .collect()
            };
            assert_eq!(rewards(&a), rewards(&b));
        }
    }

    #[test]
    fn patience_stops_training() {
        let eps: Vec<Episode> = (0..6).map(|s| episode(s, 20)).collect();
        let cfg = AvrilConfig {
            max_epochs: 50,
            patience: 2,
            // No decrease can be this large: every epoch fails to improve.
            min_delta: 1e9,
            ..quick_cfg()
        };
        let out = train_avril(&cfg, &eps[..4], &eps[4..]).unwrap();
        assert!(out.stopped_early);
        assert_eq!(out.history.val.len(), 2);
        assert_eq!(out.best_epoch, 0);
    }
}
