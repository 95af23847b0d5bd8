//! Gym-like environment: `reset(seed)` / `step(action)` over a Rapier world holding the Panda
//! and one task scene, driven through the OSC at 20 Hz with physics at 500 Hz.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::na;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::fault::{FaultError, FaultSpec, FaultState};
use crate::osc::Osc;
use crate::reflex::{limit_joint_speeds, EnvPreset, ProtectiveStop, Reflex};
use crate::robot::{ArmState, Robot, N_JOINTS, TORQUE_LIMITS};
use crate::scene::TABLE_TOP_Z;
use crate::sensor::{discretize, exo_observation, Sensor, EXO_DIM};
pub use crate::tasks::door::DOOR_SUCCESS_ANGLE;
pub use crate::tasks::lift::LIFT_SUCCESS_HEIGHT;
use crate::tasks::{door, lift, Objects, Task};

mod config;
mod world;

pub use config::EnvConfig;
use world::build_world;

/// Length of an action: 6-D pose delta + gripper (+1 closes).
pub const ACTION_DIM: usize = 7;
/// Length of the robot's part of the controller observation (see [`Env::observation`]).
pub const ROBOT_OBS_DIM: usize = 32;

/// Extra information of one control step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Control step index just completed (1 = first step after reset).
    pub t: usize,
    /// Task success by the paper's bar at the end of this step.
    pub success: bool,
    /// Door hinge angle (rad) or cube height above rest (m).
    pub progress: f32,
    /// Exogenous observation after this step (see [`crate::sensor`] for the layout); NaN on the
    /// channels of an IMU node dropped by a sensor fault.
    pub exo: [f32; EXO_DIM],
    /// Direction class per joint of the mean commanded torque over the step (0 ccw, 1 none, 2 cw).
    pub discrete_action: [u8; N_JOINTS],
    /// Mean commanded torque (after clipping, before faults) over the step (Nm). Once a
    /// protective stop has triggered, the command is the reflex's brake torque (applied as is:
    /// `tau_applied` equals it).
    pub tau_cmd: [f32; N_JOINTS],
    /// Mean torque actually applied (after fault injection) over the step (Nm).
    pub tau_applied: [f32; N_JOINTS],
    /// Whether a fault was injected during this step (`t >= start_step`, whatever the kind).
    pub fault_active: bool,
    /// Peak |q̇| per joint over the step's physics steps (rad/s).
    #[serde(default)]
    pub peak_joint_speed: [f32; N_JOINTS],
    /// The protective stop, if it triggered during this step (realistic preset only). The
    /// robot stays stopped after it: see [`Env::protective_stop`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub protective_stop: Option<ProtectiveStop>,
}

/// Result of [`Env::step`].
#[derive(Clone, Debug)]
pub struct Step {
    /// Controller observation (see [`Env::obs_dim`] for the layout).
    pub obs: Vec<f32>,
    /// robosuite-style shaped reward, normalised to at most 1.
    pub reward: f32,
    /// Horizon reached.
    pub done: bool,
    /// Extra information.
    pub info: StepInfo,
}

/// Privileged scene state for scripted controllers and diagnostics (not an observation).
#[derive(Clone, Debug)]
pub struct Privileged {
    /// Task.
    pub task: Task,
    /// TCP position.
    pub eef_pos: na::Vector3<f64>,
    /// Hand orientation (columns = hand axes; z points out of the palm).
    pub eef_rot: na::Matrix3<f64>,
    /// Target position (handle grasp point or cube centre).
    pub target: na::Vector3<f64>,
    /// Cube yaw (Lift) or 0.
    pub cube_yaw: f64,
    /// Door hinge angle (Door) or 0.
    pub hinge: f64,
    /// Door hinge axis x, y (Door) or 0.
    pub hinge_xy: [f64; 2],
    /// Door handle angle (Door) or 0.
    pub handle: f64,
    /// Whether the door latch is on.
    pub latch: bool,
    /// Gripper opening (sum of the finger positions, m).
    pub gripper_width: f64,
    /// Control steps done.
    pub t: usize,
}

