//! The fault library: actuator faults act on the joint torque commands (after torque-limit
//! clipping, on every physics step), sensor faults on what the external sensor's IMU nodes
//! report (not on the physics).
//!
//! Every fault is active on the control steps `t >= start_step` (`t` counts `step` calls from 0
//! after reset). An actuator fault changes the torques applied during step `t`; a sensor fault
//! changes the reading taken at the end of step `t` (`exo[t]`, sent as o_{t+1}), so for both
//! families o_{start_step + 1} is the first observation a fault can show in.

use detector_core::observation::IMU_NODES;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::robot::{N_JOINTS, TORQUE_LIMITS};
use crate::sensor::FIRST_SENSED_JOINT;

mod draw;
mod injection;

pub use draw::{FaultDraw, ParamRanges, ValueRange};
pub use injection::{node_channels, FaultState};

/// Default gain of [`FaultKind::PartialTorqueLoss`]: half the torque, a clear loss the OSC's
/// gravity compensation cannot hide, yet the arm still moves.
pub const DEFAULT_GAIN: f32 = 0.5;
/// Default offset of [`FaultKind::TorqueOffset`] (N·m): 6 % of the 80 N·m limit of j1–5, 42 % of
/// the 12 N·m wrist limit.
pub const DEFAULT_OFFSET_NM: f32 = 5.0;
/// Default half period of [`FaultKind::IntermittentStuck`] (control steps): 0.25 s stuck,
/// 0.25 s released, so a 100-step episode sees several cycles.
pub const DEFAULT_PERIOD_STEPS: u32 = 5;
/// Default lag of [`FaultKind::ActuationDelay`] (physics steps): 10 ms, a fifth of a control
/// period, a plausible bus or drive latency fault.
pub const DEFAULT_DELAY_PHYSICS_STEPS: u32 = 5;
/// Default viscous coefficient of [`FaultKind::JointFriction`] (N·m·s/rad): 50× the joint's own
/// damping (0.1), 5 N·m at 1 rad/s.
pub const DEFAULT_VISCOUS: f32 = 5.0;
/// Default Coulomb friction of [`FaultKind::JointFriction`] (N·m): off, so the default is the
/// purely viscous fault.
pub const DEFAULT_COULOMB_NM: f32 = 0.0;
/// Default drift rate of [`FaultKind::SensorDrift`] per control step (m, or rad/s on the rate
/// channel): one noise σ (2 mm) per step, 0.1 m after 50 steps.
pub const DEFAULT_DRIFT_PER_STEP: f32 = 0.002;

/// Largest viscous coefficient (N·m·s/rad): with the 0.1 kg·m² armature and 2 ms steps the
/// explicit friction torque stays stable (c·dt/I ≤ 1).
pub const MAX_VISCOUS: f32 = 50.0;
/// Largest Coulomb friction (N·m): its smoothed slope (F / [`COULOMB_SMOOTHING`]) obeys the same
/// stability bound as [`MAX_VISCOUS`].
pub const MAX_COULOMB_NM: f32 = 5.0;
/// Joint speed (rad/s) over which the Coulomb term `F·tanh(q̇/v₀)` reaches its full value: a hard
/// sign(q̇) would chatter around q̇ = 0 with an explicit integrator.
pub const COULOMB_SMOOTHING: f64 = 0.1;
/// Largest actuation delay (physics steps): 2 s at 2 ms.
pub const MAX_DELAY_PHYSICS_STEPS: u32 = 1000;

