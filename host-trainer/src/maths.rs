//! Special functions and divergences for the AVRIL loss: digamma ψ, trigamma ψ′ and ln Γ (f64
//! functions and differentiable candle ops), Beta and Normal log-densities, and the closed-form KL
//! divergences against a fixed prior.
//!
//! The f64 functions shift the argument by the recurrences ψ(x) = ψ(x + 1) − 1/x,
//! ψ′(x) = ψ′(x + 1) + 1/x², ln Γ(x) = ln Γ(x + 1) − ln x up to x ≥ 10, then evaluate the
//! asymptotic (Stirling) series, exact there to ~1e-14. candle has no `lgamma`/`digamma` op, so
//! [`ln_gamma_t`] and [`digamma_t`] are custom candle ops over those functions whose backward
//! passes are ψ and ψ′ (ln Γ′ = ψ, ψ′′ is never needed): one op each in the graph, where a
//! composition of tensor primitives took ~30 ops per call and dominated an AVRIL training step.
//! Valid for x > 0, which the Beta head guarantees (α, β ≥ `BETA_EPSILON`).

use candle_core::{bail, CpuStorage, CustomOp1, Layout, Result, Shape, Tensor};

/// ½ ln(2π).
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;
/// The f64 functions shift up to x ≥ 10, where the truncated series is exact to ~1e-14.
const REFERENCE_SHIFT_TO: f64 = 10.0;

/// Digamma ψ(x) = d/dx ln Γ(x) for x > 0 (f64 reference; NaN for x ≤ 0).
pub fn digamma(x: f64) -> f64 {
    shift(x, |x| -1.0 / x).map_or(f64::NAN, |(acc, x)| acc + digamma_asymptotic(x))
}

/// The recurrence's shifts up to x ≥ 10: (Σ term(x + k), the shifted x); `None` for x ≤ 0.
fn shift(x: f64, term: impl Fn(f64) -> f64) -> Option<(f64, f64)> {
    if x.is_nan() || x <= 0.0 {
        return None;
    }
    let mut x = x;
    let mut acc = 0.0;
    while x < REFERENCE_SHIFT_TO {
        acc += term(x);
        x += 1.0;
    }
    Some((acc, x))
}

fn digamma_asymptotic(x: f64) -> f64 {
    let r = 1.0 / (x * x);
    x.ln()
        - 0.5 / x
        - r * (1.0 / 12.0
            - r * (1.0 / 120.0 - r * (1.0 / 252.0 - r * (1.0 / 240.0 - r * (1.0 / 132.0)))))
}

/// Trigamma ψ′(x) = d/dx ψ(x) for x > 0 (NaN for x ≤ 0).
pub fn trigamma(x: f64) -> f64 {
    let Some((acc, x)) = shift(x, |x| 1.0 / (x * x)) else {
        return f64::NAN;
    };
    // 1/x + 1/(2x²) + 1/(6x³) − 1/(30x⁵) + 1/(42x⁷) − 1/(30x⁹).
    let r = 1.0 / (x * x);
    acc + 1.0 / x
        + 0.5 * r
        + (r / x) * (1.0 / 6.0 - r * (1.0 / 30.0 - r * (1.0 / 42.0 - r * (1.0 / 30.0))))
}

/// ln Γ(x) for x > 0 (f64 reference; NaN for x ≤ 0).
pub fn ln_gamma(x: f64) -> f64 {
    shift(x, |x| -x.ln()).map_or(f64::NAN, |(acc, x)| acc + ln_gamma_asymptotic(x))
}

fn ln_gamma_asymptotic(x: f64) -> f64 {
    let r = 1.0 / (x * x);
    (x - 0.5) * x.ln() - x
        + HALF_LN_2PI
        + (1.0 / x) * (1.0 / 12.0 - r * (1.0 / 360.0 - r * (1.0 / 1260.0 - r * (1.0 / 1680.0))))
}

