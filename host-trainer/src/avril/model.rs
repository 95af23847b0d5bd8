//! The two AVRIL encoders on candle, the input normalisation they share, and the export of the
//! reward encoder to `detector_core`'s f32 MLP (and from there to a device blob).
//!
//! - reward encoder: o (normalised, 19) → 64 → 64 → 2, ELU; the head turns (z₀, z₁) into the
//!   posterior: Beta α = softplus(z₀) + ε, β = softplus(z₁) + ε with ε = `BETA_EPSILON`, or
//!   Normal (mean z₀, log-sd z₁), exactly as `detector_core::encoder::head` does on the device;
//! - Q encoder: o → 64 → 64 → 7 × 3, ELU; entry (j, d) is Q_j(o, d), joint j's value of torque
//!   direction d, and the joint action's value is Q(o, a) = Σ_j Q_j(o, a_j) (see `loss`).
//!
//! Weights are initialised from a seeded ChaCha8 generator (candle's CPU RNG cannot be seeded):
//! uniform with variance 1/fan_in, zero biases, like haiku's default in the AVRIL reference code.

use candle_core::{DType, Device, Result, Tensor, Var};
use detector_core::blob::{Activation, OutputHead};
use detector_core::encoder::BETA_EPSILON;
use detector_core::owned::{FloatLayer, FloatMlp, OwnedModel};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{AvrilConfig, Prior, RewardReading};
use super::fused;
use crate::dataset::{N_DIRECTIONS, N_JOINTS};
use crate::maths::softplus_t;
use crate::method::StateKind;
use crate::stats::ColumnMoments;

/// One fully connected layer with its activation.
#[derive(Debug, Clone)]
struct Dense {
    weight: Var,
    bias: Var,
    activation: Activation,
}

/// A multilayer perceptron of fully connected layers: ELU on hidden layers, identity on the output.
#[derive(Debug, Clone)]
pub struct Mlp {
    layers: Vec<Dense>,
}

