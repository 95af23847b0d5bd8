//! Static scenery: the table, the robot's mount position and the realistic preset's floor
//! (each task's objects are in [`crate::tasks`]).

use rapier3d::prelude::*;

use crate::robot::{GROUP_OBJECT, GROUP_ROBOT, GROUP_STATIC};

/// Table top height (m), as robosuite.
pub const TABLE_TOP_Z: f32 = 0.8;
/// Table half extents (m).
pub const TABLE_HALF: [f32; 3] = [0.4, 0.4, 0.025];
/// Robot base position (robosuite puts the Panda on a mount behind the table edge).
pub const ROBOT_BASE: [f32; 3] = [-0.56, 0.0, 0.912];

fn static_groups() -> InteractionGroups {
    InteractionGroups::new(
        GROUP_STATIC,
        GROUP_ROBOT | GROUP_OBJECT,
        InteractionTestMode::And,
    )
}

/// Collision groups of the task objects (cube, door, handle).
pub(crate) fn object_groups() -> InteractionGroups {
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