/// Fault kinds: the paper's two, five more actuator faults and three sensor faults.
///
/// On the command line (`clap::ValueEnum`) each kind is its kebab-case name
/// (`stuck-at-zero`, …); the `help` texts are what `--help` lists, with the parameter flags.
#[derive(
    Clone,
    Copy,
    Debug,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The joint's torque command becomes zero.
    #[value(help = "Torque command forced to 0 (the paper's)")]
    StuckAtZero,
    /// The joint's torque command sticks at a random value within its limit, drawn at injection.
    #[value(
        help = "Torque command stuck at a random value within the joint's limit, drawn at injection (the paper's)"
    )]
    StuckAtConstant,
    /// The joint delivers g × its command, g ∈ (0, 1) ([`FaultParams::Gain`]).
    #[value(help = "Applied torque = g × command (--gain, default 0.5)")]
    PartialTorqueLoss,
    /// The joint delivers its command + b N·m, clipped to the joint's limit
    /// ([`FaultParams::OffsetNm`]).
    #[value(
        help = "Applied torque = command + b, clipped to the joint's limit (--offset, default 5 N·m)"
    )]
    TorqueOffset,
    /// The joint's torque is zero for k control steps, then the command for k, repeating:
    /// stuck on steps t with ⌊(t − start_step) / k⌋ even ([`FaultParams::PeriodSteps`]).
    #[value(
        help = "Torque 0 for k control steps, then the command for k, repeating from the start step (--period, default 5)"
    )]
    IntermittentStuck,
    /// The joint receives the command of d physics steps earlier; zero while fewer than d
    /// commands exist in the episode ([`FaultParams::DelayPhysicsSteps`]).
    #[value(
        help = "The joint receives the command of d physics steps earlier, 0 before the episode has d (--delay, default 5 = 10 ms)"
    )]
    ActuationDelay,
    /// Added friction opposing the joint velocity: −(c·q̇ + F·tanh(q̇ / 0.1 rad/s)) N·m on top of
    /// the command, not clipped ([`FaultParams::Friction`]).
    #[value(
        help = "Extra torque −(c·q̇ + F·tanh(q̇/0.1)) opposing the joint velocity (--viscous, default 5 N·m·s/rad; --coulomb, default 0 N·m)"
    )]
    JointFriction,
    /// The IMU node's reading (position and rate) freezes at its last healthy value; its frames
    /// keep coming with current step counters.
    #[value(
        help = "Sensor: the IMU node's reading freezes at its last healthy value (frames keep coming)"
    )]
    SensorFreeze,
    /// The IMU node's four channels gain a bias r·n after n faulty steps, added before
    /// quantization ([`FaultParams::DriftPerStep`]).
    #[value(
        help = "Sensor: the IMU node's 4 channels drift by r per control step, before quantization (--drift, default 0.002)"
    )]
    SensorDrift,
    /// The IMU node goes silent: no frames on the bus, NaN in the recorded observation.
    #[value(help = "Sensor: the IMU node stops sending (NaN in the episode file, no CAN frames)")]
    SensorDropout,
}

impl FaultKind {
    /// Every kind, the paper's two first.
    pub const ALL: [FaultKind; 10] = [
        FaultKind::StuckAtZero,
        FaultKind::StuckAtConstant,
        FaultKind::PartialTorqueLoss,
        FaultKind::TorqueOffset,
        FaultKind::IntermittentStuck,
        FaultKind::ActuationDelay,
        FaultKind::JointFriction,
        FaultKind::SensorFreeze,
        FaultKind::SensorDrift,
        FaultKind::SensorDropout,
    ];

    /// snake_case name used in files ("stuck_at_zero", "partial_torque_loss", …).
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::StuckAtZero => "stuck_at_zero",
            FaultKind::StuckAtConstant => "stuck_at_constant",
            FaultKind::PartialTorqueLoss => "partial_torque_loss",
            FaultKind::TorqueOffset => "torque_offset",
            FaultKind::IntermittentStuck => "intermittent_stuck",
            FaultKind::ActuationDelay => "actuation_delay",
            FaultKind::JointFriction => "joint_friction",
            FaultKind::SensorFreeze => "sensor_freeze",
            FaultKind::SensorDrift => "sensor_drift",
            FaultKind::SensorDropout => "sensor_dropout",
        }
    }

    /// Whether the fault hits the external sensor (its "joints" are the joints the faulty IMU
    /// nodes sit on, Panda joints 4–7) rather than an actuator.
    pub fn is_sensor(self) -> bool {
        matches!(
            self,
            FaultKind::SensorFreeze | FaultKind::SensorDrift | FaultKind::SensorDropout
        )
    }

    /// 0-based joints the kind can hit: all 7 for actuator faults, 3..7 (the IMU nodes) for
    /// sensor faults.
    pub fn joint_choices(self) -> std::ops::Range<usize> {
        if self.is_sensor() {
            FIRST_SENSED_JOINT..FIRST_SENSED_JOINT + IMU_NODES
        } else {
            0..N_JOINTS
        }
    }

    /// The kind's parameters at their documented defaults.
    pub fn default_params(self) -> FaultParams {
        match self {
            FaultKind::StuckAtZero
            | FaultKind::StuckAtConstant
            | FaultKind::SensorFreeze
            | FaultKind::SensorDropout => FaultParams::None,
            FaultKind::PartialTorqueLoss => FaultParams::Gain(DEFAULT_GAIN),
            FaultKind::TorqueOffset => FaultParams::OffsetNm(DEFAULT_OFFSET_NM),
            FaultKind::IntermittentStuck => FaultParams::PeriodSteps(DEFAULT_PERIOD_STEPS),
            FaultKind::ActuationDelay => {
                FaultParams::DelayPhysicsSteps(DEFAULT_DELAY_PHYSICS_STEPS)
            }
            FaultKind::JointFriction => FaultParams::Friction {
                viscous: DEFAULT_VISCOUS,
                coulomb: DEFAULT_COULOMB_NM,
            },
            FaultKind::SensorDrift => FaultParams::DriftPerStep(DEFAULT_DRIFT_PER_STEP),
        }
    }
}

impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for FaultKind {
    type Err = crate::error::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.to_ascii_lowercase().replace('-', "_");
        match key.as_str() {
            "zero" => return Ok(FaultKind::StuckAtZero),
            "constant" => return Ok(FaultKind::StuckAtConstant),
            _ => {}
        }
        FaultKind::ALL
            .into_iter()
            .find(|k| k.name() == key)
            .ok_or_else(|| {
                let names: Vec<&str> = FaultKind::ALL.iter().map(|k| k.name()).collect();
                crate::error::UnknownName {
                    what: "fault kind",
                    name: key,
                    expected: format!("one of {}", names.join(", ")),
                }
            })
    }
}

/// Kind-specific parameters, recorded with the fault. Each kind takes exactly one variant
/// ([`FaultKind::default_params`] names it); `None` for the stuck-at kinds, the frozen and the
/// dropped node.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultParams {
    /// No parameter.
    #[default]
    None,
    /// Torque gain g ∈ (0, 1) ([`FaultKind::PartialTorqueLoss`]).
    Gain(f32),
    /// Torque offset b (N·m), |b| ≤ 80 ([`FaultKind::TorqueOffset`]).
    OffsetNm(f32),
    /// Stuck and released phase length k ≥ 1 (control steps) ([`FaultKind::IntermittentStuck`]).
    PeriodSteps(u32),
    /// Command lag d ∈ 1..=1000 (physics steps) ([`FaultKind::ActuationDelay`]).
    DelayPhysicsSteps(u32),
    /// Viscous c ∈ [0, 50] N·m·s/rad and Coulomb F ∈ [0, 5] N·m, not both zero
    /// ([`FaultKind::JointFriction`]).
    Friction {
        /// Viscous coefficient c (N·m·s/rad).
        viscous: f32,
        /// Coulomb friction F (N·m).
        coulomb: f32,
    },
    /// Bias growth r per control step, 0 < |r| ≤ 1 (m on positions, rad/s on the rate)
    /// ([`FaultKind::SensorDrift`]).
    DriftPerStep(f32),
}

impl FaultParams {
    /// True for [`FaultParams::None`] (then the field is left out of the files, as before the
    /// fault library existed).
    pub fn is_none(&self) -> bool {
        matches!(self, FaultParams::None)
    }

    /// Whether these parameters are the right variant for `kind`, within range.
    fn check(&self, kind: FaultKind) -> Result<(), ParamsError> {
        let same_variant =
            std::mem::discriminant(self) == std::mem::discriminant(&kind.default_params());
        if !same_variant {
            return Err(ParamsError::Variant { kind, got: *self });
        }
        let ok = match *self {
            FaultParams::None => true,
            FaultParams::Gain(g) => g > 0.0 && g < 1.0,
            FaultParams::OffsetNm(b) => b.is_finite() && b.abs() <= TORQUE_LIMITS[0],
            FaultParams::PeriodSteps(k) => k >= 1,
            FaultParams::DelayPhysicsSteps(d) => (1..=MAX_DELAY_PHYSICS_STEPS).contains(&d),
            FaultParams::Friction { viscous, coulomb } => {
                (0.0..=MAX_VISCOUS).contains(&viscous)
                    && (0.0..=MAX_COULOMB_NM).contains(&coulomb)
                    && (viscous > 0.0 || coulomb > 0.0)
            }
            FaultParams::DriftPerStep(r) => r.is_finite() && r != 0.0 && r.abs() <= 1.0,
        };
        if ok {
            Ok(())
        } else {
            Err(ParamsError::Range {
                kind,
                params: *self,
            })
        }
    }
}

impl std::fmt::Display for FaultParams {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FaultParams::None => f.write_str("-"),
            FaultParams::Gain(g) => write!(f, "g={g}"),
            FaultParams::OffsetNm(b) => write!(f, "b={b} N·m"),
            FaultParams::PeriodSteps(k) => write!(f, "k={k} steps"),
            FaultParams::DelayPhysicsSteps(d) => write!(f, "d={d} physics steps"),
            FaultParams::Friction { viscous, coulomb } => {
                write!(f, "c={viscous} N·m·s/rad, F={coulomb} N·m")
            }
            FaultParams::DriftPerStep(r) => write!(f, "r={r}/step"),
        }
    }
}

