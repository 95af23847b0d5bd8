//! The Door task (robosuite's `door.py`): the hinged door with its latch and handle, its
//! placement, success and shaped reward, its part of the controller observation and the scripted
//! controller's waypoints.

use rand::Rng;
use rapier3d::na;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::env::Privileged;
use crate::scene::{object_groups, TABLE_TOP_Z};
use crate::scripted::{palm_down, rot_z, toward, Phase, Scripted};

/// Door success bar (rad), the paper's 17°.
pub const DOOR_SUCCESS_ANGLE: f32 = 0.3;
/// Length of Door's part of the controller observation: panel centre (3), handle (3),
/// panel − TCP (3), handle − TCP (3), hinge angle, hinge velocity, handle angle.
pub const OBJECT_OBS_DIM: usize = 15;

/// Seeded initial placement of the door (its hinge axis).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct DoorPlacement {
    /// Hinge axis x, y (m).
    pub hinge_xy: [f32; 2],
}

impl DoorPlacement {
    /// Nominal hinge at (0.0, 0.25), randomised by ±0.02 m in x and ±0.03 m in y.
    pub fn sample<R: Rng>(rng: &mut R) -> Self {
        DoorPlacement {
            hinge_xy: [
                rng.random_range(-0.02..0.02),
                0.25 + rng.random_range(-0.03..0.03),
            ],
        }
    }
}

/// Door panel thickness / 2, width, height (m).
pub const DOOR_HALF_THICK: f32 = 0.015;
/// Door panel width (m), from the hinge towards −y.
pub const DOOR_WIDTH: f32 = 0.42;
/// Handle grasp point in the hinge frame at zero angle (x towards the robot is negative).
pub const HANDLE_IN_HINGE: [f32; 3] = [-0.115, -0.35, 0.2];
/// Hinge damping (Nm·s/rad).
pub const HINGE_DAMPING: f32 = 1.0;
/// Hinge range (rad): opens towards the robot.
pub const HINGE_RANGE: [f32; 2] = [0.0, 1.4];
/// Handle turning range (rad), about the stick's own axis.
pub const HANDLE_RANGE: [f32; 2] = [0.0, 1.0];
/// Handle angle (rad) beyond which the latch releases the hinge.
pub const LATCH_RELEASE: f32 = 0.35;
/// Return spring (Nm/rad) and damping (Nm·s/rad) of the handle.
pub const HANDLE_SPRING: [f32; 2] = [0.3, 0.05];

/// The hinged door (a fixed frame plus a panel on a revolute joint about −z, so a positive
/// hinge angle swings the free edge towards the robot). The handle is a stick that sticks out
/// of the panel towards the robot, with a cap at its end; it turns about its own axis against a
/// return spring. With the latch on, the hinge is held shut until the handle is turned past
/// [`LATCH_RELEASE`] (as robosuite's Door with `use_latch`).
#[derive(Clone, Debug)]
pub struct Door {
    /// Fixed frame body at the hinge axis (table height).
    pub frame: RigidBodyHandle,
    /// Door panel body.
    pub panel: RigidBodyHandle,
    /// Handle body (stick and cap colliders).
    pub handle: RigidBodyHandle,
    /// Multibody joint handle of the hinge.
    pub hinge: MultibodyJointHandle,
    /// Multibody joint handle of the handle.
    pub handle_joint: MultibodyJointHandle,
    /// Whether the latch is active.
    pub latch: bool,
    /// Placement it was built with.
    pub placement: DoorPlacement,
}

