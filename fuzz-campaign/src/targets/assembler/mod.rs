//! `assembler`: the `StepAssembler` fed arbitrary frame sequences, each step it hands out run
//! through two `Detector`s (the shipped Door int8 blob, and an f32 motion-state model), as the
//! firmware loop does (a step marker flagged `episode_start` resets the detector).
//!
//! Input: a sequence of operations ([`Op`], encoded as tagged records): raw standard,
//! extended and remote frames, `push_parts` with any id and up to 64 data bytes, parsed
//! messages pushed directly (their floats may be NaN or infinite), and step-timer flushes.
//!
//! Seeds: real steps from `step_messages` over a smooth episode, with the monitor's own
//! frames in between. Mutations: frames reordered, duplicated, dropped; step markers late or
//! missing; counters rewritten (random, ±1, ±128, wrap-around); whole steps dropped or
//! repeated; unknown ids, short, extended, remote and over-long frames; data bytes flipped;
//! the target lost; non-finite floats in pushed messages.
//!
//! Oracle: no panic; every frame pushed is accounted exactly once (`LinkCounters::accounted`);
//! steps handed out = complete + degraded; a step's observation is present iff no frame is
//! missing (and none on a degraded one); step counters handed out strictly increase (mod 256);
//! an observation assembled from bus frames is finite (a frame carries scaled integers); and
//! every `StepReport` passes [`super::check_report`]: a non-finite observation (pushed as a
//! message) must come out `Degraded`, never `Normal`.
//!
//! `op.rs` holds the input record ([`Op`]), `mutations.rs` the seeds and the edits on them;
//! this file the target and its oracle.

mod mutations;
mod op;

pub use op::Op;

use detector_core::blob::{Activation, InputKind, OutputHead};
use detector_core::can::assembler::slot;
use detector_core::can::assembler::AssemblerConfig;
use detector_core::can::{AssembledStep, StepAssembler};
use detector_core::owned::{FloatMlp, OwnedModel};
use detector_core::{Detector, RewardEncoder};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{check_report, About, Reader, StepInput, Target, Violation};
use crate::corpus::SHIPPED_BLOBS;
use mutations::junk;

/// Most operations per case.
pub const MAX_OPS: usize = 400;

/// The assembler target.
pub struct AssemblerTarget {
    int8: RewardEncoder<'static>,
    delta: RewardEncoder<'static>,
}

impl AssemblerTarget {
    /// Loads the Door int8 blob and builds the motion-state model.
    pub fn new() -> Self {
        let door = SHIPPED_BLOBS
            .iter()
            .find(|(n, _)| *n == "door_int8")
            .map(|(_, b)| *b)
            .unwrap_or(&[]);
        let kind = InputKind::ObservationDelta;
        let mlp = FloatMlp::random(kind.state_len(), &[32], Activation::Elu, 5);
        let delta_bytes = OwnedModel::from_f32(&mlp, 5, OutputHead::Beta)
            .with_input_kind(kind)
            .with_alarm(3, 0.5)
            .to_bytes()
            .expect("a valid synthetic model");
        let delta_bytes: &'static [u8] = Box::leak(delta_bytes.into_boxed_slice());
        let int8 = RewardEncoder::from_bytes(door)
            .or_else(|_| RewardEncoder::from_bytes(delta_bytes))
            .expect("a loadable model");
        let delta = RewardEncoder::from_bytes(delta_bytes).expect("a loadable model");
        Self { int8, delta }
    }
}

impl Default for AssemblerTarget {
    fn default() -> Self {
        Self::new()
    }
}

static ABOUT: About = About {
    name: "assembler",
    description: "StepAssembler on reordered/duplicated/missing/late frames and random counters, into two Detectors",
    outcomes: &[
    "no step handed out",
    "only degraded steps",
    "complete steps scored",
],
};

/// What one step did to the detectors: checks every report.
fn score(
    detector: &mut Detector<'_>,
    latched: &mut bool,
    step: &AssembledStep,
) -> Result<(), Violation> {
    if step.episode_start {
        detector.reset();
        *latched = false;
    }
    let obs = step.observation.as_ref().map(|o| &o[..]);
    let report = detector.step(obs);
    check_report(&report, StepInput::of(obs), detector.threshold(), *latched)
        .map_err(|e| format!("step {}: {e}", step.counter))?;
    *latched = report.alarm_latched;
    Ok(())
}

