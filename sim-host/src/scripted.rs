//! Scripted waypoint controllers (through the OSC action interface) that solve Door and Lift.
//! They read the privileged scene state ([`Privileged`]) and emit ordinary 7-D actions. The
//! phases and the helpers are here; each task's waypoints are in its file under
//! [`crate::tasks`]. The episode loop is here too ([`run_episode_with`]), for any controller.

use rapier3d::na;

use crate::env::{Env, Privileged};
use crate::osc::orientation_error;
use crate::tasks::Task;

/// Phases of the waypoint state machine (Lift never turns).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Phase {
    Above,
    Descend,
    Grasp,
    Turn,
    Move,
}

/// Waypoint state machine: above the target → down to it → close → lift / pull the door open.
#[derive(Clone, Debug)]
pub struct Scripted {
    task: Task,
    pub(crate) phase: Phase,
    /// Actions taken in the current phase, this one included.
    pub(crate) phase_steps: usize,
    /// Lift: the TCP position when the grasp closed.
    pub(crate) lift_origin: Option<na::Vector3<f64>>,
    /// Lift: the hand's yaw, fixed once the hand is down at the cube.
    pub(crate) yaw_lock: Option<f64>,
}

/// Hand orientation with the palm down and the fingers closing along world y.
pub(crate) fn palm_down() -> na::Matrix3<f64> {
    na::Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0)
}

/// Rotation about the world z axis by `a` (rad).
pub(crate) fn rot_z(a: f64) -> na::Matrix3<f64> {
    *na::Rotation3::from_axis_angle(&na::Vector3::z_axis(), a).matrix()
}

/// Position and orientation action towards a waypoint (gain 1 on the step-size scale).
pub(crate) fn toward(
    p: &Privileged,
    wp: na::Vector3<f64>,
    rot: &na::Matrix3<f64>,
    grip: f32,
    max_speed: f64,
) -> [f32; 7] {
    let e = wp - p.eef_pos;
    let e = if e.norm() > max_speed {
        e * (max_speed / e.norm())
    } else {
        e
    };
    let r = orientation_error(rot, &p.eef_rot);
    let mut a = [0.0f32; 7];
    for i in 0..3 {
        a[i] = (1.5 * e[i] / 0.05).clamp(-1.0, 1.0) as f32;
        a[3 + i] = (1.5 * r[i] / 0.5).clamp(-1.0, 1.0) as f32;
    }
    a[6] = grip;
    a
}

impl Scripted {
    /// A fresh controller for `task` (call [`Scripted::reset`] between episodes, or make a new one).
    pub fn new(task: Task) -> Scripted {
        Scripted {
            task,
            phase: Phase::Above,
            phase_steps: 0,
            lift_origin: None,
            yaw_lock: None,
        }
    }

    /// Back to the first phase.
    pub fn reset(&mut self) {
        *self = Scripted::new(self.task);
    }

    /// Enters `phase`, its step count from 0.
    pub(crate) fn next(&mut self, phase: Phase) {
        self.phase = phase;
        self.phase_steps = 0;
    }

    /// Next action for the current privileged state.
    pub fn act(&mut self, p: &Privileged) -> [f32; 7] {
        self.phase_steps += 1;
        match self.task {
            Task::Lift => self.act_lift(p),
            Task::Door => self.act_door(p),
        }
    }
}

/// Outcome of one scripted episode.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeOutcome {
    /// Success at the final step.
    pub success: bool,
    /// Final progress (hinge angle or lift height).
    pub progress: f32,
    /// Sum of rewards.
    pub ret: f32,
    /// Control steps run.
    pub steps: usize,
    /// The protective stop, if the robot stopped itself (realistic preset).
    pub protective_stop: Option<crate::reflex::ProtectiveStop>,
    /// Peak joint speed over the episode's physics steps, relative to the joint's velocity
    /// limit (the Panda's, [`crate::reflex::VELOCITY_LIMITS`], whatever the preset), and the
    /// joint (0-based).
    pub peak_speed: (f32, usize),
}