/// A Rapier world: the physics pipeline and sets, the robot and the task's objects.
struct World {
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibodies: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    robot: Robot,
    objects: Objects,
}

/// The environment. `Send`, so episodes can run on worker threads (one `Env` per thread).
pub struct Env {
    cfg: EnvConfig,
    world: World,
    osc: Osc,
    sensor: Sensor,
    fault: Option<FaultState>,
    rng_fault: ChaCha8Rng,
    rng_noise: ChaCha8Rng,
    t: usize,
    seed: u64,
    state: ArmState,
    exo: [f32; EXO_DIM],
    reflex: Reflex,
}

fn rng_streams(seed: u64) -> [ChaCha8Rng; 3] {
    [0u64, 1, 2].map(|s| {
        let mut r = ChaCha8Rng::seed_from_u64(seed);
        r.set_stream(s);
        r
    })
}

impl Env {
    /// Creates the environment and resets it with seed 0.
    pub fn new(cfg: EnvConfig) -> Result<Env, ConfigError> {
        cfg.validate()?;
        let [mut rng_place, rng_fault, mut rng_noise] = rng_streams(0);
        let world = build_world(&cfg, &mut rng_place);
        let state = world.robot.arm_state(&world.bodies, &world.multibodies);
        let osc = Osc::new(cfg.osc, &state);
        let sensor = Sensor::new(cfg.sensor, &mut rng_noise);
        let mut env = Env {
            cfg,
            world,
            osc,
            sensor,
            fault: None,
            rng_fault,
            rng_noise,
            t: 0,
            seed: 0,
            state,
            exo: [0.0; EXO_DIM],
            reflex: Reflex::new(),
        };
        env.exo = env.measure_exo();
        Ok(env)
    }

    /// Configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// Seed of the current episode.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Control steps done in this episode.
    pub fn t(&self) -> usize {
        self.t
    }

    /// Length of the controller observation: 32 robot values + 10 (Lift) or 15 (Door).
    pub fn obs_dim(&self) -> usize {
        ROBOT_OBS_DIM + self.cfg.task.object_obs_dim()
    }

    /// Starts a fault-free episode.
    pub fn reset(&mut self, seed: u64) -> Vec<f32> {
        self.reset_inner(seed, None)
    }

    /// Starts an episode with an optional fault (validated first).
    pub fn reset_with_fault(
        &mut self,
        seed: u64,
        fault: Option<FaultSpec>,
    ) -> Result<Vec<f32>, FaultError> {
        let f = fault.map(FaultState::new).transpose()?;
        Ok(self.reset_inner(seed, f))
    }

    fn reset_inner(&mut self, seed: u64, fault: Option<FaultState>) -> Vec<f32> {
        let [mut rng_place, rng_fault, mut rng_noise] = rng_streams(seed);
        self.world = build_world(&self.cfg, &mut rng_place);
        self.state = self
            .world
            .robot
            .arm_state(&self.world.bodies, &self.world.multibodies);
        self.osc = Osc::new(self.cfg.osc, &self.state);
        self.sensor = Sensor::new(self.cfg.sensor, &mut rng_noise);
        self.rng_fault = rng_fault;
        self.rng_noise = rng_noise;
        self.fault = fault;
        self.reflex = Reflex::new();
        self.t = 0;
        self.seed = seed;
        self.exo = self.measure_exo();
        self.observation()
    }

    /// The active fault spec, if any.
    pub fn fault(&self) -> Option<&FaultSpec> {
        self.fault.as_ref().map(|f| f.spec())
    }

    /// Stuck torque per joint (Nm) of an injected stuck-at-constant fault; zeros for the other
    /// kinds, before injection or without a fault.
    pub fn fault_values(&self) -> [f32; N_JOINTS] {
        self.fault.as_ref().map_or([0.0; N_JOINTS], |f| f.values())
    }

    /// The protective stop of this episode, once triggered (realistic preset): the robot has
    /// been braking or holding since, whatever the actions and the fault.
    pub fn protective_stop(&self) -> Option<&ProtectiveStop> {
        self.reflex.stop()
    }