impl Mlp {
    /// A fresh MLP with widths `dims` (input first), initialised from `rng`.
    pub fn new(dims: &[usize], rng: &mut ChaCha8Rng, device: &Device) -> Result<Self> {
        let n = dims.len().saturating_sub(1);
        let layers = dims
            .windows(2)
            .enumerate()
            .map(|(i, d)| {
                let (fan_in, fan_out) = (d[0], d[1]);
                let bound = (3.0 / fan_in as f64).sqrt() as f32;
                let w: Vec<f32> = (0..fan_in * fan_out)
                    .map(|_| rng.random_range(-bound..bound))
                    .collect();
                Ok(Dense {
                    weight: Var::from_vec(w, (fan_out, fan_in), device)?,
                    bias: Var::zeros(fan_out, DType::F32, device)?,
                    activation: if i + 1 == n {
                        Activation::Identity
                    } else {
                        Activation::Elu
                    },
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self { layers })
    }

    /// `[B, in] → [B, out]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = x.clone();
        for l in &self.layers {
            h = fused::add_bias(&h.matmul(&l.weight.as_tensor().t()?)?, l.bias.as_tensor())?;
            if l.activation == Activation::Elu {
                h = fused::elu(&h)?;
            }
        }
        Ok(h)
    }

    /// The trainable variables.
    pub fn vars(&self) -> Vec<Var> {
        self.layers
            .iter()
            .flat_map(|l| [l.weight.clone(), l.bias.clone()])
            .collect()
    }

    /// The layers in detector-core's row-major form.
    pub fn float_layers(&self) -> Result<Vec<FloatLayer>> {
        self.layers
            .iter()
            .map(|l| {
                let (out_dim, in_dim) = l.weight.as_tensor().dims2()?;
                Ok(FloatLayer {
                    in_dim,
                    out_dim,
                    weights: l.weight.as_tensor().flatten_all()?.to_vec1()?,
                    bias: l.bias.as_tensor().to_vec1()?,
                    activation: l.activation,
                })
            })
            .collect()
    }
}

/// Per-feature standardisation fitted on training inputs (observations or states), stored
/// with the model and in the device blob.
#[derive(Debug, Clone, PartialEq)]
pub struct Normaliser {
    /// Feature means.
    pub mean: Vec<f32>,
    /// Feature standard deviations (1 where a feature is constant).
    pub std: Vec<f32>,
}

impl Normaliser {
    /// Mean and (population) std of each feature of rows of equal length (the first row sets
    /// it); a std below 1e-6 becomes 1.
    pub fn fit<R: AsRef<[f32]>>(rows: impl IntoIterator<Item = R>) -> Self {
        let moments = ColumnMoments::from_rows(rows);
        let mean = moments.means().into_iter().map(|m| m as f32).collect();
        let std = moments
            .population_variances()
            .into_iter()
            .map(|var| {
                let sd = var.sqrt();
                if sd > 1e-6 {
                    sd as f32
                } else {
                    1.0
                }
            })
            .collect();
        Self { mean, std }
    }

    /// Values per input.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// (o − mean) / std, computed as the device computes it.
    pub fn apply(&self, o: &[f32]) -> Vec<f32> {
        o.iter()
            .zip(self.mean.iter().zip(&self.std))
            .map(|(v, (m, s))| (v - m) / s)
            .collect()
    }
}

/// The reward posterior parameters of a batch: Beta (α, β) or Normal (mean, log-sd), each `[B]`
/// in f64.
#[derive(Debug, Clone)]
pub struct PosteriorParams {
    /// α, or the mean.
    pub first: Tensor,
    /// β, or the log-sd.
    pub second: Tensor,
    /// Beta or Normal.
    pub head: OutputHead,
}

impl PosteriorParams {
    /// The posterior mean E_q[R(o)] = R_AVRIL: α/(α+β), or the Normal mean.
    pub fn mean(&self) -> Result<Tensor> {
        match self.head {
            OutputHead::Beta => &self.first / (&self.first + &self.second)?,
            OutputHead::Normal => Ok(self.first.clone()),
        }
    }

    /// The posterior standard deviation: √(αβ / ((α+β)²(α+β+1))), or e^{log-sd}.
    pub fn sd(&self) -> Result<Tensor> {
        match self.head {
            OutputHead::Beta => {
                let total = (&self.first + &self.second)?;
                let var = ((&self.first * &self.second)? / (total.sqr()? * (&total + 1.0)?)?)?;
                var.sqrt()
            }
            OutputHead::Normal => self.second.exp(),
        }
    }

    /// What `reading` takes of the posterior, per row.
    pub fn read(&self, reading: RewardReading) -> Result<Tensor> {
        match reading {
            RewardReading::Mean => self.mean(),
            RewardReading::MeanMinusSd => self.mean()? - self.sd()?,
            RewardReading::LogOdds => match self.head {
                OutputHead::Beta => self.first.log()? - self.second.log()?,
                OutputHead::Normal => {
                    candle_core::bail!("the log-odds reading needs a Beta posterior")
                }
            },
        }
    }
}

/// A trained (or training) AVRIL detector: both encoders, the normalisation and the prior.
#[derive(Debug, Clone)]
pub struct AvrilModel {
    reward: Mlp,
    q: Mlp,
    normaliser: Normaliser,
    prior: Prior,
    state: StateKind,
    device: Device,
}

impl AvrilModel {
    /// Fresh encoders with the widths of `cfg.hidden`, seeded by `cfg.seed`, on the CPU.
    pub fn new(cfg: &AvrilConfig, normaliser: Normaliser) -> Result<Self> {
        let device = Device::Cpu;
        if normaliser.dim() != cfg.state.dim() {
            candle_core::bail!(
                "the normaliser has {} values, the {} state {}",
                normaliser.dim(),
                cfg.state.name(),
                cfg.state.dim()
            );
        }
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let dims = |out: usize| {
            let mut d = vec![cfg.state.dim()];
            d.extend_from_slice(&cfg.hidden);
            d.push(out);
            d
        };
        let reward = Mlp::new(&dims(2), &mut rng, &device)?;
        let q = Mlp::new(&dims(N_JOINTS * N_DIRECTIONS), &mut rng, &device)?;
        Ok(Self {
            reward,
            q,
            normaliser,
            prior: cfg.prior,
            state: cfg.state,
            device,
        })
    }

    /// The encoders' input.
    pub fn state(&self) -> StateKind {
        self.state
    }

    /// The device tensors live on (the CPU).
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The input normalisation.
    pub fn normaliser(&self) -> &Normaliser {
        &self.normaliser
    }

    /// The prior the model was trained against.
    pub fn prior(&self) -> Prior {
        self.prior
    }

    /// Number of layers of the reward encoder (hidden layers + output).
    pub fn reward_layer_count(&self) -> usize {
        self.reward.layers.len()
    }

    /// Every trainable variable (reward encoder first, then the Q encoder; per layer the
    /// weight, then the bias).
    pub fn vars(&self) -> Vec<Var> {
        let mut v = self.reward.vars();
        v.extend(self.q.vars());
        v
    }

    /// Normalised inputs (observations or states, `state().dim()` values each) as a `[B, d]`
    /// tensor.
    pub fn observations_tensor<R: AsRef<[f32]>>(&self, obs: &[R]) -> Result<Tensor> {
        let d = self.normaliser.dim();
        if let Some(i) = obs.iter().position(|o| o.as_ref().len() != d) {
            candle_core::bail!(
                "input {i} has {} values, the model reads {d}",
                obs[i].as_ref().len()
            );
        }
        let flat: Vec<f32> = obs
            .iter()
            .flat_map(|o| self.normaliser.apply(o.as_ref()))
            .collect();
        Tensor::from_vec(flat, (obs.len(), d), &self.device)
    }

    /// The reward posterior of normalised observations `[B, 19]`.
    pub fn posterior(&self, x: &Tensor) -> Result<PosteriorParams> {
        // The head and everything downstream of it (KL, log-densities) run in f64: ln Γ and ψ
        // near α ≈ ε, and softplus of very negative z, lose too much in f32.
        let z = self.reward.forward(x)?.to_dtype(DType::F64)?;
        let (z0, z1) = (
            z.narrow(1, 0, 1)?.squeeze(1)?,
            z.narrow(1, 1, 1)?.squeeze(1)?,
        );
        let head = self.prior.head();
        Ok(match head {
            OutputHead::Beta => PosteriorParams {
                first: (softplus_t(&z0)? + f64::from(BETA_EPSILON))?,
                second: (softplus_t(&z1)? + f64::from(BETA_EPSILON))?,
                head,
            },
            OutputHead::Normal => PosteriorParams {
                first: z0,
                second: z1,
                head,
            },
        })
    }

    /// Q encoder output for normalised observations: `[B, 7, 3]`, entry (j, d) = Q_j(o, d).
    pub fn q_values(&self, x: &Tensor) -> Result<Tensor> {
        let b = x.dim(0)?;
        self.q.forward(x)?.reshape((b, N_JOINTS, N_DIRECTIONS))
    }

    /// R_AVRIL (the posterior mean) of raw inputs (observations or states, as `state()`).
    pub fn rewards<R: AsRef<[f32]>>(&self, obs: &[R]) -> Result<Vec<f32>> {
        self.read_rows(obs, RewardReading::Mean)
    }

    /// `reading` of the posterior of raw inputs, one f32 per row.
    fn read_rows<R: AsRef<[f32]>>(&self, obs: &[R], reading: RewardReading) -> Result<Vec<f32>> {
        if obs.is_empty() {
            return Ok(Vec::new());
        }
        let x = self.observations_tensor(obs)?;
        self.posterior(&x)?
            .read(reading)?
            .to_dtype(DType::F32)?
            .to_vec1()
    }

    /// R_AVRIL at every step of an episode, as f64 (the per-step score of `metrics`).
    pub fn reward_trace(&self, episode: &crate::dataset::Episode) -> Result<Vec<f64>> {
        self.score_trace(episode, RewardReading::Mean)
    }

    /// `reading` of the posterior at every step of an episode, as f64 (rounded through f32 as
    /// [`AvrilModel::rewards`] is, so the mean reading is R_AVRIL's trace value for value).
    pub fn score_trace(
        &self,
        episode: &crate::dataset::Episode,
        reading: RewardReading,
    ) -> Result<Vec<f64>> {
        let v = self.read_rows(&self.state.states(episode), reading)?;
        Ok(v.into_iter().map(f64::from).collect())
    }

    /// The reward encoder with its normalisation as detector-core's f32 MLP (ELU hidden layers,
    /// identity output), ready for `OwnedModel::from_f32` or `OwnedModel::quantize_int8`.
    pub fn export_float_mlp(&self) -> Result<FloatMlp> {
        Ok(FloatMlp {
            norm_mean: self.normaliser.mean.to_vec(),
            norm_std: self.normaliser.std.to_vec(),
            layers: self.reward.float_layers()?,
        })
    }

    /// The f32 device blob of the reward encoder (threshold and window left at their defaults).
    pub fn export_f32_blob(&self, model_id: u32) -> Result<OwnedModel> {
        Ok(
            OwnedModel::from_f32(&self.export_float_mlp()?, model_id, self.prior.head())
                .with_input_kind(self.state.input_kind()),
        )
    }

    /// The int8 device blob of the reward encoder, activation ranges calibrated on
    /// `calibration` (raw observations of normal operation only).
    pub fn export_int8_blob(
        &self,
        model_id: u32,
        calibration: &[impl AsRef<[f32]>],
    ) -> Result<OwnedModel> {
        let flat: Vec<f32> = calibration
            .iter()
            .flat_map(|r| r.as_ref().iter().copied())
            .collect();
        let model = OwnedModel::quantize_int8(
            &self.export_float_mlp()?,
            model_id,
            self.prior.head(),
            &flat,
        )
        .map_err(|e| candle_core::Error::Msg(format!("int8 quantization: {e}")))?;
        Ok(model.with_input_kind(self.state.input_kind()))
    }

    /// Copies of every variable's current value, for [`AvrilModel::restore`].
    pub fn snapshot(&self) -> Result<Vec<Tensor>> {
        self.vars().iter().map(|v| v.as_tensor().copy()).collect()
    }

    /// Puts back the values of a [`AvrilModel::snapshot`].
    pub fn restore(&self, snapshot: &[Tensor]) -> Result<()> {
        for (v, t) in self.vars().iter().zip(snapshot) {
            v.set(t)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use detector_core::RewardEncoder;

    use crate::dataset::OBS_DIM;

    fn random_obs(n: usize, seed: u64) -> Vec<[f32; OBS_DIM]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                std::array::from_fn(|i| rng.random_range(-3.0f32..3.0) * (1.0 + i as f32 * 0.1))
            })
            .collect()
    }

    fn model(prior: Prior, seed: u64) -> AvrilModel {
        let cfg = AvrilConfig {
            prior,
            seed,
            ..AvrilConfig::default()
        };
        let fit = random_obs(200, seed ^ 1);
        AvrilModel::new(&cfg, Normaliser::fit(&fit)).unwrap()
    }

    /// Pushes the output layer's weights up so the heads see large and negative z too.
    fn widen_outputs(m: &AvrilModel, gain: f64) {
        let last = m.reward.layers.last().unwrap();
        last.weight
            .set(&(last.weight.as_tensor() * gain).unwrap())
            .unwrap();
    }

    #[test]
    fn candle_reward_matches_detector_core_f32() {
        for (prior, seed) in [
            (Prior::DOOR, 3),
            (Prior::LIFT, 4),
            (Prior::STANDARD_NORMAL, 5),
        ] {
            let m = model(prior, seed);
            widen_outputs(&m, 8.0);
            let blob = m.export_f32_blob(9).unwrap().to_bytes().unwrap();
            let enc = RewardEncoder::from_bytes(&blob).unwrap();
            let obs = random_obs(500, seed + 100);
            let host = m.rewards(&obs).unwrap();
            let mut spread = (f32::MAX, f32::MIN);
            for (o, r) in obs.iter().zip(&host) {
                let dev = enc.infer(o).unwrap().reward;
                assert!((dev - r).abs() < 1e-5, "{prior:?}: device {dev} host {r}");
                spread = (spread.0.min(*r), spread.1.max(*r));
            }
            // The check saw a real range of rewards, not one constant.
            assert!(spread.1 - spread.0 > 0.1, "{prior:?}: {spread:?}");
        }
    }

    #[test]
    fn posterior_sd_and_readings() {
        let dev = Device::Cpu;
        let t = |v: &[f64]| Tensor::new(v, &dev).unwrap();
        let beta = PosteriorParams {
            first: t(&[5.0, 2.0]),
            second: t(&[1.5, 2.0]),
            head: OutputHead::Beta,
        };
        let sd: Vec<f64> = beta.sd().unwrap().to_vec1().unwrap();
        // Beta(5, 1.5) is the Door prior; Beta(2, 2) has variance 4 / (16 · 5) = 0.05.
        assert!((sd[0] - Prior::DOOR.sd()).abs() < 1e-12, "{sd:?}");
        assert!((sd[1] - 0.05f64.sqrt()).abs() < 1e-12, "{sd:?}");
        let lower: Vec<f64> = beta
            .read(RewardReading::MeanMinusSd)
            .unwrap()
            .to_vec1()
            .unwrap();
        let mean: Vec<f64> = beta.read(RewardReading::Mean).unwrap().to_vec1().unwrap();
        assert_eq!(mean, vec![5.0 / 6.5, 0.5]);
        for i in 0..2 {
            assert!((lower[i] - (mean[i] - sd[i])).abs() < 1e-12);
        }
        // The log-odds is the logit of the mean: ln(5 / 1.5), and 0 for Beta(2, 2).
        let odds: Vec<f64> = beta
            .read(RewardReading::LogOdds)
            .unwrap()
            .to_vec1()
            .unwrap();
        assert!((odds[0] - (5.0f64 / 1.5).ln()).abs() < 1e-12, "{odds:?}");
        assert!(odds[1].abs() < 1e-12, "{odds:?}");
        for i in 0..2 {
            assert!((odds[i] - (mean[i] / (1.0 - mean[i])).ln()).abs() < 1e-12);
        }
        let normal = PosteriorParams {
            first: t(&[0.3]),
            second: t(&[(0.2f64).ln()]),
            head: OutputHead::Normal,
        };
        let lower: Vec<f64> = normal
            .read(RewardReading::MeanMinusSd)
            .unwrap()
            .to_vec1()
            .unwrap();
        assert!((lower[0] - 0.1).abs() < 1e-12, "{lower:?}");
        // A Normal posterior has no log-odds: refused, not read as something else.
        assert!(normal.read(RewardReading::LogOdds).is_err());
    }

    #[test]
    fn int8_blob_tracks_the_candle_reward() {
        let m = model(Prior::DOOR, 12);
        widen_outputs(&m, 4.0);
        let calib = random_obs(400, 13);
        let blob = m.export_int8_blob(3, &calib).unwrap().to_bytes().unwrap();
        let enc = RewardEncoder::from_bytes(&blob).unwrap();
        assert_eq!(enc.blob().meta.numeric, detector_core::blob::Numeric::Int8);
        let obs = random_obs(200, 14);
        let host = m.rewards(&obs).unwrap();
        let worst = obs
            .iter()
            .zip(&host)
            .map(|(o, r)| (enc.infer(o).unwrap().reward - r).abs())
            .fold(0.0f32, f32::max);
        assert!(worst < 0.05, "int8 differs from f32 by up to {worst}");
    }

    #[test]
    fn export_layout_and_seeding() {
        let m = model(Prior::DOOR, 7);
        let mlp = m.export_float_mlp().unwrap();
        let shape: Vec<_> = mlp
            .layers
            .iter()
            .map(|l| (l.in_dim, l.out_dim, l.activation))
            .collect();
        assert_eq!(
            shape,
            vec![
                (19, 64, Activation::Elu),
                (64, 64, Activation::Elu),
                (64, 2, Activation::Identity)
            ]
        );
        assert_eq!(mlp.norm_mean, m.normaliser().mean.to_vec());
        // Same seed, same weights; another seed, other weights.
        assert_eq!(model(Prior::DOOR, 7).export_float_mlp().unwrap(), mlp);
        assert_ne!(
            model(Prior::DOOR, 8).export_float_mlp().unwrap().layers,
            mlp.layers
        );
        let q = m
            .q_values(&m.observations_tensor(&random_obs(4, 1)).unwrap())
            .unwrap();
        assert_eq!(q.dims(), &[4, 7, 3]);
    }

    #[test]
    fn snapshot_restore_roundtrip() {
        let m = model(Prior::DOOR, 2);
        let obs = random_obs(10, 3);
        let before = m.rewards(&obs).unwrap();
        let snap = m.snapshot().unwrap();
        widen_outputs(&m, 3.0);
        assert_ne!(m.rewards(&obs).unwrap(), before);
        m.restore(&snap).unwrap();
        assert_eq!(m.rewards(&obs).unwrap(), before);
    }

    #[test]
    fn normaliser_standardises_and_guards_constants() {
        let mut obs = random_obs(1000, 11);
        for o in &mut obs {
            o[4] = 2.5;
        }
        let n = Normaliser::fit(&obs);
        assert_eq!((n.mean[4], n.std[4]), (2.5, 1.0));
        let z: Vec<_> = obs.iter().map(|o| n.apply(o)).collect();
        for i in [0, 10, 18] {
            let m: f32 = z.iter().map(|o| o[i]).sum::<f32>() / z.len() as f32;
            let v: f32 = z.iter().map(|o| (o[i] - m).powi(2)).sum::<f32>() / z.len() as f32;
            assert!(
                m.abs() < 1e-4 && (v - 1.0).abs() < 1e-3,
                "feature {i}: {m} {v}"
            );
        }
    }

    #[test]
    fn normaliser_fit_is_pinned_bit_for_bit() {
        // The values the one-pass f64 fit has always given (a longer row is cut to the first's
        // width); column 2's std, about 5.6e-8, is under the 1e-6 guard.
        let rows = [
            vec![0.1f32, -2.5, 1.0, 3.0],
            vec![0.7, 1.25, 1.000_000_1, 3.0],
            vec![0.3, 4.0, 1.0, 3.0, 99.0],
        ];
        let n = Normaliser::fit(&rows);
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&n.mean),
            [0x3ebb_bbbc, 0x3f6a_aaab, 0x3f80_0000, 0x4040_0000]
        );
        assert_eq!(
            bits(&n.std),
            [0x3e7f_6e33, 0x402a_7ffb, 0x3f80_0000, 0x3f80_0000]
        );
    }
}