/// Runs one full scripted episode on `env` (already configured), from `seed`, with `fault`.
pub fn run_episode(
    env: &mut Env,
    seed: u64,
    fault: Option<crate::fault::FaultSpec>,
    on_step: impl FnMut(&[f32; 7], &crate::env::Step),
) -> Result<EpisodeOutcome, crate::fault::FaultError> {
    let mut ctl = Scripted::new(env.config().task);
    run_episode_with(env, seed, fault, |e| ctl.act(&e.privileged()), on_step)
}

/// Runs one full episode on `env` from `seed`, with `fault`, taking each action from
/// `policy` (called with the env after the reset and after every step): the loop the scripted
/// controller and a learned policy ([`crate::policy::SacPolicy`]) share.
pub fn run_episode_with(
    env: &mut Env,
    seed: u64,
    fault: Option<crate::fault::FaultSpec>,
    mut policy: impl FnMut(&Env) -> [f32; 7],
    mut on_step: impl FnMut(&[f32; 7], &crate::env::Step),
) -> Result<EpisodeOutcome, crate::fault::FaultError> {
    env.reset_with_fault(seed, fault)?;
    let mut ret = 0.0;
    let mut steps = 0;
    let mut peak_speed = (0.0f32, 0usize);
    let info = loop {
        let a = policy(env);
        let s = env.step(&a);
        on_step(&a, &s);
        for (j, v) in s.info.peak_joint_speed.iter().enumerate() {
            let r = v / crate::reflex::VELOCITY_LIMITS[j];
            if r > peak_speed.0 {
                peak_speed = (r, j);
            }
        }
        ret += s.reward;
        steps += 1;
        if s.done {
            break Some(s.info);
        }
    };
    Ok(EpisodeOutcome {
        success: info.as_ref().is_some_and(|i| i.success),
        progress: info.as_ref().map_or(0.0, |i| i.progress),
        ret,
        steps,
        protective_stop: env.protective_stop().copied(),
        peak_speed,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::env::EnvConfig;
    use crate::fault::{FaultKind, FaultSpec};

    fn success_rate(task: Task, seeds: std::ops::Range<u64>, fault: Option<FaultSpec>) -> f64 {
        let mut env = Env::new(EnvConfig::new(task)).unwrap();
        let n = seeds.end - seeds.start;
        let ok = seeds
            .filter(|s| {
                run_episode(&mut env, *s, fault.clone(), |_, _| {})
                    .unwrap()
                    .success
            })
            .count();
        ok as f64 / n as f64
    }

    #[test]
    fn scripted_solves_a_few_seeds() {
        assert_eq!(success_rate(Task::Door, 0..3, None), 1.0);
        assert_eq!(success_rate(Task::Lift, 0..3, None), 1.0);
    }

    #[test]
    fn elbow_stuck_at_zero_breaks_lift() {
        // Joint 4 (the elbow) carries the forearm against gravity: with zero torque from step 1
        // the arm folds onto its joint limit and cannot lift the cube.
        let f = FaultSpec::new(FaultKind::StuckAtZero, vec![3], 1);
        assert_eq!(success_rate(Task::Lift, 0..3, Some(f)), 0.0);
    }

    #[test]
    #[ignore = "long: 200 episodes; run with --release -- --ignored"]
    fn scripted_success_over_100_seeds() {
        for task in Task::ALL {
            let r = success_rate(task, 0..100, None);
            assert!(r >= 0.95, "{task:?}: {r}");
        }
    }

    /// Door episode with a controller that never turns the handle.
    fn door_without_turning(latch: bool) -> f32 {
        let mut cfg = EnvConfig::new(Task::Door);
        cfg.door_latch = latch;
        let mut env = Env::new(cfg).unwrap();
        env.reset(1);
        let mut ctl = Scripted::new(Task::Door);
        loop {
            let mut p = env.privileged();
            p.latch = false; // the controller believes there is no latch
            let s = env.step(&ctl.act(&p));
            if s.done {
                return s.info.progress;
            }
        }
    }

    #[test]
    fn latch_holds_the_door_until_the_handle_turns() {
        assert!(door_without_turning(true) < 0.02);
        assert!(door_without_turning(false) > 0.3);
    }
}