impl Target for AssemblerTarget {
    fn about(&self) -> &'static About {
        &ABOUT
    }

    fn generate(&self, rng: &mut ChaCha8Rng, out: &mut Vec<u8>) {
        // The assembler's configuration: the default mostly, any resync threshold else.
        out.push(if rng.random_bool(0.7) {
            AssemblerConfig::DEFAULT.resync_after_late
        } else {
            rng.random()
        });
        let mut ops = if rng.random_bool(0.03) {
            // No seed at all: random ops.
            (0..rng.random_range(1..64))
                .map(|_| junk(rng, None))
                .collect()
        } else {
            Self::base(rng)
        };
        let edits = rng.random_range(0..=8);
        for _ in 0..edits {
            Self::mutate(rng, &mut ops);
        }
        for op in &ops {
            op.encode(out);
        }
        if rng.random_bool(0.02) {
            // Random bytes decoded as records.
            for _ in 0..rng.random_range(1..64) {
                out.push(rng.random());
            }
        }
    }

    fn check(&self, input: &[u8]) -> Result<usize, Violation> {
        let mut r = Reader::new(input);
        let resync_after_late = r.u8().unwrap_or(AssemblerConfig::DEFAULT.resync_after_late);
        let mut asm = StepAssembler::with_config(AssemblerConfig { resync_after_late });
        let mut detectors = [
            (Detector::new(self.int8.clone()), false),
            (Detector::new(self.delta.clone()), false),
        ];
        let mut pushed = 0u64;
        let mut handed_out = 0u64;
        let mut complete = 0u64;
        let mut non_finite_pushed = false;
        let mut last_counter: Option<u8> = None;
        let mut last_resyncs = 0u32;
        let mut ops = 0usize;
        let mut handle = |step: AssembledStep,
                          non_finite_pushed: bool,
                          resyncs: (u32, u32),
                          detectors: &mut [(Detector<'_>, bool); 2]|
         -> Result<(), Violation> {
            handed_out += 1;
            if step.missing & !slot::ALL != 0 {
                return Err(Violation(format!(
                    "missing mask {:#x} beyond the six slots",
                    step.missing
                )));
            }
            match (&step.observation, step.missing) {
                (Some(_), m) if m != 0 => {
                    return Err(Violation(format!(
                        "an observation with frames missing ({m:#x})"
                    )))
                }
                (Some(o), _) => {
                    complete += 1;
                    if !non_finite_pushed && o.iter().any(|v| !v.is_finite()) {
                        return Err(Violation(format!(
                            "a non-finite observation assembled from bus frames: {o:?}"
                        )));
                    }
                }
                (None, _) => {}
            }
            // Counters advance, unless the assembler re-anchored to a restarted stream since
            // the previous step was handed out (a resync hands out the step it closes, so
            // the count before the op that handed that one out is the reference).
            let (resyncs_before, resyncs_after) = resyncs;
            if let Some(prev) = last_counter {
                if (step.counter.wrapping_sub(prev) as i8) <= 0 && resyncs_after == last_resyncs {
                    return Err(Violation(format!(
                        "step {} handed out after step {prev}, no resync between",
                        step.counter
                    )));
                }
            }
            last_counter = Some(step.counter);
            last_resyncs = resyncs_before;
            for (d, latched) in detectors.iter_mut() {
                score(d, latched, &step)?;
            }
            Ok(())
        };
        while let Some(op) = Op::decode(&mut r) {
            ops += 1;
            if ops > MAX_OPS * 2 {
                break;
            }
            non_finite_pushed |= op.non_finite();
            if op.is_frame() {
                pushed += 1;
            }
            let resyncs_before = asm.counters().resyncs;
            let step = match &op {
                Op::Frame(f) => asm.push(f),
                Op::Parts(id, data) => asm.push_parts(*id, data),
                Op::Msg(m) => asm.push_message(*m),
                Op::Flush => asm.flush(),
            };
            if let Some(step) = step {
                let resyncs = (resyncs_before, asm.counters().resyncs);
                handle(step, non_finite_pushed, resyncs, &mut detectors)?;
            }
            let accounted = asm.counters().accounted();
            if accounted != pushed {
                return Err(Violation(format!(
                    "{pushed} frames pushed, {accounted} accounted for: {:?}",
                    asm.counters()
                )));
            }
        }
        if let Some(step) = asm.flush() {
            let resyncs = (asm.counters().resyncs, asm.counters().resyncs);
            handle(step, non_finite_pushed, resyncs, &mut detectors)?;
        }
        if asm.flush().is_some() || asm.has_open_step() {
            return Err(Violation::from("a second flush handed out a step"));
        }
        let c = asm.counters();
        let counted = u64::from(c.steps_complete) + u64::from(c.steps_degraded);
        if counted != handed_out {
            return Err(Violation(format!(
                "{handed_out} steps handed out, counters say {counted}: {c:?}"
            )));
        }
        if u64::from(c.steps_complete) != complete {
            return Err(Violation(format!(
                "{complete} complete steps handed out, counters say {}",
                c.steps_complete
            )));
        }
        Ok(match (handed_out, complete) {
            (0, _) => 0,
            (_, 0) => 1,
            _ => 2,
        })
    }
}
