//! Environment presets and the `realistic` preset's protective stop.
//!
//! The **paper** preset ([`EnvPreset::Paper`], the default) is the robosuite-like world the
//! paper used: no joint velocity limit, no floor. The **realistic** preset adds what a real
//! Franka Emika Panda does when a joint moves too fast, and a floor under the table:
//!
//! * **Joint velocity limits** [`VELOCITY_LIMITS`]: 2.175 rad/s on joints 1–4, 2.61 rad/s on
//!   joints 5–7, as published by Franka Emika in the Franka Control Interface documentation,
//!   "Robot and interface specifications" (<https://frankaemika.github.io/docs/control_parameters.html>,
//!   q̇_max; the same figures are libfranka's `kMaxJointVelocity`). The controller monitors every
//!   joint's measured velocity; when one exceeds its limit the robot triggers a reflex
//!   (libfranka reports it as the error flag `joint_velocity_violation`) and aborts the user's
//!   control: the commanded torque, and whatever an actuator fault did to it, no longer reaches
//!   the drives.
//! * **Braking** ([`Reflex::brake_torques`]): from the physics step after the violation on,
//!   every joint is brought to rest by an inertia-weighted joint damping with gravity
//!   compensation, τ = M(q)·a + g(q) with a_i = −q̇_i / [`BRAKE_TIME_CONSTANT`], each a_i capped
//!   at the datasheet's joint acceleration limit [`ACCELERATION_LIMITS`] (same page, q̈_max) and
//!   each τ_i clipped to the joint's torque limit ([`crate::robot::TORQUE_LIMITS`]): the drives
//!   cannot brake harder than their motors. Once a joint is slower than
//!   [`BRAKE_ENGAGE_SPEED`] it holds the angle it came to rest at (a critically damped,
//!   inertia-weighted hold at [`BRAKE_HOLD_HZ`], the same acceleration and torque bounds),
//!   standing in for the joint's holding brake. The robot stays stopped for the rest of the
//!   episode (a real Panda needs an explicit error recovery); the gripper, a separate device,
//!   keeps following its command.
//! * **Floor**: robosuite's arena has a floor at z = 0 under the 0.8 m table; the paper preset
//!   has none, so a cube knocked off the table falls for ever and the target tracker's reading
//!   leaves the CAN range. The realistic preset adds it (friction 1, static, collides with the
//!   robot and the objects).
//!
//! The stop is an [`EpisodeEvent`] of the episode (control step, joint, velocity, limit,
//! reason), in `StepInfo::protective_stop`, `Env::protective_stop` and the episode files'
//! metadata (`sim_host::dataset`).

use serde::{Deserialize, Serialize};

use crate::robot::{ArmState, N_JOINTS, TORQUE_LIMITS};

/// Joint velocity limits of the Franka Emika Panda (rad/s): 2.175 on joints 1–4, 2.61 on
/// joints 5–7. Source: Franka Control Interface documentation, "Robot and interface
/// specifications" (frankaemika.github.io/docs/control_parameters.html), q̇_max.
pub const VELOCITY_LIMITS: [f32; N_JOINTS] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];

/// Joint acceleration limits of the Franka Emika Panda (rad/s²), same source (q̈_max): the
/// braking deceleration is capped at these.
pub const ACCELERATION_LIMITS: [f64; N_JOINTS] = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];

/// Time constant of the braking damping (s): a_i = −q̇_i / T until the acceleration cap.
/// 20 ms is 10 physics steps, so the explicit, inertia-weighted damping is far from its
/// stability bound (dt / T = 0.1).
pub const BRAKE_TIME_CONSTANT: f64 = 0.02;

/// Speed (rad/s) below which a braking joint's holding brake engages.
pub const BRAKE_ENGAGE_SPEED: f64 = 0.02;

/// Natural frequency (Hz) of the critically damped hold of an engaged joint.
pub const BRAKE_HOLD_HZ: f64 = 10.0;

/// Fraction of the velocity limits the realistic preset's controller keeps the joints under
/// ([`limit_joint_speeds`]).
pub const CONTROLLER_SPEED_FRACTION: f64 = 0.9;

/// Time constant (s) in which the controller's speed shaping brings a joint back under its
/// controller speed (5 physics steps).
pub const CONTROLLER_SPEED_TIME_CONSTANT: f64 = 0.01;

