//! The experiment end to end on synthetic episodes (no simulator): two rounds, every method,
//! every table, figure and the round-0 detector in the run folder (~3 s in the dev profile).
//! `pipeline_sim_tiny` runs the real pipeline, collection included, on 12 simulated Door
//! episodes per set with the scripted controller, then again to check the files are reused
//! (~8 s in the dev profile).

use std::path::Path;

use host_trainer::dataset::{Episode, FaultInfo, FaultKind};
use host_trainer::experiment::run::{run_experiment, run_pipeline, write_outcome};
use host_trainer::experiment::{PipelineConfig, TaskData};
use host_trainer::synthetic::SyntheticTask;
use sim_host::Task;

fn tiny_config() -> PipelineConfig {
    let mut c = PipelineConfig::quick();
    c.collect.episodes = 40;
    c.protocol.rounds = 2;
    c.protocol.train_episodes = 20;
    c.protocol.val_episodes = 5;
    c.protocol.eval_episodes = 20;
    c.protocol.threads = 2;
    c.avril.train.max_epochs = 4;
    c.lstm_ae.max_epochs = 2;
    c.lstm_ae.hidden = 16;
    c.ocsvm.max_points = 150;
    c
}

fn synthetic(task: Task, task_seed: u64) -> TaskData {
    let gen = SyntheticTask {
        task_seed,
        ..SyntheticTask::default()
    };
    let normal = gen.normal(40, 0);
    let faulty = [FaultKind::StuckAtZero, FaultKind::StuckAtConstant]
        .iter()
        .enumerate()
        .map(|(k, &kind)| {
            let eps: Vec<Episode> = (0..30u64)
                .map(|i| {
                    let joints: Vec<u8> = (0..=(i % 3) as u8).collect();
                    gen.episode(
                        1000 * (k as u64 + 1) + i,
                        Some(FaultInfo {
                            kind,
                            joints,
                            injection_step: 1 + (i % 5) as u32,
                        }),
                    )
                })
                .collect();
            (kind, eps)
        })
        .collect::<Vec<_>>();
    let pair = (gen.episode(1000, None), faulty[0].1[0].clone());
    TaskData {
        task,
        normal,
        faulty,
        trace_pair: Some(pair),
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn check_run_folder(dir: &Path, o: &host_trainer::experiment::run::Outcome, tasks: &[&str]) {
    for f in [
        "auc_a.csv",
        "alarm.csv",
        "delays.csv",
        "summary.csv",
        "results.json",
        "summary.txt",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    for t in tasks {
        let ckpt = dir.join(format!("detector/{t}_avril_beta.safetensors"));
        host_trainer::avril::checkpoint::load(&ckpt).expect("checkpoint loads");
        let blob = std::fs::read(dir.join(format!("detector/{t}_avril_beta_f32.blob"))).unwrap();
        assert!(!blob.is_empty());
        assert!(dir.join(format!("windows/round00_{t}.csv")).is_file());
    }
    if o.figures.iter().all(|f| !f.starts_with("error")) {
        for f in [
            "fig5_auc_boxplot",
            "fig6_prior_ablation",
            "fig3_reward_trace",
        ] {
            assert!(dir.join(format!("{f}.svg")).is_file(), "{f}.svg");
            assert!(dir.join(format!("{f}.png")).is_file(), "{f}.png");
        }
    }
    assert!(o.auc.iter().all(|e| (0.0..=1.0).contains(&e.auc_a)));
    // 4 methods × 2 kinds × 4 joint groups per task.
    assert_eq!(o.summary.len(), tasks.len() * 4 * 2 * 4);
    assert!(o
        .alarm
        .iter()
        .all(|a| (0.0..=1.0).contains(&a.realised_far)));
}

#[test]
fn pipeline_on_synthetic_data_writes_the_run_folder() {
    let cfg = tiny_config();
    let data = [synthetic(Task::Door, 1), synthetic(Task::Lift, 2)];
    let dir = tmp("ht-pipeline-smoke");
    let o = run_experiment(&cfg, &data, Vec::new(), &dir, false).unwrap();
    let text = write_outcome(&o, &dir).unwrap();
    assert!(text.contains("AVRIL Beta"), "{text}");
    check_run_folder(&dir, &o, &["door", "lift"]);
    // Every round × task × method × kind × group has an AUC_a entry.
    assert_eq!(o.auc.len(), 2 * 2 * 4 * 2 * 4);
    // The per-window file lets anyone recompute: header and one row per window.
    let csv = std::fs::read_to_string(dir.join("windows/round00_door.csv")).unwrap();
    assert!(csv.starts_with("round,task,method,set,episode_seed,n_joints,injection_step,t,r_a"));
    let rows = csv.lines().count() - 1;
    // 4 methods × (5 val + 20 eval + 60 faulty) episodes × 28 windows of 3 in 30 steps.
    assert_eq!(rows, 4 * (5 + 20 + 60) * 28);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn pipeline_sim_tiny() {
    let mut cfg = tiny_config();
    cfg.collect.episodes = 12;
    cfg.protocol.rounds = 1;
    cfg.protocol.train_episodes = 6;
    cfg.protocol.val_episodes = 2;
    cfg.protocol.eval_episodes = 6;
    cfg.collect.controller = Some(host_trainer::collect::ControllerKind::Scripted);
    let dir = tmp("ht-pipeline-sim");
    let t0 = std::time::Instant::now();
    let o = run_pipeline(&cfg, &[Task::Door], &dir, None, false).unwrap();
    eprintln!("{}", host_trainer::experiment::run::report(&o));
    eprintln!("{:.1} s", t0.elapsed().as_secs_f64());
    check_run_folder(&dir, &o, &["door"]);
    assert!(dir.join("data/door_normal.safetensors").is_file());
    // A second run reuses the collected files.
    let o2 = run_pipeline(&cfg, &[Task::Door], &dir, None, false).unwrap();
    assert!(!o2.data[0].collected);
    std::fs::remove_dir_all(&dir).unwrap();
}