impl Door {
    /// Adds the door to the world.
    pub fn build(
        bodies: &mut RigidBodySet,
        colliders: &mut ColliderSet,
        multibodies: &mut MultibodyJointSet,
        placement: DoorPlacement,
        latch: bool,
    ) -> Door {
        let frame = bodies.insert(RigidBodyBuilder::fixed().translation(Vector::new(
            placement.hinge_xy[0],
            placement.hinge_xy[1],
            TABLE_TOP_Z,
        )));
        let panel_half = Vector::new(DOOR_HALF_THICK, DOOR_WIDTH / 2.0, 0.25);
        let panel_c = Vector::new(0.0, -DOOR_WIDTH / 2.0 - 0.01, 0.05 + 0.25);
        let mass = 2.0;
        let mp = MassProperties::from_cuboid(1.0, panel_half)
            .transform_by(&Pose::from_translation(panel_c));
        let mut mp = mp;
        mp.set_mass(mass, true);
        let panel = bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(Vector::new(
                    placement.hinge_xy[0],
                    placement.hinge_xy[1],
                    TABLE_TOP_Z,
                ))
                .additional_mass_properties(mp)
                .can_sleep(false),
        );
        let g = object_groups();
        colliders.insert_with_parent(
            ColliderBuilder::cuboid(panel_half.x, panel_half.y, panel_half.z)
                .translation(panel_c)
                .density(0.0)
                .friction(0.5)
                .collision_groups(g),
            panel,
            bodies,
        );
        // Handle: a body at the hub on the panel face, turning about the stick axis (−x at
        // rest); the stick runs towards the robot and ends in a cap.
        let h = Vector::from(HANDLE_IN_HINGE);
        let hub = Vector::new(-DOOR_HALF_THICK, h.y, h.z);
        let hinge_origin = Vector::new(placement.hinge_xy[0], placement.hinge_xy[1], TABLE_TOP_Z);
        let handle = bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(hinge_origin + hub)
                .additional_mass_properties(MassProperties::new(
                    Vector::new(-0.075, 0.0, 0.0),
                    0.2,
                    Vector::new(1.0e-3, 1.0e-3, 1.0e-3),
                ))
                .can_sleep(false),
        );
        colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.075, 0.01, 0.01)
                .translation(Vector::new(-0.075, 0.0, 0.0))
                .density(0.0)
                .friction(1.0)
                .collision_groups(g),
            handle,
            bodies,
        );
        colliders.insert_with_parent(
            ColliderBuilder::cuboid(0.006, 0.02, 0.02)
                .translation(Vector::new(-0.156, 0.0, 0.0))
                .density(0.0)
                .friction(1.0)
                .collision_groups(g),
            handle,
            bodies,
        );
        let r = Rotation::from_rotation_y(std::f32::consts::FRAC_PI_2); // x → −z
        let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(Pose::from_rotation(r))
            .local_frame2(Pose::from_rotation(r))
            .limits(JointAxis::AngX, HINGE_RANGE)
            .build();
        let hinge = multibodies
            .insert(frame, panel, joint, true)
            .expect("door multibody insertion cannot fail");
        let rz = Rotation::from_rotation_z(std::f32::consts::PI); // x → −x
        let hjoint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
            .local_frame1(Pose::from_parts(hub, rz))
            .local_frame2(Pose::from_rotation(rz))
            .limits(JointAxis::AngX, HANDLE_RANGE)
            .contacts_enabled(false)
            .build();
        let handle_joint = multibodies
            .insert(panel, handle, hjoint, true)
            .expect("door handle insertion cannot fail");
        for h in [frame, panel, handle] {
            if let Some(rb) = bodies.get_mut(h) {
                rb.recompute_mass_properties_from_colliders(colliders);
            }
        }
        let panel_id = multibodies.rigid_body_link(panel).map_or(1, |l| l.id);
        let handle_id = multibodies.rigid_body_link(handle).map_or(2, |l| l.id);
        let (mb, _) = multibodies.get_mut(hinge).expect("door multibody");
        mb.set_self_contacts_enabled(false);
        mb.forward_kinematics(bodies, true);
        let hinge_dof = mb.link(panel_id).map_or(0, |l| l.assembly_id());
        let handle_dof = mb.link(handle_id).map_or(1, |l| l.assembly_id());
        mb.damping_mut()[hinge_dof] = HINGE_DAMPING;
        mb.damping_mut()[handle_dof] = HANDLE_SPRING[1];
        if let Some(l) = mb.link_mut(handle_id) {
            l.joint.set_spring(3, HANDLE_SPRING[0], 0.0);
        }
        mb.forward_kinematics(bodies, true);
        mb.update_rigid_bodies(bodies, true);
        let mut door = Door {
            frame,
            panel,
            handle,
            hinge,
            handle_joint,
            latch,
            placement,
        };
        door.update_latch(multibodies);
        door
    }

    /// Handle angle (rad); positive = turned towards the release.
    pub fn handle_angle(&self, multibodies: &MultibodyJointSet) -> f32 {
        multibodies
            .get(self.handle_joint)
            .and_then(|(mb, id)| mb.link(id).map(|l| l.joint().coords()[3]))
            .unwrap_or(0.0)
    }

    /// Latch logic, called every physics step: while the door is shut and the handle is not
    /// turned past [`LATCH_RELEASE`], the hinge cannot open.
    pub fn update_latch(&mut self, multibodies: &mut MultibodyJointSet) {
        if !self.latch {
            return;
        }
        let hinge = self.hinge_angle(multibodies);
        let handle = self.handle_angle(multibodies);
        // "Shut" allows for the small limit violation a hard pull produces.
        let locked = handle < LATCH_RELEASE && hinge < 0.05;
        let upper = if locked { 0.0 } else { HINGE_RANGE[1] };
        if let Some((mb, id)) = multibodies.get_mut(self.hinge) {
            if let Some(l) = mb.link_mut(id) {
                l.joint
                    .data
                    .set_limits(JointAxis::AngX, [HINGE_RANGE[0], upper]);
            }
        }
    }

    /// Hinge angle (rad); positive = open towards the robot.
    pub fn hinge_angle(&self, multibodies: &MultibodyJointSet) -> f32 {
        multibodies
            .get(self.hinge)
            .and_then(|(mb, id)| mb.link(id).map(|l| l.joint().coords()[3]))
            .unwrap_or(0.0)
    }

    /// Hinge angular velocity (rad/s).
    pub fn hinge_velocity(&self, multibodies: &MultibodyJointSet) -> f32 {
        multibodies
            .get(self.hinge)
            .and_then(|(mb, id)| {
                let dof = mb.link(id)?.assembly_id();
                mb.generalized_velocity().get(dof).copied()
            })
            .unwrap_or(0.0)
    }

    /// World position of the handle grasp point.
    pub fn handle_position(&self, bodies: &RigidBodySet) -> Vector {
        bodies[self.panel]
            .position()
            .transform_point(Vector::from(HANDLE_IN_HINGE))
    }

    /// World position of the handle grasp point for a given hinge angle (for planning).
    pub fn handle_position_at(&self, angle: f32) -> Vector {
        let hinge = Vector::new(
            self.placement.hinge_xy[0],
            self.placement.hinge_xy[1],
            TABLE_TOP_Z,
        );
        hinge + Rotation::from_rotation_z(-angle) * Vector::from(HANDLE_IN_HINGE)
    }

    /// World position of the panel centre.
    pub fn panel_position(&self, bodies: &RigidBodySet) -> Vector {
        bodies[self.panel].position().transform_point(Vector::new(
            0.0,
            -DOOR_WIDTH / 2.0 - 0.01,
            0.3,
        ))
    }
}

