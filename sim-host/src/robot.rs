//! Franka Emika Panda: the 7-DOF arm as one Rapier multibody, plus a parallel-jaw gripper
//! (its constants are in [`crate::panda`], re-exported here).
//!
//! Kinematics and inertials follow MuJoCo Menagerie's `franka_emika_panda/panda.xml`
//! (Apache-2.0, © DeepMind; inertials from Gaz et al. 2019); see the crate README.
//! The hand is merged into link 7 (one rigid body, combined inertia). The two fingers are
//! rigid bodies on prismatic impulse joints to link 7 (outside the multibody, which halves the
//! cost of a physics step), driven by force-limited velocity motors (20 N, robosuite's gripper
//! force range) and coupled to each other by a spring on their opening difference (MuJoCo's
//! `finger_joint1 = finger_joint2` equality).

use rapier3d::na;
use rapier3d::prelude::*;

pub use crate::panda::*;

fn mass_props(i: &Inertial) -> MassProperties {
    let [ixx, iyy, izz, ixy, ixz, iyz] = i.inertia;
    let m = Matrix::from_cols(
        Vector::new(ixx, ixy, ixz),
        Vector::new(ixy, iyy, iyz),
        Vector::new(ixz, iyz, izz),
    );
    MassProperties::with_inertia_matrix(Vector::from(i.com), i.mass, m)
}

/// Handles and cached constants of the robot inside a physics world.
#[derive(Clone, Debug)]
pub struct Robot {
    /// Fixed base body.
    pub base: RigidBodyHandle,
    /// Link bodies 1..7 (index 0 = link 1). Link 7 carries the hand.
    pub links: [RigidBodyHandle; N_JOINTS],
    /// Left and right finger bodies.
    pub fingers: [RigidBodyHandle; 2],
    /// A joint handle of the multibody (to fetch it from the set).
    pub mb_handle: MultibodyJointHandle,
    /// Prismatic impulse joints of the fingers (on link 7).
    pub finger_joints: [ImpulseJointHandle; 2],
    /// Finger joint frames (at zero opening) in the link-7 frame; fingers move along their +y.
    pub finger_frames: [Pose; 2],
    /// Multibody-internal link ids of links 1..7.
    pub link_ids: [usize; N_JOINTS],
    /// Generalised-velocity (DOF) index of each arm joint.
    pub dof_ids: [usize; N_JOINTS],
    /// Mass of links 1..7 (7 includes the hand) and of the two fingers.
    pub masses: [f32; N_JOINTS + 2],
    /// Inertia tensors about the COM in each body frame (same order as `masses`).
    pub local_inertia: [na::Matrix3<f64>; N_JOINTS + 2],
    /// Centre of mass in each body frame (same order as `masses`).
    pub local_com: [Vector; N_JOINTS + 2],
    /// TCP in the link-7 frame.
    pub tcp_in_link7: Vector,
    /// Hand orientation in the link-7 frame.
    pub hand_in_link7: Rotation,
}

/// Rotation taking a revolute joint's native x axis onto the body's z axis.
fn x_to_z() -> Rotation {
    Rotation::from_rotation_y(-std::f32::consts::FRAC_PI_2)
}

fn mat3_f64(m: Matrix) -> na::Matrix3<f64> {
    let c = m.to_cols_array();
    na::Matrix3::from_column_slice(&c.map(|v| v as f64))
}

