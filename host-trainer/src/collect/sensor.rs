//! The exogenous sensor profiles a collection can use: exact observations (the paper's) or a
//! realistic IMU-like sensor, and the episodes as the detector then receives them.

use sim_host::EnvConfig;

/// What the external sensor delivers to the detector.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Default,
    serde::Serialize,
    serde::Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum SensorProfile {
    /// Exact observations (the paper's simulation).
    #[default]
    Clean,
    /// IMU-like white noise (2 mm positions, 0.01 rad/s rates, 2 mm target) plus a per-episode
    /// bias (σ 2 mm or 0.002 rad/s on every channel), and the CAN frames' quantization applied
    /// when the episodes are read (what the monitor actually receives).
    Realistic,
}

impl SensorProfile {
    /// Name in configs and tables.
    pub fn name(self) -> &'static str {
        match self {
            SensorProfile::Clean => "clean",
            SensorProfile::Realistic => "realistic",
        }
    }

    /// Sets `cfg`'s sensor noise for this profile (`Clean` leaves it as it is).
    pub fn configure(self, cfg: &mut EnvConfig) {
        if self == SensorProfile::Realistic {
            cfg.sensor.noise = Some(sim_host::sensor::NoiseConfig {
                bias_std: 0.002,
                ..sim_host::sensor::NoiseConfig::default()
            });
        }
    }

    /// The episodes as the detector receives them: CAN-quantized for `Realistic`.
    pub fn received(
        self,
        mut episodes: Vec<crate::dataset::Episode>,
    ) -> Vec<crate::dataset::Episode> {
        if self == SensorProfile::Realistic {
            for ep in &mut episodes {
                for o in &mut ep.exo {
                    *o = detector_core::can::quantize_observation(o);
                }
            }
        }
        episodes
    }
}