    /// Exogenous observation of the current state (after reset: the initial one).
    pub fn exo(&self) -> [f32; EXO_DIM] {
        self.exo
    }

    /// Runs one control step (25 physics steps by default).
    pub fn step(&mut self, action: &[f32; ACTION_DIM]) -> Step {
        let a = action.map(|v| {
            if v.is_finite() {
                v.clamp(-1.0, 1.0)
            } else {
                0.0
            }
        });
        let delta = [a[0], a[1], a[2], a[3], a[4], a[5]];
        self.osc.set_goal(&delta, &self.state);
        if let Some(f) = self.fault.as_mut() {
            f.begin_control_step(self.t, &mut self.rng_fault);
        }
        let fault_active = self.fault.as_ref().is_some_and(|f| f.active());
        {
            let w = &mut self.world;
            w.robot.set_grip(&mut w.impulse_joints, a[6]);
        }
        let mut cmd_sum = [0.0f64; N_JOINTS];
        let mut app_sum = [0.0f64; N_JOINTS];
        let mut peak = [0.0f32; N_JOINTS];
        let mut stop_now = None;
        let limits = self.cfg.preset == EnvPreset::Realistic;
        for sub in 0..self.cfg.substeps {
            let mut tau = [0.0f32; N_JOINTS];
            if self.reflex.stopped() {
                // Protective stop: the reflex commands the drives; neither the OSC's torque
                // nor an actuator fault's rewrite of it reaches them.
                tau = self.reflex.brake_torques(&self.state);
                for i in 0..N_JOINTS {
                    cmd_sum[i] += tau[i] as f64;
                }
            } else {
                let mut tau64 = self.osc.torques(&self.state);
                if limits {
                    limit_joint_speeds(&mut tau64, &self.state);
                }
                for i in 0..N_JOINTS {
                    let v = if tau64[i].is_finite() {
                        tau64[i] as f32
                    } else {
                        0.0
                    };
                    tau[i] = v.clamp(-TORQUE_LIMITS[i], TORQUE_LIMITS[i]);
                    cmd_sum[i] += tau[i] as f64;
                }
                if let Some(f) = self.fault.as_mut() {
                    f.apply(&mut tau, &self.state.qd);
                }
            }
            for i in 0..N_JOINTS {
                app_sum[i] += tau[i] as f64;
            }
            let w = &mut self.world;
            w.robot.apply_torques(&mut w.bodies, &tau, &self.state);
            w.step_physics();
            if let Objects::Door(d) = &mut w.objects {
                d.update_latch(&mut w.multibodies);
            }
            self.state = w.robot.arm_state(&w.bodies, &w.multibodies);
            for (p, v) in peak.iter_mut().zip(&self.state.qd) {
                *p = p.max(v.abs() as f32);
            }
            if limits {
                if let Some(s) = self.reflex.check(self.t, sub, &self.state.qd) {
                    stop_now = Some(s);
                }
            }
        }
        self.t += 1;
        let n = self.cfg.substeps as f64;
        let tau_cmd = cmd_sum.map(|v| (v / n) as f32);
        let tau_applied = app_sum.map(|v| (v / n) as f32);
        self.exo = self.measure_exo();
        let (success, progress) = self.success();
        let info = StepInfo {
            t: self.t,
            success,
            progress,
            exo: self.exo,
            discrete_action: discretize(&tau_cmd, &self.cfg.dead_band),
            tau_cmd,
            tau_applied,
            fault_active,
            peak_joint_speed: peak,
            protective_stop: stop_now,
        };
        Step {
            obs: self.observation(),
            reward: self.reward(),
            done: self.t >= self.cfg.horizon,
            info,
        }
    }

    fn eef_pos(&self) -> Vector {
        let p = self.state.eef_pos;
        Vector::new(p.x as f32, p.y as f32, p.z as f32)
    }

    fn target_pos(&self) -> Vector {
        self.world.objects.target(&self.world.bodies)
    }