/// The realistic preset's controller side: a torque controller on a Panda must keep the joints
/// under their velocity limits itself, or the robot stops. Given the OSC's torque `tau` (gravity
/// compensation included) in state `s`, this predicts the joint accelerations it causes,
/// q̈ = M⁻¹(τ − g), caps each one so that the joint's speed stays within
/// [`CONTROLLER_SPEED_FRACTION`] of its limit (q̈_i ∈ [(−v_i − q̇_i)/T, (v_i − q̇_i)/T], with
/// T = [`CONTROLLER_SPEED_TIME_CONSTANT`]), and maps the capped accelerations back to torques,
/// τ = M q̈ + g. `tau` is left untouched (bit for bit) when no cap binds; returns whether one did.
/// Coriolis terms and contacts are not predicted: the 10 % margin to the limit absorbs them. A
/// fault that overrides a joint's torque bypasses this, which is how a fault still trips the
/// protective stop.
pub fn limit_joint_speeds(tau: &mut [f64; N_JOINTS], s: &ArmState) -> bool {
    let Some(chol) = rapier3d::na::Cholesky::new(s.m) else {
        return false;
    };
    let rhs = rapier3d::na::SVector::<f64, N_JOINTS>::from_fn(|i, _| tau[i] - s.gravity[i]);
    let mut qdd = chol.solve(&rhs);
    let mut capped = false;
    for i in 0..N_JOINTS {
        let v = CONTROLLER_SPEED_FRACTION * VELOCITY_LIMITS[i] as f64;
        let lo = (-v - s.qd[i]) / CONTROLLER_SPEED_TIME_CONSTANT;
        let hi = (v - s.qd[i]) / CONTROLLER_SPEED_TIME_CONSTANT;
        if qdd[i] < lo || qdd[i] > hi {
            qdd[i] = qdd[i].clamp(lo, hi);
            capped = true;
        }
    }
    if capped {
        let t = s.m * qdd;
        for i in 0..N_JOINTS {
            tau[i] = t[i] + s.gravity[i];
        }
    }
    capped
}

/// The environment preset.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum EnvPreset {
    /// The paper's (robosuite-like) world: no joint velocity limit, no floor.
    #[default]
    Paper,
    /// The Panda's published joint velocity limits, enforced by a protective stop (the
    /// controller's `joint_velocity_violation` reflex), and a floor under the table.
    Realistic,
}

impl EnvPreset {
    /// Name in configs and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            EnvPreset::Paper => "paper",
            EnvPreset::Realistic => "realistic",
        }
    }

    /// Whether this is the paper's preset (the default; left out of serialized configs, so
    /// a paper-preset config is byte for byte what it was before presets existed).
    pub fn is_paper(&self) -> bool {
        *self == EnvPreset::Paper
    }
}

impl std::fmt::Display for EnvPreset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for EnvPreset {
    type Err = crate::error::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "paper" => Ok(EnvPreset::Paper),
            "realistic" => Ok(EnvPreset::Realistic),
            other => Err(crate::error::UnknownName {
                what: "environment preset",
                name: other.into(),
                expected: "paper or realistic".into(),
            }),
        }
    }
}

/// Why the robot stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// A joint's measured velocity exceeded its limit (libfranka's error flag of that name).
    JointVelocityViolation,
}

/// A protective stop: when and why the robot stopped.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProtectiveStop {
    /// Control step during which it triggered (0-based, as `FaultSpec::start_step`: the
    /// `StepInfo::t` of that step is `step + 1`).
    pub step: usize,
    /// Physics step within that control step (0-based).
    pub substep: usize,
    /// The joint that violated its limit (0-based, as `FaultSpec::joints`; the one furthest
    /// over its limit, relative to the limit, if several did on the same physics step).
    pub joint: usize,
    /// Its velocity (rad/s, signed) at the violation.
    pub velocity: f32,
    /// Its limit (rad/s).
    pub limit: f32,
    /// Why.
    pub reason: StopReason,
}

/// Something that happened in an episode, as recorded in the episode files.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "snake_case")]
pub enum EpisodeEvent {
    /// The robot stopped itself (realistic preset).
    ProtectiveStop(ProtectiveStop),
}

/// The protective-stop state of one episode.
#[derive(Clone, Debug, Default)]
pub struct Reflex {
    stop: Option<ProtectiveStop>,
    /// Per joint: the angle its holding brake holds, once engaged.
    hold: [Option<f64>; N_JOINTS],
}

impl Reflex {
    /// A robot under the user's control.
    pub fn new() -> Reflex {
        Reflex::default()
    }

    /// The stop, once triggered.
    pub fn stop(&self) -> Option<&ProtectiveStop> {
        self.stop.as_ref()
    }

