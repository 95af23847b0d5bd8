//! The campaign loop: deterministic per-case inputs, `catch_unwind` around every case, the
//! findings with their inputs, a greedy minimizer, and the per-target figures.

use std::cell::RefCell;
use std::panic::{self, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::targets::Target;

/// Findings kept (with their inputs) per target; later ones are only counted.
pub const MAX_KEPT_FINDINGS: usize = 8;
/// Attempts the minimizer makes per finding.
const MINIMIZE_ATTEMPTS: usize = 4000;

/// How one target is run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Cases to run.
    pub cases: u64,
    /// Campaign seed: with the target and the case index it fixes the input.
    pub seed: u64,
    /// Worker threads.
    pub threads: usize,
    /// Stop after this many seconds (the figures then cover the cases that ran).
    pub max_seconds: Option<f64>,
    /// Print each case index to stderr before running it (to locate an abort).
    pub trace: bool,
    /// Minimize the inputs of kept findings.
    pub minimize: bool,
}

/// A case whose oracle failed.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    /// Target name.
    pub target: String,
    /// Case index (replay: `fuzz-campaign repro --target T --seed S --case N`).
    pub case: u64,
    /// `panic` (caught unwind in the code under test), `oracle` (a property broken), or
    /// `generator` (a bug of this crate's own mutators).
    pub kind: String,
    /// The panic message and location, or the broken property.
    pub message: String,
    /// The input, hex.
    pub input_hex: String,
    /// The smallest input found that fails the same way, hex.
    pub minimized_hex: Option<String>,
}

/// What one target's run measured.
#[derive(Debug, Clone, Serialize)]
pub struct TargetReport {
    /// Target name.
    pub target: String,
    /// Cases run.
    pub cases: u64,
    /// Cases whose oracle failed (all of them, kept or not).
    pub findings: u64,
    /// Wall seconds.
    pub seconds: f64,
    /// Cases per second over all threads.
    pub inputs_per_s: f64,
    /// Worker threads.
    pub threads: usize,
    /// Input bytes generated, in total.
    pub input_bytes: u64,
    /// How far the inputs got (the target's outcome classes, e.g. "refused: CRC" … "ran").
    pub outcomes: Vec<(String, u64)>,
    /// The first findings, with inputs.
    pub kept: Vec<Finding>,
}

/// A whole campaign.
#[derive(Debug, Clone, Serialize)]
pub struct CampaignReport {
    /// The seed.
    pub seed: u64,
    /// Whether integer overflow panics in this build (else it wraps unseen).
    pub overflow_checks: bool,
    /// Whether debug assertions are on.
    pub debug_assertions: bool,
    /// Per target.
    pub targets: Vec<TargetReport>,
    /// Findings over all targets.
    pub total_findings: u64,
    /// Cases over all targets.
    pub total_cases: u64,
}

thread_local! {
    static LAST_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// Installs a panic hook that records the message and location for the runner instead of
/// printing it (a campaign would otherwise print every caught panic).
pub fn install_quiet_panic_hook() {
    panic::set_hook(Box::new(|info| {
        let msg = if let Some(s) = info.payload().downcast_ref::<&str>() {
            (*s).to_string()
        } else if let Some(s) = info.payload().downcast_ref::<String>() {
            s.clone()
        } else {
            "non-string panic payload".to_string()
        };
        let loc = info
            .location()
            .map(|l| format!("{}:{}:{}", l.file(), l.line(), l.column()))
            .unwrap_or_else(|| "unknown location".into());
        LAST_PANIC.with(|p| *p.borrow_mut() = Some(format!("{msg} at {loc}")));
    }));
}

fn take_panic() -> String {
    LAST_PANIC
        .with(|p| p.borrow_mut().take())
        .unwrap_or_else(|| "panic (hook not installed)".into())
}

/// SplitMix64 finaliser.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn name_hash(name: &str) -> u64 {
    name.bytes().fold(0xCBF2_9CE4_8422_2325u64, |h, b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01B3)
    })
}

/// The generator of one case: a function of the seed, the target and the index only.
pub fn case_rng(seed: u64, target: &str, case: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix(mix(seed ^ name_hash(target)).wrapping_add(case)))
}

/// The input of one case.
pub fn case_input(target: &dyn Target, seed: u64, case: u64) -> Vec<u8> {
    let mut rng = case_rng(seed, target.name(), case);
    let mut out = Vec::new();
    target.generate(&mut rng, &mut out);
    out
}

/// The verdict on one input: `Ok(outcome class)`, or the failure (kind, message).
pub fn run_one(target: &dyn Target, input: &[u8]) -> Result<usize, (&'static str, String)> {
    match panic::catch_unwind(AssertUnwindSafe(|| target.check(input))) {
        Ok(Ok(outcome)) => Ok(outcome),
        Ok(Err(violation)) => Err(("oracle", violation.0)),
        Err(_) => Err(("panic", take_panic())),
    }
}