/// (success, progress): the hinge angle against the paper's bar.
pub(crate) fn success(door: &Door, multibodies: &MultibodyJointSet) -> (bool, f32) {
    let a = door.hinge_angle(multibodies);
    (a > DOOR_SUCCESS_ANGLE, a)
}

/// robosuite Door's shaped reward: 1 on success, else 0.25 reach + 0.25 handle turn (latch);
/// plus hinge progress up to 0.5.
pub(crate) fn reward(
    door: &Door,
    multibodies: &MultibodyJointSet,
    reach: f32,
    success: bool,
    progress: f32,
) -> f32 {
    if success {
        1.0
    } else {
        let handle = if door.latch {
            door.handle_angle(multibodies)
        } else {
            0.0
        };
        0.25 * reach
            + 0.25 * (handle / std::f32::consts::FRAC_PI_2).clamp(-1.0, 1.0)
            + 0.5 * (progress / DOOR_SUCCESS_ANGLE).clamp(0.0, 1.0)
    }
}

/// Appends Door's part of the controller observation ([`OBJECT_OBS_DIM`] values).
pub(crate) fn observe(
    door: &Door,
    bodies: &RigidBodySet,
    multibodies: &MultibodyJointSet,
    eef: Vector,
    o: &mut Vec<f32>,
) {
    let panel = door.panel_position(bodies);
    let handle = door.handle_position(bodies);
    o.extend(panel.to_array());
    o.extend(handle.to_array());
    o.extend((panel - eef).to_array());
    o.extend((handle - eef).to_array());
    o.push(door.hinge_angle(multibodies));
    o.push(door.hinge_velocity(multibodies));
    o.push(door.handle_angle(multibodies));
}

