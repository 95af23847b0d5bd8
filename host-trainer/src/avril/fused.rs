//! The dense layer's element-wise steps as single candle ops: the bias add and the ELU, each one
//! graph node with a one-pass backward.
//!
//! Why: in candle 0.11 `broadcast_add` backpropagates through a generic strided reduction and
//! `elu` through seven tensor ops (two comparisons, two casts, an affine, a multiply and an add),
//! so an AVRIL training step spent about a fifth of its time there (`perf`, session 14).
//!
//! Invariant: every value, forward and backward, is the one candle's own ops compute, bit for bit
//! (same operations in the same order, NaN and signed zeros included), so a model trained with
//! these ops has exactly the weights it had without them. The tests below check it against candle.

use candle_core::{bail, CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

/// `x + bias` for `x: [B, N]` and `bias: [N]`, as `x.broadcast_add(bias)`.
pub fn add_bias(x: &Tensor, bias: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op2(&bias.contiguous()?, BiasAdd)
}

/// ELU with α = 1 (x for x ≥ +0, eˣ − 1 otherwise), as `x.elu(1.0)`.
pub fn elu(x: &Tensor) -> Result<Tensor> {
    x.contiguous()?.apply_op1(Elu)
}

/// The contiguous f32 slice of a tensor's storage.
fn f32_slice<'a>(op: &str, storage: &'a CpuStorage, layout: &Layout) -> Result<&'a [f32]> {
    let (Some((start, end)), CpuStorage::F32(v)) = (layout.contiguous_offsets(), storage) else {
        bail!("{op}: needs a contiguous f32 tensor")
    };
    Ok(&v[start..end])
}

/// The contiguous f32 slices of a two-input op's storages.
fn f32_pair<'a>(
    op: &str,
    (s1, l1): (&'a CpuStorage, &Layout),
    (s2, l2): (&'a CpuStorage, &Layout),
) -> Result<(&'a [f32], &'a [f32])> {
    Ok((f32_slice(op, s1, l1)?, f32_slice(op, s2, l2)?))
}

/// The bias add; its backward passes the gradient through to `x` and sums its rows for `bias`.
struct BiasAdd;

impl CustomOp2 for BiasAdd {
    fn name(&self) -> &'static str {
        "bias-add"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, bias) = f32_pair(self.name(), (s1, l1), (s2, l2))?;
        let (rows, n) = l1.shape().dims2()?;
        if l2.shape().dims() != [n] || x.len() != rows * n {
            bail!("bias-add: x {:?} and bias {:?}", l1.shape(), l2.shape())
        }
        // In place on a copy: a `flat_map` collect cannot know its length and grows the vector.
        let mut out = x.to_vec();
        for row in out.chunks_exact_mut(n.max(1)) {
            for (a, b) in row.iter_mut().zip(bias) {
                *a += b;
            }
        }
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        _x: &Tensor,
        _bias: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        Ok((
            Some(grad.clone()),
            Some(grad.contiguous()?.apply_op1_no_bwd(&RowSum)?),
        ))
    }
}

/// `[B, N] → [N]`, the rows added in order from +0, as candle's `sum_keepdim(0)` adds them.
struct RowSum;

impl CustomOp1 for RowSum {
    fn name(&self) -> &'static str {
        "row-sum"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let g = f32_slice(self.name(), storage, layout)?;
        let (_, n) = layout.shape().dims2()?;
        let mut sum = vec![0f32; n];
        for row in g.chunks_exact(n.max(1)) {
            for (s, v) in sum.iter_mut().zip(row) {
                *s += v;
            }
        }
        Ok((CpuStorage::F32(sum), Shape::from(n)))
    }
}

/// ELU α = 1; backward g · (1 if x > 0, else 0) + g · (0 or 1) · (y + 1), as candle writes it.
struct Elu;

