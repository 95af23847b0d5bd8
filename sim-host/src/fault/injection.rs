//! The fault inside a running episode ([`FaultState`]): when it is active, how it rewrites the
//! faulty joints' torques and the faulty IMU nodes' readings.

use std::collections::VecDeque;

use detector_core::observation::{position_index, velocity_index};
use rand::Rng;

use super::{FaultError, FaultKind, FaultParams, FaultSpec, COULOMB_SMOOTHING};
use crate::robot::{N_JOINTS, TORQUE_LIMITS};
use crate::sensor::{EXO_DIM, FIRST_SENSED_JOINT};

/// Live fault state inside an episode.
#[derive(Clone, Debug)]
pub struct FaultState {
    spec: FaultSpec,
    /// Stuck value per joint (valid once active).
    values: [f32; N_JOINTS],
    active: bool,
    /// Control step in progress (set by `begin_control_step`).
    step: usize,
    /// ActuationDelay: the last d + 1 commands, oldest first (recorded from the episode start,
    /// so at injection the joint replays real earlier commands).
    history: VecDeque<[f32; N_JOINTS]>,
    /// SensorFreeze: the last reading output before the fault.
    last_reading: [f32; EXO_DIM],
    /// SensorDrift: faulty readings taken so far.
    drift_steps: u32,
}

impl FaultState {
    /// Wraps a validated spec.
    pub fn new(spec: FaultSpec) -> Result<FaultState, FaultError> {
        spec.validate()?;
        let history = match spec.params {
            FaultParams::DelayPhysicsSteps(d) => VecDeque::with_capacity(d as usize + 1),
            _ => VecDeque::new(),
        };
        Ok(FaultState {
            spec,
            values: [0.0; N_JOINTS],
            active: false,
            step: 0,
            history,
            last_reading: [0.0; EXO_DIM],
            drift_steps: 0,
        })
    }

    /// The spec.
    pub fn spec(&self) -> &FaultSpec {
        &self.spec
    }

    /// Whether the fault has been injected (every control step from `start_step` on, including
    /// the released phases of an intermittent fault).
    pub fn active(&self) -> bool {
        self.active
    }

    /// Stuck torque values (Nm) per joint: the constant of stuck-at-constant, zero otherwise
    /// (and where not faulty or not yet active).
    pub fn values(&self) -> [f32; N_JOINTS] {
        self.values
    }

    /// Called at the start of control step `t`: activates the fault (drawing stuck-at-constant
    /// values from `rng`, the only kind that draws) when `t` reaches the start step.
    pub fn begin_control_step<R: Rng>(&mut self, t: usize, rng: &mut R) {
        self.step = t;
        if !self.active && t >= self.spec.start_step {
            self.active = true;
            if self.spec.kind == FaultKind::StuckAtConstant {
                for &j in &self.spec.joints {
                    self.values[j] = rng.random_range(-TORQUE_LIMITS[j]..=TORQUE_LIMITS[j]);
                }
            }
        }
    }

    /// Turns the commanded (clipped) torques of one physics step into the applied ones, in
    /// place; `qd` is the joint velocity (rad/s) the step starts from. No-op for sensor faults
    /// and before activation (except that ActuationDelay records the command).
    pub fn apply(&mut self, tau: &mut [f32; N_JOINTS], qd: &[f64; N_JOINTS]) {
        let delayed = match self.spec.params {
            FaultParams::DelayPhysicsSteps(d) => {
                self.history.push_back(*tau);
                if self.history.len() > d as usize + 1 {
                    self.history.pop_front();
                }
                Some(if self.history.len() == d as usize + 1 {
                    self.history[0]
                } else {
                    [0.0; N_JOINTS]
                })
            }
            _ => None,
        };
        if !self.active {
            return;
        }
        for &j in &self.spec.joints {
            match (self.spec.kind, self.spec.params) {
                (FaultKind::StuckAtZero | FaultKind::StuckAtConstant, _) => tau[j] = self.values[j],
                (_, FaultParams::Gain(g)) => tau[j] *= g,
                (_, FaultParams::OffsetNm(b)) => {
                    tau[j] = (tau[j] + b).clamp(-TORQUE_LIMITS[j], TORQUE_LIMITS[j])
                }
                (_, FaultParams::PeriodSteps(k)) => {
                    let phase = (self.step - self.spec.start_step) / k as usize;
                    if phase.is_multiple_of(2) {
                        tau[j] = 0.0;
                    }
                }
                (_, FaultParams::DelayPhysicsSteps(_)) => {
                    if let Some(old) = &delayed {
                        tau[j] = old[j];
                    }
                }
                (_, FaultParams::Friction { viscous, coulomb }) => {
                    let v = qd[j];
                    let friction =
                        viscous as f64 * v + coulomb as f64 * (v / COULOMB_SMOOTHING).tanh();
                    tau[j] -= friction as f32;
                }
                _ => {}
            }
        }
    }

    /// IMU nodes (0..4) the fault hits, if it is a sensor fault.
    fn nodes(&self) -> impl Iterator<Item = usize> + '_ {
        let sensor = self.spec.kind.is_sensor();
        self.spec
            .joints
            .iter()
            .filter(move |_| sensor)
            .map(|j| j - FIRST_SENSED_JOINT)
    }

    /// Sensor faults, before quantization: adds the drift bias (r·n after n faulty readings) to
    /// the faulty nodes' channels of a noisy reading. No-op otherwise.
    pub fn distort_reading(&mut self, raw: &mut [f32; EXO_DIM]) {
        let FaultParams::DriftPerStep(r) = self.spec.params else {
            return;
        };
        if !self.active {
            return;
        }
        self.drift_steps += 1;
        let bias = r * self.drift_steps as f32;
        for n in self.nodes() {
            for axis in 0..3 {
                raw[position_index(n, axis)] += bias;
            }
            raw[velocity_index(n)] += bias;
        }
    }

    /// Sensor faults, on the final reading: a frozen node repeats its last healthy output, a
    /// dropped node reads NaN (no frame). Before activation it remembers the reading.
    pub fn finish_reading(&mut self, out: &mut [f32; EXO_DIM]) {
        if !self.active {
            self.last_reading = *out;
            return;
        }
        let hold = match self.spec.kind {
            FaultKind::SensorFreeze => Some(self.last_reading),
            FaultKind::SensorDropout => Some([f32::NAN; EXO_DIM]),
            _ => None,
        };
        if let Some(src) = hold {
            for n in self.nodes() {
                for i in node_channels(n) {
                    out[i] = src[i];
                }
            }
        }
    }
}

/// The four observation indices IMU node `node` (0..4) reports: its joint's position x, y, z and
/// its joint rate.
pub fn node_channels(node: usize) -> [usize; 4] {
    [
        position_index(node, 0),
        position_index(node, 1),
        position_index(node, 2),
        velocity_index(node),
    ]
}
