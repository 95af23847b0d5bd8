//! The known-problem proof (ignored: minutes in release). Run with
//! `cargo test --release -p host-trainer --test sac_pendulum -- --ignored --nocapture`.
use host_trainer::sac::{self, PendulumEnv, SacConfig, TrainOptions};

#[test]
#[ignore]
fn sac_solves_pendulum_within_20k_steps() {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/sac-pendulum.toml");
    let cfg = SacConfig::from_file(&p).unwrap();
    assert!(cfg.total_steps <= 20_000);
    let opts = TrainOptions {
        run_dir: None,
        resume: false,
        progress: false,
        policy_meta: Default::default(),
        max_seconds: None,
    };
    let t0 = std::time::Instant::now();
    let (agent, _) = sac::train(
        &cfg,
        &mut PendulumEnv::default(),
        &mut PendulumEnv::default(),
        None,
        &opts,
    )
    .unwrap();
    let ev = sac::evaluate(
        &agent,
        &mut PendulumEnv::default(),
        20,
        sac::train::FRESH_EVAL_SEED_BASE,
    )
    .unwrap();
    eprintln!(
        "pendulum: mean return {:.1} ± {:.1} in {:.0} s",
        ev.mean_return,
        ev.std_return,
        t0.elapsed().as_secs_f64()
    );
    assert!(ev.mean_return >= -200.0, "mean return {}", ev.mean_return);
}
