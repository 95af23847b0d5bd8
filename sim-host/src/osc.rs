//! Operational-space pose controller, as robosuite's `OSC_POSE`.
//!
//! τ = Jₚᵀ Λₚ (kp·e_p − kd·v) + Jₒᵀ Λₒ (kp·e_o − kd·ω) + g(q) + Nᵀ M (kp_null (q₀ − q) − kd_null q̇),
//! with kd = 2·√kp (critical damping), Λₚ = (Jₚ M⁻¹ Jₚᵀ)⁻¹, Λₒ likewise (robosuite's default
//! `uncouple_pos_ori`), N = I − J̄ J, J̄ = M⁻¹ Jᵀ Λ. The goal is set once per control step from
//! the action's 6-D delta (scaled to the output limits); torques are recomputed every physics step.

use rapier3d::na;
use serde::{Deserialize, Serialize};

use crate::robot::{ArmState, N_JOINTS};

/// OSC gains and limits (robosuite defaults).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OscConfig {
    /// Position and orientation stiffness.
    pub kp: f64,
    /// Damping ratio (kd = 2·ratio·√kp).
    pub damping_ratio: f64,
    /// Nullspace joint stiffness.
    pub kp_null: f64,
    /// Maximum position delta per control step (m) at |action| = 1.
    pub max_pos_delta: f64,
    /// Maximum rotation delta per control step (rad) at |action| = 1.
    pub max_rot_delta: f64,
}

impl Default for OscConfig {
    fn default() -> Self {
        OscConfig {
            kp: 150.0,
            damping_ratio: 1.0,
            kp_null: 10.0,
            max_pos_delta: 0.05,
            max_rot_delta: 0.5,
        }
    }
}

/// The controller's goal and nullspace posture.
#[derive(Clone, Debug)]
pub struct Osc {
    cfg: OscConfig,
    goal_pos: na::Vector3<f64>,
    goal_rot: na::Matrix3<f64>,
    q_null: [f64; N_JOINTS],
}

type M7 = na::SMatrix<f64, N_JOINTS, N_JOINTS>;

fn inv3(m: &na::Matrix3<f64>) -> na::Matrix3<f64> {
    m.try_inverse().unwrap_or_else(|| {
        m.pseudo_inverse(1e-9)
            .unwrap_or_else(|_| na::Matrix3::zeros())
    })
}

/// robosuite's `orientation_error`: ½ Σ cᵢ × dᵢ over the frame axes.
pub fn orientation_error(
    desired: &na::Matrix3<f64>,
    current: &na::Matrix3<f64>,
) -> na::Vector3<f64> {
    let mut e = na::Vector3::zeros();
    for i in 0..3 {
        e += current.column(i).cross(&desired.column(i));
    }
    e * 0.5
}

impl Osc {
    /// A controller holding the current pose, with the current joints as nullspace posture.
    pub fn new(cfg: OscConfig, state: &ArmState) -> Osc {
        Osc {
            cfg,
            goal_pos: state.eef_pos,
            goal_rot: state.eef_rot,
            q_null: state.q,
        }
    }

    /// Configuration in use.
    pub fn config(&self) -> &OscConfig {
        &self.cfg
    }

    /// Current goal position (world).
    pub fn goal_pos(&self) -> na::Vector3<f64> {
        self.goal_pos
    }

    /// Sets the goal from a 6-D action delta in [−1, 1] (clipped), relative to the current pose.
    pub fn set_goal(&mut self, delta: &[f32; 6], state: &ArmState) {
        let d: [f64; 6] = delta.map(|v| (v as f64).clamp(-1.0, 1.0));
        let dp = na::Vector3::new(d[0], d[1], d[2]) * self.cfg.max_pos_delta;
        let dr = na::Vector3::new(d[3], d[4], d[5]) * self.cfg.max_rot_delta;
        self.goal_pos = state.eef_pos + dp;
        let r = na::Rotation3::from_scaled_axis(dr);
        self.goal_rot = r.matrix() * state.eef_rot;
    }

    /// Joint torques for the current state (before torque-limit clipping).
    pub fn torques(&self, s: &ArmState) -> [f64; N_JOINTS] {
        let kp = self.cfg.kp;
        let kd = 2.0 * self.cfg.damping_ratio * kp.sqrt();
        let e_p = self.goal_pos - s.eef_pos;
        let e_o = orientation_error(&self.goal_rot, &s.eef_rot);
        let v = s.eef_vel.fixed_rows::<3>(0).into_owned();
        let w = s.eef_vel.fixed_rows::<3>(3).into_owned();
        let f = e_p * kp - v * kd;
        let t = e_o * kp - w * kd;

        let m_inv: M7 = match na::Cholesky::new(s.m) {
            Some(ch) => ch.inverse(),
            None => s.m.try_inverse().unwrap_or_else(M7::identity),
        };
        let jp = s.j.fixed_rows::<3>(0).into_owned();
        let jo = s.j.fixed_rows::<3>(3).into_owned();
        let lam_p = inv3(&(jp * m_inv * jp.transpose()));
        let lam_o = inv3(&(jo * m_inv * jo.transpose()));
        let wrench_f = lam_p * f;
        let wrench_t = lam_o * t;
        let mut tau = jp.transpose() * wrench_f + jo.transpose() * wrench_t;

        // Nullspace posture term.
        let lam_full_inv = s.j * m_inv * s.j.transpose();
        let lam_full = lam_full_inv.try_inverse().unwrap_or_else(|| {
            lam_full_inv
                .pseudo_inverse(1e-9)
                .unwrap_or_else(|_| na::Matrix6::zeros())
        });
        let j_bar = m_inv * s.j.transpose() * lam_full;
        let null = M7::identity() - j_bar * s.j;
        let kd_null = 2.0 * self.cfg.kp_null.sqrt();
        let mut qerr = na::SVector::<f64, N_JOINTS>::zeros();
        for i in 0..N_JOINTS {
            qerr[i] = self.cfg.kp_null * (self.q_null[i] - s.q[i]) - kd_null * s.qd[i];
        }
        tau += null.transpose() * (s.m * qerr);

        let mut out = [0.0; N_JOINTS];
        for i in 0..N_JOINTS {
            out[i] = tau[i] + s.gravity[i];
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_error_is_small_angle_axis() {
        let cur = na::Matrix3::identity();
        let des = *na::Rotation3::from_scaled_axis(na::Vector3::new(0.0, 0.0, 0.1)).matrix();
        let e = orientation_error(&des, &cur);
        assert!((e.z - 0.1f64.sin()).abs() < 1e-9, "{e:?}");
        assert!(e.x.abs() < 1e-12 && e.y.abs() < 1e-12);
    }
}