/// ln B(a, b) = ln Γ(a) + ln Γ(b) − ln Γ(a + b).
pub fn ln_beta(a: f64, b: f64) -> f64 {
    ln_gamma(a) + ln_gamma(b) - ln_gamma(a + b)
}

/// KL(Beta(α, β) ‖ Beta(α₀, β₀)), closed form (f64 reference).
pub fn beta_kl(alpha: f64, beta: f64, alpha0: f64, beta0: f64) -> f64 {
    ln_beta(alpha0, beta0) - ln_beta(alpha, beta)
        + (alpha - alpha0) * digamma(alpha)
        + (beta - beta0) * digamma(beta)
        + (alpha0 - alpha + beta0 - beta) * digamma(alpha + beta)
}

/// KL(N(μ, σ²) ‖ N(μ₀, σ₀²)) (f64 reference).
pub fn normal_kl(mean: f64, sd: f64, mean0: f64, sd0: f64) -> f64 {
    (sd0 / sd).ln() + (sd * sd + (mean - mean0).powi(2)) / (2.0 * sd0 * sd0) - 0.5
}

/// ln Γ, ψ and ψ′ as element-wise candle ops (f32 or f64, computed in f64).
#[derive(Debug, Clone, Copy)]
enum Special {
    LnGamma,
    Digamma,
    Trigamma,
}

impl Special {
    fn f(self, x: f64) -> f64 {
        match self {
            Special::LnGamma => ln_gamma(x),
            Special::Digamma => digamma(x),
            Special::Trigamma => trigamma(x),
        }
    }

    /// Applies the op to a tensor of any layout.
    fn apply(self, x: &Tensor) -> Result<Tensor> {
        x.contiguous()?.apply_op1(self)
    }
}

impl CustomOp1 for Special {
    fn name(&self) -> &'static str {
        match self {
            Special::LnGamma => "ln-gamma",
            Special::Digamma => "digamma",
            Special::Trigamma => "trigamma",
        }
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let Some((start, end)) = layout.contiguous_offsets() else {
            bail!("{}: needs a contiguous tensor", self.name())
        };
        let out = match storage {
            CpuStorage::F32(v) => CpuStorage::F32(
                v[start..end]
                    .iter()
                    .map(|x| self.f(f64::from(*x)) as f32)
                    .collect(),
            ),
            CpuStorage::F64(v) => {
                CpuStorage::F64(v[start..end].iter().map(|x| self.f(*x)).collect())
            }
            _ => bail!("{}: needs f32 or f64", self.name()),
        };
        Ok((out, layout.shape().clone()))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let derivative = match self {
            Special::LnGamma => Special::Digamma.apply(arg)?,
            Special::Digamma => Special::Trigamma.apply(arg)?,
            Special::Trigamma => bail!("trigamma has no backward pass (never needed)"),
        };
        Ok(Some(grad_res.mul(&derivative)?))
    }
}

/// Element-wise ψ(x) for x > 0, differentiable (its gradient is ψ′).
pub fn digamma_t(x: &Tensor) -> Result<Tensor> {
    Special::Digamma.apply(x)
}

/// Element-wise ln Γ(x) for x > 0, differentiable (its gradient is ψ).
pub fn ln_gamma_t(x: &Tensor) -> Result<Tensor> {
    Special::LnGamma.apply(x)
}

/// Element-wise ln B(a, b), differentiable.
pub fn ln_beta_t(a: &Tensor, b: &Tensor) -> Result<Tensor> {
    ((ln_gamma_t(a)? + ln_gamma_t(b)?)? - ln_gamma_t(&(a + b)?)?)?.contiguous()
}

/// Element-wise KL(Beta(α, β) ‖ Beta(α₀, β₀)) against a fixed prior, differentiable in α, β.
pub fn beta_kl_t(alpha: &Tensor, beta: &Tensor, alpha0: f64, beta0: f64) -> Result<Tensor> {
    let sum = (alpha + beta)?;
    let t_alpha = (alpha.affine(1.0, -alpha0)? * digamma_t(alpha)?)?;
    let t_beta = (beta.affine(1.0, -beta0)? * digamma_t(beta)?)?;
    let t_sum = (sum.affine(-1.0, alpha0 + beta0)? * digamma_t(&sum)?)?;
    ((ln_beta_t(alpha, beta)?.affine(-1.0, ln_beta(alpha0, beta0))? + t_alpha)? + t_beta)? + t_sum
}

