//! The experiment end to end on synthetic episodes (no simulator): two rounds, every method,
//! every table, figure and the round-0 detector in the run folder (~3 s in the dev profile),
//! and the AVRIL ablation on the same synthetic data.
//! `pipeline_sim_tiny` runs the real pipeline, collection included, on 12 simulated Door
//! episodes per set with the scripted controller, then again to check the files are reused, and
//! once more with another seed to check they are never overwritten (~8 s in the dev profile).

use std::path::Path;

use host_trainer::dataset::{Episode, FaultInfo, FaultKind};
use host_trainer::experiment::run::{run_experiment, run_pipeline, write_outcome, RunRequest};
use host_trainer::experiment::{Method, PipelineConfig, TaskData};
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
    c.ocsvm_rbf.max_points = 150;
    c.selection.holdout_episodes = 4;
    c.selection.lstm_hidden = vec![16];
    // Small AVRIL grids keep the test quick.
    c.selection.avril_contrast_weights = vec![1.0];
    c.selection.avril_contrast_noise_min = vec![0.1];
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
        for scheme in ["f32", "int8", "int16x8"] {
            let blob =
                std::fs::read(dir.join(format!("detector/{t}_avril_beta_{scheme}.blob"))).unwrap();
            let enc = detector_core::RewardEncoder::from_bytes(&blob).unwrap();
            assert_eq!(enc.blob().meta.window_len, 3, "{scheme}");
        }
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
    // The selection stage judged every method on every task, and the run folder records it.
    assert_eq!(o.selection.len(), tasks.len() * Method::ALL.len());
    assert!(o.selection.iter().all(|r| r.chosen < r.candidates.len()));
    let sel = std::fs::read_to_string(dir.join("selection.csv")).unwrap();
    assert_eq!(sel.matches(",true,").count(), o.selection.len());
    // Per-episode operating points: 2 rates × methods × kinds per task and round.
    assert!(dir.join("episode_alarm.csv").is_file());
    assert!(o
        .episode_alarm
        .iter()
        .all(|e| (0.0..=1.0).contains(&e.realised_episode_far)
            && (0.0..=1.0).contains(&e.detected_within_horizon)));
    // Every method × 2 kinds × 4 joint groups per task.
    assert_eq!(o.summary.len(), tasks.len() * Method::ALL.len() * 2 * 4);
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
    assert_eq!(o.auc.len(), 2 * 2 * Method::ALL.len() * 2 * 4);
    // The per-window file lets anyone recompute: header and one row per window.
    let csv = std::fs::read_to_string(dir.join("windows/round00_door.csv")).unwrap();
    assert!(csv.starts_with("round,task,method,set,episode_seed,n_joints,injection_step,t,r_a"));
    let rows = csv.lines().count() - 1;
    // Every method × (5 val + 20 eval + 60 faulty) episodes × 28 windows of 3 in 30 steps.
    assert_eq!(rows, Method::ALL.len() * (5 + 20 + 60) * 28);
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
    cfg.selection.holdout_episodes = 2;
    cfg.collect.controller = Some(host_trainer::collect::ControllerKind::Scripted);
    let dir = tmp("ht-pipeline-sim");
    let req = RunRequest {
        tasks: &[Task::Door],
        run_dir: &dir,
        data_dir: None,
        progress: false,
        resume: false,
    };
    let t0 = std::time::Instant::now();
    let o = run_pipeline(&cfg, &req).unwrap();
    eprintln!("{}", host_trainer::experiment::run::report(&o));
    eprintln!("{:.1} s", t0.elapsed().as_secs_f64());
    check_run_folder(&dir, &o, &["door"]);
    assert!(dir.join("data/door_normal.safetensors").is_file());
    // A second run reuses the collected files.
    let o2 = run_pipeline(&cfg, &req).unwrap();
    assert!(!o2.data[0].collected);
    // Another configuration never overwrites them: the run stops, naming the file and the reason.
    let normal = std::fs::read(dir.join("data/door_normal.safetensors")).unwrap();
    let mut other = cfg.clone();
    other.collect.seed = 7;
    let err = run_pipeline(&other, &req).unwrap_err().to_string();
    assert!(
        err.contains("refusing to overwrite")
            && err.contains("door_normal.safetensors")
            && err.contains("collection seed 0"),
        "{err}"
    );
    assert_eq!(
        std::fs::read(dir.join("data/door_normal.safetensors")).unwrap(),
        normal
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ablation_runs_every_variant_and_summarises() {
    use host_trainer::experiment::ablation::{csv, markdown, run_variant, summarise, VariantFile};
    let cfg = tiny_config();
    let data = synthetic(Task::Door, 3);
    let file = VariantFile::from_toml_str(
        "[[variant]]\nname = \"paper loss\"\ncontrast_weight = 0.0\n\
         [[variant]]\nname = \"contrast\"\n\
         [[variant]]\nname = \"N(0,1)\"\ndoor_prior = { kind = \"normal\", mean = 0.0, sd = 1.0 }\n",
        &cfg,
    )
    .unwrap();
    let mut entries = Vec::new();
    for round in 0..2 {
        for v in &file.variant {
            entries.push(run_variant(&cfg, v, &data, round).unwrap());
        }
    }
    for e in &entries {
        assert_eq!(e.auc_a.len(), 2, "{e:?}");
        assert!(e.auc_a.values().all(|a| (0.0..=1.0).contains(a)), "{e:?}");
        assert!(e.val_reward_sd.is_finite() && e.val_reward_sd >= 0.0);
    }
    // Same seed, same variant → same result; a different loss → a different model.
    let again = run_variant(&cfg, &file.variant[1], &data, 0).unwrap();
    assert_eq!(again.auc_a, entries[1].auc_a);
    assert_ne!(entries[0].val_reward_mean, entries[1].val_reward_mean);
    let rows = summarise(&entries, &file.variant);
    assert_eq!(rows.len(), 3);
    assert!(rows.iter().all(|r| r.val_reward_sd.n == 2));
    assert_eq!(markdown(&rows).lines().count(), 2 + 3);
    assert_eq!(csv(&entries).lines().count(), 1 + 6);
}

#[test]
fn slices_merge_into_the_single_run() {
    let mut cfg = tiny_config();
    cfg.protocol.rounds = 2;
    let data = [synthetic(Task::Door, 1)];
    let whole_dir = tmp("ht-merge-whole");
    let whole = run_experiment(&cfg, &data, Vec::new(), &whole_dir, false).unwrap();
    write_outcome(&whole, &whole_dir).unwrap();
    let mut dirs = Vec::new();
    for first in [1, 0] {
        let mut c = cfg.clone();
        c.protocol.first_round = first;
        c.protocol.rounds = 1;
        let d = tmp(&format!("ht-merge-slice{first}"));
        let o = run_experiment(&c, &data, Vec::new(), &d, false).unwrap();
        write_outcome(&o, &d).unwrap();
        dirs.push(d);
    }
    let out = tmp("ht-merge-out");
    let merged = host_trainer::experiment::run::merge_runs(&dirs, &out).unwrap();
    assert_eq!(merged.config.protocol.rounds, 2);
    assert_eq!(merged.round_seeds, whole.round_seeds);
    let key = |e: &host_trainer::experiment::evaluate::AucEntry| {
        (
            e.round,
            e.method,
            e.fault.name(),
            e.joints.clone(),
            e.auc_a.to_bits(),
        )
    };
    let mut a: Vec<_> = merged.auc.iter().map(key).collect();
    let mut b: Vec<_> = whole.auc.iter().map(key).collect();
    a.sort();
    b.sort();
    assert_eq!(a, b, "slices reproduce the single run's rounds exactly");
    assert!(out.join("detector/door_avril_beta.safetensors").is_file());
    assert!(out.join("windows/round01_door.csv").is_file());
    // A slice with another configuration, or a round twice, is refused.
    let mut other = cfg.clone();
    other.avril.train.lambda = 1.0;
    other.protocol.rounds = 1;
    let od = tmp("ht-merge-other");
    let o = run_experiment(&other, &data, Vec::new(), &od, false).unwrap();
    write_outcome(&o, &od).unwrap();
    let e = host_trainer::experiment::run::merge_runs(&[dirs[1].clone(), od.clone()], &out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("another configuration"), "{e}");
    let e = host_trainer::experiment::run::merge_runs(&[dirs[1].clone(), dirs[1].clone()], &out)
        .unwrap_err()
        .to_string();
    assert!(e.contains("twice"), "{e}");
    for d in dirs.iter().chain([&whole_dir, &out, &od]) {
        let _ = std::fs::remove_dir_all(d);
    }
}
