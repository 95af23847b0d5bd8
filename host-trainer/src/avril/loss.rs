//! The AVRIL objective (Eqs. 2–5) on a batch of transitions, as a loss to minimise:
//!
//! ```text
//! L = mean_b[ −Σ_j ln softmax(ψ·Q_j(o))[a_j] ]            behaviour NLL   (Eq. 2, first term)
//!   + mean_b[ KL(q_φ(R(o)) ‖ p(R)) ]                      KL to the prior (Eq. 2, second term)
//!   − λ · mean_b[ ln q_φ(R(o))(TD) ]                      consistency     (Eq. 3)
//!   + w · (Var_b[E_q R(o)] − v)²                          variance reg.   (Eq. 4)
//!   + κ · mean_b[ softplus((E_q R(õ) − E_q R(o)) / s₀) ]   state contrast  (beyond the paper)
//! ```
//!
//! The state-contrast term (κ = `contrast_weight`, 0 in the paper's loss) is the IRL premise
//! written out: the states the expert visits are worth more than states next to them that it
//! does not visit. õ = o + σ·ε is the observation perturbed by Gaussian noise (σ =
//! `contrast_noise`, normalised units) and s₀ the prior's standard deviation, so the term has
//! the same scale under both priors. Nothing in Eqs. 2–5 says what the reward of an unseen
//! observation is; without this term the encoder extrapolates in whatever direction its
//! weights happen to point, which is what a fault detector cannot afford. Only normal
//! observations and noise enter it: the detector stays zero-shot.
//!
//! Readings (stated once, here):
//! - Eq. 2 prints the softmax itself; AVRIL's ELBO (and the notes) use its logarithm.
//! - 7 joints × 3 directions make 2187 joint actions. The Q encoder outputs 7 × 3 values and the
//!   joint action's value is Q(o, a) = Σ_j Q_j(o, a_j); the Boltzmann policy over joint actions
//!   then factorises exactly into one softmax per joint, so the behaviour log-likelihood is the
//!   sum over joints of ln softmax(ψ·Q_j(o))\[a_j\].
//! - TD = Q(o, a) − γ·Q(o', a'), with a' the action actually taken at o' (the data's a_{t+1}).
//!   A Beta posterior scores it through [`TdMapping`]; a Normal posterior scores it directly.
//! - Var_b is the unbiased variance over the batch, computed on the posterior means.

use candle_core::{DType, Result, Tensor, D};

use super::config::{AvrilConfig, Prior, TdMapping};
use super::model::AvrilModel;
use crate::maths::{
    beta_kl_t, beta_log_density_t, ln_beta_t, normal_kl_t, normal_log_density_t, softplus_t,
};

/// A mini-batch of transitions: normalised `obs`/`next_obs` `[B, 19]` (f32) and the actions
/// `[B, 7]` (u32 direction indices).
#[derive(Debug, Clone)]
pub struct Batch {
    /// o_t.
    pub obs: Tensor,
    /// a_t.
    pub actions: Tensor,
    /// o_{t+1}.
    pub next_obs: Tensor,
    /// a_{t+1}.
    pub next_actions: Tensor,
    /// õ_t = o_t + σ·ε for the state-contrast term (`None` when it is off).
    pub perturbed: Option<Tensor>,
}

/// The loss of one batch: the differentiable total and each term's value.
#[derive(Debug, Clone)]
pub struct LossTerms {
    /// Scalar f64 tensor to call `backward` on.
    pub total: Tensor,
    /// The term values (all as minimised, so `total` is their weighted sum).
    pub values: LossValues,
}

/// Values of the loss terms for logging (means over the batch, unweighted).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct LossValues {
    /// The total loss.
    pub total: f64,
    /// Behaviour negative log-likelihood.
    pub behaviour: f64,
    /// KL to the prior.
    pub kl: f64,
    /// −ln q(TD) (multiplied by λ in the total).
    pub consistency: f64,
    /// (Var_b[E_q R] − v)² (multiplied by the variance weight in the total).
    pub variance: f64,
    /// The state-contrast term (multiplied by its weight in the total; 0 when off).
    #[serde(default)]
    pub contrast: f64,
}

impl LossValues {
    /// `self + other · w`, term by term (to accumulate weighted means).
    pub fn add_scaled(&self, other: &LossValues, w: f64) -> LossValues {
        LossValues {
            total: self.total + other.total * w,
            behaviour: self.behaviour + other.behaviour * w,
            kl: self.kl + other.kl * w,
            consistency: self.consistency + other.consistency * w,
            variance: self.variance + other.variance * w,
            contrast: self.contrast + other.contrast * w,
        }
    }
}