/// Element-wise KL(N(μ, e^{2s}) ‖ N(μ₀, σ₀²)) with s the log-sd, differentiable in μ, s.
pub fn normal_kl_t(mean: &Tensor, log_sd: &Tensor, mean0: f64, sd0: f64) -> Result<Tensor> {
    let var = (log_sd * 2.0)?.exp()?;
    let quad = ((var + mean.affine(1.0, -mean0)?.sqr()?)? / (2.0 * sd0 * sd0))?;
    (quad - log_sd)? + (sd0.ln() - 0.5)
}

/// Element-wise Beta(α, β) log-density at x ∈ (0, 1) given as ln x and ln(1 − x).
pub fn beta_log_density_t(
    alpha: &Tensor,
    beta: &Tensor,
    ln_x: &Tensor,
    ln_1mx: &Tensor,
) -> Result<Tensor> {
    let a = (alpha.affine(1.0, -1.0)? * ln_x)?;
    let b = (beta.affine(1.0, -1.0)? * ln_1mx)?;
    (a + b)? - ln_beta_t(alpha, beta)?
}

/// Element-wise N(μ, e^{2s}) log-density at x.
pub fn normal_log_density_t(mean: &Tensor, log_sd: &Tensor, x: &Tensor) -> Result<Tensor> {
    let z = ((x - mean)? * log_sd.neg()?.exp()?)?;
    ((z.sqr()? * -0.5)? - log_sd)? - HALF_LN_2PI
}