/// A fault on 1–3 distinct joints (0-based, 0..7; for sensor faults, the joints 3..7 whose IMU
/// nodes fail), active from control step `start_step` on (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FaultSpec {
    /// Fault kind.
    pub kind: FaultKind,
    /// Faulty joints, 0-based (sensor faults: the joints carrying the faulty IMU nodes).
    pub joints: Vec<usize>,
    /// First faulty control step.
    pub start_step: usize,
    /// Kind-specific parameters; left out of the file when `None`, so the paper kinds' records
    /// read and write exactly as before.
    #[serde(default, skip_serializing_if = "FaultParams::is_none")]
    pub params: FaultParams,
}

/// Why a [`FaultSpec`] was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// Not 1–3 joints.
    #[error("a fault needs 1 to 3 joints, got {0}")]
    JointCount(usize),
    /// A joint index ≥ 7.
    #[error("joint {0} out of range 0..7")]
    JointOutOfRange(usize),
    /// The same joint twice.
    #[error("joint {0} listed twice")]
    Duplicate(usize),
    /// A sensor fault on a joint without an IMU node (0-based 0..3).
    #[error("joint {0} (Panda joint {panda}) carries no IMU node; sensor faults take Panda joints 4..7", panda = .0 + 1)]
    NoImuNode(usize),
    /// Parameters of the wrong variant for the kind, or out of range.
    #[error(transparent)]
    Params(#[from] ParamsError),
}

/// Why a fault's [`FaultParams`] do not fit its kind.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamsError {
    /// Another variant than the kind takes.
    #[error("{kind} takes {:?}-style parameters, got {got:?}", kind.default_params())]
    Variant {
        /// The fault's kind.
        kind: FaultKind,
        /// The parameters given.
        got: FaultParams,
    },
    /// The right variant, a value out of range.
    #[error("{kind}: parameter {params:?} out of range")]
    Range {
        /// The fault's kind.
        kind: FaultKind,
        /// The parameters given.
        params: FaultParams,
    },
}

impl FaultSpec {
    /// A fault of `kind` with the kind's default parameters.
    pub fn new(kind: FaultKind, joints: Vec<usize>, start_step: usize) -> FaultSpec {
        FaultSpec {
            kind,
            joints,
            start_step,
            params: kind.default_params(),
        }
    }

    /// Checks 1–3 distinct joints in 0..7 (3..7 for sensor faults) and the parameters.
    pub fn validate(&self) -> Result<(), FaultError> {
        if self.joints.is_empty() || self.joints.len() > 3 {
            return Err(FaultError::JointCount(self.joints.len()));
        }
        for (i, &j) in self.joints.iter().enumerate() {
            if j >= N_JOINTS {
                return Err(FaultError::JointOutOfRange(j));
            }
            if !self.kind.joint_choices().contains(&j) {
                return Err(FaultError::NoImuNode(j));
            }
            if self.joints[..i].contains(&j) {
                return Err(FaultError::Duplicate(j));
            }
        }
        Ok(self.params.check(self.kind)?)
    }

