//! Pendulum with Gymnasium `Pendulum-v1` dynamics, the known problem SAC is checked on.
//!
//! g = 10, m = 1, l = 1, dt = 0.05, |u| ≤ 2, |θ̇| ≤ 8, 200-step episodes,
//! reward −(θ² + 0.1 θ̇² + 0.001 u²) with θ wrapped to [−π, π), observation (cos θ, sin θ, θ̇),
//! start θ ~ U(−π, π), θ̇ ~ U(−1, 1). Actions arrive normalised to [−1, 1] and are scaled by
//! the maximum torque (SB3's action rescaling).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Gravity (m/s²).
pub const G: f32 = 10.0;
/// Mass (kg).
pub const M: f32 = 1.0;
/// Length (m).
pub const L: f32 = 1.0;
/// Time step (s).
pub const DT: f32 = 0.05;
/// Maximum torque.
pub const MAX_TORQUE: f32 = 2.0;
/// Maximum angular speed.
pub const MAX_SPEED: f32 = 8.0;
/// Episode length (Gymnasium's TimeLimit).
pub const HORIZON: usize = 200;

/// The pendulum state.
#[derive(Clone, Debug)]
pub struct Pendulum {
    /// Angle θ (0 = upright).
    pub th: f32,
    /// Angular velocity θ̇.
    pub thdot: f32,
    /// Steps since reset.
    pub t: usize,
}

/// θ wrapped to [−π, π).
pub fn angle_normalize(x: f32) -> f32 {
    use std::f32::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

impl Pendulum {
    /// A pendulum at rest, upright (call [`Pendulum::reset`]).
    pub fn new() -> Self {
        Pendulum {
            th: 0.0,
            thdot: 0.0,
            t: 0,
        }
    }

    /// Random start from `seed`; returns the observation.
    pub fn reset(&mut self, seed: u64) -> [f32; 3] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        self.th = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        self.thdot = rng.random_range(-1.0..1.0);
        self.t = 0;
        self.obs()
    }

    /// (cos θ, sin θ, θ̇).
    pub fn obs(&self) -> [f32; 3] {
        [self.th.cos(), self.th.sin(), self.thdot]
    }

    /// One step with normalised action `a` ∈ [−1, 1]: (observation, reward, time limit reached).
    pub fn step(&mut self, a: f32) -> ([f32; 3], f32, bool) {
        let a = if a.is_finite() { a } else { 0.0 };
        let u = (a * MAX_TORQUE).clamp(-MAX_TORQUE, MAX_TORQUE);
        let th = self.th;
        let cost = angle_normalize(th).powi(2) + 0.1 * self.thdot.powi(2) + 0.001 * u * u;
        let newthdot = self.thdot + (3.0 * G / (2.0 * L) * th.sin() + 3.0 / (M * L * L) * u) * DT;
        let newthdot = newthdot.clamp(-MAX_SPEED, MAX_SPEED);
        self.th = th + newthdot * DT;
        self.thdot = newthdot;
        self.t += 1;
        (self.obs(), -cost, self.t >= HORIZON)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_gymnasium_equations() {
        let mut p = Pendulum {
            th: 1.0,
            thdot: 0.5,
            t: 0,
        };
        let (o, r, done) = p.step(0.5);
        // By hand: u = 1; cost = 1 + 0.025 + 0.001; θ̇' = 0.5 + (15 sin 1 + 3)·0.05.
        let thd = 0.5 + (15.0 * 1.0f32.sin() + 3.0) * 0.05;
        assert!((r + 1.026).abs() < 1e-5);
        assert!((p.thdot - thd).abs() < 1e-6);
        assert!((p.th - (1.0 + thd * 0.05)).abs() < 1e-6);
        assert!((o[0] - p.th.cos()).abs() < 1e-6 && !done);
        assert!((angle_normalize(3.5) - (3.5 - 2.0 * std::f32::consts::PI)).abs() < 1e-6);
        let mut q = Pendulum::new();
        q.thdot = 7.9;
        q.th = 0.1;
        q.step(1.0);
        assert_eq!(q.thdot, MAX_SPEED);
        let mut e = Pendulum::new();
        e.reset(3);
        let n = (0..HORIZON).filter(|_| e.step(0.0).2).count();
        assert_eq!(n, 1);
    }
}