/// Greedy delta debugging over the input bytes: removes ever smaller chunks while the input
/// still fails with the same kind (and, for a panic, at the same location).
pub fn minimize(target: &dyn Target, input: &[u8], kind: &str, message: &str) -> Vec<u8> {
    // The same failure: a panic at the same location, or the same broken property (the
    // message with its numbers and quoted values left out).
    let shape = |m: &str| -> String {
        if kind == "panic" {
            m.rsplit(" at ").next().unwrap_or("").to_string()
        } else {
            m.split(':')
                .next()
                .unwrap_or("")
                .chars()
                .filter(|c| !c.is_ascii_digit())
                .collect()
        }
    };
    let wanted = shape(message);
    let same = |candidate: &[u8]| match run_one(target, candidate) {
        Err((k, m)) if k == kind => shape(&m) == wanted,
        _ => false,
    };
    let mut best = input.to_vec();
    let mut attempts = 0;
    let mut chunk = best.len().div_ceil(2).max(1);
    while chunk >= 1 && attempts < MINIMIZE_ATTEMPTS {
        let mut i = 0;
        let mut shrunk = false;
        while i < best.len() && attempts < MINIMIZE_ATTEMPTS {
            let end = (i + chunk).min(best.len());
            let mut candidate = best[..i].to_vec();
            candidate.extend_from_slice(&best[end..]);
            attempts += 1;
            if same(&candidate) {
                best = candidate;
                shrunk = true;
            } else {
                i += chunk;
            }
        }
        if !shrunk {
            if chunk == 1 {
                break;
            }
            chunk /= 2;
        }
    }
    best
}

/// Runs `options.cases` cases of one target.
pub fn run_target(
    target: &dyn Target,
    options: &RunOptions,
    progress: &progress::ProgressBar,
) -> TargetReport {
    let threads = options.threads.max(1);
    let next = AtomicU64::new(0);
    let done = AtomicU64::new(0);
    let findings = AtomicU64::new(0);
    let bytes = AtomicU64::new(0);
    let stop = AtomicBool::new(false);
    let kept: Mutex<Vec<Finding>> = Mutex::new(Vec::new());
    let n_outcomes = target.outcomes().len();
    let outcomes: Vec<AtomicU64> = (0..n_outcomes).map(|_| AtomicU64::new(0)).collect();
    const CHUNK: u64 = 256;
    let start = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                let mut input = Vec::new();
                let mut local_outcomes = vec![0u64; n_outcomes];
                loop {
                    if stop.load(Ordering::Relaxed) {
                        break;
                    }
                    let first = next.fetch_add(CHUNK, Ordering::Relaxed);
                    if first >= options.cases {
                        break;
                    }
                    let last = (first + CHUNK).min(options.cases);
                    let mut local_bytes = 0u64;
                    for case in first..last {
                        if options.trace {
                            eprintln!("trace: {} case {case}", target.name());
                        }
                        input.clear();
                        let mut rng = case_rng(options.seed, target.name(), case);
                        let generated = panic::catch_unwind(AssertUnwindSafe(|| {
                            target.generate(&mut rng, &mut input)
                        }));
                        local_bytes += input.len() as u64;
                        let verdict = match generated {
                            Err(_) => Err(("generator", take_panic())),
                            Ok(()) => run_one(target, &input),
                        };
                        match verdict {
                            Ok(o) => local_outcomes[o.min(n_outcomes - 1)] += 1,
                            Err((kind, message)) => {
                                findings.fetch_add(1, Ordering::Relaxed);
                                let mut k = kept.lock().unwrap_or_else(|e| e.into_inner());
                                if k.len() < MAX_KEPT_FINDINGS {
                                    let minimized_hex = (options.minimize && kind != "generator")
                                        .then(|| {
                                            crate::to_hex(&minimize(target, &input, kind, &message))
                                        });
                                    k.push(Finding {
                                        target: target.name().into(),
                                        case,
                                        kind: kind.into(),
                                        message,
                                        input_hex: crate::to_hex(&input),
                                        minimized_hex,
                                    });
                                }
                            }
                        }
                    }
                    bytes.fetch_add(local_bytes, Ordering::Relaxed);
                    done.fetch_add(last - first, Ordering::Relaxed);
                    progress.inc(last - first);
                    if let Some(limit) = options.max_seconds {
                        if start.elapsed().as_secs_f64() >= limit {
                            stop.store(true, Ordering::Relaxed);
                        }
                    }
                }
                for (a, l) in outcomes.iter().zip(&local_outcomes) {
                    a.fetch_add(*l, Ordering::Relaxed);
                }
            });
        }
    });
    let seconds = start.elapsed().as_secs_f64();
    let cases = done.load(Ordering::Relaxed);
    let mut kept = kept.into_inner().unwrap_or_else(|e| e.into_inner());
    kept.sort_by_key(|f| f.case);
    TargetReport {
        target: target.name().into(),
        cases,
        findings: findings.load(Ordering::Relaxed),
        seconds,
        inputs_per_s: cases as f64 / seconds.max(1e-9),
        threads,
        input_bytes: bytes.load(Ordering::Relaxed),
        outcomes: target
            .outcomes()
            .iter()
            .zip(&outcomes)
            .map(|(n, c)| (n.to_string(), c.load(Ordering::Relaxed)))
            .collect(),
        kept,
    }
}
