//! Partial faults injected into the joint torque commands (after torque-limit clipping).

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::robot::{N_JOINTS, TORQUE_LIMITS};

/// The two fault kinds of the paper.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultKind {
    /// The joint's torque command becomes zero.
    StuckAtZero,
    /// The joint's torque command sticks at a random value within its limit, drawn at injection.
    StuckAtConstant,
}

impl FaultKind {
    /// snake_case name used in files ("stuck_at_zero" / "stuck_at_constant").
    pub fn name(self) -> &'static str {
        match self {
            FaultKind::StuckAtZero => "stuck_at_zero",
            FaultKind::StuckAtConstant => "stuck_at_constant",
        }
    }
}

impl std::str::FromStr for FaultKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().replace('-', "_").as_str() {
            "stuck_at_zero" | "zero" => Ok(FaultKind::StuckAtZero),
            "stuck_at_constant" | "constant" => Ok(FaultKind::StuckAtConstant),
            other => Err(format!(
                "unknown fault kind '{other}' (expected stuck_at_zero or stuck_at_constant)"
            )),
        }
    }
}

/// A fault on 1–3 distinct arm joints (0-based, 0..7), active on every physics step of the
/// control steps `t >= start_step` (t counts `step` calls from 0 after reset).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultSpec {
    /// Fault kind.
    pub kind: FaultKind,
    /// Faulty joints, 0-based.
    pub joints: Vec<usize>,
    /// First faulty control step.
    pub start_step: usize,
}

/// Why a [`FaultSpec`] was refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum FaultError {
    /// Not 1–3 joints.
    JointCount(usize),
    /// A joint index ≥ 7.
    JointOutOfRange(usize),
    /// The same joint twice.
    Duplicate(usize),
}

impl std::fmt::Display for FaultError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FaultError::JointCount(n) => write!(f, "a fault needs 1 to 3 joints, got {n}"),
            FaultError::JointOutOfRange(j) => write!(f, "joint {j} out of range 0..7"),
            FaultError::Duplicate(j) => write!(f, "joint {j} listed twice"),
        }
    }
}

impl std::error::Error for FaultError {}

impl FaultSpec {
    /// Checks 1–3 distinct joints in 0..7.
    pub fn validate(&self) -> Result<(), FaultError> {
        if self.joints.is_empty() || self.joints.len() > 3 {
            return Err(FaultError::JointCount(self.joints.len()));
        }
        for (i, &j) in self.joints.iter().enumerate() {
            if j >= N_JOINTS {
                return Err(FaultError::JointOutOfRange(j));
            }
            if self.joints[..i].contains(&j) {
                return Err(FaultError::Duplicate(j));
            }
        }
        Ok(())
    }

    /// A random fault as in the paper: 1–3 distinct joints, start step uniform in
    /// `start_range` (inclusive; the paper uses 1..=5).
    pub fn sample<R: Rng>(
        rng: &mut R,
        kind: FaultKind,
        start_range: std::ops::RangeInclusive<usize>,
    ) -> FaultSpec {
        let n = rng.random_range(1..=3usize);
        let mut joints = Vec::with_capacity(n);
        while joints.len() < n {
            let j = rng.random_range(0..N_JOINTS);
            if !joints.contains(&j) {
                joints.push(j);
            }
        }
        FaultSpec {
            kind,
            joints,
            start_step: rng.random_range(start_range),
        }
    }
}

/// Live fault state inside an episode.
#[derive(Clone, Debug)]
pub struct FaultState {
    spec: FaultSpec,
    /// Stuck value per joint (valid once active).
    values: [f32; N_JOINTS],
    active: bool,
}

impl FaultState {
    /// Wraps a validated spec.
    pub fn new(spec: FaultSpec) -> Result<FaultState, FaultError> {
        spec.validate()?;
        Ok(FaultState {
            spec,
            values: [0.0; N_JOINTS],
            active: false,
        })
    }

    /// The spec.
    pub fn spec(&self) -> &FaultSpec {
        &self.spec
    }

    /// Whether the fault has been injected.
    pub fn active(&self) -> bool {
        self.active
    }

    /// Stuck torque values (Nm) per joint; zero where not faulty or not yet active.
    pub fn values(&self) -> [f32; N_JOINTS] {
        self.values
    }

    /// Called at the start of control step `t`: activates the fault (drawing stuck-at-constant
    /// values from `rng`) when `t` reaches the start step.
    pub fn begin_control_step<R: Rng>(&mut self, t: usize, rng: &mut R) {
        if !self.active && t >= self.spec.start_step {
            self.active = true;
            for &j in &self.spec.joints {
                self.values[j] = match self.spec.kind {
                    FaultKind::StuckAtZero => 0.0,
                    FaultKind::StuckAtConstant => {
                        rng.random_range(-TORQUE_LIMITS[j]..=TORQUE_LIMITS[j])
                    }
                };
            }
        }
    }

    /// Overrides the faulty joints' torques in place (no-op before activation).
    pub fn apply(&self, tau: &mut [f32; N_JOINTS]) {
        if self.active {
            for &j in &self.spec.joints {
                tau[j] = self.values[j];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn validation() {
        let mk = |joints: Vec<usize>| FaultSpec {
            kind: FaultKind::StuckAtZero,
            joints,
            start_step: 1,
        };
        assert!(mk(vec![0]).validate().is_ok());
        assert!(mk(vec![0, 6, 3]).validate().is_ok());
        assert_eq!(mk(vec![]).validate(), Err(FaultError::JointCount(0)));
        assert_eq!(
            mk(vec![0, 1, 2, 3]).validate(),
            Err(FaultError::JointCount(4))
        );
        assert_eq!(mk(vec![7]).validate(), Err(FaultError::JointOutOfRange(7)));
        assert_eq!(mk(vec![2, 2]).validate(), Err(FaultError::Duplicate(2)));
    }

    #[test]
    fn injection_timing_and_values() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut f = FaultState::new(FaultSpec {
            kind: FaultKind::StuckAtConstant,
            joints: vec![1, 5],
            start_step: 2,
        })
        .unwrap();
        let mut tau = [1.0; N_JOINTS];
        f.begin_control_step(1, &mut rng);
        f.apply(&mut tau);
        assert_eq!(tau, [1.0; N_JOINTS]);
        f.begin_control_step(2, &mut rng);
        f.apply(&mut tau);
        assert!(f.active());
        assert!(tau[1].abs() <= 80.0 && tau[5].abs() <= 12.0);
        assert_ne!(tau[1], 1.0);
        assert_eq!(tau[0], 1.0);
        let v = f.values();
        f.begin_control_step(3, &mut rng); // values are drawn once
        assert_eq!(v, f.values());
    }

    #[test]
    fn sampled_specs_are_valid() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        for _ in 0..200 {
            let s = FaultSpec::sample(&mut rng, FaultKind::StuckAtZero, 1..=5);
            assert!(s.validate().is_ok());
            assert!((1..=5).contains(&s.start_step));
        }
    }
}