    /// A random fault as in the paper: 1–3 distinct joints (of [`FaultKind::joint_choices`]),
    /// start step uniform in `start_range` (inclusive; the paper uses 1..=5), default
    /// parameters. The paper kinds draw exactly what they drew before the library existed.
    pub fn sample<R: Rng>(
        rng: &mut R,
        kind: FaultKind,
        start_range: std::ops::RangeInclusive<usize>,
    ) -> FaultSpec {
        let choices = kind.joint_choices();
        let n = rng.random_range(1..=3usize);
        let mut joints = Vec::with_capacity(n);
        while joints.len() < n {
            let j = rng.random_range(choices.clone());
            if !joints.contains(&j) {
                joints.push(j);
            }
        }
        FaultSpec {
            kind,
            joints,
            start_step: rng.random_range(start_range),
            params: kind.default_params(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sensor::EXO_DIM;
    use rand::SeedableRng;

    #[test]
    fn parameter_ranges_read_from_config_files_and_are_checked() {
        let p: ParamRanges = serde_json::from_str(
            r#"{"gain": 0.3, "offset_nm": "2..8", "period_steps": {"lo": 2, "hi": 6}}"#,
        )
        .unwrap();
        assert_eq!(p.gain, Some(ValueRange::fixed(0.3)));
        assert_eq!(p.offset_nm, Some(ValueRange { lo: 2.0, hi: 8.0 }));
        assert_eq!(p.period_steps, Some(ValueRange { lo: 2, hi: 6 }));
        // Written out as bounds, read back the same.
        let back: ParamRanges = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
        for bad in [
            r#"{"gain": "0.8..0.2"}"#,
            r#"{"gain": {"lo": 0.8, "hi": 0.2}}"#,
            r#"{"bogus": 1}"#,
        ] {
            assert!(serde_json::from_str::<ParamRanges>(bad).is_err(), "{bad}");
        }
        p.check(FaultKind::PartialTorqueLoss).unwrap();
        p.check(FaultKind::StuckAtZero).unwrap();
        let too_strong = ParamRanges {
            gain: Some(ValueRange { lo: 0.5, hi: 1.5 }),
            ..ParamRanges::default()
        };
        assert!(too_strong.check(FaultKind::PartialTorqueLoss).is_err());
    }

    #[test]
    fn validation() {
        let mk = |joints: Vec<usize>| FaultSpec::new(FaultKind::StuckAtZero, joints, 1);
        assert!(mk(vec![0]).validate().is_ok());
        assert!(mk(vec![0, 6, 3]).validate().is_ok());
        assert_eq!(mk(vec![]).validate(), Err(FaultError::JointCount(0)));
        assert_eq!(
            mk(vec![0, 1, 2, 3]).validate(),
            Err(FaultError::JointCount(4))
        );
        assert_eq!(mk(vec![7]).validate(), Err(FaultError::JointOutOfRange(7)));
        assert_eq!(mk(vec![2, 2]).validate(), Err(FaultError::Duplicate(2)));
        // sensor faults only on the IMU nodes (joints 4..7, 0-based 3..7)
        let s = |joints: Vec<usize>| FaultSpec::new(FaultKind::SensorFreeze, joints, 1);
        assert!(s(vec![3, 6]).validate().is_ok());
        assert_eq!(s(vec![2]).validate(), Err(FaultError::NoImuNode(2)));
        // parameters: the kind's variant, within range
        let p = |kind, params| FaultSpec {
            params,
            ..FaultSpec::new(kind, vec![1], 1)
        };
        for kind in FaultKind::ALL {
            let j = kind.joint_choices().start;
            assert!(
                FaultSpec::new(kind, vec![j], 0).validate().is_ok(),
                "{kind}"
            );
        }
        let bad = [
            (FaultKind::PartialTorqueLoss, FaultParams::Gain(1.0)),
            (FaultKind::PartialTorqueLoss, FaultParams::Gain(0.0)),
            (FaultKind::PartialTorqueLoss, FaultParams::Gain(f32::NAN)),
            (FaultKind::PartialTorqueLoss, FaultParams::OffsetNm(1.0)),
            (FaultKind::TorqueOffset, FaultParams::OffsetNm(81.0)),
            (FaultKind::TorqueOffset, FaultParams::None),
            (FaultKind::IntermittentStuck, FaultParams::PeriodSteps(0)),
            (FaultKind::ActuationDelay, FaultParams::DelayPhysicsSteps(0)),
            (
                FaultKind::ActuationDelay,
                FaultParams::DelayPhysicsSteps(1001),
            ),
            (
                FaultKind::JointFriction,
                FaultParams::Friction {
                    viscous: 0.0,
                    coulomb: 0.0,
                },
            ),
            (
                FaultKind::JointFriction,
                FaultParams::Friction {
                    viscous: 51.0,
                    coulomb: 0.0,
                },
            ),
            (FaultKind::StuckAtZero, FaultParams::Gain(0.5)),
        ];
        for (kind, params) in bad {
            assert!(
                matches!(p(kind, params).validate(), Err(FaultError::Params(_))),
                "{kind} {params:?}"
            );
        }
        let drift = FaultSpec {
            params: FaultParams::DriftPerStep(0.0),
            ..FaultSpec::new(FaultKind::SensorDrift, vec![4], 1)
        };
        assert!(matches!(drift.validate(), Err(FaultError::Params(_))));
    }

    #[test]
    fn injection_timing_and_values() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut f =
            FaultState::new(FaultSpec::new(FaultKind::StuckAtConstant, vec![1, 5], 2)).unwrap();
        let qd = [0.0; N_JOINTS];
        let mut tau = [1.0; N_JOINTS];
        f.begin_control_step(1, &mut rng);
        f.apply(&mut tau, &qd);
        assert_eq!(tau, [1.0; N_JOINTS]);
        f.begin_control_step(2, &mut rng);
        f.apply(&mut tau, &qd);
        assert!(f.active());
        assert!(tau[1].abs() <= 80.0 && tau[5].abs() <= 12.0);
        assert_ne!(tau[1], 1.0);
        assert_eq!(tau[0], 1.0);
        let v = f.values();
        f.begin_control_step(3, &mut rng); // values are drawn once
        assert_eq!(v, f.values());
    }

    /// The stuck-at kinds inject what they did before the library existed: the same
    /// stuck-at-constant draws from the same fault stream (values pinned from the earlier code).
    #[test]
    fn paper_kinds_are_unchanged() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut f =
            FaultState::new(FaultSpec::new(FaultKind::StuckAtConstant, vec![1, 5], 0)).unwrap();
        f.begin_control_step(0, &mut rng);
        let mut expect = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let v1 = expect.random_range(-80.0f32..=80.0);
        let v5 = expect.random_range(-12.0f32..=12.0);
        let mut tau = [7.0; N_JOINTS];
        f.apply(&mut tau, &[3.0; N_JOINTS]);
        assert_eq!(tau, [7.0, v1, 7.0, 7.0, 7.0, v5, 7.0]);
        assert_eq!(f.values(), [0.0, v1, 0.0, 0.0, 0.0, v5, 0.0]);
        let mut z = FaultState::new(FaultSpec::new(FaultKind::StuckAtZero, vec![3], 0)).unwrap();
        let mut untouched = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        z.begin_control_step(0, &mut untouched);
        // stuck-at-zero draws nothing
        assert_eq!(
            untouched.random::<u64>(),
            rand_chacha::ChaCha8Rng::seed_from_u64(5).random::<u64>()
        );
        let mut tau = [7.0; N_JOINTS];
        z.apply(&mut tau, &[3.0; N_JOINTS]);
        assert_eq!(tau, [7.0, 7.0, 7.0, 0.0, 7.0, 7.0, 7.0]);
        // no params are written for them: the serialized spec is the pre-library one
        let json =
            serde_json::to_string(&FaultSpec::new(FaultKind::StuckAtZero, vec![1], 3)).unwrap();
        assert_eq!(
            json,
            r#"{"kind":"stuck_at_zero","joints":[1],"start_step":3}"#
        );
        let back: FaultSpec = serde_json::from_str(&json).unwrap();
        assert_eq!(back.params, FaultParams::None);
    }

    /// Runs `spec` on joint 2 through `steps` control steps of `substeps` physics steps, the
    /// command of physics step p being `cmd(p)`; returns the applied torque of joint 2 per
    /// physics step.
    fn applied(spec: FaultSpec, steps: usize, substeps: usize, qd: f64) -> Vec<f32> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut f = FaultState::new(spec).unwrap();
        let mut out = Vec::new();
        let mut qdv = [0.0; N_JOINTS];
        qdv[2] = qd;
        for t in 0..steps {
            f.begin_control_step(t, &mut rng);
            for s in 0..substeps {
                let p = t * substeps + s;
                let mut tau = [10.0 + p as f32; N_JOINTS];
                f.apply(&mut tau, &qdv);
                assert_eq!(tau[0], 10.0 + p as f32, "joint 0 is not faulty");
                out.push(tau[2]);
            }
        }
        out
    }