impl Robot {
    /// Builds the arm at `base_pose` with joint angles `q` (fingers open).
    pub fn build(
        bodies: &mut RigidBodySet,
        colliders: &mut ColliderSet,
        multibodies: &mut MultibodyJointSet,
        impulse_joints: &mut ImpulseJointSet,
        base_pose: Pose,
        q: &[f32; N_JOINTS],
    ) -> Robot {
        let robot_groups = InteractionGroups::new(
            GROUP_ROBOT,
            GROUP_STATIC | GROUP_OBJECT,
            InteractionTestMode::And,
        );
        let base = bodies.insert(
            RigidBodyBuilder::fixed()
                .pose(base_pose)
                .additional_mass_properties(mass_props(&LINK0)),
        );
        let hand_pose = Pose::from_parts(Vector::from(HAND_POS), quat_wxyz(HAND_QUAT));
        let mut links = [base; N_JOINTS];
        let mut parent = base;
        let mut masses = [0.0f32; N_JOINTS + 2];
        let mut local_inertia = [na::Matrix3::<f64>::zeros(); N_JOINTS + 2];
        let mut local_com = [Vector::ZERO; N_JOINTS + 2];
        let mut mb_handle = None;
        for (i, spec) in LINKS.iter().enumerate() {
            let mut mp = mass_props(&spec.inertial);
            if i == N_JOINTS - 1 {
                mp += mass_props(&HAND).transform_by(&hand_pose);
            }
            masses[i] = mp.mass();
            local_inertia[i] = rot_inertia(&mp);
            local_com[i] = mp.local_com;
            let body = bodies.insert(
                RigidBodyBuilder::dynamic()
                    .additional_mass_properties(mp)
                    .can_sleep(false),
            );
            let frame1 = Pose::from_parts(Vector::from(spec.pos), quat_wxyz(spec.quat) * x_to_z());
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_REVOLUTE_AXES)
                .local_frame1(frame1)
                .local_frame2(Pose::from_rotation(x_to_z()))
                .limits(JointAxis::AngX, JOINT_RANGES[i])
                .contacts_enabled(false)
                .build();
            let h = multibodies.insert(parent, body, joint, true);
            mb_handle = mb_handle.or(h);
            links[i] = body;
            parent = body;
        }
        let link7 = links[N_JOINTS - 1];
        // Approximate link volumes (capsules between the joint anchors, in each link's frame),
        // so a faulty arm hits the table or the door instead of passing through them.
        for (i, (a, b, r)) in LINK_CAPSULES.iter().enumerate() {
            colliders.insert_with_parent(
                ColliderBuilder::capsule_from_endpoints(Vector::from(*a), Vector::from(*b), *r)
                    .density(0.0)
                    .friction(0.5)
                    .collision_groups(robot_groups),
                links[i],
                bodies,
            );
        }
        // Hand colliders (density 0: inertials are set explicitly above).
        let hand_shapes = [
            // palm block
            (Vector::new(0.0, 0.0, 0.03), Vector::new(0.025, 0.1, 0.025)),
        ];
        for (c, he) in hand_shapes {
            colliders.insert_with_parent(
                ColliderBuilder::cuboid(he.x, he.y, he.z)
                    .position(hand_pose * Pose::from_translation(c))
                    .density(0.0)
                    .friction(1.0)
                    .collision_groups(robot_groups),
                link7,
                bodies,
            );
        }
        let mb_handle = mb_handle.expect("multibody insertion of a fresh chain cannot fail");
        let mut link_ids = [0usize; N_JOINTS];
        for (i, h) in links.iter().enumerate() {
            link_ids[i] = multibodies
                .rigid_body_link(*h)
                .expect("robot body belongs to the multibody")
                .id;
        }
        let mut dof_ids = [0usize; N_JOINTS];
        let link7_pose;
        // Rapier computes mass properties lazily (at the first step); do it now so the first
        // Jacobians use the right centres of mass.
        for h in std::iter::once(base).chain(links) {
            if let Some(rb) = bodies.get_mut(h) {
                rb.recompute_mass_properties_from_colliders(colliders);
            }
        }
        {
            let (mb, _) = multibodies
                .get_mut(mb_handle)
                .expect("robot multibody exists");
            mb.set_self_contacts_enabled(false);
            // Resolves the fixed root (drops its 6 free DOFs) so assembly ids are final.
            mb.forward_kinematics(bodies, true);
            for i in 0..N_JOINTS {
                dof_ids[i] = mb.link(link_ids[i]).expect("link").assembly_id();
                mb.damping_mut()[dof_ids[i]] = JOINT_DAMPING[i];
                mb.armature_mut()[dof_ids[i]] = JOINT_ARMATURE[i];
            }
            let mut disp = vec![0.0f32; mb.ndofs()];
            for i in 0..N_JOINTS {
                disp[dof_ids[i]] = q[i];
            }
            mb.apply_displacements(&disp);
            mb.forward_kinematics(bodies, true);
            mb.update_rigid_bodies(bodies, true);
            link7_pose = *mb
                .link(link_ids[N_JOINTS - 1])
                .expect("link7")
                .local_to_world();
        }
        // Fingers: separate bodies on prismatic impulse joints to link 7 (kept out of the
        // multibody: each contact on a multibody link costs an M⁻¹ solve, and the fingers carry
        // most contacts). Left moves along +y of the hand, right along −y (rotated π about z).
        let mut fingers = [base; 2];
        let mut finger_joints = Vec::with_capacity(2);
        let mut finger_frames = [Pose::IDENTITY; 2];
        let rz90 = Pose::from_rotation(Rotation::from_rotation_z(std::f32::consts::FRAC_PI_2));
        for (k, rot) in [
            Rotation::IDENTITY,
            Rotation::from_rotation_z(std::f32::consts::PI),
        ]
        .into_iter()
        .enumerate()
        {
            let mp = MassProperties::new(Vector::new(0.0, 0.01, 0.03), FINGER_MASS, FINGER_INERTIA);
            masses[N_JOINTS + k] = FINGER_MASS;
            local_inertia[N_JOINTS + k] = rot_inertia(&mp);
            local_com[N_JOINTS + k] = mp.local_com;
            // finger body frame at hand z = 0.0584; pad inner face at finger y = 0.
            let frame = hand_pose * Pose::from_parts(Vector::new(0.0, 0.0, 0.0584), rot);
            finger_frames[k] = frame;
            let open = frame * Pose::from_translation(Vector::new(0.0, FINGER_RANGE[1], 0.0));
            let body = bodies.insert(
                RigidBodyBuilder::dynamic()
                    .pose(link7_pose * open)
                    .additional_mass_properties(mp)
                    .can_sleep(false),
            );
            let joint = GenericJointBuilder::new(JointAxesMask::LOCKED_PRISMATIC_AXES)
                .local_frame1(frame * rz90)
                .local_frame2(rz90)
                .limits(JointAxis::LinX, FINGER_RANGE)
                .motor_model(JointAxis::LinX, MotorModel::ForceBased)
                .motor_velocity(JointAxis::LinX, 0.0, FINGER_MOTOR_DAMPING)
                .motor_max_force(JointAxis::LinX, FINGER_FORCE)
                .contacts_enabled(false)
                .build();
            finger_joints.push(impulse_joints.insert(link7, body, joint, true));
            // Finger pad (inner face at y = 0), centred on the TCP height.
            colliders.insert_with_parent(
                ColliderBuilder::cuboid(0.01, 0.006, 0.012)
                    .translation(Vector::new(0.0, 0.006, 0.045))
                    .density(0.0)
                    .friction(1.5)
                    .collision_groups(robot_groups),
                body,
                bodies,
            );
            if let Some(rb) = bodies.get_mut(body) {
                rb.recompute_mass_properties_from_colliders(colliders);
            }
            fingers[k] = body;
        }
        Robot {
            base,
            links,
            fingers,
            finger_joints: [finger_joints[0], finger_joints[1]],
            finger_frames,
            mb_handle,
            link_ids,
            dof_ids,
            masses,
            local_inertia,
            local_com,
            tcp_in_link7: hand_pose.transform_point(Vector::from(TCP_IN_HAND)),
            hand_in_link7: hand_pose.rotation,
        }
    }
}