    fn measure_exo(&mut self) -> [f32; EXO_DIM] {
        let mut jp = [[0.0f32; 3]; N_JOINTS];
        let mut qd = [0.0f32; N_JOINTS];
        for i in 0..N_JOINTS {
            jp[i] = self.state.joint_pos[i].to_array();
            qd[i] = self.state.qd[i] as f32;
        }
        let rel = (self.target_pos() - self.eef_pos()).to_array();
        let exact = exo_observation(&jp, &qd, rel);
        // Sensor faults sit inside the sensor: a drift adds to the noisy reading before it is
        // quantized, a freeze or dropout replaces the final output. Without a sensor fault this
        // is `Sensor::measure`, operation for operation.
        let mut reading = self.sensor.add_noise(exact, &mut self.rng_noise);
        if let Some(f) = self.fault.as_mut() {
            f.distort_reading(&mut reading);
        }
        let mut out = self.sensor.quantize(reading);
        if let Some(f) = self.fault.as_mut() {
            f.finish_reading(&mut out);
        }
        out
    }

    /// (success, progress) by the paper's bars.
    fn success(&self) -> (bool, f32) {
        let w = &self.world;
        w.objects.success(&w.bodies, &w.multibodies)
    }

    /// The task's shaped reward (robosuite's), normalised so success gives 1.
    fn reward(&self) -> f32 {
        let d = (self.target_pos() - self.eef_pos()).length();
        let reach = 1.0 - (10.0 * d).tanh();
        let (success, progress) = self.success();
        let w = &self.world;
        match &w.objects {
            Objects::Lift(c) => lift::reward(reach, success, progress, || {
                lift::grasping(c, &w.bodies, &w.colliders, &w.narrow_phase, w.robot.fingers)
            }),
            Objects::Door(d) => door::reward(d, &w.multibodies, reach, success, progress),
        }
    }

    /// Controller observation (robosuite-like). Robot part ([`ROBOT_OBS_DIM`]): cos q (7),
    /// sin q (7), q̇ (7), TCP position (3), hand quaternion x,y,z,w (4), finger positions (2),
    /// finger velocities (2). Then the task's part: [`lift::OBJECT_OBS_DIM`] (+10) or
    /// [`door::OBJECT_OBS_DIM`] (+15), listed there.
    pub fn observation(&self) -> Vec<f32> {
        let s = &self.state;
        let mut o = Vec::with_capacity(self.obs_dim());
        o.extend(s.q.iter().map(|v| v.cos() as f32));
        o.extend(s.q.iter().map(|v| v.sin() as f32));
        o.extend(s.qd.iter().map(|v| *v as f32));
        let eef = self.eef_pos();
        o.extend(eef.to_array());
        let w = &self.world;
        let l7 = w.bodies[w.robot.links[N_JOINTS - 1]].position().rotation * w.robot.hand_in_link7;
        o.extend([l7.x, l7.y, l7.z, l7.w]);
        o.extend(s.fingers.iter().map(|v| *v as f32));
        match &w.objects {
            Objects::Lift(c) => lift::observe(c, &w.bodies, eef, &mut o),
            Objects::Door(d) => door::observe(d, &w.bodies, &w.multibodies, eef, &mut o),
        }
        debug_assert_eq!(o.len(), self.obs_dim());
        o
    }

    /// Privileged state for scripted controllers.
    pub fn privileged(&self) -> Privileged {
        let w = &self.world;
        let t = self.target_pos();
        let (cube_yaw, hinge, hinge_xy, handle, latch) = match &w.objects {
            Objects::Lift(c) => (c.yaw(&w.bodies), 0.0, [0.0, 0.0], 0.0, false),
            Objects::Door(d) => (
                0.0,
                d.hinge_angle(&w.multibodies) as f64,
                d.placement.hinge_xy.map(|v| v as f64),
                d.handle_angle(&w.multibodies) as f64,
                d.latch,
            ),
        };
        Privileged {
            task: self.cfg.task,
            eef_pos: self.state.eef_pos,
            eef_rot: self.state.eef_rot,
            target: na::Vector3::new(t.x as f64, t.y as f64, t.z as f64),
            cube_yaw,
            hinge,
            hinge_xy,
            handle,
            latch,
            gripper_width: self.state.fingers[0] + self.state.fingers[1],
            t: self.t,
        }
    }