/// ln sigmoid(d) and ln(1 − sigmoid(d)), exact at both edges: −softplus(−d), −softplus(d).
pub fn log_sigmoid_pair(d: &Tensor) -> Result<(Tensor, Tensor)> {
    Ok((softplus_t(&d.neg()?)?.neg()?, softplus_t(d)?.neg()?))
}

/// Log-likelihood of the TD values `d` under Beta(α, β) through `mapping`.
pub fn beta_td_log_likelihood(
    alpha: &Tensor,
    beta: &Tensor,
    d: &Tensor,
    mapping: TdMapping,
) -> Result<Tensor> {
    let (ln_x, ln_1mx) = log_sigmoid_pair(d)?;
    match mapping {
        // ln Beta(σ(d)) + ln σ(d) + ln(1 − σ(d)) = α ln x + β ln(1 − x) − ln B(α, β).
        TdMapping::LogitBeta => ((alpha * &ln_x)? + (beta * &ln_1mx)?)? - ln_beta_t(alpha, beta)?,
        TdMapping::SigmoidBeta => beta_log_density_t(alpha, beta, &ln_x, &ln_1mx),
    }
}

/// Σ_j of `values[b, j, actions[b, j]]`: `[B, 7, 3]`, `[B, 7]` → `[B]`.
fn pick(values: &Tensor, actions: &Tensor) -> Result<Tensor> {
    values
        .gather(&actions.unsqueeze(D::Minus1)?, D::Minus1)?
        .squeeze(D::Minus1)?
        .sum(1)
}