/// Kinematic and dynamic state of the arm at one instant (f64, arm joints only).
#[derive(Clone, Debug)]
pub struct ArmState {
    /// Joint angles (rad).
    pub q: [f64; N_JOINTS],
    /// Joint velocities (rad/s).
    pub qd: [f64; N_JOINTS],
    /// Finger positions (m) and velocities (m/s).
    pub fingers: [f64; 4],
    /// Joint-space mass matrix (arm block of the full matrix, armature included).
    pub m: na::SMatrix<f64, N_JOINTS, N_JOINTS>,
    /// TCP Jacobian: rows 0–2 linear, 3–5 angular (world frame).
    pub j: na::SMatrix<f64, 6, N_JOINTS>,
    /// Joint torques that cancel gravity (including hand and fingers).
    pub gravity: [f64; N_JOINTS],
    /// TCP position (world).
    pub eef_pos: na::Vector3<f64>,
    /// Hand orientation (world), columns = hand axes.
    pub eef_rot: na::Matrix3<f64>,
    /// TCP twist [v; ω] (world).
    pub eef_vel: na::Vector6<f64>,
    /// World origins of the link frames 1..7 (each joint's anchor).
    pub joint_pos: [Vector; N_JOINTS],
}

fn v64(v: Vector) -> na::Vector3<f64> {
    na::Vector3::new(v.x as f64, v.y as f64, v.z as f64)
}

