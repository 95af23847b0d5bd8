//! The one-class SVM against scikit-learn's `OneClassSVM` (libsvm inside) on the same data:
//! decision values, ρ and the number of support vectors. The reference values were produced
//! by `tests/data/make_ocsvm_fixture.py`; this test needs no Python.

use host_trainer::ocsvm::{Gamma, OcSvmConfig, OneClassSvm};
use serde::Deserialize;

#[derive(Deserialize)]
struct Case {
    name: String,
    nu: f64,
    coef0: f64,
    degree: i32,
    gamma: f64,
    train: Vec<Vec<f64>>,
    probe: Vec<Vec<f64>>,
    decision: Vec<f64>,
    rho: f64,
    n_support: usize,
}

#[derive(Deserialize)]
struct Fixture {
    sklearn_version: String,
    cases: Vec<Case>,
}

#[test]
fn decision_values_match_scikit_learn() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/ocsvm_sklearn.json"
    ))
    .expect("fixture present");
    let fixture: Fixture = serde_json::from_str(&text).expect("fixture parses");
    assert!(!fixture.cases.is_empty());
    for case in &fixture.cases {
        let cfg = OcSvmConfig {
            nu: case.nu,
            degree: case.degree,
            gamma: Gamma::Scale,
            coef0: case.coef0,
            tol: 1e-9,
            ..OcSvmConfig::default()
        };
        let m = OneClassSvm::fit(&cfg, &case.train).unwrap();
        assert!(m.converged, "{}", case.name);
        assert!(
            (m.gamma - case.gamma).abs() < 1e-12 * case.gamma,
            "{}: gamma 'scale' {} vs {}",
            case.name,
            m.gamma,
            case.gamma
        );
        let scale = case.decision.iter().fold(1e-12f64, |a, d| a.max(d.abs()));
        for (p, want) in case.probe.iter().zip(&case.decision) {
            let got = m.decision(p);
            assert!(
                (got - want).abs() <= 1e-5 * scale,
                "{} (sklearn {}): decision {got} vs {want} (scale {scale})",
                case.name,
                fixture.sklearn_version
            );
        }
        assert!(
            (m.rho - case.rho).abs() <= 1e-5 * case.rho.abs().max(1e-12),
            "{}: rho {} vs {}",
            case.name,
            m.rho,
            case.rho
        );
        assert_eq!(m.support.len(), case.n_support, "{}", case.name);
    }
}
