//! The Rapier world an [`crate::Env`] steps: physics sets, the robot and the task's objects,
//! built anew at every reset.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::*;

use super::{EnvConfig, World};
use crate::reflex::EnvPreset;
use crate::robot::{Robot, INIT_QPOS};
use crate::scene::{build_floor, build_table, ROBOT_BASE};
use crate::tasks::door::{Door, DoorPlacement};
use crate::tasks::lift::{Cube, CubePlacement};
use crate::tasks::{Objects, Task};

impl World {
    /// One physics step under gravity.
    pub(super) fn step_physics(&mut self) {
        self.pipeline.step(
            Vector::new(0.0, 0.0, -crate::robot::GRAVITY as f32),
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibodies,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
    }
}

/// The world of one episode: table (and floor in the realistic preset), the arm at the
/// initial posture with its noise, the task's objects, all drawn from the placement stream
/// `rng` in that order.
pub(super) fn build_world(cfg: &EnvConfig, rng: &mut ChaCha8Rng) -> World {
    let mut bodies = RigidBodySet::new();
    let mut colliders = ColliderSet::new();
    let mut multibodies = MultibodyJointSet::new();
    let mut impulse_joints = ImpulseJointSet::new();
    build_table(&mut bodies, &mut colliders);
    if cfg.preset == EnvPreset::Realistic {
        build_floor(&mut bodies, &mut colliders);
    }
    let mut q = INIT_QPOS;
    for v in q.iter_mut() {
        if cfg.init_qpos_noise > 0.0 {
            *v += rng.random_range(-cfg.init_qpos_noise..=cfg.init_qpos_noise);
        }
    }
    let robot = Robot::build(
        &mut bodies,
        &mut colliders,
        &mut multibodies,
        &mut impulse_joints,
        Pose::from_translation(Vector::from(ROBOT_BASE)),
        &q,
    );
    let objects = match cfg.task {
        Task::Lift => {
            let mut p = CubePlacement::sample(rng);
            if !cfg.randomize_placement {
                p = CubePlacement {
                    xy: [0.0, 0.0],
                    yaw: 0.0,
                    half: 0.021,
                };
            }
            Objects::Lift(Cube::build(&mut bodies, &mut colliders, p))
        }
        Task::Door => {
            let mut p = DoorPlacement::sample(rng);
            if !cfg.randomize_placement {
                p = DoorPlacement {
                    hinge_xy: [0.0, 0.25],
                };
            }
            Objects::Door(Door::build(
                &mut bodies,
                &mut colliders,
                &mut multibodies,
                p,
                cfg.door_latch,
            ))
        }
    };
    let params = IntegrationParameters {
        dt: cfg.physics_dt,
        num_solver_iterations: cfg.solver_iterations,
        // Stiff contacts (300 Hz): the default 30 Hz lets the fingers sink into the cube.
        contact_softness: SpringCoefficients::new(300.0, 10.0),
        ..IntegrationParameters::default()
    };
    World {
        pipeline: PhysicsPipeline::new(),
        params,
        islands: IslandManager::new(),
        broad_phase: BroadPhaseBvh::new(),
        narrow_phase: NarrowPhase::new(),
        bodies,
        colliders,
        impulse_joints,
        multibodies,
        soft_bodies: SoftBodySet::new(),
        ccd: CCDSolver::new(),
        robot,
        objects,
    }
}