fn rot64(r: Rotation) -> na::Matrix3<f64> {
    let m = Matrix::from_quat(r);
    mat3_f64(m)
}

impl Robot {
    /// Reads q, q̇, M, the TCP Jacobian and the gravity torques from the multibody.
    /// Jacobians must be current (after a `step` or `forward_kinematics`).
    pub fn arm_state(&self, bodies: &RigidBodySet, multibodies: &MultibodyJointSet) -> ArmState {
        let (mb, _) = multibodies.get(self.mb_handle).expect("robot multibody");
        let n = mb.ndofs();
        let vel = mb.generalized_velocity();
        let mut q = [0.0; N_JOINTS];
        let mut qd = [0.0; N_JOINTS];
        let mut joint_pos = [Vector::ZERO; N_JOINTS];
        for i in 0..N_JOINTS {
            let link = mb.link(self.link_ids[i]).expect("link");
            q[i] = link.joint().coords()[3] as f64;
            qd[i] = vel[self.dof_ids[i]] as f64;
            joint_pos[i] = link.local_to_world().translation;
        }
        let l7 = *mb
            .link(self.link_ids[N_JOINTS - 1])
            .expect("link7")
            .local_to_world();
        let rb7 = &bodies[self.links[N_JOINTS - 1]];
        let mut fingers = [0.0; 4];
        for k in 0..2 {
            let fb = &bodies[self.fingers[k]];
            let frame = l7 * self.finger_frames[k];
            let axis = frame.rotation * Vector::Y;
            let p = fb.translation();
            fingers[k] = (p - frame.translation).dot(axis) as f64;
            let v_rel = fb.linvel() - rb7.velocity_at_point(p);
            fingers[2 + k] = v_rel.dot(axis) as f64;
        }
        // M = Σ Jᵢᵀ diag(mᵢ I, Iᵢ) Jᵢ over the arm columns (fingers ride on link 7).
        let mut m = na::SMatrix::<f64, N_JOINTS, N_JOINTS>::zeros();
        let mut gravity = [0.0; N_JOINTS];
        let mut jl = na::SMatrix::<f64, 3, N_JOINTS>::zeros();
        let mut ja = na::SMatrix::<f64, 3, N_JOINTS>::zeros();
        let mut tcp_j = na::SMatrix::<f64, 6, N_JOINTS>::zeros();
        for li in 0..N_JOINTS + 2 {
            // Fingers (li = 7, 8) count as rigidly attached to link 7 at their current pose.
            let link_id = self.link_ids[li.min(N_JOINTS - 1)];
            let bj = mb.body_jacobian(link_id);
            debug_assert_eq!(bj.ncols(), n);
            for (c, &d) in self.dof_ids.iter().enumerate() {
                for r in 0..3 {
                    jl[(r, c)] = bj[(r, d)] as f64;
                    ja[(r, c)] = bj[(r + 3, d)] as f64;
                }
            }
            let pose = if li < N_JOINTS {
                *mb.link(link_id).expect("link").local_to_world()
            } else {
                let fpose = *bodies[self.fingers[li - N_JOINTS]].position();
                let com7 = l7.transform_point(self.local_com[N_JOINTS - 1]);
                let r = v64(fpose.transform_point(self.local_com[li]) - com7);
                jl -= r.cross_matrix() * ja;
                fpose
            };
            let rw = rot64(pose.rotation);
            let iw = rw * self.local_inertia[li] * rw.transpose();
            let mass = self.masses[li] as f64;
            m += (jl.transpose() * jl) * mass + ja.transpose() * iw * ja;
            for c in 0..N_JOINTS {
                gravity[c] += mass * GRAVITY * jl[(2, c)];
            }
            if li == N_JOINTS - 1 {
                let com = pose.transform_point(self.local_com[li]);
                let p = pose.transform_point(self.tcp_in_link7);
                let r = v64(p - com);
                // v_p = v_com + ω × r = v_com − [r]× ω
                let rx = r.cross_matrix();
                let jp = jl - rx * ja;
                tcp_j.fixed_view_mut::<3, N_JOINTS>(0, 0).copy_from(&jp);
                tcp_j.fixed_view_mut::<3, N_JOINTS>(3, 0).copy_from(&ja);
            }
        }
        for i in 0..N_JOINTS {
            m[(i, i)] += mb.armature()[self.dof_ids[i]] as f64;
        }
        let m = (m + m.transpose()) * 0.5;
        let eef_pos = v64(l7.transform_point(self.tcp_in_link7));
        let eef_rot = rot64(l7.rotation * self.hand_in_link7);
        let qdv = na::SVector::<f64, N_JOINTS>::from_column_slice(&qd);
        let eef_vel = tcp_j * qdv;
        ArmState {
            q,
            qd,
            fingers,
            m,
            j: tcp_j,
            gravity,
            eef_pos,
            eef_rot,
            eef_vel,
            joint_pos,
        }
    }

