//! The fuzz targets, one module each, and the oracle they share for the `Detector`.

use detector_core::{DegradedReason, DetectorState, StepReport};
use rand_chacha::ChaCha8Rng;

pub mod assembler;
pub mod blob;
pub mod candump;
pub mod client;
pub mod server;
pub mod tokenizer;

/// A broken property: what [`Target::check`] found wrong with the code under test on an
/// input (a finding, not a refused input: refusing bad input is an outcome class).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Violation(pub String);

impl From<String> for Violation {
    fn from(message: String) -> Self {
        Self(message)
    }
}

impl From<&str> for Violation {
    fn from(message: &str) -> Self {
        Self(message.to_string())
    }
}

/// What a target is: the data behind [`Target::name`], [`Target::describe`] and
/// [`Target::outcomes`], one `static` per target beside its type.
#[derive(Debug)]
pub struct About {
    /// Short name (`--target NAME`).
    pub name: &'static str,
    /// What it exercises, one line.
    pub description: &'static str,
    /// The classes [`Target::check`] sorts inputs into (how deep they got), the deepest last.
    pub outcomes: &'static [&'static str],
}

/// One fuzz target: a generator of inputs from real seeds and an oracle over an input.
pub trait Target: Sync {
    /// What it is: its name, what it exercises and its outcome classes.
    fn about(&self) -> &'static About;
    /// Short name (`--target NAME`).
    fn name(&self) -> &'static str {
        self.about().name
    }
    /// What it exercises, one line.
    fn describe(&self) -> &'static str {
        self.about().description
    }
    /// The classes [`Target::check`] sorts inputs into (how deep they got).
    fn outcomes(&self) -> &'static [&'static str] {
        self.about().outcomes
    }
    /// Writes one input into `out` (empty on entry), from the case's generator only.
    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>);
    /// Runs the code under test on `input`: `Ok(outcome class)` or the broken property. A
    /// panic inside is caught by the runner.
    fn check(&self, input: &[u8]) -> Result<usize, Violation>;
}

/// Every target, in campaign order.
pub fn all_targets() -> Vec<Box<dyn Target>> {
    vec![
        Box::new(blob::BlobTarget::new()),
        Box::new(assembler::AssemblerTarget::new()),
        Box::new(tokenizer::TokenizerTarget::new()),
        Box::new(client::ClientTarget::new()),
        Box::new(server::ServerTarget::new()),
        Box::new(candump::CandumpTarget::new()),
    ]
}

/// What the caller handed `Detector::step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepInput {
    /// `None`: the step was degraded upstream.
    Missing,
    /// 19 values, all finite.
    Finite,
    /// 19 values, at least one NaN or infinite.
    NonFinite,
    /// A slice that is not 19 values long.
    WrongLength,
}

impl StepInput {
    /// Classifies an observation slice.
    pub fn of(observation: Option<&[f32]>) -> Self {
        match observation {
            None => Self::Missing,
            Some(o) if o.len() != detector_core::OBS_DIM => Self::WrongLength,
            Some(o) if o.iter().all(|v| v.is_finite()) => Self::Finite,
            Some(_) => Self::NonFinite,
        }
    }
}

/// The properties every `StepReport` must have: non-finite values fail closed (never
/// `Normal`), the reported reward and window mean are finite whenever present, the verdict
/// agrees with the threshold, `degraded` is set exactly on `Degraded` steps, and an alarm
/// latches.
pub fn check_report(
    report: &StepReport,
    input: StepInput,
    threshold: f32,
    latched_before: bool,
) -> Result<(), Violation> {
    let fail = |what: &str| {
        Err(Violation(format!(
            "{what}: input {input:?}, report {report:?}"
        )))
    };
    if report.reward.is_some_and(|r| !r.is_finite()) {
        return fail("reported reward is not finite");
    }
    if report.window_mean.is_some_and(|m| !m.is_finite()) {
        return fail("reported window mean is not finite");
    }
    if (report.state == DetectorState::Degraded) != report.degraded.is_some() {
        return fail("`degraded` reason set iff state is Degraded broken");
    }
    match report.state {
        DetectorState::Normal | DetectorState::Alarm | DetectorState::WarmingUp => {
            if input != StepInput::Finite {
                return fail("a step without 19 finite values was not Degraded");
            }
            if report.reward.is_none() {
                return fail("a scored step reports no reward");
            }
        }
        DetectorState::Degraded => {
            let expected_reason = match input {
                StepInput::Missing => Some(DegradedReason::Incomplete),
                _ => None,
            };
            if let Some(r) = expected_reason {
                if report.degraded != Some(r) {
                    return fail("a missing step is not Degraded(Incomplete)");
                }
            }
            if matches!(input, StepInput::NonFinite | StepInput::WrongLength)
                && !matches!(report.degraded, Some(DegradedReason::Refused(_)))
            {
                return fail("a non-finite or wrong-length observation was not refused");
            }
            if report.reward.is_some() || report.window_mean.is_some() {
                return fail("a Degraded step reports a reward or window mean");
            }
        }
    }
    match (report.state, report.window_mean) {
        (DetectorState::Normal, Some(m)) if m < threshold => fail("Normal below the threshold"),
        (DetectorState::Alarm, Some(m)) if m >= threshold => fail("Alarm at/above the threshold"),
        (DetectorState::Normal | DetectorState::Alarm, None) => fail("a verdict without a mean"),
        (DetectorState::WarmingUp, Some(_)) => fail("WarmingUp with a window mean"),
        _ => {
            if report.state == DetectorState::Alarm && !report.alarm_latched {
                return fail("Alarm without the latch");
            }
            if latched_before && !report.alarm_latched {
                return fail("the alarm latch cleared without a reset");
            }
            Ok(())
        }
    }
}

/// Little-endian f32s of a byte slice (a trailing partial word is ignored).
pub fn f32s(bytes: &[u8]) -> impl Iterator<Item = f32> + '_ {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
}

/// A reader over an input's bytes that runs dry instead of failing.
pub struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    /// Reads from `bytes`.
    pub fn new(bytes: &'a [u8]) -> Self {
        Self { bytes }
    }
    /// Bytes left.
    pub fn remaining(&self) -> usize {
        self.bytes.len()
    }
    /// The next `n` bytes, or `None` (and nothing consumed) if fewer are left.
    pub fn take(&mut self, n: usize) -> Option<&'a [u8]> {
        if self.bytes.len() < n {
            return None;
        }
        let (head, tail) = self.bytes.split_at(n);
        self.bytes = tail;
        Some(head)
    }
    /// The next byte.
    pub fn u8(&mut self) -> Option<u8> {
        self.take(1).map(|b| b[0])
    }
    /// The next little-endian u16.
    pub fn u16(&mut self) -> Option<u16> {
        self.take(2).map(|b| u16::from_le_bytes([b[0], b[1]]))
    }
    /// The next little-endian u32.
    pub fn u32(&mut self) -> Option<u32> {
        self.take(4)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    /// The next little-endian f32.
    pub fn f32(&mut self) -> Option<f32> {
        self.u32().map(f32::from_bits)
    }
    /// Everything left.
    pub fn rest(&mut self) -> &'a [u8] {
        std::mem::take(&mut self.bytes)
    }
}
