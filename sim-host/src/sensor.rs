//! The external (exogenous) virtual sensor and the per-joint torque-direction discretization.
//!
//! Exogenous observation layout (19 × f32, the CAN contract):
//! `[0..12]`  world positions (x, y, z) of Panda joints 4, 5, 6, 7 (1-indexed), in that order;
//! `[12..16]` angular velocities q̇4, q̇5, q̇6, q̇7 (rad/s, each relative to its parent link);
//! `[16..19]` target position minus TCP position (world frame, m): door handle or cube centre.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use crate::robot::N_JOINTS;

/// Length of the exogenous observation.
pub const EXO_DIM: usize = 19;
/// Index of the first joint the sensor sees (0-based: Panda joint 4).
pub const FIRST_SENSED_JOINT: usize = 3;

/// Optional IMU-like measurement noise (white Gaussian plus a per-episode constant bias).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct NoiseConfig {
    /// σ of the position noise (m).
    pub pos_std: f32,
    /// σ of the angular-velocity noise (rad/s).
    pub vel_std: f32,
    /// σ of the target-tracker noise (m).
    pub target_std: f32,
    /// σ of the per-episode bias, drawn once at reset (same units, applied to every channel).
    pub bias_std: f32,
}

impl Default for NoiseConfig {
    /// A plausible IMU/tracker: 2 mm, 0.01 rad/s, 2 mm, no bias.
    fn default() -> Self {
        NoiseConfig {
            pos_std: 0.002,
            vel_std: 0.01,
            target_std: 0.002,
            bias_std: 0.0,
        }
    }
}

/// Quantization step sizes, to mimic the scaled integers of the CAN frames.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct QuantConfig {
    /// Position step (m).
    pub pos_step: f32,
    /// Angular-velocity step (rad/s).
    pub vel_step: f32,
    /// Target step (m).
    pub target_step: f32,
}

impl Default for QuantConfig {
    /// 0.1 mm and 0.001 rad/s (int16 ranges ±3.27 m and ±32.7 rad/s).
    fn default() -> Self {
        QuantConfig {
            pos_step: 1e-4,
            vel_step: 1e-3,
            target_step: 1e-4,
        }
    }
}

/// Sensor configuration: noise and quantization are both off by default.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SensorConfig {
    /// Measurement noise; `None` = exact readings.
    pub noise: Option<NoiseConfig>,
    /// Quantization; `None` = full f32 precision.
    pub quant: Option<QuantConfig>,
}

/// Assembles the exogenous observation from exact quantities.
pub fn exo_observation(
    joint_pos: &[[f32; 3]; N_JOINTS],
    qd: &[f32; N_JOINTS],
    target_rel: [f32; 3],
) -> [f32; EXO_DIM] {
    let mut o = [0.0; EXO_DIM];
    for k in 0..4 {
        o[3 * k..3 * k + 3].copy_from_slice(&joint_pos[FIRST_SENSED_JOINT + k]);
        o[12 + k] = qd[FIRST_SENSED_JOINT + k];
    }
    o[16..19].copy_from_slice(&target_rel);
    o
}

/// Noise/bias state of one episode's sensor.
#[derive(Clone, Debug)]
pub struct Sensor {
    cfg: SensorConfig,
    bias: [f32; EXO_DIM],
}

impl Sensor {
    /// Creates the sensor, drawing the per-episode bias from `rng` if noise is on.
    pub fn new<R: Rng>(cfg: SensorConfig, rng: &mut R) -> Sensor {
        let mut bias = [0.0; EXO_DIM];
        if let Some(n) = cfg.noise {
            if n.bias_std > 0.0 {
                if let Ok(d) = Normal::new(0.0, n.bias_std) {
                    for b in bias.iter_mut() {
                        *b = d.sample(rng);
                    }
                }
            }
        }
        Sensor { cfg, bias }
    }

    /// Applies noise (from `rng`) and quantization to an exact observation.
    pub fn measure<R: Rng>(&self, exact: [f32; EXO_DIM], rng: &mut R) -> [f32; EXO_DIM] {
        self.quantize(self.add_noise(exact, rng))
    }

    /// The noise half of [`Sensor::measure`] (a sensor fault's drift goes in between).
    pub fn add_noise<R: Rng>(&self, exact: [f32; EXO_DIM], rng: &mut R) -> [f32; EXO_DIM] {
        let mut o = exact;
        if let Some(n) = self.cfg.noise {
            for (i, v) in o.iter_mut().enumerate() {
                let std = match i {
                    0..12 => n.pos_std,
                    12..16 => n.vel_std,
                    _ => n.target_std,
                };
                let w = if std > 0.0 {
                    Normal::new(0.0, std).map(|d| d.sample(rng)).unwrap_or(0.0)
                } else {
                    0.0
                };
                *v += w + self.bias[i];
            }
        }
        o
    }