    fn with(kind: FaultKind, params: FaultParams, start: usize) -> FaultSpec {
        FaultSpec {
            params,
            ..FaultSpec::new(kind, vec![2], start)
        }
    }

    #[test]
    fn torque_each_actuator_kind_applies() {
        let cmd = |p: usize| 10.0 + p as f32;
        // partial loss: g × command from the start step
        let a = applied(
            with(FaultKind::PartialTorqueLoss, FaultParams::Gain(0.25), 1),
            3,
            2,
            0.0,
        );
        assert_eq!(a, vec![10.0, 11.0, 3.0, 3.25, 3.5, 3.75]);
        // offset: + b, clipped to the 80 N·m limit
        let a = applied(
            with(FaultKind::TorqueOffset, FaultParams::OffsetNm(-4.0), 0),
            2,
            2,
            0.0,
        );
        assert_eq!(a, vec![6.0, 7.0, 8.0, 9.0]);
        let a = applied(
            with(FaultKind::TorqueOffset, FaultParams::OffsetNm(75.0), 0),
            1,
            2,
            0.0,
        );
        assert_eq!(a, vec![80.0, 80.0]);
        // intermittent: stuck for k = 2 control steps from step 1, released for 2, …
        let a = applied(
            with(FaultKind::IntermittentStuck, FaultParams::PeriodSteps(2), 1),
            7,
            1,
            0.0,
        );
        assert_eq!(a, vec![10.0, 0.0, 0.0, 13.0, 14.0, 0.0, 0.0]);
        // delay: from step 1 (physics step 4 on) the command of 3 physics steps earlier
        let a = applied(
            with(
                FaultKind::ActuationDelay,
                FaultParams::DelayPhysicsSteps(3),
                1,
            ),
            3,
            4,
            0.0,
        );
        let want: Vec<f32> = (0..12)
            .map(|p| if p < 4 { cmd(p) } else { cmd(p - 3) })
            .collect();
        assert_eq!(a, want);
        // delay from step 0: nothing has arrived for the first d physics steps
        let a = applied(
            with(
                FaultKind::ActuationDelay,
                FaultParams::DelayPhysicsSteps(3),
                0,
            ),
            1,
            5,
            0.0,
        );
        assert_eq!(a, vec![0.0, 0.0, 0.0, cmd(0), cmd(1)]);
        // friction: − c·q̇ − F·tanh(q̇/0.1), opposing the motion
        let friction = |viscous, coulomb| {
            with(
                FaultKind::JointFriction,
                FaultParams::Friction { viscous, coulomb },
                0,
            )
        };
        assert_eq!(applied(friction(5.0, 0.0), 1, 1, 2.0), vec![0.0]);
        let a = applied(friction(1.0, 2.0), 1, 1, -1.0);
        let want = 10.0 - (-1.0 + 2.0 * (-10.0f64).tanh()) as f32;
        assert_eq!(a, vec![want]);
        // sensor faults leave the torques alone
        for kind in [
            FaultKind::SensorFreeze,
            FaultKind::SensorDrift,
            FaultKind::SensorDropout,
        ] {
            let spec = FaultSpec::new(kind, vec![3], 0);
            let mut f = FaultState::new(spec).unwrap();
            f.begin_control_step(0, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
            let mut tau = [4.0; N_JOINTS];
            f.apply(&mut tau, &[1.0; N_JOINTS]);
            assert_eq!(tau, [4.0; N_JOINTS], "{kind}");
        }
    }

    /// Feeds readings `v = 100·t + i` (channel i, reading after step t) through a sensor fault
    /// on `joints`; returns the outputs, the reset reading first.
    fn readings(spec: FaultSpec, steps: usize) -> Vec<[f32; EXO_DIM]> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut f = FaultState::new(spec).unwrap();
        let read = |f: &mut FaultState, t: usize| {
            let mut raw: [f32; EXO_DIM] = std::array::from_fn(|i| (100 * t + i) as f32);
            f.distort_reading(&mut raw);
            f.finish_reading(&mut raw);
            raw
        };
        let mut out = vec![read(&mut f, 0)];
        for t in 0..steps {
            f.begin_control_step(t, &mut rng);
            out.push(read(&mut f, t + 1));
        }
        out
    }