    /// Sets the finger motors from the gripper command `grip` ∈ [−1, 1] (+1 closes at
    /// [`FINGER_SPEED`], force-limited to [`FINGER_FORCE`]).
    pub fn set_grip(&self, impulse_joints: &mut ImpulseJointSet, grip: f32) {
        let v = -grip.clamp(-1.0, 1.0) * FINGER_SPEED;
        for h in self.finger_joints {
            if let Some(j) = impulse_joints.get_mut(h, true) {
                j.data
                    .set_motor_velocity(JointAxis::LinX, v, FINGER_MOTOR_DAMPING)
                    .set_motor_max_force(JointAxis::LinX, FINGER_FORCE);
            }
        }
    }

    /// Applies joint torques `tau` (Nm) as equal and opposite link torques about each joint
    /// axis. Clears the previous step's user forces.
    ///
    /// Also applies the finger coupling (MuJoCo's Panda has an equality `finger_joint1 =
    /// finger_joint2`): a spring-damper on the opening difference, with its reaction on link 7.
    pub fn apply_torques(
        &self,
        bodies: &mut RigidBodySet,
        tau: &[f32; N_JOINTS],
        state: &ArmState,
    ) {
        for h in self.links.iter().chain(self.fingers.iter()) {
            let rb = &mut bodies[*h];
            rb.reset_forces(false);
            rb.reset_torques(false);
        }
        for i in 0..N_JOINTS {
            let axis = bodies[self.links[i]].position().rotation * Vector::Z;
            let t = axis * tau[i];
            bodies[self.links[i]].add_torque(t, false);
            if i > 0 {
                bodies[self.links[i - 1]].add_torque(-t, false);
            }
        }
        let d = (state.fingers[0] - state.fingers[1]) as f32;
        let dv = (state.fingers[2] - state.fingers[3]) as f32;
        let f = -FINGER_COUPLING_K * d / 2.0 - FINGER_COUPLING_D * dv / 2.0;
        let l7 = *bodies[self.links[N_JOINTS - 1]].position();
        for (k, fk) in [f, -f].into_iter().enumerate() {
            let axis = l7.rotation * (self.finger_frames[k].rotation * Vector::Y);
            let fb = &mut bodies[self.fingers[k]];
            let com = fb.center_of_mass();
            fb.add_force(axis * fk, false);
            bodies[self.links[N_JOINTS - 1]].add_force_at_point(-axis * fk, com, false);
        }
    }
}

