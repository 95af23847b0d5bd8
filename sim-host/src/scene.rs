//! Static scenery and task objects: the table, the Lift cube and the hinged Door.

use rand::Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use crate::robot::{GROUP_OBJECT, GROUP_ROBOT, GROUP_STATIC};

/// Table top height (m), as robosuite.
pub const TABLE_TOP_Z: f32 = 0.8;
/// Table half extents (m).
pub const TABLE_HALF: [f32; 3] = [0.4, 0.4, 0.025];
/// Robot base position (robosuite puts the Panda on a mount behind the table edge).
pub const ROBOT_BASE: [f32; 3] = [-0.56, 0.0, 0.912];

/// Which manipulation task a world holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Hash, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Task {
    /// Open a hinged door by its handle (success: hinge > 0.3 rad).
    Door,
    /// Lift a cube from the table (success: > 0.15 m above its rest height).
    Lift,
}

impl Task {
    /// Every task, in report order.
    pub const ALL: [Task; 2] = [Task::Door, Task::Lift];

    /// Lower-case name ("door" / "lift").
    pub fn name(self) -> &'static str {
        match self {
            Task::Door => "door",
            Task::Lift => "lift",
        }
    }
}

impl std::str::FromStr for Task {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.to_ascii_lowercase();
        Task::ALL
            .into_iter()
            .find(|t| t.name() == key)
            .ok_or_else(|| {
                let names: Vec<&str> = Task::ALL.iter().map(|t| t.name()).collect();
                format!("unknown task '{key}' (expected {})", names.join(" or "))
            })
    }
}

fn static_groups() -> InteractionGroups {
    InteractionGroups::new(
        GROUP_STATIC,
        GROUP_ROBOT | GROUP_OBJECT,
        InteractionTestMode::And,
    )
}

fn object_groups() -> InteractionGroups {
    InteractionGroups::new(
        GROUP_OBJECT,
        GROUP_ROBOT | GROUP_STATIC,
        InteractionTestMode::And,
    )
}

/// Adds the fixed table (top at [`TABLE_TOP_Z`]).
pub fn build_table(bodies: &mut RigidBodySet, colliders: &mut ColliderSet) -> RigidBodyHandle {
    let h = bodies.insert(RigidBodyBuilder::fixed().translation(Vector::new(
        0.0,
        0.0,
        TABLE_TOP_Z - TABLE_HALF[2],
    )));
    colliders.insert_with_parent(
        ColliderBuilder::cuboid(TABLE_HALF[0], TABLE_HALF[1], TABLE_HALF[2])
            .friction(1.0)
            .collision_groups(static_groups()),
        h,
        bodies,
    );
    h
}

/// Half thickness (m) of the floor slab of the realistic preset (top at z = 0).
pub const FLOOR_HALF_THICK: f32 = 0.05;
/// Half extent (m) of the floor slab: 10 m around the origin.
pub const FLOOR_HALF: f32 = 10.0;

/// Adds a floor at z = 0 (robosuite's arena floor under its 0.8 m table; realistic preset).
pub fn build_floor(bodies: &mut RigidBodySet, colliders: &mut ColliderSet) -> RigidBodyHandle {
    let h = bodies.insert(RigidBodyBuilder::fixed().translation(Vector::new(
        0.0,
        0.0,
        -FLOOR_HALF_THICK,
    )));
    colliders.insert_with_parent(
        ColliderBuilder::cuboid(FLOOR_HALF, FLOOR_HALF, FLOOR_HALF_THICK)
            .friction(1.0)
            .collision_groups(static_groups()),
        h,
        bodies,
    );
    h
}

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
}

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

    #[test]
    fn task_parse() {
        assert_eq!("Door".parse::<Task>(), Ok(Task::Door));
        assert_eq!(
            "x".parse::<Task>(),
            Err("unknown task 'x' (expected door or lift)".to_string())
        );
        for task in Task::ALL {
            assert_eq!(task.name().parse::<Task>(), Ok(task));
        }
    }
}