/// Numerically stable softplus ln(1 + eˣ), with detector-core's cut at x > 20 (then x).
/// The inner exponent is clamped so no branch of the graph overflows (no NaN gradients).
pub fn softplus_t(x: &Tensor) -> Result<Tensor> {
    let soft = (x.clamp(f64::MIN, 20.0)?.exp()? + 1.0)?.log()?;
    x.gt(20.0)?.where_cond(x, &soft)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};

    const EULER_GAMMA: f64 = 0.577_215_664_901_532_9;

    fn t64(v: &[f64]) -> Tensor {
        Tensor::new(v, &Device::Cpu).unwrap()
    }

    fn values(t: &Tensor) -> Vec<f64> {
        t.to_dtype(DType::F64).unwrap().to_vec1().unwrap()
    }

    #[test]
    fn digamma_known_values() {
        assert!((digamma(1.0) + EULER_GAMMA).abs() < 1e-12);
        assert!((digamma(0.5) + EULER_GAMMA + 2.0 * 2f64.ln()).abs() < 1e-12);
        // ψ(2) = 1 − γ; ψ(10) = H₉ − γ.
        assert!((digamma(2.0) - (1.0 - EULER_GAMMA)).abs() < 1e-12);
        let h9: f64 = (1..=9).map(|k| 1.0 / k as f64).sum();
        assert!((digamma(10.0) - (h9 - EULER_GAMMA)).abs() < 1e-12);
        for &x in &[1e-4, 0.03, 0.7, 3.3, 5.99, 6.0, 17.0, 250.0] {
            let lhs = digamma(x + 1.0);
            let rhs = digamma(x) + 1.0 / x;
            assert!((lhs - rhs).abs() < 1e-9 * (1.0 + rhs.abs()), "x={x}");
        }
        assert!(digamma(0.0).is_nan() && digamma(-1.0).is_nan());
    }

    #[test]
    fn trigamma_known_values() {
        let pi2 = std::f64::consts::PI * std::f64::consts::PI;
        assert!((trigamma(1.0) - pi2 / 6.0).abs() < 1e-12);
        assert!((trigamma(0.5) - pi2 / 2.0).abs() < 1e-12);
        // Trigamma is the derivative of digamma.
        for &x in &[0.05f64, 0.9, 3.0, 12.5, 400.0] {
            let h = 1e-5 * x.max(1.0);
            let fd = (digamma(x + h) - digamma(x - h)) / (2.0 * h);
            assert!((fd - trigamma(x)).abs() < 1e-5 * (1.0 + fd.abs()), "x={x}");
        }
        assert!(trigamma(0.0).is_nan());
    }

    #[test]
    fn special_ops_differentiate_to_their_derivatives() {
        let xs = [1e-4, 0.3, 1.0, 7.5, 250.0];
        let x = Var::new(&xs, &Device::Cpu).unwrap();
        let g = ln_gamma_t(x.as_tensor())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let dl = values(g.get(x.as_tensor()).unwrap());
        let g = digamma_t(x.as_tensor())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let dd = values(g.get(x.as_tensor()).unwrap());
        for (i, &xi) in xs.iter().enumerate() {
            assert_eq!(dl[i], digamma(xi), "d lnΓ/dx at {xi}");
            assert_eq!(dd[i], trigamma(xi), "dψ/dx at {xi}");
        }
        // A strided (transposed) input goes through the same ops.
        let m = t64(&[0.5, 1.5, 2.5, 3.5])
            .reshape((2, 2))
            .unwrap()
            .t()
            .unwrap();
        let v: Vec<Vec<f64>> = digamma_t(&m).unwrap().to_vec2().unwrap();
        assert_eq!((v[0][1], v[1][0]), (digamma(2.5), digamma(1.5)));
    }

    #[test]
    fn ln_gamma_known_values() {
        let sqrt_pi_ln = 0.5 * std::f64::consts::PI.ln();
        assert!((ln_gamma(0.5) - sqrt_pi_ln).abs() < 1e-12);
        assert!(ln_gamma(1.0).abs() < 1e-12);
        assert!(ln_gamma(2.0).abs() < 1e-12);
        assert!((ln_gamma(5.0) - 24f64.ln()).abs() < 1e-12);
        assert!((ln_gamma(11.0) - 3_628_800f64.ln()).abs() < 1e-10);
        for &x in &[1e-4, 0.3, 2.5, 7.5, 100.0] {
            assert!(
                (ln_gamma(x + 1.0) - ln_gamma(x) - x.ln()).abs() < 1e-10,
                "x={x}"
            );
        }
        // Digamma is the derivative of ln Γ.
        for &x in &[0.2, 1.7, 9.0] {
            let h = 1e-5;
            let fd = (ln_gamma(x + h) - ln_gamma(x - h)) / (2.0 * h);
            assert!((fd - digamma(x)).abs() < 1e-6, "x={x}");
        }
    }

    #[test]
    fn tensor_versions_match_references() {
        let xs = [1e-4, 0.01, 0.5, 1.0, 1.5, 4.0, 5.9, 6.0, 30.0, 1e3];
        let x = t64(&xs);
        let (d, g) = (
            values(&digamma_t(&x).unwrap()),
            values(&ln_gamma_t(&x).unwrap()),
        );
        for (i, &xi) in xs.iter().enumerate() {
            assert!(
                (d[i] - digamma(xi)).abs() < 1e-9 * (1.0 + digamma(xi).abs()),
                "ψ({xi})"
            );
            assert!(
                (g[i] - ln_gamma(xi)).abs() < 1e-9 * (1.0 + ln_gamma(xi).abs()),
                "lnΓ({xi})"
            );
        }
        // f32 graphs stay close too (the trainer runs in f32).
        let x32 = x.to_dtype(DType::F32).unwrap();
        let d32 = values(&digamma_t(&x32).unwrap());
        for (i, &xi) in xs.iter().enumerate() {
            assert!(
                (d32[i] - digamma(xi)).abs() < 1e-4 * (1.0 + digamma(xi).abs()),
                "ψ32({xi})"
            );
        }
    }

    /// KL(p ‖ q) = ∫ p ln(p / q) by composite Simpson on (0, 1).
    fn beta_kl_numeric(a: f64, b: f64, a0: f64, b0: f64) -> f64 {
        let n = 200_000; // even
        let h = 1.0 / n as f64;
        let (lb, lb0) = (ln_beta(a, b), ln_beta(a0, b0));
        let f = |x: f64| {
            if x <= 0.0 || x >= 1.0 {
                return 0.0; // every case below has a, b > 1: the integrand vanishes at the ends
            }
            let lp = (a - 1.0) * x.ln() + (b - 1.0) * (1.0 - x).ln() - lb;
            let lq = (a0 - 1.0) * x.ln() + (b0 - 1.0) * (1.0 - x).ln() - lb0;
            lp.exp() * (lp - lq)
        };
        let mut s = f(0.0) + f(1.0);
        for i in 1..n {
            s += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    }

    #[test]
    fn beta_kl_matches_numeric_integration() {
        let cases = [
            (2.0, 3.0, 5.0, 1.5),
            (5.0, 1.5, 2.0, 2.0),
            (1.5, 1.5, 15.0, 1.5),
            (20.0, 4.0, 5.0, 1.5),
            (3.0, 7.0, 1.2, 1.2),
        ];
        for (a, b, a0, b0) in cases {
            let closed = beta_kl(a, b, a0, b0);
            let numeric = beta_kl_numeric(a, b, a0, b0);
            assert!(
                (closed - numeric).abs() < 1e-6 * (1.0 + numeric.abs()),
                "KL(Beta({a},{b}) ‖ Beta({a0},{b0})): closed {closed}, numeric {numeric}"
            );
            let tensor = values(&beta_kl_t(&t64(&[a]), &t64(&[b]), a0, b0).unwrap())[0];
            assert!((tensor - closed).abs() < 1e-9 * (1.0 + closed.abs()));
        }
    }

    #[test]
    fn kl_is_zero_at_the_prior_and_positive_elsewhere() {
        for (a, b) in [(5.0, 1.5), (15.0, 1.5), (0.3, 0.8), (1.0, 1.0)] {
            assert!(beta_kl(a, b, a, b).abs() < 1e-12);
            let t = values(&beta_kl_t(&t64(&[a]), &t64(&[b]), a, b).unwrap())[0];
            assert!(t.abs() < 1e-9, "{t}");
            assert!(beta_kl(a * 1.3, b, a, b) > 0.0);
        }
        assert!(normal_kl(0.0, 1.0, 0.0, 1.0).abs() < 1e-15);
        let t = values(&normal_kl_t(&t64(&[0.0]), &t64(&[0.0]), 0.0, 1.0).unwrap())[0];
        assert!(t.abs() < 1e-15);
    }

    #[test]
    fn normal_kl_matches_reference_and_numeric() {
        for (m, s, m0, s0) in [(0.3, 0.5, 0.0, 1.0), (-1.0, 2.0, 0.5, 0.7)] {
            let closed = normal_kl(m, s, m0, s0);
            let t = values(&normal_kl_t(&t64(&[m]), &t64(&[f64::ln(s)]), m0, s0).unwrap())[0];
            assert!((t - closed).abs() < 1e-12);
            // Simpson over μ ± 12σ.
            let (lo, hi, n) = (m - 12.0 * s, m + 12.0 * s, 100_000);
            let h = (hi - lo) / n as f64;
            let lp =
                |x: f64, mu: f64, sd: f64| -0.5 * ((x - mu) / sd).powi(2) - sd.ln() - HALF_LN_2PI;
            let f = |x: f64| lp(x, m, s).exp() * (lp(x, m, s) - lp(x, m0, s0));
            let mut acc = f(lo) + f(hi);
            for i in 1..n {
                acc += f(lo + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
            }
            let numeric = acc * h / 3.0;
            assert!((closed - numeric).abs() < 1e-8, "{closed} vs {numeric}");
            // Log-density against the closed form.
            let ld = values(
                &normal_log_density_t(&t64(&[m]), &t64(&[f64::ln(s)]), &t64(&[m0])).unwrap(),
            )[0];
            assert!((ld - lp(m0, m, s)).abs() < 1e-12);
        }
    }

    #[test]
    fn kl_gradients_are_finite_and_match_finite_differences() {
        let (a0, b0) = (5.0, 1.5);
        let pts: [(f64, f64); 4] = [(1e-4, 1e-4), (0.05, 3.0), (2.0, 0.7), (40.0, 90.0)];
        for (a, b) in pts {
            let va = Var::new(&[a], &Device::Cpu).unwrap();
            let vb = Var::new(&[b], &Device::Cpu).unwrap();
            let kl = beta_kl_t(va.as_tensor(), vb.as_tensor(), a0, b0)
                .unwrap()
                .sum_all()
                .unwrap();
            let grads = kl.backward().unwrap();
            let ga = values(grads.get(va.as_tensor()).unwrap())[0];
            let gb = values(grads.get(vb.as_tensor()).unwrap())[0];
            assert!(ga.is_finite() && gb.is_finite(), "({a},{b}): {ga} {gb}");
            let h = 1e-6 * a.max(1e-3);
            let fa = (beta_kl(a + h, b, a0, b0) - beta_kl(a - h, b, a0, b0)) / (2.0 * h);
            let h = 1e-6 * b.max(1e-3);
            let fb = (beta_kl(a, b + h, a0, b0) - beta_kl(a, b - h, a0, b0)) / (2.0 * h);
            assert!(
                (ga - fa).abs() < 1e-4 * (1.0 + fa.abs()),
                "dα at ({a},{b}): {ga} vs {fa}"
            );
            assert!(
                (gb - fb).abs() < 1e-4 * (1.0 + fb.abs()),
                "dβ at ({a},{b}): {gb} vs {fb}"
            );
        }
        // Normal KL: d/dμ = (μ − μ₀)/σ₀², d/ds = e^{2s}/σ₀² − 1.
        let vm = Var::new(&[0.4f64], &Device::Cpu).unwrap();
        let vs = Var::new(&[-0.3f64], &Device::Cpu).unwrap();
        let kl = normal_kl_t(vm.as_tensor(), vs.as_tensor(), 0.0, 1.0)
            .unwrap()
            .sum_all()
            .unwrap();
        let g = kl.backward().unwrap();
        let gm = values(g.get(vm.as_tensor()).unwrap())[0];
        let gs = values(g.get(vs.as_tensor()).unwrap())[0];
        assert!((gm - 0.4).abs() < 1e-12);
        assert!((gs - ((-0.6f64).exp() - 1.0)).abs() < 1e-12);
    }

    #[test]
    fn softplus_matches_detector_core() {
        let xs = [
            -100.0f32, -20.0, -3.0, -1e-3, 0.0, 1e-3, 2.5, 19.9, 20.0, 20.1, 1e4,
        ];
        let got: Vec<f32> = softplus_t(&Tensor::new(&xs, &Device::Cpu).unwrap())
            .unwrap()
            .to_vec1()
            .unwrap();
        for (x, g) in xs.iter().zip(&got) {
            let want = detector_core::encoder::softplus(*x);
            assert!(
                (g - want).abs() <= 1e-6 * (1.0 + want.abs()),
                "{x}: {g} vs {want}"
            );
        }
        // Gradients stay finite even where eˣ would overflow.
        let v = Var::new(&[-1e4f32, 0.0, 200.0], &Device::Cpu).unwrap();
        let g = softplus_t(v.as_tensor())
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        let g: Vec<f32> = g.get(v.as_tensor()).unwrap().to_vec1().unwrap();
        assert_eq!(g[0], 0.0);
        assert!((g[1] - 0.5).abs() < 1e-6);
        assert_eq!(g[2], 1.0);
    }
}
