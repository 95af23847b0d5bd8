//! AVRIL (Beta and N(0, 1) priors) against both baselines on synthetic episodes, printed as a
//! table (a smoke comparison, not the paper's benchmark). Run with `--ignored --nocapture`.

use host_trainer::alarm::{calibrate_threshold, detection_rate, detections};
use host_trainer::avril::{split_train_val, train_avril, AvrilConfig, Prior};
use host_trainer::dataset::Episode;
use host_trainer::lstm_ae::{LstmAe, LstmAeConfig};
use host_trainer::method::ocsvm::OcSvmSection;
use host_trainer::method::{DetectionMethod, NormalEpisodes};
use host_trainer::metrics::{auc_a, faulty_scores, window_scores, LATEST_INJECTION, WINDOW};
use host_trainer::ocsvm::OcSvmConfig;
use host_trainer::synthetic::SyntheticTask;

fn report(
    name: &str,
    val: &[Vec<f64>],
    eval: &[Vec<f64>],
    faulty: &[Episode],
    traces: Vec<Vec<f64>>,
) {
    let f = faulty_scores(faulty, traces);
    let a = auc_a(eval, &f, 1..=LATEST_INJECTION, WINDOW).unwrap();
    let val_windows: Vec<f64> = val.iter().flat_map(|s| window_scores(s, WINDOW)).collect();
    let thr = calibrate_threshold(&val_windows, 0.05).unwrap();
    let dets = detections(&f, thr, WINDOW);
    let rate = detection_rate(&dets, 3).unwrap();
    let early = dets.iter().filter(|d| d.early_alarm).count() as f64 / dets.len() as f64;
    println!(
        "{name:<18} AUC_a {:.3}   at 5% FAR: detected within 3 steps {:.2}, early alarms {:.2}",
        a.mean, rate, early
    );
}

#[test]
#[ignore]
fn compare_methods_on_synthetic() {
    for drift in [0.15, 0.03] {
        let task = SyntheticTask {
            drift,
            ..SyntheticTask::default()
        };
        println!("-- drift {drift}");
        let normal = task.normal(100, 0);
        let (fit, eval) = normal.split_at(60);
        let (train, val) = split_train_val(fit, 15, 0);
        let faulty = task.faulty(10, 1..=LATEST_INJECTION, 10_000);
        for (label, prior) in [
            ("AVRIL Beta(5,1.5)", Prior::DOOR),
            ("AVRIL N(0,1)", Prior::STANDARD_NORMAL),
        ] {
            let cfg = AvrilConfig {
                prior,
                max_epochs: 40,
                learning_rate: 1e-3,
                progress: false,
                ..AvrilConfig::default()
            };
            let m = train_avril(&cfg, &train, &val).unwrap().model;
            let s = |eps: &[Episode]| -> Vec<Vec<f64>> {
                eps.iter().map(|e| m.reward_trace(e).unwrap()).collect()
            };
            report(label, &s(&val), &s(eval), &faulty, s(&faulty));
        }
        let normal_train = NormalEpisodes::new(train.clone()).unwrap();
        let normal_val = NormalEpisodes::new(val.clone()).unwrap();
        let svm = OcSvmSection {
            svm: OcSvmConfig {
                coef0: 1.0,
                ..OcSvmConfig::default()
            },
            max_points: 2000,
            ..OcSvmSection::default()
        }
        .fit(&normal_train, &normal_val)
        .unwrap();
        let s = |eps: &[Episode]| -> Vec<Vec<f64>> {
            eps.iter().map(|e| svm.score(e).unwrap()).collect()
        };
        report("OC-SVM", &s(&val), &s(eval), &faulty, s(&faulty));
        let ae = LstmAe::train(
            &LstmAeConfig {
                max_epochs: 40,
                ..LstmAeConfig::default()
            },
            &train,
            &val,
        )
        .unwrap();
        let s = |eps: &[Episode]| -> Vec<Vec<f64>> {
            eps.iter().map(|e| ae.episode_scores(e).unwrap()).collect()
        };
        report("LSTM-AE", &s(&val), &s(eval), &faulty, s(&faulty));
    }
}
