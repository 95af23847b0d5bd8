//! SAC: configuration, checkpoint/resume determinism, policy files and the controller.
use std::collections::HashMap;

use host_trainer::controller::Controller;
use host_trainer::sac::{
    self, PendulumEnv, Sac, SacConfig, SacController, SacEnv, SimEnv, TrainOptions,
};

fn tiny(total: usize) -> SacConfig {
    SacConfig {
        seed: 7,
        hidden: vec![32, 32],
        batch_size: 32,
        learning_starts: 200,
        total_steps: total,
        eval_every: 400,
        eval_episodes: 1,
        checkpoint_every: 400,
        ..SacConfig::default()
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("sac-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn config_defaults_roundtrip_and_errors() {
    let d = SacConfig::default();
    assert_eq!(
        (d.hidden.clone(), d.batch_size, d.gamma, d.tau, d.actor_lr),
        (vec![256, 256], 256, 0.99, 0.005, 3e-4)
    );
    let back = SacConfig::from_toml_str(&d.to_toml_string()).unwrap();
    assert_eq!(back, d);
    let e = SacConfig::from_toml_str("gamma = 1.5")
        .unwrap_err()
        .to_string();
    assert!(e.contains("gamma"), "{e}");
    let e = SacConfig::from_toml_str("gama = 0.9")
        .unwrap_err()
        .to_string();
    assert!(e.contains("gama"), "{e}");
    let e = SacConfig::from_file(std::path::Path::new("/nonexistent/sac.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot read"), "{e}");
    for f in [
        "sac.toml",
        "sac-door.toml",
        "sac-lift.toml",
        "sac-pendulum.toml",
    ] {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../configs")
            .join(f);
        SacConfig::from_file(&p).unwrap_or_else(|e| panic!("{e}"));
    }
}

fn opts(dir: &std::path::Path, resume: bool) -> TrainOptions {
    TrainOptions {
        run_dir: Some(dir.to_path_buf()),
        resume,
        progress: false,
        policy_meta: HashMap::new(),
        max_seconds: None,
    }
}

#[test]
fn resume_is_bit_identical_to_an_uninterrupted_run() {
    let (a, b) = (tmp("a"), tmp("b"));
    let (mut e1, mut e2) = (PendulumEnv::default(), PendulumEnv::default());
    let (full, ra) = sac::train(&tiny(800), &mut e1, &mut e2, None, &opts(&a, false)).unwrap();
    sac::train(&tiny(400), &mut e1, &mut e2, None, &opts(&b, false)).unwrap();
    // Starting again in a folder with a checkpoint, without --resume, is refused.
    assert!(sac::train(&tiny(800), &mut e1, &mut e2, None, &opts(&b, false)).is_err());
    let (resumed, rb) = sac::train(&tiny(800), &mut e1, &mut e2, None, &opts(&b, true)).unwrap();
    assert_eq!((ra.steps, ra.updates), (rb.steps, rb.updates));
    assert_eq!(ra.updates, 601);
    for ((na, ta), (_, tb)) in full
        .named_tensors()
        .iter()
        .zip(resumed.named_tensors().iter())
    {
        let (va, vb) = (
            ta.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            tb.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert_eq!(va, vb, "{na} differs after resume");
    }
    assert!(a.join("curve.svg").exists() && a.join("best_policy.safetensors").exists());
    let _ = (std::fs::remove_dir_all(&a), std::fs::remove_dir_all(&b));
}

#[test]
fn policy_file_drives_the_door_env_as_a_controller() {
    let cfg = SacConfig {
        hidden: vec![16],
        ..SacConfig::default()
    };
    let mut env = SimEnv::new(sim_host::EnvConfig::new(sim_host::Task::Door)).unwrap();
    let obs = env.reset(3);
    let agent = Sac::new(&cfg, env.obs_dim(), env.act_dim()).unwrap();
    let dir = tmp("policy");
    let path = dir.join("door_policy.safetensors");
    agent
        .save_policy(
            &path,
            HashMap::from([("task".to_string(), "door".to_string())]),
        )
        .unwrap();
    let mut ctl = SacController::load(&path).unwrap();
    assert_eq!(ctl.task(), Some("door"));
    ctl.reset(3);
    let a1 = ctl.act(&obs, &env.env);
    let a2 = ctl.act(&obs, &env.env);
    assert_eq!(a1, a2, "deterministic");
    assert!(a1.iter().all(|v| v.is_finite() && v.abs() <= 1.0));
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    assert_eq!(agent.act(&obs, true, &mut rng).unwrap(), a1.to_vec());
    assert!(ctl.try_act(&obs[..5]).is_err());
    // Missing and corrupt files are clear errors.
    assert!(SacController::load(&dir.join("missing.safetensors")).is_err());
    std::fs::write(dir.join("bad.safetensors"), b"not a safetensors file").unwrap();
    let e = SacController::load(&dir.join("bad.safetensors"))
        .err()
        .unwrap();
    assert!(format!("{e:#}").contains("safetensors"), "{e:#}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn critic_fits_a_fixed_batch() {
    // Gradients flow: repeated updates on one batch shrink the critic loss.
    let cfg = SacConfig {
        hidden: vec![32, 32],
        batch_size: 64,
        ..SacConfig::default()
    };
    let mut agent = Sac::new(&cfg, 3, 1).unwrap();
    let mut buf = host_trainer::sac::ReplayBuffer::new(1000, 3, 1);
    let mut env = PendulumEnv::default();
    let mut o = env.reset(1);
    for i in 0..64 {
        let a = [((i % 7) as f32 / 3.5) - 1.0];
        let s = env.step(&a);
        buf.push(&o, &a, s.reward, &s.obs, false);
        o = s.obs;
    }
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let mut b = host_trainer::sac::buffer::Batch::default();
    buf.sample_into(64, &mut rng, false, &mut b);
    let first = agent.update(&b).unwrap().critic_loss;
    let mut last = first;
    for _ in 0..150 {
        last = agent.update(&b).unwrap().critic_loss;
    }
    assert!(last < 0.5 * first, "critic loss {first} -> {last}");
}
