//! Smoke test: AVRIL trained for a few epochs on synthetic normal episodes learns (its loss
//! falls) and its reward separates normal from drifting faulty episodes (AUC_a > 0.5).
//! Faults are used only for scoring, never for training.

use std::time::Instant;

use host_trainer::avril::{split_train_val, train_avril, AvrilConfig};
use host_trainer::metrics::{auc_a, faulty_scores, LATEST_INJECTION, WINDOW};
use host_trainer::synthetic::SyntheticTask;

/// What one training and evaluation run measured.
struct Run {
    initial_val: f64,
    best_val: f64,
    first_train: f64,
    last_train: f64,
    auc_a: f64,
    epochs: usize,
}

fn run(cfg: &AvrilConfig, task: &SyntheticTask) -> Run {
    let normal = task.normal(60, 0);
    let (fit, eval) = normal.split_at(40);
    let (train, val) = split_train_val(fit, 10, cfg.seed);
    let faulty = task.faulty(8, 1..=LATEST_INJECTION, 10_000);
    let out = train_avril(cfg, &train, &val).expect("training runs");
    let h = &out.history;
    let model = &out.model;
    let normal_scores: Vec<Vec<f64>> = eval
        .iter()
        .map(|e| model.reward_trace(e).unwrap())
        .collect();
    let fault_traces = faulty
        .iter()
        .map(|e| model.reward_trace(e).unwrap())
        .collect();
    let r = auc_a(
        &normal_scores,
        &faulty_scores(&faulty, fault_traces),
        1..=LATEST_INJECTION,
        WINDOW,
    )
    .unwrap();
    // Loss curves for a person to look at: HOST_TRAINER_PLOT_DIR=/some/dir.
    if let Ok(dir) = std::env::var("HOST_TRAINER_PLOT_DIR") {
        let name = format!("{}/avril_smoke_seed{}.svg", dir, cfg.seed);
        std::fs::write(&name, h.to_svg("AVRIL on synthetic episodes")).expect("plot written");
    }
    Run {
        initial_val: h.initial_val.total,
        best_val: h.val.iter().map(|v| v.total).fold(f64::INFINITY, f64::min),
        first_train: h.train[0].total,
        last_train: h.train[h.train.len() - 1].total,
        auc_a: r.mean,
        epochs: h.val.len(),
    }
}

#[test]
fn avril_learns_and_detects_synthetic_faults() {
    let start = Instant::now();
    let cfg = AvrilConfig {
        max_epochs: 15,
        patience: 15,
        learning_rate: 1e-3,
        progress: false,
        seed: 3,
        ..AvrilConfig::default()
    };
    let task = SyntheticTask::default();
    let r = run(&cfg, &task);
    eprintln!(
        "smoke: val loss {:.4} -> {:.4}, train loss {:.4} -> {:.4}, {} epochs, AUC_a {:.3}, {:.1} s",
        r.initial_val,
        r.best_val,
        r.first_train,
        r.last_train,
        r.epochs,
        r.auc_a,
        start.elapsed().as_secs_f64()
    );
    assert!(
        r.best_val < r.initial_val,
        "validation loss did not decrease"
    );
    assert!(
        r.last_train < r.first_train,
        "training loss did not decrease"
    );
    assert!(r.auc_a > 0.5, "AUC_a {} not above chance", r.auc_a);
}

/// Several seeds and both priors, printed (longer; run with `--ignored --nocapture`).
#[test]
#[ignore]
fn avril_synthetic_seeds() {
    let task = SyntheticTask::default();
    for prior in [
        host_trainer::avril::Prior::DOOR,
        host_trainer::avril::Prior::STANDARD_NORMAL,
    ] {
        for seed in 0..5 {
            let cfg = AvrilConfig {
                prior,
                max_epochs: 40,
                learning_rate: 1e-3,
                progress: false,
                seed,
                ..AvrilConfig::default()
            };
            let r = run(&cfg, &task);
            println!(
                "{prior:?} seed {seed}: val {:.4} -> {:.4} ({} ep), AUC_a {:.3}",
                r.initial_val, r.best_val, r.epochs, r.auc_a
            );
        }
    }
}

/// Training speed at the paper's scale (400 training + 100 validation episodes); prints the
/// seconds per epoch. Run with `--ignored --nocapture`.
#[test]
#[ignore]
fn avril_epoch_time_at_paper_scale() {
    let task = SyntheticTask {
        len: 100,
        ..SyntheticTask::default()
    };
    let normal = task.normal(500, 0);
    let (train, val) = split_train_val(&normal, 100, 0);
    let cfg = AvrilConfig {
        max_epochs: 2,
        progress: false,
        ..AvrilConfig::default()
    };
    let start = Instant::now();
    let out = train_avril(&cfg, &train, &val).unwrap();
    let per_epoch = start.elapsed().as_secs_f64() / out.history.train.len() as f64;
    let steps: usize = train.iter().map(|e| e.len() - 1).sum();
    println!(
        "AVRIL: {steps} training transitions ({} batches of {}), {per_epoch:.1} s per epoch",
        steps.div_ceil(cfg.batch_size),
        cfg.batch_size
    );
}