    /// Names of the body pairs currently in contact (diagnostics).
    pub fn contacts(&self) -> Vec<(String, String)> {
        let w = &self.world;
        let name = |h: RigidBodyHandle| -> String {
            if let Some(i) = w.robot.links.iter().position(|l| *l == h) {
                return format!("link{}", i + 1);
            }
            if let Some(i) = w.robot.fingers.iter().position(|l| *l == h) {
                let p = w.bodies[h].translation();
                return format!(
                    "{}@({:.3},{:.3},{:.3})",
                    ["finger_left", "finger_right"][i],
                    p.x,
                    p.y,
                    p.z
                );
            }
            match &w.objects {
                Objects::Lift(c) if c.body == h => "cube".into(),
                Objects::Door(d) if d.panel == h => "door".into(),
                Objects::Door(d) if d.handle == h => "handle".into(),
                _ => "static".into(),
            }
        };
        let mut out = Vec::new();
        for pair in w.narrow_phase.contact_pairs() {
            if !pair.has_any_active_contact() {
                continue;
            }
            let b1 = w.colliders.get(pair.collider1).and_then(|c| c.parent());
            let b2 = w.colliders.get(pair.collider2).and_then(|c| c.parent());
            if let (Some(b1), Some(b2)) = (b1, b2) {
                out.push((name(b1), name(b2)));
            }
        }
        out
    }

    /// Current joint angles (rad), for plots.
    pub fn joint_positions(&self) -> [f32; N_JOINTS] {
        self.state.q.map(|v| v as f32)
    }

