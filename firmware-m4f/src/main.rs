//! The AVRIL fault monitor on a Cortex-M4F (thumbv7em-none-eabihf), run in QEMU's mps2-an386;
//! the same source builds for a Cortex-M0 (thumbv6m-none-eabi, QEMU's microbit).
//!
//! It replays the sensor frames of the candump logs embedded at build time (see build.rs)
//! through detector-core's [`Monitor`] — the same monitor loop firmware-sim and the no_std
//! proof run — and prints one detector frame per step through semihosting as a candump line,
//! exactly as `firmware-sim offline --alarm-reset per-episode` prints them (the timestamp of the
//! sensor frame that closed the step; 0 for a step closed at the end of the log). The monitor's
//! clock is the log's own timestamps (ms since the first line), with `Monitor::tick` called
//! before every frame, as a device receiving those frames at their recorded times would.
//!
//! Then it measures, on the emulated core (see scripts/mcu.sh and docs/mcu.md for the method):
//! SysTick ticks over a loop of known length (calibration), over N calls of
//! `RewardEncoder::infer`, and over the monitor's own calls per log; and the stack peak, by
//! painting the stack at start and scanning it at the end. Lines starting with `#` are these
//! measurements; the exit status (semihosting) is 0 when every blob and log was processed.
#![no_std]
#![no_main]

use core::arch::asm;
use core::fmt::Write as _;

use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use detector_core::can::candump::{parse_line, write_line};
use detector_core::can::{Monitor, MonitorOutput, StepAssembler};
use detector_core::{AlarmReset, MonitorConfig, RewardEncoder};

include!("common.rs");
include!("stack.rs");

mod panic;
/// The panic handler prints where (src/panic.rs).
const PANIC_LOCATION: bool = true;

/// 4-byte alignment for the embedded blob.
#[repr(C, align(4))]
pub struct Aligned<T: ?Sized>(T);

include!(concat!(env!("OUT_DIR"), "/embedded.rs"));

/// Inferences timed for the per-inference count.
const INFERENCES: u32 = 64;
/// The calibration loop's iteration counts (two instructions each: `subs`, `bne`).
const CAL_SHORT: u32 = 100_000;
const CAL_LONG: u32 = 1_100_000;

/// `firmware-sim offline`'s configuration: `MonitorConfig::DEFAULT` (step timeout 75 ms,
/// silence 250 ms, at most one reset per 10 steps, resync after 8 late frames) with the alarm
/// cleared at an episode start (`--alarm-reset per-episode`, offline's default).
const CONFIG: MonitorConfig = MonitorConfig {
    alarm_reset: AlarmReset::PerEpisode,
    ..MonitorConfig::DEFAULT
};

/// A line buffer for semihosting output (one host call per line).
struct Line {
    buf: [u8; 160],
    len: usize,
}

impl Line {
    const fn new() -> Self {
        Self {
            buf: [0; 160],
            len: 0,
        }
    }
    fn flush(&mut self, out: &mut hio::HostStream) {
        let _ = self.buf.get_mut(self.len).map(|b| *b = b'\n');
        let _ = out.write_all(self.buf.get(..self.len + 1).unwrap_or(&self.buf));
        self.len = 0;
    }
}

impl core::fmt::Write for Line {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        let end = self.len + s.len();
        // One byte kept for the newline.
        if end >= self.buf.len() {
            return Err(core::fmt::Error);
        }
        let dst = self.buf.get_mut(self.len..end).ok_or(core::fmt::Error)?;
        dst.copy_from_slice(s.as_bytes());
        self.len = end;
        Ok(())
    }
}

/// SysTick's current value (a 24-bit down-counter at the core clock).
#[inline(always)]
fn now_ticks() -> u32 {
    cortex_m::peripheral::SYST::get_current()
}

/// Ticks elapsed from `start` to `end` on the 24-bit down-counter.
#[inline(always)]
fn ticks_between(start: u32, end: u32) -> u32 {
    start.wrapping_sub(end) & 0x00FF_FFFF
}

/// Exactly `2 n` instructions (`n` ≥ 1).
#[inline(never)]
fn known_loop(n: u32) {
    // SAFETY: touches only its own register.
    unsafe {
        asm!("2:", "subs {0}, {0}, #1", "bne 2b", inout(reg) n => _, options(nomem, nostack));
    }
}

/// Marks for an instruction trace (`-d exec -singlestep`): the instructions executed between
/// the first entry of `marker_begin` and that of `marker_end` are the timed inference loop's.
#[inline(never)]
#[no_mangle]
fn marker_begin() {
    core::hint::black_box(());
}

/// See [`marker_begin`].
#[inline(never)]
#[no_mangle]
fn marker_end() {
    core::hint::black_box(1u32);
}

fn emit(out: &mut hio::HostStream, line: &mut Line, timestamp_us: u64, o: &MonitorOutput) {
    let _ = write_line(line, timestamp_us, "vcan0", &o.message().to_raw());
    line.flush(out);
}

