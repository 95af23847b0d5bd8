//! The Franka Emika Panda's numbers: joint limits, damping and armature, initial posture,
//! gripper constants, link kinematics and inertials (MuJoCo Menagerie's
//! `franka_emika_panda/panda.xml`, Apache-2.0, © DeepMind; inertials from Gaz et al. 2019),
//! collision capsules and groups. [`crate::robot`] builds the multibody from them.

use rapier3d::prelude::*;

/// Number of arm joints.
pub const N_JOINTS: usize = 7;

/// Torque limits per joint (Nm), robosuite's Panda model: ±80 Nm j1–5, ±12 Nm j6–7.
pub const TORQUE_LIMITS: [f32; N_JOINTS] = [80.0, 80.0, 80.0, 80.0, 80.0, 12.0, 12.0];

/// Viscous joint damping (Nm·s/rad), robosuite's values: 0.1, and 0.01 on joints 6–7.
pub const JOINT_DAMPING: [f32; N_JOINTS] = [0.1, 0.1, 0.1, 0.1, 0.1, 0.01, 0.01];

/// Reflected rotor inertia per joint (kg·m²), Menagerie's `armature="0.1"`.
pub const JOINT_ARMATURE: [f32; N_JOINTS] = [0.1; N_JOINTS];

/// Joint ranges (rad), Menagerie / Franka datasheet.
pub const JOINT_RANGES: [[f32; 2]; N_JOINTS] = [
    [-2.8973, 2.8973],
    [-1.7628, 1.7628],
    [-2.8973, 2.8973],
    [-3.0718, -0.0698],
    [-2.8973, 2.8973],
    [-0.0175, 3.7525],
    [-2.8973, 2.8973],
];

/// robosuite's Panda `init_qpos`.
pub const INIT_QPOS: [f32; N_JOINTS] = [
    0.0,
    std::f32::consts::PI / 16.0,
    0.0,
    -std::f32::consts::PI / 2.0 - std::f32::consts::PI / 3.0,
    0.0,
    std::f32::consts::PI - 0.2,
    std::f32::consts::PI / 4.0,
];

/// Finger travel (m): each finger moves 0..0.04 (opening width 0..0.08).
pub const FINGER_RANGE: [f32; 2] = [0.0, 0.04];
/// Gripper force limit per finger (N), robosuite's `forcerange="-20 20"`.
pub const FINGER_FORCE: f32 = 20.0;
/// Finger closing speed at full gripper action (m/s).
pub const FINGER_SPEED: f32 = 0.2;
/// Finger velocity-motor gain (N·s/m, force-based): saturates at [`FINGER_FORCE`] when blocked.
pub const FINGER_MOTOR_DAMPING: f32 = 400.0;
/// Stiffness (N/m) and damping (N·s/m) of the finger coupling spring.
pub const FINGER_COUPLING_K: f32 = 2000.0;
/// See [`FINGER_COUPLING_K`].
pub const FINGER_COUPLING_D: f32 = 20.0;
/// Finger principal inertia (kg·m²). ~100× a 0.1 kg finger's real inertia: with lighter
/// rotational inertia the prismatic impulse joint yields under a 20 N squeeze and the cube
/// pivots out of the grasp (a numerical stabiliser, like MuJoCo's armature).
pub const FINGER_INERTIA: Vector = Vector::new(2.4e-3, 2.4e-3, 1.0e-3);
/// Finger mass (kg). Menagerie's 0.015 kg fingers are too light against the 0.7–5 kg
/// links for Rapier's solver; 0.1 kg keeps the grasp stable (documented deviation).
pub const FINGER_MASS: f32 = 0.1;

/// Tool centre point in the hand frame (m): Franka's flange-to-TCP offset.
pub const TCP_IN_HAND: [f32; 3] = [0.0, 0.0, 0.1034];
/// Hand frame in link 7 (Menagerie: pos 0 0 0.107, quat rotating −45° about z).
pub(crate) const HAND_POS: [f32; 3] = [0.0, 0.0, 0.107];
pub(crate) const HAND_QUAT: [f32; 4] = [0.923_879_5, 0.0, 0.0, -0.382_683_4];

/// Inertial of a body in its own frame: MuJoCo `fullinertia` order ixx iyy izz ixy ixz iyz.
#[derive(Clone, Copy, Debug)]
pub struct Inertial {
    /// Mass (kg).
    pub mass: f32,
    /// Centre of mass in the body frame (m).
    pub com: [f32; 3],
    /// ixx, iyy, izz, ixy, ixz, iyz (kg·m²) about the COM.
    pub inertia: [f32; 6],
}

/// One arm link: its pose in the parent body (MuJoCo pos + quat w,x,y,z) and inertial.
/// Every Panda joint turns about the child body's z axis.
#[derive(Clone, Copy, Debug)]
pub struct LinkSpec {
    /// Body position in the parent frame (m).
    pub pos: [f32; 3],
    /// Body orientation in the parent frame (w, x, y, z; need not be normalised).
    pub quat: [f32; 4],
    /// Inertial of the link.
    pub inertial: Inertial,
}