    /// Whether the robot is stopped (for the rest of the episode).
    pub fn stopped(&self) -> bool {
        self.stop.is_some()
    }

    /// Checks the measured joint velocities after physics step `substep` of control step
    /// `step`; triggers the stop (and returns it) on the first violation.
    pub fn check(
        &mut self,
        step: usize,
        substep: usize,
        qd: &[f64; N_JOINTS],
    ) -> Option<ProtectiveStop> {
        if self.stop.is_some() {
            return None;
        }
        let mut worst: Option<(usize, f64)> = None;
        for (i, v) in qd.iter().enumerate() {
            // A non-finite velocity is a violation too (and the worst one).
            let ratio = match v.abs() / VELOCITY_LIMITS[i] as f64 {
                r if r.is_nan() => f64::INFINITY,
                r => r,
            };
            if ratio > 1.0 && worst.is_none_or(|(_, r)| ratio > r) {
                worst = Some((i, ratio));
            }
        }
        let (joint, _) = worst?;
        let stop = ProtectiveStop {
            step,
            substep,
            joint,
            velocity: qd[joint] as f32,
            limit: VELOCITY_LIMITS[joint],
            reason: StopReason::JointVelocityViolation,
        };
        self.stop = Some(stop);
        Some(stop)
    }

    /// The stopped robot's joint torques for the state `s` (see the module docs): braking to
    /// rest, then holding, gravity compensated, within the acceleration and torque limits.
    pub fn brake_torques(&mut self, s: &ArmState) -> [f32; N_JOINTS] {
        let w = 2.0 * std::f64::consts::PI * BRAKE_HOLD_HZ;
        let mut a = rapier3d::na::SVector::<f64, N_JOINTS>::zeros();
        for i in 0..N_JOINTS {
            if self.hold[i].is_none() && s.qd[i].abs() < BRAKE_ENGAGE_SPEED {
                self.hold[i] = Some(s.q[i]);
            }
            let want = match self.hold[i] {
                None => -s.qd[i] / BRAKE_TIME_CONSTANT,
                Some(q0) => -w * w * (s.q[i] - q0) - 2.0 * w * s.qd[i],
            };
            a[i] = if want.is_finite() {
                want.clamp(-ACCELERATION_LIMITS[i], ACCELERATION_LIMITS[i])
            } else {
                0.0
            };
        }
        let tau = s.m * a;
        std::array::from_fn(|i| {
            let v = (tau[i] + s.gravity[i]) as f32;
            if v.is_finite() {
                v.clamp(-TORQUE_LIMITS[i], TORQUE_LIMITS[i])
            } else {
                0.0
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_violation_stops_once() {
        let mut r = Reflex::new();
        let mut qd = [0.0; N_JOINTS];
        qd[4] = 2.6;
        qd[1] = -2.17;
        assert_eq!(r.check(3, 0, &qd), None);
        qd[1] = -2.3; // 5.7 % over
        qd[4] = 2.7; // 3.4 % over
        let s = r.check(3, 7, &qd).unwrap();
        assert_eq!((s.step, s.substep, s.joint), (3, 7, 1));
        assert_eq!(s.velocity, -2.3);
        assert_eq!(s.limit, 2.175);
        assert!(r.stopped());
        qd[6] = 9.0;
        assert_eq!(r.check(4, 0, &qd), None, "a stop triggers once");
        assert_eq!(r.stop().unwrap().joint, 1);
        let mut r = Reflex::new();
        qd = [0.0; N_JOINTS];
        qd[3] = f64::NAN;
        assert_eq!(r.check(0, 0, &qd).unwrap().joint, 3);
    }

    #[test]
    fn names_and_events_serialize() {
        for p in [EnvPreset::Paper, EnvPreset::Realistic] {
            assert_eq!(p.name().parse::<EnvPreset>(), Ok(p));
            assert_eq!(
                serde_json::to_string(&p).unwrap(),
                format!("\"{}\"", p.name())
            );
        }
        let e = EpisodeEvent::ProtectiveStop(ProtectiveStop {
            step: 4,
            substep: 2,
            joint: 5,
            velocity: -2.75,
            limit: 2.61,
            reason: StopReason::JointVelocityViolation,
        });
        let json = serde_json::to_string(&e).unwrap();
        assert_eq!(
            json,
            r#"{"event":"protective_stop","step":4,"substep":2,"joint":5,"velocity":-2.75,"limit":2.61,"reason":"joint_velocity_violation"}"#
        );
        assert_eq!(serde_json::from_str::<EpisodeEvent>(&json).unwrap(), e);
    }
}