/// Replays one log; returns (detector frames, lines refused, SysTick ticks spent in the monitor).
fn replay(
    out: &mut hio::HostStream,
    line: &mut Line,
    encoder: &RewardEncoder<'static>,
    text: &[u8],
) -> (u32, u32, u32) {
    let mut monitor = Monitor::new(encoder.clone(), CONFIG);
    let (mut frames, mut bad, mut ticks) = (0u32, 0u32, 0u32);
    let mut first_us: Option<u64> = None;
    for raw in text.split(|&b| b == b'\n') {
        let Ok(s) = core::str::from_utf8(raw) else {
            bad += 1;
            continue;
        };
        if s.trim().is_empty() {
            continue;
        }
        let Ok(l) = parse_line(s) else {
            bad += 1;
            continue;
        };
        let t0 = *first_us.get_or_insert(l.timestamp_us);
        let now_ms = (l.timestamp_us.wrapping_sub(t0) / 1000) as u32;
        let start = now_ticks();
        let timed_out = monitor.tick(now_ms);
        let pushed = monitor.push(&l.frame, now_ms);
        ticks = ticks.wrapping_add(ticks_between(start, now_ticks()));
        for o in timed_out.iter().chain(pushed.iter()) {
            emit(out, line, l.timestamp_us, o);
            frames += 1;
        }
    }
    let start = now_ticks();
    let flushed = monitor.flush();
    ticks = ticks.wrapping_add(ticks_between(start, now_ticks()));
    if let Some(o) = flushed {
        emit(out, line, 0, &o);
        frames += 1;
    }
    (frames, bad, ticks)
}

/// The first complete observation of a log (for the inference measurement).
fn first_observation(text: &[u8]) -> Option<detector_core::Observation> {
    let mut assembler = StepAssembler::new();
    for raw in text.split(|&b| b == b'\n') {
        let Ok(l) = core::str::from_utf8(raw)
            .map_err(|_| ())
            .and_then(|s| parse_line(s).map_err(|_| ()))
        else {
            continue;
        };
        if let Some(o) = assembler.push(&l.frame).and_then(|s| s.observation) {
            return Some(o);
        }
    }
    None
}

fn run(out: &mut hio::HostStream) -> bool {
    let mut line = Line::new();
    let encoder = match RewardEncoder::from_bytes(&BLOB.0) {
        Ok(e) => e,
        Err(_) => {
            // No `Display` of the error here: its float formatting alone is ~15 KiB of flash.
            // `firmware-sim inspect` names the reason on the host.
            let _ = write!(line, "#error blob {BLOB_NAME} refused");
            line.flush(out);
            return false;
        }
    };
    let _ = write!(
        line,
        "#blob name={BLOB_NAME} bytes={} macs={}",
        BLOB.0.len(),
        encoder.blob().mac_count()
    );
    line.flush(out);

    let mut syst = match cortex_m::Peripherals::take() {
        Some(p) => p.SYST,
        None => return false,
    };
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(0x00FF_FFFF);
    syst.clear_current();
    syst.enable_counter();

    let mut ok = true;
    for (name, text) in LOGS.iter() {
        let _ = write!(line, "#log {name}");
        line.flush(out);
        let (frames, bad, ticks) = replay(out, &mut line, &encoder, text);
        let _ = write!(
            line,
            "#end {name} frames={frames} bad_lines={bad} monitor_ticks={ticks}"
        );
        line.flush(out);
        ok &= frames > 0;
    }

    // Calibration: ticks over two loops of known length; their difference is 2 (LONG − SHORT)
    // instructions, free of the timer reads' own cost.
    for n in [CAL_SHORT, CAL_LONG] {
        let start = now_ticks();
        known_loop(core::hint::black_box(n));
        let t = ticks_between(start, now_ticks());
        let _ = write!(line, "#cal iterations={n} instructions={} ticks={t}", 2 * n);
        line.flush(out);
    }

    // Inference: N calls of `infer_observation` on a real observation (the first complete step
    // of the first log; a fixed one without logs), against N turns of the same loop without it.
    // It is the monitor's per-step call: a Markov-state encoder builds (o_t, o_t − o_{t−1}) from
    // the previous observation (here the same one; the cost does not depend on the values).
    let obs = LOGS
        .first()
        .and_then(|(_, t)| first_observation(t))
        .unwrap_or([0.1; detector_core::OBS_DIM]);
    let encoder = core::hint::black_box(&encoder);
    if encoder.infer_observation(&obs, Some(&obs)).is_err() {
        // A refused inference would time an early return, not the network.
        let _ = write!(line, "#error inference refused on the timing observation");
        line.flush(out);
        return false;
    }
    marker_begin();
    let start = now_ticks();
    for _ in 0..INFERENCES {
        let o = core::hint::black_box(&obs);
        let _ = core::hint::black_box(encoder.infer_observation(o, Some(o)));
    }
    let full = ticks_between(start, now_ticks());
    marker_end();
    let start = now_ticks();
    for _ in 0..INFERENCES {
        let _ = core::hint::black_box(core::hint::black_box(&obs));
    }
    let empty = ticks_between(start, now_ticks());
    // The reward as its bits: printing a float would link ~15 KiB of float formatting.
    let reward = encoder
        .infer_observation(&obs, Some(&obs))
        .map(|p| p.reward)
        .unwrap_or(f32::NAN);
    let _ = write!(
        line,
        "#infer n={INFERENCES} ticks={full} empty_ticks={empty} reward_bits={:08x}",
        reward.to_bits()
    );
    line.flush(out);

    let (peak, painted) = stack_peak();
    let _ = write!(line, "#stack peak={peak} painted={painted}");
    line.flush(out);
    ok
}

#[entry]
fn main() -> ! {
    paint_run_exit(run)
}