fn rot_inertia(mp: &MassProperties) -> na::Matrix3<f64> {
    mat3_f64(mp.reconstruct_inertia_matrix())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn world() -> (RigidBodySet, ColliderSet, MultibodyJointSet, Robot) {
        let mut b = RigidBodySet::new();
        let mut c = ColliderSet::new();
        let mut m = MultibodyJointSet::new();
        let mut ij = ImpulseJointSet::new();
        let r = Robot::build(
            &mut b,
            &mut c,
            &mut m,
            &mut ij,
            Pose::IDENTITY,
            &[0.0; N_JOINTS],
        );
        (b, c, m, r)
    }

    #[test]
    fn zero_pose_flange_matches_dh() {
        // At q = 0 the flange (link7 origin + 0.107 z) sits at x = 0.088, z = 0.333+0.316+0.384-0.107.
        let (b, _c, _m, r) = world();
        let p7 = b[r.links[6]].position();
        let flange = p7.transform_point(Vector::new(0.0, 0.0, 0.107));
        assert!((flange.x - 0.088).abs() < 1e-4, "{flange:?}");
        assert!(flange.y.abs() < 1e-4, "{flange:?}");
        assert!(
            (flange.z - (0.333 + 0.316 + 0.384 - 0.107)).abs() < 1e-4,
            "{flange:?}"
        );
    }

    /// Modified-DH forward kinematics (Craig), independent of the multibody: frame origins.
    fn dh_origins(q: &[f32; N_JOINTS]) -> Vec<na::Vector3<f64>> {
        let a = [0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088];
        let d = [0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0];
        let h = std::f64::consts::FRAC_PI_2;
        let alpha = [0.0, -h, h, h, -h, h, h];
        let mut t = na::Isometry3::<f64>::identity();
        let mut out = Vec::new();
        for i in 0..N_JOINTS {
            let step = na::Isometry3::rotation(na::Vector3::x() * alpha[i])
                * na::Isometry3::translation(a[i], 0.0, 0.0)
                * na::Isometry3::rotation(na::Vector3::z() * q[i] as f64)
                * na::Isometry3::translation(0.0, 0.0, d[i]);
            t *= step;
            out.push(t.translation.vector);
        }
        out
    }

    #[test]
    fn link_origins_match_modified_dh() {
        let q = [0.3, -0.5, 0.7, -1.9, 0.4, 1.8, -0.6];
        let mut b = RigidBodySet::new();
        let mut c = ColliderSet::new();
        let mut m = MultibodyJointSet::new();
        let mut ij = ImpulseJointSet::new();
        let r = Robot::build(&mut b, &mut c, &mut m, &mut ij, Pose::IDENTITY, &q);
        let s = r.arm_state(&b, &m);
        for (i, p) in dh_origins(&q).iter().enumerate() {
            let got = s.joint_pos[i];
            let err = ((got.x as f64 - p.x).powi(2)
                + (got.y as f64 - p.y).powi(2)
                + (got.z as f64 - p.z).powi(2))
            .sqrt();
            assert!(err < 1e-4, "joint {} at {got:?}, DH says {p:?}", i + 1);
            assert!((s.q[i] - q[i] as f64).abs() < 1e-5);
        }
    }

    #[test]
    fn jacobian_matches_finite_difference() {
        // The TCP Jacobian from the multibody must agree with moving one joint a little.
        let q0 = [0.1, 0.4, -0.2, -2.0, 0.3, 2.2, 0.5];
        let tcp = |q: &[f32; N_JOINTS]| {
            let mut b = RigidBodySet::new();
            let mut c = ColliderSet::new();
            let mut m = MultibodyJointSet::new();
            let mut ij = ImpulseJointSet::new();
            let r = Robot::build(&mut b, &mut c, &mut m, &mut ij, Pose::IDENTITY, q);
            r.arm_state(&b, &m)
        };
        let s0 = tcp(&q0);
        let h = 1e-3f32;
        for j in 0..N_JOINTS {
            let mut q = q0;
            q[j] += h;
            let s1 = tcp(&q);
            let fd = (s1.eef_pos - s0.eef_pos) / h as f64;
            let jc = s0.j.fixed_view::<3, 1>(0, j).into_owned();
            assert!(
                (fd - jc).norm() < 2e-3 * (1.0 + jc.norm()),
                "joint {j}: fd {fd:?} vs J {jc:?}"
            );
        }
        // M is symmetric positive definite.
        assert!((s0.m - s0.m.transpose()).norm() < 1e-9);
        assert!(na::Cholesky::new(s0.m).is_some());
    }

    #[test]
    fn mass_matrix_predicts_acceleration() {
        // From rest without gravity, τ = M·a must produce q̈ ≈ a in Rapier (fingers included).
        let q0 = [0.2, 0.3, -0.1, -2.2, 0.2, 2.4, 0.7];
        let mut b = RigidBodySet::new();
        let mut c = ColliderSet::new();
        let mut m = MultibodyJointSet::new();
        let mut ij = ImpulseJointSet::new();
        let r = Robot::build(&mut b, &mut c, &mut m, &mut ij, Pose::IDENTITY, &q0);
        let s = r.arm_state(&b, &m);
        let a =
            na::SVector::<f64, N_JOINTS>::from_column_slice(&[1.0, -0.5, 0.8, 0.6, -1.0, 1.2, 2.0]);
        let tau = s.m * a;
        let tau32: [f32; N_JOINTS] = std::array::from_fn(|i| tau[i] as f32);
        r.apply_torques(&mut b, &tau32, &s);
        let params = IntegrationParameters {
            dt: 1e-3,
            num_solver_iterations: 1,
            ..IntegrationParameters::default()
        };
        let mut pipeline = PhysicsPipeline::new();
        pipeline.step(
            Vector::ZERO,
            &params,
            &mut IslandManager::new(),
            &mut BroadPhaseBvh::new(),
            &mut NarrowPhase::new(),
            &mut b,
            &mut c,
            &mut ij,
            &mut m,
            &mut SoftBodySet::new(),
            &mut CCDSolver::new(),
            &(),
            &(),
        );
        let s1 = r.arm_state(&b, &m);
        for i in 0..N_JOINTS {
            let acc = s1.qd[i] / 1e-3;
            assert!(
                (acc - a[i]).abs() < 0.05 * a.amax(),
                "joint {}: q̈ {acc} vs {}",
                i + 1,
                a[i]
            );
        }
    }

    #[test]
    fn masses_and_dofs() {
        let (_b, _c, m, r) = world();
        let total: f32 = r.masses.iter().sum();
        let expect: f32 =
            LINKS.iter().map(|l| l.inertial.mass).sum::<f32>() + HAND.mass + 2.0 * FINGER_MASS;
        assert!((total - expect).abs() < 1e-4, "{total} vs {expect}");
        let (mb, _) = m.get(r.mb_handle).unwrap();
        assert_eq!(mb.ndofs(), N_JOINTS);
        let mut d = r.dof_ids.to_vec();
        d.sort();
        assert_eq!(d, (0..N_JOINTS).collect::<Vec<_>>());
    }
}