    /// Table-top height (m).
    pub fn table_top(&self) -> f32 {
        TABLE_TOP_Z
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// See `paper_kinds_reproduce_the_previous_episodes`.
    const PINNED_LIFT_CONSTANT: u64 = 10_040_784_847_577_325_843;
    /// See `paper_kinds_reproduce_the_previous_episodes`.
    const PINNED_DOOR_ZERO: u64 = 12_582_284_355_183_490_300;

    fn assert_send<T: Send>() {}

    #[test]
    fn env_is_send() {
        assert_send::<Env>();
    }

    #[test]
    fn zero_action_holds_pose() {
        // gravity compensation + OSC hold: the TCP must barely move in 1 s with a zero action.
        let mut env = Env::new(EnvConfig::new(Task::Lift)).unwrap();
        env.reset(1);
        let p0 = env.privileged().eef_pos;
        for _ in 0..20 {
            env.step(&[0.0; 7]);
        }
        let p1 = env.privileged().eef_pos;
        assert!((p1 - p0).norm() < 0.01, "drift {:?}", p1 - p0);
    }

    fn scripted_trace(task: Task, seed: u64, fault: Option<FaultSpec>, noise: bool) -> Vec<u32> {
        let mut cfg = EnvConfig::new(task);
        cfg.horizon = 40;
        if noise {
            cfg.sensor.noise = Some(crate::sensor::NoiseConfig::default());
        }
        let mut env = Env::new(cfg).unwrap();
        env.reset_with_fault(seed, fault).unwrap();
        let mut ctl = crate::scripted::Scripted::new(task);
        let mut bits: Vec<u32> = env.exo().iter().map(|v| v.to_bits()).collect();
        loop {
            let a = ctl.act(&env.privileged());
            let s = env.step(&a);
            bits.extend(s.info.exo.iter().map(|v| v.to_bits()));
            bits.extend(s.obs.iter().map(|v| v.to_bits()));
            bits.extend(s.info.discrete_action.iter().map(|v| *v as u32));
            bits.extend(s.info.tau_applied.iter().map(|v| v.to_bits()));
            bits.push(s.reward.to_bits());
            if s.done {
                break;
            }
        }
        bits
    }

    #[test]
    fn same_seed_gives_bit_identical_episode() {
        let fault = Some(FaultSpec::new(
            crate::fault::FaultKind::StuckAtConstant,
            vec![1, 5],
            3,
        ));
        for task in Task::ALL {
            let a = scripted_trace(task, 11, fault.clone(), true);
            let b = scripted_trace(task, 11, fault.clone(), true);
            assert_eq!(a, b, "{task:?}: same seed must give identical bits");
            let c = scripted_trace(task, 12, fault.clone(), true);
            assert_ne!(a, c, "{task:?}: another seed must differ");
        }
    }

    #[test]
    fn every_kind_gives_bit_identical_episodes_per_seed() {
        use crate::fault::FaultKind;
        for task in Task::ALL {
            let normal = scripted_trace(task, 11, None, true);
            for kind in FaultKind::ALL {
                let j = kind.joint_choices().start + 1;
                let fault = Some(FaultSpec::new(kind, vec![j], 3));
                let a = scripted_trace(task, 11, fault.clone(), true);
                let b = scripted_trace(task, 11, fault.clone(), true);
                assert_eq!(a, b, "{task:?} {kind}: same seed must give identical bits");
                assert_ne!(a, normal, "{task:?} {kind}: the fault must show");
                let c = scripted_trace(task, 12, fault, true);
                assert_ne!(a, c, "{task:?} {kind}: another seed must differ");
            }
        }
    }

    /// The paper's two kinds give the episodes they gave before the fault library: FNV-1a of
    /// the `exo` and `tau_applied` tensors of `sim-host run` files written by the previous
    /// binary (`--horizon 30 --noise`, the faults below).
    #[test]
    fn paper_kinds_reproduce_the_previous_episodes() {
        use crate::fault::FaultKind;
        let cases = [
            (
                Task::Lift,
                11,
                FaultSpec::new(FaultKind::StuckAtConstant, vec![1, 5], 2),
                PINNED_LIFT_CONSTANT,
            ),
            (
                Task::Door,
                3,
                FaultSpec::new(FaultKind::StuckAtZero, vec![1], 3),
                PINNED_DOOR_ZERO,
            ),
        ];
        for (task, seed, fault, want) in cases {
            let mut cfg = EnvConfig::new(task);
            cfg.horizon = 30;
            cfg.sensor.noise = Some(crate::sensor::NoiseConfig::default());
            let mut env = Env::new(cfg).unwrap();
            let mut ctl = crate::scripted::Scripted::new(task);
            let rec = crate::dataset::record_episode(&mut env, seed, Some(fault), |e| {
                ctl.act(&e.privileged())
            })
            .unwrap();
            let bytes: Vec<u8> = rec
                .exo
                .iter()
                .flatten()
                .chain(rec.tau_applied.iter().flatten())
                .flat_map(|v| v.to_le_bytes())
                .collect();
            assert_eq!(
                crate::dataset::fnv1a64(&bytes),
                want,
                "{task:?} seed {seed}"
            );
        }
    }

    #[test]
    fn each_kind_changes_the_applied_torque_as_documented() {
        use crate::fault::{FaultKind, FaultParams};
        let run = |spec: FaultSpec| {
            let mut cfg = EnvConfig::new(Task::Lift);
            cfg.horizon = 12;
            let mut env = Env::new(cfg).unwrap();
            env.reset_with_fault(2, Some(spec)).unwrap();
            let mut ctl = crate::scripted::Scripted::new(Task::Lift);
            (0..12)
                .map(|_| env.step(&ctl.act(&env.privileged())).info)
                .collect::<Vec<_>>()
        };
        let j = 1;
        let gain = run(FaultSpec {
            params: FaultParams::Gain(0.25),
            ..FaultSpec::new(FaultKind::PartialTorqueLoss, vec![j], 2)
        });
        let offset = run(FaultSpec::new(FaultKind::TorqueOffset, vec![j], 2));
        let intermittent = run(FaultSpec {
            params: FaultParams::PeriodSteps(3),
            ..FaultSpec::new(FaultKind::IntermittentStuck, vec![j], 2)
        });
        for t in 0..12 {
            for (infos, name) in [(&gain, "gain"), (&offset, "offset"), (&intermittent, "int")] {
                let i = &infos[t];
                assert_eq!(i.fault_active, t >= 2, "{name} step {t}");
                assert_eq!(i.tau_applied[0], i.tau_cmd[0], "{name}: joint 1 is healthy");
            }
            let (g, o, k) = (&gain[t], &offset[t], &intermittent[t]);
            if t < 2 {
                assert_eq!(g.tau_applied, g.tau_cmd);
                assert_eq!(o.tau_applied, o.tau_cmd);
                assert_eq!(k.tau_applied, k.tau_cmd);
                continue;
            }
            assert!(
                (g.tau_applied[j] - 0.25 * g.tau_cmd[j]).abs() < 1e-4,
                "step {t}"
            );
            assert!(
                (o.tau_applied[j] - (o.tau_cmd[j] + 5.0)).abs() < 1e-4,
                "step {t}"
            );
            // stuck on steps 2–4 and 8–10, released on 5–7 and 11
            if ((t - 2) / 3).is_multiple_of(2) {
                assert_eq!(k.tau_applied[j], 0.0, "step {t}");
            } else {
                assert_eq!(k.tau_applied[j], k.tau_cmd[j], "step {t}");
            }
        }
        // sensor faults: physics and torques untouched
        let normal = run(FaultSpec::new(FaultKind::SensorDrift, vec![4], 1000));
        let drift = run(FaultSpec::new(FaultKind::SensorDrift, vec![4], 2));
        for (a, b) in normal.iter().zip(&drift) {
            assert_eq!(a.tau_applied, b.tau_applied);
            assert_eq!(a.progress.to_bits(), b.progress.to_bits());
        }
        assert_ne!(normal[5].exo, drift[5].exo);
    }

    #[test]
    fn fault_overrides_applied_torque_only() {
        let mut env = Env::new(EnvConfig::new(Task::Lift)).unwrap();
        env.reset_with_fault(
            2,
            Some(FaultSpec::new(
                crate::fault::FaultKind::StuckAtConstant,
                vec![3],
                2,
            )),
        )
        .unwrap();
        let mut ctl = crate::scripted::Scripted::new(Task::Lift);
        for t in 0..6 {
            let s = env.step(&ctl.act(&env.privileged()));
            let v = env.fault_values()[3];
            if t < 2 {
                assert!(!s.info.fault_active);
                assert_eq!(s.info.tau_applied, s.info.tau_cmd);
            } else {
                assert!(s.info.fault_active);
                assert!(v.abs() <= TORQUE_LIMITS[3] && v != 0.0);
                assert_eq!(s.info.tau_applied[3], v);
                assert_eq!(s.info.tau_applied[0], s.info.tau_cmd[0]);
            }
        }
    }

    #[test]
    fn exo_target_is_target_minus_tcp() {
        let mut env = Env::new(EnvConfig::new(Task::Lift)).unwrap();
        env.reset(4);
        let p = env.privileged();
        let o = env.exo();
        for k in 0..3 {
            assert!((o[16 + k] as f64 - (p.target[k] - p.eef_pos[k])).abs() < 1e-5);
        }
        // all sensor positions stay within ±2 m of the origin
        assert!(o[..12].iter().all(|v| v.abs() < 2.0));
    }

    #[test]
    fn bad_fault_is_refused() {
        let mut env = Env::new(EnvConfig::new(Task::Door)).unwrap();
        let r = env.reset_with_fault(
            0,
            Some(FaultSpec::new(
                crate::fault::FaultKind::StuckAtZero,
                vec![9],
                1,
            )),
        );
        assert!(r.is_err());
    }

    #[test]
    fn obs_dims() {
        for task in [Task::Lift, Task::Door] {
            let mut env = Env::new(EnvConfig::new(task)).unwrap();
            let o = env.reset(3);
            assert_eq!(o.len(), env.obs_dim());
            let s = env.step(&[0.1, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
            assert_eq!(s.obs.len(), env.obs_dim());
            assert!(s.obs.iter().all(|v| v.is_finite()));
        }
    }
}