/// The AVRIL loss of one batch.
pub fn avril_loss(model: &AvrilModel, batch: &Batch, cfg: &AvrilConfig) -> Result<LossTerms> {
    let b = batch.obs.dim(0)?;
    let both = Tensor::cat(&[&batch.obs, &batch.next_obs], 0)?;
    let q_all = model.q_values(&both)?;
    let (q, q_next) = (q_all.narrow(0, 0, b)?, q_all.narrow(0, b, b)?);

    let log_pi = candle_nn::ops::log_softmax(&(&q * cfg.psi)?, D::Minus1)?;
    let behaviour = pick(&log_pi, &batch.actions)?
        .neg()?
        .to_dtype(DType::F64)?
        .mean_all()?;

    let td = (pick(&q, &batch.actions)? - (pick(&q_next, &batch.next_actions)? * cfg.gamma)?)?
        .to_dtype(DType::F64)?;
    let post = model.posterior(&batch.obs)?;
    let (kl, loglik) = match cfg.prior {
        Prior::Beta { a, b } => (
            beta_kl_t(&post.first, &post.second, a, b)?,
            beta_td_log_likelihood(&post.first, &post.second, &td, cfg.td_mapping)?,
        ),
        Prior::Normal { mean, sd } => (
            normal_kl_t(&post.first, &post.second, mean, sd)?,
            normal_log_density_t(&post.first, &post.second, &td)?,
        ),
    };
    let kl = kl.mean_all()?;
    let consistency = loglik.neg()?.mean_all()?;
    let mean = post.mean()?;
    let variance = (mean.var(0)? - cfg.target_variance)?.sqr()?;
    let contrast = match (&batch.perturbed, cfg.contrast_weight > 0.0) {
        (Some(p), true) => {
            let off = model.posterior(p)?.mean()?;
            softplus_t(&((off - &mean)? / cfg.prior.sd())?)?.mean_all()?
        }
        _ => Tensor::new(0f64, model.device())?,
    };

    let total = ((((&behaviour + &kl)? + (&consistency * cfg.lambda)?)?
        + (&variance * cfg.variance_weight)?)?
        + (&contrast * cfg.contrast_weight)?)?;
    let values = LossValues {
        total: total.to_scalar()?,
        behaviour: behaviour.to_scalar()?,
        kl: kl.to_scalar()?,
        consistency: consistency.to_scalar()?,
        variance: variance.to_scalar()?,
        contrast: contrast.to_scalar()?,
    };
    Ok(LossTerms { total, values })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::avril::model::Normaliser;
    use crate::dataset::OBS_DIM;
    use candle_core::{Device, Var};

    fn t64(v: &[f64]) -> Tensor {
        Tensor::new(v, &Device::Cpu).unwrap()
    }

    fn vals(t: &Tensor) -> Vec<f64> {
        t.to_vec1().unwrap()
    }

    #[test]
    fn td_mapping_matches_the_direct_formula_in_the_middle() {
        let (a, b) = (3.0, 2.0);
        let lb = crate::maths::ln_beta(a, b);
        for d in [-3.0f64, -0.2, 0.0, 1.5, 4.0] {
            let x = 1.0 / (1.0 + (-d).exp());
            let direct = (a - 1.0) * x.ln() + (b - 1.0) * (1.0 - x).ln() - lb;
            let logit = direct + x.ln() + (1.0 - x).ln();
            let t = |m| {
                vals(&beta_td_log_likelihood(&t64(&[a]), &t64(&[b]), &t64(&[d]), m).unwrap())[0]
            };
            assert!((t(TdMapping::SigmoidBeta) - direct).abs() < 1e-9, "d={d}");
            assert!((t(TdMapping::LogitBeta) - logit).abs() < 1e-9, "d={d}");
        }
    }

    #[test]
    fn td_mapping_edges_are_finite_with_finite_gradients() {
        let (a, b) = (5.0, 1.5);
        let ds = [-1e4, -800.0, -40.0, 40.0, 800.0, 1e4];
        for mapping in [TdMapping::LogitBeta, TdMapping::SigmoidBeta] {
            let d = Var::new(&ds, &Device::Cpu).unwrap();
            let alpha = Var::new(&[a; 6], &Device::Cpu).unwrap();
            let beta = Var::new(&[b; 6], &Device::Cpu).unwrap();
            let ll =
                beta_td_log_likelihood(alpha.as_tensor(), beta.as_tensor(), d.as_tensor(), mapping)
                    .unwrap();
            let v = vals(&ll);
            assert!(v.iter().all(|x| x.is_finite()), "{mapping:?}: {v:?}");
            let g = ll.sum_all().unwrap().backward().unwrap();
            for var in [&d, &alpha, &beta] {
                let gv = vals(g.get(var.as_tensor()).unwrap());
                assert!(gv.iter().all(|x| x.is_finite()), "{mapping:?}: {gv:?}");
            }
            // Far from the mode the log-likelihood falls linearly in |d| on both sides:
            // slope −α on the left and −β on the right (LogitBeta), −(α−1), −(β−1) (SigmoidBeta).
            let (sl, sr) = match mapping {
                TdMapping::LogitBeta => (a, b),
                TdMapping::SigmoidBeta => (a - 1.0, b - 1.0),
            };
            assert!(((v[1] - v[0]) / (ds[1] - ds[0]) - sl).abs() < 1e-9);
            assert!(((v[5] - v[4]) / (ds[5] - ds[4]) + sr).abs() < 1e-9);
        }
        // LogitBeta stays bounded above even for α, β < 1 (SigmoidBeta does not).
        let (a, b) = (0.5, 0.5);
        let ll = |m, d: f64| {
            vals(&beta_td_log_likelihood(&t64(&[a]), &t64(&[b]), &t64(&[d]), m).unwrap())[0]
        };
        assert!(ll(TdMapping::LogitBeta, -50.0) < ll(TdMapping::LogitBeta, 0.0));
        assert!(ll(TdMapping::SigmoidBeta, -50.0) > ll(TdMapping::SigmoidBeta, 0.0));
    }

    fn batch(model: &AvrilModel, n: usize) -> Batch {
        let obs: Vec<[f32; OBS_DIM]> = (0..n)
            .map(|k| std::array::from_fn(|i| ((k * 7 + i) % 11) as f32 * 0.3 - 1.5))
            .collect();
        let next: Vec<[f32; OBS_DIM]> = obs.iter().map(|o| o.map(|v| v + 0.1)).collect();
        let acts = |s: usize| {
            let v: Vec<u32> = (0..n * 7).map(|i| ((i + s) % 3) as u32).collect();
            Tensor::from_vec(v, (n, 7), &Device::Cpu).unwrap()
        };
        Batch {
            obs: model.observations_tensor(&obs).unwrap(),
            actions: acts(0),
            next_obs: model.observations_tensor(&next).unwrap(),
            next_actions: acts(1),
            perturbed: Some(
                model
                    .observations_tensor(&obs)
                    .unwrap()
                    .affine(1.0, 0.5)
                    .unwrap(),
            ),
        }
    }

    #[test]
    fn loss_terms_add_up_and_every_weight_gets_a_gradient() {
        for (prior, contrast_weight) in [
            (Prior::DOOR, 0.0),
            (Prior::STANDARD_NORMAL, 0.0),
            (Prior::DOOR, 2.0),
            (Prior::STANDARD_NORMAL, 2.0),
        ] {
            let cfg = AvrilConfig {
                prior,
                contrast_weight,
                ..AvrilConfig::default()
            };
            let model = AvrilModel::new(&cfg, Normaliser::fit([[0.0; OBS_DIM]])).unwrap();
            let terms = avril_loss(&model, &batch(&model, 16), &cfg).unwrap();
            let v = terms.values;
            let sum = v.behaviour
                + v.kl
                + cfg.lambda * v.consistency
                + v.variance
                + contrast_weight * v.contrast;
            assert_eq!(v.contrast > 0.0, contrast_weight > 0.0, "{v:?}");
            assert!((v.total - sum).abs() < 1e-9 * (1.0 + sum.abs()), "{v:?}");
            // Uniform-ish policy at init: NLL near 7 ln 3.
            assert!((v.behaviour - 7.0 * 3f64.ln()).abs() < 2.0, "{v:?}");
            assert!(v.kl >= 0.0 && v.variance >= 0.0);
            let grads = terms.total.backward().unwrap();
            for var in model.vars() {
                let g = grads
                    .get(var.as_tensor())
                    .expect("every variable is in the graph");
                let g: Vec<f32> = g.flatten_all().unwrap().to_vec1().unwrap();
                assert!(g.iter().all(|x| x.is_finite()));
                assert!(
                    g.iter().any(|x| *x != 0.0),
                    "{prior:?}: a variable got a zero gradient"
                );
            }
        }
    }

    #[test]
    fn contrast_term_is_softplus_of_the_scaled_reward_gap() {
        let cfg = AvrilConfig {
            contrast_weight: 1.0,
            ..AvrilConfig::default()
        };
        let model = AvrilModel::new(&cfg, Normaliser::fit([[0.0; OBS_DIM]])).unwrap();
        let bt = batch(&model, 8);
        let got = avril_loss(&model, &bt, &cfg).unwrap().values.contrast;
        let mean = |x: &Tensor| -> Vec<f64> {
            model
                .posterior(x)
                .unwrap()
                .mean()
                .unwrap()
                .to_vec1()
                .unwrap()
        };
        let (on, off) = (mean(&bt.obs), mean(bt.perturbed.as_ref().unwrap()));
        // Beta(5, 1.5): sd = sqrt(7.5 / (6.5² · 7.5)) = 1 / 6.5.
        let sd = 1.0 / 6.5;
        assert!((cfg.prior.sd() - sd).abs() < 1e-12);
        let want = on
            .iter()
            .zip(&off)
            .map(|(a, b)| ((b - a) / sd).exp().ln_1p())
            .sum::<f64>()
            / on.len() as f64;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        // Off, or without perturbed observations, it is exactly zero.
        let off_cfg = AvrilConfig::default();
        assert_eq!(
            avril_loss(&model, &bt, &off_cfg).unwrap().values.contrast,
            0.0
        );
        let bare = Batch {
            perturbed: None,
            ..bt
        };
        assert_eq!(
            avril_loss(&model, &bare, &cfg).unwrap().values.contrast,
            0.0
        );
    }

    #[test]
    fn behaviour_term_is_the_factorised_boltzmann_nll() {
        let cfg = AvrilConfig {
            psi: 2.0,
            ..AvrilConfig::default()
        };
        let model = AvrilModel::new(&cfg, Normaliser::fit([[0.0; OBS_DIM]])).unwrap();
        let bt = batch(&model, 4);
        let got = avril_loss(&model, &bt, &cfg).unwrap().values.behaviour;
        // Recompute by hand from the Q values.
        let q: Vec<Vec<Vec<f32>>> = model.q_values(&bt.obs).unwrap().to_vec3().unwrap();
        let acts: Vec<Vec<u32>> = bt.actions.to_vec2().unwrap();
        let mut nll = 0.0f64;
        for (qb, ab) in q.iter().zip(&acts) {
            for (qj, &aj) in qb.iter().zip(ab) {
                let z: Vec<f64> = qj.iter().map(|v| 2.0 * f64::from(*v)).collect();
                let lse = z.iter().map(|v| v.exp()).sum::<f64>().ln();
                nll -= z[aj as usize] - lse;
            }
        }
        nll /= 4.0;
        assert!((got - nll).abs() < 1e-5, "{got} vs {nll}");
    }
}
