//! The monitor-only image: what a deployed monitor holds, for the flash and RAM figures of
//! issue 12's goal. detector-core's [`Monitor`] (step assembler, encoder, window, alarm) over
//! the blob in flash, fed CAN frames and emitting one detector frame per step, and nothing of
//! the test harness: no candump text parser (the logs arrive as binary frame records parsed at
//! build time, in `.canlog` like the text logs, standing in for the CAN receive FIFO), no
//! `core::fmt`, no measurement code beyond the stack paint.
//!
//! The transmit side is the one concession: each detector frame goes out through semihosting
//! as the candump line `firmware-sim offline` prints (formatted by hand, ~0.2 KiB of code) so
//! that `scripts/mcu.sh` checks this image's frames against the host's byte for byte, as it
//! does the harness image's. Prints `#log`/`#end` around each log, `#stack peak=<bytes>` at the
//! end, `#error` if the blob is refused; exits through semihosting (0 when every log produced
//! frames).
#![no_std]
#![no_main]

use core::arch::asm;

use cortex_m_rt::entry;
use cortex_m_semihosting::hio;
use detector_core::can::{Monitor, MonitorOutput, RawFrame};
use detector_core::{AlarmReset, MonitorConfig, RewardEncoder};
use embedded_can::{ExtendedId, Frame as _, Id, StandardId};

include!("../common.rs");
include!("../stack.rs");

#[path = "../panic.rs"]
mod panic;
/// No message: a panic (none is reachable from detector-core's input paths) ends the run
/// (src/panic.rs), without `core::fmt` or location strings in this image.
const PANIC_LOCATION: bool = false;

/// 4-byte alignment for the embedded blob.
#[repr(C, align(4))]
pub struct Aligned<T: ?Sized>(T);

/// One received frame: the monitor's clock when it arrives (ms since the log's first frame),
/// its log timestamp (for the printed line), id (bit 31: extended), length and data.
pub struct Rec {
    now_ms: u32,
    secs: u32,
    micros: u32,
    id: u32,
    len: u8,
    data: [u8; 8],
}

include!(concat!(env!("OUT_DIR"), "/embedded.rs"));
include!(concat!(env!("OUT_DIR"), "/frames.rs"));

/// `firmware-sim offline`'s configuration (as the harness image's).
const CONFIG: MonitorConfig = MonitorConfig {
    alarm_reset: AlarmReset::PerEpisode,
    ..MonitorConfig::DEFAULT
};

/// A line being written (no `core::fmt`).
struct Line {
    buf: [u8; 64],
    len: usize,
}

impl Line {
    fn new() -> Self {
        Self {
            buf: [0; 64],
            len: 0,
        }
    }
    fn bytes(&mut self, s: &[u8]) {
        for b in s {
            if let Some(d) = self.buf.get_mut(self.len) {
                *d = *b;
                self.len += 1;
            }
        }
    }
    /// `v` in decimal, at least `width` digits.
    fn decimal(&mut self, mut v: u32, width: usize) {
        let mut digits = [0u8; 20];
        let mut n = 0;
        while (v > 0 || n < width.max(1)) && n < digits.len() {
            digits[n] = b'0' + (v % 10) as u8;
            v /= 10;
            n += 1;
        }
        for k in (0..n).rev() {
            self.bytes(&digits[k..k + 1]);
        }
    }
    /// The low `digits` nibbles of `v` in upper-case hex.
    fn hex(&mut self, v: u32, digits: u32) {
        for k in (0..digits).rev() {
            let d = ((v >> (4 * k)) & 0xF) as usize;
            self.bytes(&b"0123456789ABCDEF"[d..d + 1]);
        }
    }
    fn send(&mut self, out: &mut hio::HostStream) {
        self.bytes(b"\n");
        let _ = out.write_all(self.buf.get(..self.len).unwrap_or(&[]));
        self.len = 0;
    }
}

/// The detector frame as `firmware-sim offline` prints it: `(s.µs) vcan0 ID#DATA`.
fn emit(out: &mut hio::HostStream, (secs, micros): (u32, u32), o: &MonitorOutput) {
    let frame = o.message().to_raw();
    let mut line = Line::new();
    line.bytes(b"(");
    line.decimal(secs, 1);
    line.bytes(b".");
    line.decimal(micros, 6);
    line.bytes(b") vcan0 ");
    match frame.id() {
        Id::Standard(id) => line.hex(u32::from(id.as_raw()), 3),
        Id::Extended(id) => line.hex(id.as_raw(), 8),
    }
    line.bytes(b"#");
    for b in frame.data() {
        line.hex(u32::from(*b), 2);
    }
    line.send(out);
}

fn frame_of(r: &Rec) -> Option<RawFrame> {
    let data = r.data.get(..usize::from(r.len))?;
    let id: Id = if r.id & 0x8000_0000 != 0 {
        ExtendedId::new(r.id & 0x1FFF_FFFF)?.into()
    } else {
        StandardId::new(u16::try_from(r.id).ok()?)?.into()
    };
    RawFrame::new(id, data)
}

/// Replays one log through a fresh monitor; returns the detector frames emitted.
fn replay(out: &mut hio::HostStream, encoder: &RewardEncoder<'static>, recs: &[Rec]) -> u32 {
    let mut monitor = Monitor::new(encoder.clone(), CONFIG);
    let mut frames = 0;
    for r in recs {
        let Some(frame) = frame_of(r) else { continue };
        let timed_out = monitor.tick(r.now_ms);
        let pushed = monitor.push(&frame, r.now_ms);
        for o in timed_out.iter().chain(pushed.iter()) {
            emit(out, (r.secs, r.micros), o);
            frames += 1;
        }
    }
    if let Some(o) = monitor.flush() {
        emit(out, (0, 0), &o);
        frames += 1;
    }
    frames
}

fn run(out: &mut hio::HostStream) -> bool {
    let mut line = Line::new();
    let Ok(encoder) = RewardEncoder::from_bytes(&BLOB.0) else {
        line.bytes(b"#error blob refused");
        line.send(out);
        return false;
    };
    let mut ok = true;
    for (name, recs, bad) in FRAMES.iter() {
        line.bytes(b"#log ");
        line.bytes(name.as_bytes());
        line.send(out);
        let frames = replay(out, &encoder, recs);
        line.bytes(b"#end ");
        line.bytes(name.as_bytes());
        line.bytes(b" frames=");
        line.decimal(frames, 1);
        line.bytes(b" bad_lines=");
        line.decimal(*bad, 1);
        line.send(out);
        ok &= frames > 0;
    }
    line.bytes(b"#stack peak=");
    line.decimal(stack_peak().0, 1);
    line.send(out);
    ok
}

#[entry]
fn main() -> ! {
    paint_run_exit(run)
}
