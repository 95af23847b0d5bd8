//! The Lift task (robosuite's `lift.py`): the cube, its placement, success and shaped reward,
//! its part of the controller observation and the scripted controller's waypoints.

use rand::Rng;
use rapier3d::na;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::Privileged;
use crate::osc::orientation_error;
use crate::scene::{object_groups, TABLE_TOP_Z};
use crate::scripted::{palm_down, rot_z, toward, Phase, Scripted};

/// Lift success bar (m above the cube's rest height), the paper's 15 cm.
pub const LIFT_SUCCESS_HEIGHT: f32 = 0.15;
/// Length of Lift's part of the controller observation: cube position (3), cube quaternion
/// x,y,z,w (4), cube − TCP (3).
pub const OBJECT_OBS_DIM: usize = 10;

/// Seeded initial placement of the Lift cube.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CubePlacement {
    /// Centre x, y on the table (m).
    pub xy: [f32; 2],
    /// Rotation about the vertical (rad).
    pub yaw: f32,
    /// Half edge length (m).
    pub half: f32,
}

impl CubePlacement {
    /// robosuite-like randomisation: x, y ∈ ±0.03 m, any yaw, half size 0.020–0.022 m.
    pub fn sample<R: Rng>(rng: &mut R) -> Self {
        CubePlacement {
            xy: [rng.random_range(-0.03..0.03), rng.random_range(-0.03..0.03)],
            yaw: rng.random_range(-std::f32::consts::PI..std::f32::consts::PI),
            half: rng.random_range(0.020..0.022),
        }
    }
}

/// The Lift cube in a world.
#[derive(Clone, Debug)]
pub struct Cube {
    /// Cube body.
    pub body: RigidBodyHandle,
    /// Placement it was built with.
    pub placement: CubePlacement,
    /// Centre height at rest (m).
    pub rest_z: f32,
}

impl Cube {
    /// Adds the cube (density 1000 kg/m³, friction 1) resting on the table.
    pub fn build(
        bodies: &mut RigidBodySet,
        colliders: &mut ColliderSet,
        placement: CubePlacement,
    ) -> Cube {
        let rest_z = TABLE_TOP_Z + placement.half;
        let body = bodies.insert(
            RigidBodyBuilder::dynamic()
                .pose(Pose::from_parts(
                    Vector::new(placement.xy[0], placement.xy[1], rest_z),
                    Rotation::from_rotation_z(placement.yaw),
                ))
                .can_sleep(false),
        );
        let h = placement.half;
        colliders.insert_with_parent(
            ColliderBuilder::cuboid(h, h, h)
                .density(1000.0)
                .friction(1.0)
                .collision_groups(object_groups()),
            body,
            bodies,
        );
        if let Some(rb) = bodies.get_mut(body) {
            rb.recompute_mass_properties_from_colliders(colliders);
        }
        Cube {
            body,
            placement,
            rest_z,
        }
    }

    /// Current centre position.
    pub fn position(&self, bodies: &RigidBodySet) -> Vector {
        bodies[self.body].translation()
    }

    /// Current orientation.
    pub fn rotation(&self, bodies: &RigidBodySet) -> Rotation {
        bodies[self.body].position().rotation
    }

    /// Current rotation about the vertical (rad), from the cube's x axis.
    pub fn yaw(&self, bodies: &RigidBodySet) -> f64 {
        let x = self.rotation(bodies) * Vector::X;
        (x.y as f64).atan2(x.x as f64)
    }
}

/// (success, progress): the cube's height above its rest height against the paper's bar.
pub(crate) fn success(cube: &Cube, bodies: &RigidBodySet) -> (bool, f32) {
    let h = cube.position(bodies).z - cube.rest_z;
    (h > LIFT_SUCCESS_HEIGHT, h)
}