impl CustomOp1 for Elu {
    fn name(&self) -> &'static str {
        "elu"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = f32_slice(self.name(), storage, layout)?;
        // The signs of a hidden layer are a coin toss, so a per-element branch mispredicts half
        // the time; list the negative entries without a branch, then exponentiate only those.
        // Same `exp`, same operations: the bits do not change.
        let mut negative = vec![0u32; x.len()];
        let mut count = 0;
        for (i, &v) in x.iter().enumerate() {
            negative[count] = i as u32;
            count += usize::from(v.is_sign_negative());
        }
        let mut out = x.to_vec();
        for &i in &negative[..count] {
            let v = &mut out[i as usize];
            *v = (v.exp() - 1.0) * 1.0;
        }
        Ok((CpuStorage::F32(out), layout.shape().clone()))
    }

    fn bwd(&self, x: &Tensor, y: &Tensor, grad: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(x.apply_op2_no_bwd(y, &EluGradFactor)?.mul(grad)?))
    }
}

/// ELU's derivative from its input and output, candle's mask form: pos + neg · (y + α).
struct EluGradFactor;

impl CustomOp2 for EluGradFactor {
    fn name(&self) -> &'static str {
        "elu-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (x, y) = f32_pair(self.name(), (s1, l1), (s2, l2))?;
        if x.len() != y.len() {
            bail!("elu-grad: {:?} against {:?}", l1.shape(), l2.shape())
        }
        let out = x
            .iter()
            .zip(y)
            .map(|(&x, &y)| {
                let positive = f32::from(u8::from(x > 0.0));
                let negative = f32::from(u8::from(x <= 0.0));
                positive + negative * (y * 1.0 + 1.0)
            })
            .collect();
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    /// Values that reach every branch: both signs, signed zeros, tiny and large magnitudes.
    fn values(n: usize) -> Vec<f32> {
        let special = [0.0, -0.0, 1e-30, -1e-30, 90.0, -90.0, 3.5, -3.5];
        (0..n)
            .map(|i| {
                special
                    .get(i)
                    .copied()
                    .unwrap_or(((i * 7919) % 2003) as f32 / 97.0 - 10.0)
            })
            .collect()
    }

    fn bits(t: &Tensor) -> Vec<u32> {
        let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
        v.iter().map(|x| x.to_bits()).collect()
    }

    /// A small dense ELU layer twice, with the candle ops or the fused ones, and its gradients.
    fn layer(fused: bool) -> (Vec<u32>, Vec<Vec<u32>>) {
        let dev = Device::Cpu;
        let x = Var::from_vec(values(6 * 5), (6, 5), &dev).unwrap();
        let w = Var::from_vec(
            values(4 * 5).iter().map(|v| v * 0.3).collect(),
            (4, 5),
            &dev,
        )
        .unwrap();
        let b = Var::from_vec(values(4), 4, &dev).unwrap();
        let forward = |input: &Tensor| {
            let h = input.matmul(&w.as_tensor().t().unwrap()).unwrap();
            if fused {
                elu(&add_bias(&h, b.as_tensor()).unwrap()).unwrap()
            } else {
                h.broadcast_add(b.as_tensor()).unwrap().elu(1.0).unwrap()
            }
        };
        // Two uses of the same weights, as AVRIL's reward network sees the batch and its
        // perturbed copy: the gradients of both uses accumulate.
        let y1 = forward(x.as_tensor());
        let y2 = forward(&(x.as_tensor() * 0.5).unwrap());
        let loss = ((y1.sqr().unwrap() + (&y2 * 3.0).unwrap()).unwrap())
            .sum_all()
            .unwrap();
        let grads = loss.backward().unwrap();
        let g = [&x, &w, &b].map(|v| bits(grads.get(v.as_tensor()).unwrap()));
        (bits(&y1), g.to_vec())
    }

    #[test]
    fn fused_layer_equals_candle_bit_for_bit() {
        assert_eq!(layer(true), layer(false));
    }

    #[test]
    fn elu_matches_candle_on_every_branch() {
        let x = Tensor::new(values(64).as_slice(), &Device::Cpu).unwrap();
        assert_eq!(bits(&elu(&x).unwrap()), bits(&x.elu(1.0).unwrap()));
    }

    #[test]
    fn shape_mismatch_is_an_error() {
        let dev = Device::Cpu;
        let x = Tensor::zeros((2, 3), candle_core::DType::F32, &dev).unwrap();
        let b = Tensor::zeros(4, candle_core::DType::F32, &dev).unwrap();
        assert!(add_bias(&x, &b).is_err());
        let x64 = Tensor::zeros(3, candle_core::DType::F64, &dev).unwrap();
        assert!(elu(&x64).is_err());
    }
}