    /// The quantization half of [`Sensor::measure`].
    pub fn quantize(&self, reading: [f32; EXO_DIM]) -> [f32; EXO_DIM] {
        let mut o = reading;
        if let Some(q) = self.cfg.quant {
            for (i, v) in o.iter_mut().enumerate() {
                let step = match i {
                    0..12 => q.pos_step,
                    12..16 => q.vel_step,
                    _ => q.target_step,
                };
                if step > 0.0 {
                    *v = (*v / step).round() * step;
                }
            }
        }
        o
    }
}

/// Torque direction classes: 0 = counter-clockwise, 1 = none, 2 = clockwise.
///
/// Convention: looking along the joint's +z axis (from the parent side towards the child), a
/// positive torque turns the child clockwise. So 0 = negative torque (ccw), 1 = |τ| within the
/// dead band, 2 = positive torque (cw). This keeps the paper's order {ccw, none, cw}.
pub mod direction {
    /// Negative torque.
    pub const CCW: u8 = 0;
    /// Torque within the dead band.
    pub const NONE: u8 = 1;
    /// Positive torque.
    pub const CW: u8 = 2;
}

/// Default dead band per joint (Nm): 0.5 on j1–5, 0.1 on the 12 Nm wrist joints 6–7.
pub const DEFAULT_DEAD_BAND: [f32; N_JOINTS] = [0.5, 0.5, 0.5, 0.5, 0.5, 0.1, 0.1];

/// Discretizes mean joint torques into {0 = ccw (τ < −band), 1 = none, 2 = cw (τ > band)}.
pub fn discretize(tau: &[f32; N_JOINTS], dead_band: &[f32; N_JOINTS]) -> [u8; N_JOINTS] {
    let mut out = [direction::NONE; N_JOINTS];
    for i in 0..N_JOINTS {
        out[i] = if tau[i] < -dead_band[i] {
            direction::CCW
        } else if tau[i] > dead_band[i] {
            direction::CW
        } else {
            direction::NONE
        };
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn layout() {
        let mut jp = [[0.0; 3]; N_JOINTS];
        let mut qd = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            jp[i] = [i as f32, 10.0 + i as f32, 20.0 + i as f32];
            qd[i] = 100.0 + i as f32;
        }
        let o = exo_observation(&jp, &qd, [7.0, 8.0, 9.0]);
        assert_eq!(&o[0..3], &[3.0, 13.0, 23.0]); // joint 4
        assert_eq!(&o[9..12], &[6.0, 16.0, 26.0]); // joint 7
        assert_eq!(&o[12..16], &[103.0, 104.0, 105.0, 106.0]);
        assert_eq!(&o[16..19], &[7.0, 8.0, 9.0]);
    }

    #[test]
    fn discretization_dead_band() {
        let tau = [-1.0, -0.4, 0.0, 0.4, 1.0, 0.2, -0.2];
        assert_eq!(discretize(&tau, &DEFAULT_DEAD_BAND), [0, 1, 1, 1, 2, 2, 0]);
    }

    #[test]
    fn noise_and_quantization() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let exact = [0.123_456_7f32; EXO_DIM];
        let off = Sensor::new(SensorConfig::default(), &mut rng);
        assert_eq!(off.measure(exact, &mut rng), exact);
        let q = Sensor::new(
            SensorConfig {
                noise: None,
                quant: Some(QuantConfig::default()),
            },
            &mut rng,
        );
        let m = q.measure(exact, &mut rng);
        assert!((m[0] - 0.1235).abs() < 1e-6, "{}", m[0]);
        assert!((m[12] - 0.123).abs() < 1e-6, "{}", m[12]);
        let n = Sensor::new(
            SensorConfig {
                noise: Some(NoiseConfig::default()),
                quant: None,
            },
            &mut rng,
        );
        let mut sum = 0.0f64;
        let mut sq = 0.0f64;
        let k = 2000;
        for _ in 0..k {
            let d = (n.measure(exact, &mut rng)[0] - exact[0]) as f64;
            sum += d;
            sq += d * d;
        }
        let std = (sq / k as f64 - (sum / k as f64).powi(2)).sqrt();
        assert!((std - 0.002).abs() < 0.0003, "{std}");
    }
}
