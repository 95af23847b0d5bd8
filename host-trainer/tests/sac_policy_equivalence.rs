//! sim-host's candle-free `SacPolicy` against host-trainer's SAC actor on the shipped policies:
//! the same deterministic actions on observations of real Door and Lift episodes, and the same
//! success when each drives a whole episode.

use std::path::{Path, PathBuf};

use host_trainer::collect::run_one;
use host_trainer::controller::Controller;
use host_trainer::sac::SacController;
use sim_host::policy::{policy_path, SacPolicy};
use sim_host::scripted::run_episode_with;
use sim_host::{Env, EnvConfig, FaultKind, FaultSpec, Task};

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models")
}

/// Both implementations of the policy of `task`.
fn both(task: Task) -> (SacController, SacPolicy) {
    let path = policy_path(&models(), task);
    let trainer = SacController::load(&path).unwrap_or_else(|e| panic!("{e:#}"));
    let plain = SacPolicy::load_for(&path, task).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(trainer.obs_dim(), plain.obs_dim());
    (trainer, plain)
}

/// The observations of episodes driven by host-trainer's controller: fault-free ones and one
/// with the elbow stuck, so the policy also sees states it was not trained on.
fn observations(task: Task, ctl: &mut SacController) -> Vec<Vec<f32>> {
    let mut env = Env::new(EnvConfig::new(task)).unwrap();
    let faults = [
        (0, None),
        (1, None),
        (2, Some(FaultSpec::new(FaultKind::StuckAtZero, vec![3], 3))),
    ];
    let mut out = Vec::new();
    for (seed, fault) in faults {
        let mut obs = env.reset_with_fault(seed, fault).unwrap();
        loop {
            let a = ctl.try_act(&obs).unwrap();
            out.push(obs);
            let s = env.step(&a);
            obs = s.obs;
            if s.done {
                break;
            }
        }
    }
    out
}

#[test]
fn deterministic_actions_agree_on_real_episodes() {
    for task in Task::ALL {
        let (mut trainer, plain) = both(task);
        let obs = observations(task, &mut trainer);
        assert!(obs.len() >= 300, "{} observations", obs.len());
        let mut worst = 0.0f32;
        for o in &obs {
            let a = trainer.try_act(o).unwrap();
            let b = plain.mean_action(o).unwrap();
            for (x, y) in a.iter().zip(&b) {
                worst = worst.max((x - y).abs());
            }
        }
        assert!(
            worst <= 1e-5,
            "{}: largest action difference {worst:e} over {} observations",
            task.name(),
            obs.len()
        );
    }
}

#[test]
fn a_whole_episode_succeeds_alike() {
    for task in Task::ALL {
        let (mut trainer, plain) = both(task);
        let mut env = Env::new(EnvConfig::new(task)).unwrap();
        for seed in [5, 6] {
            let by_trainer = run_one(&mut env, &mut trainer, seed, None).unwrap();
            let by_plain =
                run_episode_with(&mut env, seed, None, |e| plain.act(e).unwrap(), |_, _| {})
                    .unwrap();
            assert_eq!(
                by_trainer.final_success(),
                by_plain.success,
                "{} seed {seed}",
                task.name()
            );
        }
        assert!(trainer.name().starts_with("sac:"));
    }
}