    #[test]
    fn sensor_output_under_each_sensor_kind() {
        let healthy = |t: usize, i: usize| (100 * t + i) as f32;
        let node5 = node_channels(1); // Panda joint 5 = IMU node 1
        assert_eq!(node5, [3, 4, 5, 13]);
        // freeze from step 2: readings after steps 2, 3 repeat the reading after step 1
        let r = readings(FaultSpec::new(FaultKind::SensorFreeze, vec![4], 2), 4);
        for (t, o) in r.iter().enumerate() {
            for (i, v) in o.iter().enumerate() {
                let frozen = node5.contains(&i) && t >= 3;
                let want = if frozen { healthy(2, i) } else { healthy(t, i) };
                assert_eq!(*v, want, "t {t} channel {i}");
            }
        }
        // drift r from step 1: the reading after step t gains r·(t − 1 + 1) on the node
        let spec = FaultSpec {
            params: FaultParams::DriftPerStep(0.5),
            ..FaultSpec::new(FaultKind::SensorDrift, vec![4], 1)
        };
        let r = readings(spec, 4);
        for (t, o) in r.iter().enumerate() {
            for (i, v) in o.iter().enumerate() {
                let bias = if node5.contains(&i) && t >= 2 {
                    0.5 * (t - 1) as f32
                } else {
                    0.0
                };
                assert_eq!(*v, healthy(t, i) + bias, "t {t} channel {i}");
            }
        }
        // dropout of nodes 0 and 3 from step 0: NaN there, everything else untouched
        let r = readings(FaultSpec::new(FaultKind::SensorDropout, vec![3, 6], 0), 2);
        let dropped: Vec<usize> = node_channels(0)
            .into_iter()
            .chain(node_channels(3))
            .collect();
        for (t, o) in r.iter().enumerate() {
            for (i, v) in o.iter().enumerate() {
                if t >= 1 && dropped.contains(&i) {
                    assert!(v.is_nan(), "t {t} channel {i}");
                } else {
                    assert_eq!(*v, healthy(t, i), "t {t} channel {i}");
                }
            }
        }
        // actuator faults leave the readings alone
        let r = readings(FaultSpec::new(FaultKind::TorqueOffset, vec![4], 0), 2);
        for (t, o) in r.iter().enumerate() {
            assert!(o.iter().enumerate().all(|(i, v)| *v == healthy(t, i)));
        }
    }