/// Both fingers touch the cube.
pub(crate) fn grasping(
    cube: &Cube,
    bodies: &RigidBodySet,
    colliders: &ColliderSet,
    narrow_phase: &NarrowPhase,
    fingers: [RigidBodyHandle; 2],
) -> bool {
    let mut touch = [false; 2];
    for &ch in bodies[cube.body].colliders() {
        for pair in narrow_phase.contact_pairs_with(ch) {
            if !pair.has_any_active_contact() {
                continue;
            }
            let other = if pair.collider1 == ch {
                pair.collider2
            } else {
                pair.collider1
            };
            if let Some(parent) = colliders.get(other).and_then(|co| co.parent()) {
                for (t, f) in touch.iter_mut().zip(fingers) {
                    *t |= parent == f;
                }
            }
        }
    }
    touch[0] && touch[1]
}

/// robosuite Lift's shaped reward, normalised so success gives 1: reach + 0.25 grasp, 2.25 on
/// success; plus a lift term up to the paper's 15 cm bar (so the shaped maximum meets the
/// success value). `grasping` is asked only when the cube is not lifted yet.
pub(crate) fn reward(
    reach: f32,
    success: bool,
    progress: f32,
    grasping: impl FnOnce() -> bool,
) -> f32 {
    let r = if success {
        2.25
    } else {
        let grasp = grasping();
        let lift = if grasp {
            (progress / LIFT_SUCCESS_HEIGHT).clamp(0.0, 1.0)
        } else {
            0.0
        };
        reach + if grasp { 0.25 } else { 0.0 } + lift
    };
    r / 2.25
}

/// Appends Lift's part of the controller observation ([`OBJECT_OBS_DIM`] values).
pub(crate) fn observe(cube: &Cube, bodies: &RigidBodySet, eef: Vector, o: &mut Vec<f32>) {
    let p = cube.position(bodies);
    let r = cube.rotation(bodies);
    o.extend(p.to_array());
    o.extend([r.x, r.y, r.z, r.w]);
    o.extend((p - eef).to_array());
}

/// Wraps an angle to [−π/4, π/4] (a cube looks the same every quarter turn).
fn wrap_quarter(a: f64) -> f64 {
    let q = std::f64::consts::FRAC_PI_2;
    a - q * (a / q).round()
}

impl Scripted {
    /// Lift's waypoints: above the cube (palm down, yaw matched to a cube face) → down to it →
    /// close → up 0.25 m.
    pub(crate) fn act_lift(&mut self, p: &Privileged) -> [f32; 7] {
        let yaw = self.yaw_lock.unwrap_or(wrap_quarter(p.cube_yaw));
        let rot = rot_z(yaw) * palm_down();
        let above = p.target + na::Vector3::new(0.0, 0.0, 0.10);
        match self.phase {
            Phase::Above => {
                let e = (above - p.eef_pos).norm();
                let ang = orientation_error(&rot, &p.eef_rot).norm();
                if (e < 0.01 && ang < 0.05) || self.phase_steps > 40 {
                    self.next(Phase::Descend);
                }
                toward(p, above, &rot, -1.0, 0.08)
            }
            Phase::Descend => {
                let e = (p.target - p.eef_pos).norm();
                if e < 0.006 || self.phase_steps > 30 {
                    self.yaw_lock = Some(yaw);
                    self.next(Phase::Grasp);
                }
                toward(p, p.target, &rot, -1.0, 0.04)
            }
            Phase::Grasp => {
                if self.phase_steps > 6 {
                    self.lift_origin = Some(p.eef_pos);
                    self.next(Phase::Move);
                }
                toward(p, p.target, &rot, 1.0, 0.04)
            }
            Phase::Turn | Phase::Move => {
                let o = self.lift_origin.unwrap_or(p.eef_pos);
                let wp = o + na::Vector3::new(0.0, 0.0, 0.25);
                toward(p, wp, &rot, 1.0, 0.05)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quarter_wrap() {
        assert!((wrap_quarter(1.0) - (1.0 - std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
        assert!((wrap_quarter(0.3) - 0.3).abs() < 1e-12);
    }
}
