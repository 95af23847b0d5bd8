//! The exogenous observation: what the external sensor sees in one control step.
//!
//! Layout (19 values, the order of the paper's list and of the CAN frames):
//!
//! | index  | value                                                        | unit  |
//! |--------|--------------------------------------------------------------|-------|
//! | 0..12  | world position (x, y, z) of Panda joints 4, 5, 6, 7          | m     |
//! | 12..16 | angular velocity of joints 4, 5, 6, 7 relative to the parent | rad/s |
//! | 16..19 | target position relative to the end effector (x, y, z)       | m     |

/// Number of IMU nodes: one on each of the four distal links.
pub const IMU_NODES: usize = 4;
/// Length of the exogenous observation.
pub const OBS_DIM: usize = 19;
/// First index of the joint positions (3 per node).
pub const POSITION_START: usize = 0;
/// First index of the joint angular velocities (1 per node).
pub const VELOCITY_START: usize = 12;
/// First index of the target's relative position.
pub const TARGET_START: usize = 16;

/// One control step's exogenous observation.
pub type Observation = [f32; OBS_DIM];

/// Index of node `node`'s position component `axis` (0 = x, 1 = y, 2 = z).
pub const fn position_index(node: usize, axis: usize) -> usize {
    POSITION_START + 3 * node + axis
}

/// Index of node `node`'s angular velocity.
pub const fn velocity_index(node: usize) -> usize {
    VELOCITY_START + node
}