/// Base (link0) inertial — kept for completeness; the base is fixed.
pub const LINK0: Inertial = Inertial {
    mass: 0.629769,
    com: [-0.041018, -0.00014, 0.049974],
    inertia: [0.00315, 0.00388, 0.004285, 8.2904e-7, 0.00015, 8.2299e-6],
};

/// Links 1..7 (Menagerie panda.xml).
pub const LINKS: [LinkSpec; N_JOINTS] = [
    LinkSpec {
        pos: [0.0, 0.0, 0.333],
        quat: [1.0, 0.0, 0.0, 0.0],
        inertial: Inertial {
            mass: 4.970684,
            com: [0.003875, 0.002081, -0.04762],
            inertia: [0.70337, 0.70661, 0.009117, -0.000139, 0.006772, 0.019169],
        },
    },
    LinkSpec {
        pos: [0.0, 0.0, 0.0],
        quat: [1.0, -1.0, 0.0, 0.0],
        inertial: Inertial {
            mass: 0.646926,
            com: [-0.003141, -0.02872, 0.003495],
            inertia: [0.007962, 0.02811, 0.025995, -0.003925, 0.010254, 0.000704],
        },
    },
    LinkSpec {
        pos: [0.0, -0.316, 0.0],
        quat: [1.0, 1.0, 0.0, 0.0],
        inertial: Inertial {
            mass: 3.228604,
            com: [0.027518, 0.039252, -0.066502],
            inertia: [0.037242, 0.036155, 0.01083, -0.004761, -0.011396, -0.012805],
        },
    },
    LinkSpec {
        pos: [0.0825, 0.0, 0.0],
        quat: [1.0, 1.0, 0.0, 0.0],
        inertial: Inertial {
            mass: 3.587895,
            com: [-0.05317, 0.104419, 0.027454],
            inertia: [0.025853, 0.019552, 0.028323, 0.007796, -0.001332, 0.008641],
        },
    },
    LinkSpec {
        pos: [-0.0825, 0.384, 0.0],
        quat: [1.0, -1.0, 0.0, 0.0],
        inertial: Inertial {
            mass: 1.225946,
            com: [-0.011953, 0.041065, -0.038437],
            inertia: [0.035549, 0.029474, 0.008627, -0.002117, -0.004037, 0.000229],
        },
    },
    LinkSpec {
        pos: [0.0, 0.0, 0.0],
        quat: [1.0, 1.0, 0.0, 0.0],
        inertial: Inertial {
            mass: 1.666555,
            com: [0.060149, -0.014117, -0.010517],
            inertia: [0.001964, 0.004354, 0.005433, 0.000109, -0.001158, 0.000341],
        },
    },
    LinkSpec {
        pos: [0.088, 0.0, 0.0],
        quat: [1.0, 1.0, 0.0, 0.0],
        inertial: Inertial {
            mass: 0.735522,
            com: [0.010517, -0.004252, 0.061597],
            inertia: [
                0.012516, 0.010027, 0.004815, -0.000428, -0.001196, -0.000741,
            ],
        },
    },
];

/// Collision capsules per link 1..7 (endpoints in the link frame, radius), a coarse stand-in
/// for the Panda's meshes.
pub const LINK_CAPSULES: [([f32; 3], [f32; 3], f32); N_JOINTS] = [
    ([0.0, 0.0, -0.19], [0.0, 0.0, -0.05], 0.06),
    ([0.0, 0.0, 0.0], [0.0, -0.2, 0.0], 0.06),
    ([0.0, 0.0, -0.12], [0.0825, 0.0, 0.0], 0.055),
    ([0.0, 0.0, 0.0], [-0.0825, 0.3, 0.0], 0.055),
    ([0.0, 0.0, -0.22], [0.0, 0.08, -0.1], 0.05),
    ([0.0, 0.0, 0.0], [0.088, 0.0, 0.0], 0.045),
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.06], 0.045),
];

/// Hand inertial (Menagerie), in the hand frame.
pub const HAND: Inertial = Inertial {
    mass: 0.73,
    com: [-0.01, 0.0, 0.03],
    inertia: [0.001, 0.0025, 0.0017, 0.0, 0.0, 0.0],
};

/// Collision group of the robot's colliders.
pub const GROUP_ROBOT: Group = Group::GROUP_1;
/// Collision group of static scenery (table).
pub const GROUP_STATIC: Group = Group::GROUP_2;
/// Collision group of manipulated objects (cube, door, handle).
pub const GROUP_OBJECT: Group = Group::GROUP_3;

/// Quaternion from MuJoCo (w, x, y, z), normalised.
pub fn quat_wxyz(q: [f32; 4]) -> Rotation {
    Rotation::from_xyzw(q[1], q[2], q[3], q[0]).normalize()
}

/// Gravity magnitude used for compensation (m/s²); the world uses the same.
pub const GRAVITY: f64 = 9.81;
