//! The campaign's own checks: every target runs clean on a few hundred cases, the runner
//! catches and minimizes a planted panic, the oracle flags a `Normal` on a non-finite value,
//! and inputs are a function of (seed, target, case) only.

use detector_core::{DegradedReason, DetectorState, StepReport};
use fuzz_campaign::runner::{self, RunOptions};
use fuzz_campaign::targets::{check_report, StepInput, Violation};
use fuzz_campaign::{all_targets, About, Target};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

fn options(cases: u64) -> RunOptions {
    RunOptions {
        cases,
        seed: 7,
        threads: 2,
        max_seconds: None,
        trace: false,
        minimize: true,
    }
}

#[test]
fn every_target_runs_clean_and_reaches_its_deep_outcome() {
    runner::install_quiet_panic_hook();
    let bar = progress::ProgressBar::hidden();
    for t in all_targets() {
        let r = runner::run_target(t.as_ref(), &options(400), &bar);
        assert_eq!(r.cases, 400, "{}", t.name());
        assert_eq!(r.findings, 0, "{}: {:?}", t.name(), r.kept);
        // The last outcome class is the deepest one (a blob that parsed and ran, a step
        // scored, a token parsed, …): the mutations must keep reaching it.
        let (name, deepest) = r.outcomes.last().cloned().unwrap_or_default();
        assert!(deepest > 0, "{}: no case reached {name:?}", t.name());
    }
}

/// Panics on any input holding the byte 0x42.
struct Planted;

impl Target for Planted {
    fn about(&self) -> &'static About {
        &About {
            name: "planted",
            description: "test target",
            outcomes: &["ok"],
        }
    }
    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        for _ in 0..64 {
            out.push(rng.random_range(0..0x43));
        }
    }
    fn check(&self, input: &[u8]) -> Result<usize, Violation> {
        if input.contains(&0x42) {
            panic!("planted bug");
        }
        Ok(0)
    }
}

#[test]
fn a_panic_is_a_finding_with_its_input_minimized() {
    runner::install_quiet_panic_hook();
    let bar = progress::ProgressBar::hidden();
    let r = runner::run_target(&Planted, &options(50), &bar);
    assert!(r.findings > 0);
    let f = &r.kept[0];
    assert_eq!(f.kind, "panic");
    assert!(f.message.contains("planted bug"), "{}", f.message);
    assert!(f.message.contains("campaign.rs"), "location: {}", f.message);
    assert_eq!(f.minimized_hex.as_deref(), Some("42"));
    let input = runner::case_input(&Planted, 7, f.case);
    assert_eq!(
        fuzz_campaign::to_hex(&input),
        f.input_hex,
        "replay by case index"
    );
}

#[test]
fn a_normal_verdict_on_a_non_finite_value_is_a_finding() {
    let normal = |reward: f32, mean: f32| StepReport {
        reward: Some(reward),
        window_mean: Some(mean),
        state: DetectorState::Normal,
        alarm_latched: false,
        degraded: None,
    };
    assert!(check_report(&normal(0.9, 0.9), StepInput::Finite, 0.5, false).is_ok());
    assert!(check_report(&normal(f32::NAN, 0.9), StepInput::Finite, 0.5, false).is_err());
    assert!(check_report(&normal(0.9, f32::NAN), StepInput::Finite, 0.5, false).is_err());
    assert!(check_report(&normal(0.9, f32::INFINITY), StepInput::Finite, 0.5, false).is_err());
    assert!(check_report(&normal(0.9, 0.9), StepInput::NonFinite, 0.5, false).is_err());
    assert!(check_report(&normal(0.9, 0.9), StepInput::Missing, 0.5, false).is_err());
    assert!(check_report(&normal(0.9, 0.4), StepInput::Finite, 0.5, false).is_err());
    assert!(
        check_report(&normal(0.9, 0.9), StepInput::Finite, 0.5, true).is_err(),
        "latch lost"
    );
    let degraded = StepReport {
        reward: None,
        window_mean: None,
        state: DetectorState::Degraded,
        alarm_latched: false,
        degraded: Some(DegradedReason::NonFiniteReward),
    };
    assert!(check_report(&degraded, StepInput::Finite, 0.5, false).is_ok());
    assert!(check_report(&degraded, StepInput::Missing, 0.5, false).is_err());
}

#[test]
fn inputs_depend_on_seed_target_and_case_only() {
    for t in all_targets() {
        let a = runner::case_input(t.as_ref(), 3, 12345);
        let b = runner::case_input(t.as_ref(), 3, 12345);
        let c = runner::case_input(t.as_ref(), 4, 12345);
        assert_eq!(a, b, "{}", t.name());
        assert_ne!(a, c, "{}", t.name());
    }
}

#[test]
fn every_shipped_blob_is_a_seed() {
    let seeds = fuzz_campaign::corpus::seed_blobs();
    for (name, _) in fuzz_campaign::corpus::SHIPPED_BLOBS {
        assert!(
            seeds.iter().any(|s| s.name == name),
            "{name} does not parse"
        );
    }
    for numeric in ["f32", "int8", "int16x8"] {
        assert!(seeds.iter().any(|s| s.name.contains(numeric)));
    }
}