/// Wrist roll used to turn the door handle (rad).
const TURN_ANGLE: f64 = 0.7;

/// Yaw following the door at `hinge`, then a roll `roll` about the handle's stick axis.
fn turned(hinge: f64, roll: f64) -> na::Matrix3<f64> {
    let yaw = rot_z(-hinge);
    let axis = na::Unit::new_normalize(yaw * na::Vector3::new(-1.0, 0.0, 0.0));
    na::Rotation3::from_axis_angle(&axis, roll).matrix() * yaw
}

/// World position of the door's handle grasp point at hinge angle `angle`.
fn handle_at(p: &Privileged, angle: f64) -> na::Vector3<f64> {
    let h = HANDLE_IN_HINGE.map(|v| v as f64);
    let (s, c) = (-angle).sin_cos();
    na::Vector3::new(
        p.hinge_xy[0] + c * h[0] - s * h[1],
        p.hinge_xy[1] + s * h[0] + c * h[1],
        TABLE_TOP_Z as f64 + h[2],
    )
}

impl Scripted {
    /// Door's waypoints: above the handle → down to it → close → roll the wrist past the latch
    /// → pull the handle along the door's arc.
    pub(crate) fn act_door(&mut self, p: &Privileged) -> [f32; 7] {
        let rot = rot_z(-p.hinge) * palm_down();
        let handle = handle_at(p, p.hinge);
        let above = handle + na::Vector3::new(0.0, 0.0, 0.08);
        match self.phase {
            Phase::Above => {
                let e = (above - p.eef_pos).norm();
                if e < 0.01 || self.phase_steps > 40 {
                    self.next(Phase::Descend);
                }
                // Rise first, so the fingers clear the handle's end cap.
                let wp = if p.eef_pos.z < above.z - 0.03 {
                    na::Vector3::new(p.eef_pos.x, p.eef_pos.y, above.z)
                } else {
                    above
                };
                toward(p, wp, &rot, -1.0, 0.08)
            }
            Phase::Descend => {
                let e = (handle - p.eef_pos).norm();
                if e < 0.006 || self.phase_steps > 30 {
                    self.next(Phase::Grasp);
                }
                toward(p, handle, &rot, -1.0, 0.04)
            }
            Phase::Grasp => {
                if self.phase_steps > 6 {
                    self.next(if p.latch { Phase::Turn } else { Phase::Move });
                }
                toward(p, handle, &rot, 1.0, 0.04)
            }
            Phase::Turn => {
                // Roll the wrist about the stick axis to turn the handle past the latch.
                if p.handle > LATCH_RELEASE as f64 + 0.15 || self.phase_steps > 20 {
                    self.next(Phase::Move);
                }
                let rot = turned(p.hinge, TURN_ANGLE) * palm_down();
                toward(p, handle, &rot, 1.0, 0.04)
            }
            Phase::Move => {
                let goal = (p.hinge + 0.2).min(0.6);
                let wp = handle_at(p, goal);
                let roll = if p.latch { TURN_ANGLE } else { 0.0 };
                let rot = turned((p.hinge + 0.1).min(0.6), roll) * palm_down();
                toward(p, wp, &rot, 1.0, 0.04)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn handle_planning_matches_body_pose_at_zero() {
        let mut b = RigidBodySet::new();
        let mut c = ColliderSet::new();
        let mut m = MultibodyJointSet::new();
        let d = Door::build(
            &mut b,
            &mut c,
            &mut m,
            DoorPlacement {
                hinge_xy: [0.0, 0.25],
            },
            true,
        );
        let p = d.handle_position(&b);
        let q = d.handle_position_at(0.0);
        assert!((p - q).length() < 1e-5, "{p:?} {q:?}");
        assert!((p.z - 1.0).abs() < 1e-5);
        // opening swings the handle towards the robot (−x)
        assert!(d.handle_position_at(0.3).x < p.x - 0.05);
    }
}
