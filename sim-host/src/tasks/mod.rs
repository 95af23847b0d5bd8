//! The task registry: [`Task`] lists the tasks once, and each task keeps its objects, success,
//! shaped reward, observation part and scripted waypoints in its own file, as robosuite keeps
//! `door.py` and `lift.py`.

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

pub mod door;
pub mod lift;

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

    /// Length of the task's part of the controller observation, after the robot's.
    pub fn object_obs_dim(self) -> usize {
        match self {
            Task::Door => door::OBJECT_OBS_DIM,
            Task::Lift => lift::OBJECT_OBS_DIM,
        }
    }
}

impl std::str::FromStr for Task {
    type Err = crate::error::UnknownName;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.to_ascii_lowercase();
        Task::ALL
            .into_iter()
            .find(|t| t.name() == key)
            .ok_or_else(|| {
                let names: Vec<&str> = Task::ALL.iter().map(|t| t.name()).collect();
                crate::error::UnknownName {
                    what: "task",
                    name: key,
                    expected: names.join(" or "),
                }
            })
    }
}

/// The task objects a world holds, one variant per [`Task`].
pub(crate) enum Objects {
    Lift(lift::Cube),
    Door(door::Door),
}

impl Objects {
    /// World position of the task's target: the cube centre (Lift) or the handle grasp point
    /// (Door).
    pub(crate) fn target(&self, bodies: &RigidBodySet) -> Vector {
        match self {
            Objects::Lift(c) => c.position(bodies),
            Objects::Door(d) => d.handle_position(bodies),
        }
    }

    /// (success, progress) by the paper's bars: the cube's lift height or the hinge angle.
    pub(crate) fn success(
        &self,
        bodies: &RigidBodySet,
        multibodies: &MultibodyJointSet,
    ) -> (bool, f32) {
        match self {
            Objects::Lift(c) => lift::success(c, bodies),
            Objects::Door(d) => door::success(d, multibodies),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn task_parse() {
        assert_eq!("Door".parse::<Task>(), Ok(Task::Door));
        assert_eq!(
            "x".parse::<Task>().map_err(|e| e.to_string()),
            Err("unknown task 'x' (expected door or lift)".to_string())
        );
        for task in Task::ALL {
            assert_eq!(task.name().parse::<Task>(), Ok(task));
        }
    }
}
