//! The per-step baselines against scikit-learn on the same data: the k-th neighbour distance
//! (`NearestNeighbors`), Ledoit–Wolf shrinkage and Mahalanobis distances (`LedoitWolf`), and
//! RBF one-class SVM decision values (`OneClassSVM`). The reference values were produced by
//! `tests/data/make_baselines_fixture.py`; this test needs no Python.

use host_trainer::method::knn::KthNeighbour;
use host_trainer::method::mahalanobis::LedoitWolf;
use host_trainer::ocsvm::{Gamma, KernelKind, OcSvmConfig, OneClassSvm};
use serde::Deserialize;

#[derive(Deserialize)]
struct Case {
    name: String,
    train: Vec<Vec<f64>>,
    probe: Vec<Vec<f64>>,
    knn_k: usize,
    knn_distance: Vec<f64>,
    lw_shrinkage: f64,
    lw_mahalanobis: Vec<f64>,
    rbf_nu: f64,
    rbf_gamma: f64,
    rbf_decision: Vec<f64>,
    rbf_n_support: usize,
}

#[derive(Deserialize)]
struct Fixture {
    sklearn_version: String,
    cases: Vec<Case>,
}

fn fixture() -> Fixture {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/baselines_sklearn.json"
    ))
    .expect("fixture present");
    let f: Fixture = serde_json::from_str(&text).expect("fixture parses");
    assert!(!f.cases.is_empty());
    f
}

fn close(got: f64, want: f64, rel: f64, what: &str) {
    assert!(
        (got - want).abs() <= rel * want.abs().max(1e-12),
        "{what}: {got} vs scikit-learn {want}"
    );
}

#[test]
fn kth_neighbour_distance_matches_scikit_learn() {
    let f = fixture();
    for c in &f.cases {
        let idx = KthNeighbour::fit(c.train.clone(), c.knn_k).unwrap();
        for (p, want) in c.probe.iter().zip(&c.knn_distance) {
            let what = format!("{} (sklearn {}) k-NN", c.name, f.sklearn_version);
            close(idx.kth_distance(p).unwrap(), *want, 1e-12, &what);
        }
    }
}

#[test]
fn ledoit_wolf_matches_scikit_learn() {
    let f = fixture();
    for c in &f.cases {
        let lw = LedoitWolf::fit(&c.train).unwrap();
        let what = format!("{} (sklearn {}) shrinkage", c.name, f.sklearn_version);
        close(lw.shrinkage, c.lw_shrinkage, 1e-9, &what);
        for (p, want) in c.probe.iter().zip(&c.lw_mahalanobis) {
            close(
                lw.squared_distance(p),
                *want,
                1e-8,
                &format!("{} Mahalanobis", c.name),
            );
        }
    }
}

#[test]
fn rbf_one_class_svm_matches_scikit_learn() {
    let f = fixture();
    for c in &f.cases {
        let cfg = OcSvmConfig {
            kernel: KernelKind::Rbf,
            nu: c.rbf_nu,
            gamma: Gamma::Scale,
            tol: 1e-9,
            ..OcSvmConfig::default()
        };
        let m = OneClassSvm::fit(&cfg, &c.train).unwrap();
        assert!(m.converged, "{}", c.name);
        close(m.gamma, c.rbf_gamma, 1e-12, &format!("{} gamma", c.name));
        let scale = c.rbf_decision.iter().fold(1e-12f64, |a, d| a.max(d.abs()));
        for (p, want) in c.probe.iter().zip(&c.rbf_decision) {
            let got = m.decision(p);
            assert!(
                (got - want).abs() <= 1e-5 * scale,
                "{} (sklearn {}): RBF decision {got} vs {want}",
                c.name,
                f.sklearn_version
            );
        }
        let n = m.support.len() as i64;
        assert!(
            (n - c.rbf_n_support as i64).abs() <= 2,
            "{}: {n} support vectors, scikit-learn {}",
            c.name,
            c.rbf_n_support
        );
    }
}
