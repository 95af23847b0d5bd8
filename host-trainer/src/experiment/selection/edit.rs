//! The synthetic anomalies of the selection criterion: a normal episode's observations edited
//! from a step t₀ on, at a configured severity ([`Edit`]: a mix with another normal episode, a
//! time warp). No torque is touched and no fault of the fault library is imitated.

use serde::{Deserialize, Serialize};

use crate::dataset::Episode;
use crate::error::ConfigError;

/// A synthetic anomaly made from a normal episode from step t₀ on (no torque, no sensor fault
/// of the fault library), at a configured severity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "edit", rename_all = "snake_case", deny_unknown_fields)]
pub enum Edit {
    /// o_t := (1 − w)·o_t + w·(the donor episode's o_t): w = 1 jumps onto another normal
    /// trajectory; w < 1 lands between two normal states, off the arm's manifold.
    Mix {
        /// Weight w ∈ (0, 1] of the donor.
        weight: f64,
    },
    /// o_t := o at t₀ + s·(t − t₀) (linear interpolation, the last one held): the maneuver at
    /// s times its speed.
    TimeWarp {
        /// Speed factor s > 1.
        speed: f64,
    },
}

impl Edit {
    /// The edits of the criterion, from strong to faint, so that it does not saturate: a jump
    /// onto another trajectory, a blend half-way and a fifth of the way, the maneuver at double
    /// and at 1.25 × speed.
    pub const DEFAULT: [Edit; 5] = [
        Edit::Mix { weight: 1.0 },
        Edit::Mix { weight: 0.5 },
        Edit::Mix { weight: 0.2 },
        Edit::TimeWarp { speed: 2.0 },
        Edit::TimeWarp { speed: 1.25 },
    ];

    /// Name in records (`mix_0.5`, `time_warp_2`).
    pub fn name(self) -> String {
        match self {
            Edit::Mix { weight } => format!("mix_{weight}"),
            Edit::TimeWarp { speed } => format!("time_warp_{speed}"),
        }
    }

    /// Checks the severity is usable.
    pub fn validate(self) -> Result<(), ConfigError> {
        match self {
            Edit::Mix { weight } if !(weight > 0.0 && weight <= 1.0) => Err(ConfigError::domain(
                format!("selection.edits: a mix weight must be in (0, 1], got {weight}"),
            )),
            Edit::TimeWarp { speed } if !(speed.is_finite() && speed > 1.0) => {
                Err(ConfigError::domain(format!(
                    "selection.edits: a time-warp speed must be finite and > 1, got {speed}"
                )))
            }
            _ => Ok(()),
        }
    }

    /// `ep` edited from step `t0` on, with `donor` another normal episode.
    pub fn apply(self, ep: &Episode, donor: &Episode, t0: usize) -> Episode {
        let mut out = ep.clone();
        let n = ep.exo.len();
        let donor_at = |t: usize| donor.exo.get(t).or(donor.exo.last()).copied();
        for t in t0..n {
            let edited = match self {
                Edit::Mix { weight } => donor_at(t).map(|d| {
                    let w = weight as f32;
                    let mut o = ep.exo[t];
                    o.iter_mut()
                        .zip(d)
                        .for_each(|(a, b)| *a = (1.0 - w) * *a + w * b);
                    o
                }),
                Edit::TimeWarp { speed } => {
                    let at = t0 as f64 + speed * (t - t0) as f64;
                    let i = at.floor() as usize;
                    let f = (at - at.floor()) as f32;
                    match (ep.exo.get(i), ep.exo.get(i + 1)) {
                        (Some(&a), _) if f == 0.0 => Some(a),
                        (Some(&a), Some(b)) => {
                            let mut o = a;
                            o.iter_mut().zip(b).for_each(|(x, y)| *x += f * (*y - *x));
                            Some(o)
                        }
                        _ => ep.exo.last().copied(),
                    }
                }
            };
            if let Some(o) = edited {
                out.exo[t] = o;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn edits_change_only_steps_from_t0() {
        let task = crate::synthetic::SyntheticTask::default();
        let eps = task.normal(2, 0);
        let (a, b) = (&eps[0], &eps[1]);
        for edit in Edit::DEFAULT {
            edit.validate().unwrap();
            let e = edit.apply(a, b, 3);
            assert_eq!(&e.exo[..3], &a.exo[..3], "{edit:?}");
            assert_ne!(&e.exo[3..], &a.exo[3..], "{edit:?}");
            assert!(e.is_normal() && e.actions == a.actions);
        }
        let s = Edit::Mix { weight: 1.0 }.apply(a, b, 3);
        assert_eq!(&s.exo[3..], &b.exo[3..]);
        let w = Edit::TimeWarp { speed: 2.0 }.apply(a, b, 3);
        assert_eq!((w.exo[4], w.exo[5]), (a.exo[5], a.exo[7]));
        let n = a.exo.len();
        assert_eq!(
            w.exo[n - 1],
            a.exo[n - 1],
            "past the end the last one is held"
        );
        let m = Edit::Mix { weight: 0.5 }.apply(a, b, 3);
        assert_eq!(m.exo[3][0], 0.5 * (a.exo[3][0] + b.exo[3][0]));
        let f = Edit::Mix { weight: 0.2 }.apply(a, b, 3);
        assert_eq!(f.exo[3][0], 0.8 * a.exo[3][0] + 0.2 * b.exo[3][0]);
        // 1.25 × speed: step 3 + 4 lands on a.exo[8]; step 3 + 2 half-way between 5 and 6.
        let g = Edit::TimeWarp { speed: 1.25 }.apply(a, b, 3);
        assert_eq!(g.exo[7], a.exo[8]);
        let mid = a.exo[5][0] + 0.5 * (a.exo[6][0] - a.exo[5][0]);
        assert_eq!(g.exo[5][0], mid);
        assert_eq!(
            Edit::DEFAULT.map(Edit::name)[2..4],
            ["mix_0.2", "time_warp_2"]
        );
    }
}
