//! AdamW for AVRIL's f32 variables, value for value what `candle_nn::AdamW` computes, in one
//! pass per variable over host vectors.
//!
//! `candle_nn::AdamW::step` spends ~15 tensor ops per variable (each an allocation and a
//! pass over a few thousand values); with AVRIL's 12 small variables that per-op cost was a
//! large share of a training step. This loop does the same f32 operations in the same order
//! on each element: a tensor op `x * c` is candle's `affine(c, 0)`, i.e. `x * (c as f32) + 0`
//! (the `+ 0.0` turns −0 into +0, so it is kept), `x + c` is `x * 1 + c`. Rust does not fuse
//! `a * b + c` into an FMA, and neither does candle, so the bits agree (the tests train with
//! both and compare every weight).

use candle_core::backprop::GradStore;
use candle_core::{DType, Result, Tensor, Var};
use candle_nn::ParamsAdamW;

/// One variable with its first and second moments.
struct Slot {
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// AdamW over f32 variables (see the module docs).
pub struct FusedAdamW {
    slots: Vec<Slot>,
    step_t: usize,
    params: ParamsAdamW,
}

impl FusedAdamW {
    /// The optimizer of `vars` (all f32) with zero moments, as `candle_nn::AdamW::new`.
    pub fn new(vars: Vec<Var>, params: ParamsAdamW) -> Result<Self> {
        let slots = vars
            .into_iter()
            .map(|var| {
                if var.dtype() != DType::F32 {
                    candle_core::bail!("FusedAdamW takes f32 variables, got {:?}", var.dtype());
                }
                let n = var.elem_count();
                Ok(Slot {
                    var,
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            slots,
            step_t: 0,
            params,
        })
    }

    /// Backpropagates `loss` and takes one step (`Optimizer::backward_step`).
    pub fn backward_step(&mut self, loss: &Tensor) -> Result<()> {
        let grads = loss.backward()?;
        self.step(&grads)
    }

    /// One AdamW step with `grads` (variables without a gradient are left as they are).
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_t += 1;
        let p = &self.params;
        let lr_lambda = p.lr * p.weight_decay;
        let scale_m = 1f64 / (1f64 - p.beta1.powi(self.step_t as i32));
        let scale_v = 1f64 / (1f64 - p.beta2.powi(self.step_t as i32));
        // The f32 constants candle's affine ops apply (`T::from_f64`).
        let beta1 = p.beta1 as f32;
        let one_m_beta1 = (1.0 - p.beta1) as f32;
        let beta2 = p.beta2 as f32;
        let one_m_beta2 = (1.0 - p.beta2) as f32;
        let scale_m = scale_m as f32;
        let scale_v = scale_v as f32;
        let decay = (1f64 - lr_lambda) as f32;
        let eps = p.eps as f32;
        let lr = p.lr as f32;
        for s in &mut self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            // Logical (row-major) order, whatever the gradient's layout.
            let g: Vec<f32> = g.flatten_all()?.to_vec1()?;
            let theta = s.var.as_tensor();
            let mut t: Vec<f32> = theta.flatten_all()?.to_vec1()?;
            if g.len() != t.len() {
                candle_core::bail!("gradient of {} values for {} weights", g.len(), t.len());
            }
            // Zipped iterators, no indexing: the loop vectorises (SIMD sqrt and division are
            // correctly rounded, so the bits are the scalar loop's).
            let moments = s.m.iter_mut().zip(s.v.iter_mut());
            for ((t, &g), (m, v)) in t.iter_mut().zip(&g).zip(moments) {
                // next_m = m·β₁ + g·(1 − β₁); next_v = v·β₂ + g²·(1 − β₂)
                *m = (*m * beta1 + 0.0) + (g * one_m_beta1 + 0.0);
                *v = (*v * beta2 + 0.0) + ((g * g) * one_m_beta2 + 0.0);
                let m_hat = *m * scale_m + 0.0;
                let v_hat = *v * scale_v + 0.0;
                let next = *t * decay + 0.0;
                let adjusted = m_hat / (v_hat.sqrt() * 1.0 + eps);
                *t = next - (adjusted * lr + 0.0);
            }
            let next = Tensor::from_vec(t, theta.shape(), theta.device())?;
            s.var.set(&next)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;
    use candle_nn::{AdamW, Optimizer};
    use rand::{Rng, SeedableRng};

    /// A small regression trained with both optimizers: every weight agrees bit for bit.
    #[test]
    fn same_bits_as_candle_adamw() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let dev = Device::Cpu;
        let mut vals =
            |n: usize| -> Vec<f32> { (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect() };
        let (w0, b0, x) = (vals(6 * 5), vals(6), vals(32 * 5));
        let target = Tensor::from_vec(vals(32 * 6), (32, 6), &dev).unwrap();
        let x = Tensor::from_vec(x, (32, 5), &dev).unwrap();
        for weight_decay in [0.0, 0.01] {
            let params = ParamsAdamW {
                lr: 1e-2,
                weight_decay,
                ..ParamsAdamW::default()
            };
            let make = || {
                (
                    Var::from_vec(w0.clone(), (6, 5), &dev).unwrap(),
                    Var::from_vec(b0.clone(), 6, &dev).unwrap(),
                )
            };
            let loss = |w: &Var, b: &Var| {
                // w.t() makes the weight's gradient a transposed layout, as in the MLPs.
                let y = x
                    .matmul(&w.as_tensor().t().unwrap())
                    .unwrap()
                    .broadcast_add(b.as_tensor())
                    .unwrap()
                    .elu(1.0)
                    .unwrap();
                (y - &target).unwrap().sqr().unwrap().mean_all().unwrap()
            };
            let (wa, ba) = make();
            let (wb, bb) = make();
            let mut a = AdamW::new(vec![wa.clone(), ba.clone()], params.clone()).unwrap();
            let mut b = FusedAdamW::new(vec![wb.clone(), bb.clone()], params).unwrap();
            for _ in 0..50 {
                a.backward_step(&loss(&wa, &ba)).unwrap();
                b.backward_step(&loss(&wb, &bb)).unwrap();
            }
            let bits = |v: &Var| -> Vec<u32> {
                v.as_tensor()
                    .flatten_all()
                    .unwrap()
                    .to_vec1::<f32>()
                    .unwrap()
                    .into_iter()
                    .map(f32::to_bits)
                    .collect()
            };
            assert_eq!(bits(&wa), bits(&wb));
            assert_eq!(bits(&ba), bits(&bb));
            assert_ne!(
                bits(&wa),
                w0.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
        }
    }
}