    #[test]
    fn sampled_specs_are_valid() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for kind in FaultKind::ALL {
            for _ in 0..200 {
                let s = FaultSpec::sample(&mut rng, kind, 1..=5);
                assert!(s.validate().is_ok(), "{s:?}");
                assert!((1..=5).contains(&s.start_step));
            }
        }
    }

    #[test]
    fn kind_names_round_trip() {
        for kind in FaultKind::ALL {
            assert_eq!(kind.name().parse::<FaultKind>(), Ok(kind));
            assert_eq!(kind.name().replace('_', "-").parse::<FaultKind>(), Ok(kind));
            let json = serde_json::to_string(&kind).unwrap();
            assert_eq!(json, format!("\"{}\"", kind.name()));
        }
        assert_eq!("zero".parse::<FaultKind>(), Ok(FaultKind::StuckAtZero));
        assert!("stuck".parse::<FaultKind>().is_err());
        for kind in FaultKind::ALL {
            let spec = FaultSpec::new(kind, vec![kind.joint_choices().start], 7);
            let json = serde_json::to_string(&spec).unwrap();
            assert_eq!(serde_json::from_str::<FaultSpec>(&json).unwrap(), spec);
        }
    }

    #[test]
    fn value_ranges_parse_and_draw() {
        assert_eq!(
            "5".parse::<ValueRange<usize>>(),
            Ok(ValueRange::fixed(5usize))
        );
        assert_eq!(
            "10..20".parse::<ValueRange<usize>>(),
            Ok(ValueRange { lo: 10, hi: 20 })
        );
        assert_eq!(
            "0.25..=0.75".parse::<ValueRange<f32>>(),
            Ok(ValueRange { lo: 0.25, hi: 0.75 })
        );
        assert!("8..2".parse::<ValueRange<usize>>().is_err());
        assert!("x".parse::<ValueRange<f32>>().is_err());
        assert!("NaN".parse::<ValueRange<f32>>().is_err());
        for s in ["5", "10..20"] {
            assert_eq!(s.parse::<ValueRange<usize>>().unwrap().to_string(), s);
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let r: ValueRange<f32> = "0.2..0.4".parse().unwrap();
        for _ in 0..100 {
            let v = r.draw(&mut rng);
            assert!((0.2..=0.4).contains(&v));
        }
        // a fixed value draws nothing
        let before = rng.clone();
        assert_eq!(ValueRange::fixed(3u32).draw(&mut rng), 3);
        assert_eq!(rng, before);
    }

    #[test]
    fn fault_draw_reproduces_the_cli_of_the_paper_kinds() {
        // before the library: FaultSpec::sample(rng, kind, 1..=5), then --joints/--start-step
        let draw = FaultDraw {
            kind: FaultKind::StuckAtConstant,
            joints: Some(vec![1]),
            start_step: Some(ValueRange::fixed(9)),
            params: ParamRanges::default(),
        };
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut b = a.clone();
        for _ in 0..5 {
            let s = draw.sample(&mut a).unwrap();
            let mut old = FaultSpec::sample(&mut b, FaultKind::StuckAtConstant, 1..=5);
            old.joints = vec![1];
            old.start_step = 9;
            assert_eq!(s, old);
        }
        // ranges: start steps beyond 1..5, parameters drawn per episode
        let draw = FaultDraw {
            kind: FaultKind::PartialTorqueLoss,
            joints: None,
            start_step: Some(ValueRange { lo: 20, hi: 40 }),
            params: ParamRanges {
                gain: Some(ValueRange { lo: 0.1, hi: 0.9 }),
                ..Default::default()
            },
        };
        let specs: Vec<FaultSpec> = (0..50).map(|_| draw.sample(&mut a).unwrap()).collect();
        assert!(specs.iter().all(|s| (20..=40).contains(&s.start_step)));
        let gains: Vec<f32> = specs
            .iter()
            .map(|s| match s.params {
                FaultParams::Gain(g) => g,
                _ => panic!("{s:?}"),
            })
            .collect();
        assert!(gains.iter().all(|g| (0.1..=0.9).contains(g)));
        assert!(gains.iter().any(|g| *g != gains[0]));
        // out-of-range parameters are refused
        let bad = FaultDraw {
            params: ParamRanges {
                gain: Some(ValueRange::fixed(1.5)),
                ..Default::default()
            },
            ..draw
        };
        assert!(bad.sample(&mut a).is_err());
        assert_eq!(bad.params.unused_by(FaultKind::TorqueOffset), vec!["gain"]);
        assert!(bad
            .params
            .unused_by(FaultKind::PartialTorqueLoss)
            .is_empty());
    }
}
