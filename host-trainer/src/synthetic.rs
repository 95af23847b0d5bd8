//! Synthetic episodes for tests and smoke runs (no simulator): a repeated maneuver whose
//! observations follow a smooth curve of a phase variable, with actions that depend on the
//! phase, and faults that push the observations off that curve from the injection step on.
//!
//! Normal episode with seed s: phase φ_t = π·t/(T−1) + small per-episode jitter; latent
//! features (cos φ, sin φ, cos 2φ, sin 2φ, φ) mapped to 19 values by a fixed random matrix,
//! plus N(0, noise²)-like uniform noise. Joint j's action is the sign of d/dφ of latent j mod 5
//! (0 = negative, 1 = near zero, 2 = positive). A faulty episode follows the same curve until
//! `injection_step`, then its observations drift by `drift·(t − t_inj + 1)` along a fixed random
//! unit direction and its faulty joints' actions stick at 1 (no torque).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::dataset::{Episode, FaultInfo, FaultKind, N_JOINTS, OBS_DIM};

const LATENT: usize = 5;

/// The generator's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticTask {
    /// Steps per episode.
    pub len: usize,
    /// Observation noise amplitude.
    pub noise: f32,
    /// Per-step drift of a faulty episode's observations.
    pub drift: f32,
    /// Seed of the fixed projection and drift direction (the "task").
    pub task_seed: u64,
}

impl Default for SyntheticTask {
    fn default() -> Self {
        Self {
            len: 30,
            noise: 0.02,
            drift: 0.15,
            task_seed: 1,
        }
    }
}

impl SyntheticTask {
    fn projection(&self) -> ([[f32; LATENT]; OBS_DIM], [f32; OBS_DIM]) {
        let mut rng = ChaCha8Rng::seed_from_u64(self.task_seed);
        let m = std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-1.0f32..1.0)));
        let mut u: [f32; OBS_DIM] = std::array::from_fn(|_| rng.random_range(-1.0f32..1.0));
        let norm = u.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
        u.iter_mut().for_each(|v| *v /= norm);
        (m, u)
    }

    /// One episode; `fault` = `None` for normal operation.
    pub fn episode(&self, seed: u64, fault: Option<FaultInfo>) -> Episode {
        let (m, u) = self.projection();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let jitter = rng.random_range(-0.05f32..0.05);
        let span = (self.len.max(2) - 1) as f32;
        let mut exo = Vec::with_capacity(self.len);
        let mut actions = Vec::with_capacity(self.len);
        for t in 0..self.len {
            let phi = std::f32::consts::PI * t as f32 / span + jitter;
            let z = [
                phi.cos(),
                phi.sin(),
                (2.0 * phi).cos(),
                (2.0 * phi).sin(),
                phi,
            ];
            let dz = [
                -phi.sin(),
                phi.cos(),
                -2.0 * (2.0 * phi).sin(),
                2.0 * (2.0 * phi).cos(),
                1.0,
            ];
            let mut o: [f32; OBS_DIM] = std::array::from_fn(|i| {
                m[i].iter().zip(&z).map(|(a, b)| a * b).sum::<f32>()
                    + self.noise * rng.random_range(-1.0f32..1.0)
            });
            let mut a: [u8; N_JOINTS] = std::array::from_fn(|j| {
                let d = dz[j % LATENT];
                if d > 0.2 {
                    2
                } else if d < -0.2 {
                    0
                } else {
                    1
                }
            });
            if let Some(f) = &fault {
                let t0 = f.injection_step as usize;
                if t > t0 {
                    // The torque at step t0 first shows in the observation at t0 + 1.
                    let k = self.drift * (t - t0) as f32;
                    o.iter_mut().zip(&u).for_each(|(v, d)| *v += k * d);
                }
                if t >= t0 {
                    for &j in &f.joints {
                        a[usize::from(j) % N_JOINTS] = 1;
                    }
                }
            }
            exo.push(o);
            actions.push(a);
        }
        Episode {
            exo,
            actions,
            fault,
            success: true,
            seed,
        }
    }

    /// `count` normal episodes with seeds `first_seed..`.
    pub fn normal(&self, count: usize, first_seed: u64) -> Vec<Episode> {
        (0..count as u64)
            .map(|k| self.episode(first_seed + k, None))
            .collect()
    }

    /// `per_step` stuck-at-zero episodes on joint 1 for each injection step in `steps`.
    pub fn faulty(
        &self,
        per_step: usize,
        steps: std::ops::RangeInclusive<u32>,
        first_seed: u64,
    ) -> Vec<Episode> {
        let mut out = Vec::new();
        let mut seed = first_seed;
        for t in steps {
            for _ in 0..per_step {
                out.push(self.episode(
                    seed,
                    Some(FaultInfo {
                        kind: FaultKind::StuckAtZero,
                        joints: vec![1],
                        injection_step: t,
                    }),
                ));
                seed += 1;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_change_nothing_before_their_effect() {
        let task = SyntheticTask::default();
        let normal = task.episode(7, None);
        let fault = FaultInfo {
            kind: FaultKind::StuckAtZero,
            joints: vec![1],
            injection_step: 3,
        };
        let faulty = task.episode(7, Some(fault));
        assert_eq!(normal.exo[..4], faulty.exo[..4]);
        assert_eq!(normal.actions[..3], faulty.actions[..3]);
        assert_ne!(normal.exo[4], faulty.exo[4]);
        assert!(faulty.actions[3..].iter().all(|a| a[1] == 1));
        normal.validate().unwrap();
        faulty.validate().unwrap();
        assert_eq!(task.episode(7, None), normal, "seeded");
        assert_eq!(task.faulty(2, 1..=5, 0).len(), 10);
    }
}
