//! `firmware-sim bench`: the socketcand path under load, measured end to end.
//!
//! One process hosts the server, the firmware loop (a real detector on a real blob) and two
//! Rust socketcand clients over loopback TCP: a sensor that sends whole control steps, and a
//! listener that receives everything the bus carries. It reports
//! - **throughput**: frames per second the sensor pushed through the server while the listener
//!   received every one of them (zero loss is checked, not assumed);
//! - **latency**: from the moment a step's last frame is written by the sensor to the moment its
//!   detector frame reaches the listener, p50 and p99, at a paced 20 Hz-like rate and flat out.
//!
//! Its inputs are checked before anything is allocated ([`BenchError::Invalid`]): every rate
//! finite, above 0 and at most [`MAX_RATE_FPS`]; a trial of at least 1 ms whose planned frames
//! (rate × length) stay within [`MAX_TRIAL_FRAMES`]; 1 to [`MAX_LATENCY_STEPS`] latency steps.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use detector_core::can::{ids, step_messages, RawFrame};
use detector_core::{RewardEncoder, OBS_DIM};
use serde::Serialize;

use crate::firmware::{run, Firmware, FirmwareConfig, RunLimits};
use can_link::bus::{Bus, BusError};
use can_link::hub::Hub;
use can_link::socketcand::client::SocketcandClient;
use can_link::socketcand::server::SocketcandServer;

/// The highest offered rate, frames/s (a 1 Mbit/s CAN bus carries at most ~9k).
pub const MAX_RATE_FPS: f64 = 10_000_000.0;
/// The most sensor frames one trial plans (they are built before it starts).
pub const MAX_TRIAL_FRAMES: f64 = 20_000_000.0;
/// The most latency steps.
pub const MAX_LATENCY_STEPS: usize = 1_000_000;

/// Why the bench did not run.
#[derive(Debug)]
pub enum BenchError {
    /// An input is out of range (the text says which and why).
    Invalid(String),
    /// The bus failed.
    Bus(BusError),
}

impl std::fmt::Display for BenchError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            BenchError::Invalid(why) => write!(f, "bench: {why}"),
            BenchError::Bus(e) => write!(f, "bench: {e}"),
        }
    }
}

impl std::error::Error for BenchError {}

impl From<BusError> for BenchError {
    fn from(e: BusError) -> Self {
        BenchError::Bus(e)
    }
}

/// Checks the bench's inputs (see the module docs).
pub fn validate(
    rates: &[f64],
    trial_time: Duration,
    latency_steps: usize,
) -> Result<(), BenchError> {
    let invalid = |s: String| Err(BenchError::Invalid(s));
    if rates.is_empty() {
        return invalid("no rate to try".into());
    }
    if trial_time < Duration::from_millis(1) {
        return invalid(format!(
            "a trial of {trial_time:?} is too short (at least 1 ms)"
        ));
    }
    for &fps in rates {
        if !fps.is_finite() || fps <= 0.0 || fps > MAX_RATE_FPS {
            return invalid(format!(
                "rate {fps} frames/s is not a finite rate in (0, {MAX_RATE_FPS}]"
            ));
        }
        let frames = fps * trial_time.as_secs_f64();
        if frames > MAX_TRIAL_FRAMES {
            return invalid(format!(
                "{fps} frames/s for {trial_time:?} plans {frames:.0} frames, more than {MAX_TRIAL_FRAMES}"
            ));
        }
    }
    if latency_steps == 0 || latency_steps > MAX_LATENCY_STEPS {
        return invalid(format!(
            "{latency_steps} latency steps is not in 1..={MAX_LATENCY_STEPS}"
        ));
    }
    Ok(())
}

/// One paced throughput trial.
#[derive(Debug, Serialize)]
pub struct Trial {
    /// Offered sensor frames per second.
    pub offered_fps: f64,
    /// Achieved sensor frames per second (sent / time to send).
    pub achieved_fps: f64,
    /// Sensor frames sent.
    pub sent: u64,
    /// Of those, received by the listening client.
    pub received: u64,
    /// Detector frames the listener received (one per step when nothing is lost).
    pub detector_frames: u64,
    /// Frames the firmware's receive queue dropped.
    pub firmware_rx_overflow: u64,
    /// Frames the server dropped for a client that fell behind.
    pub server_client_drops: u64,
    /// Frames the listener's own receive queue dropped.
    pub listener_rx_overflow: u64,
    /// Whether every frame reached both the listener and the firmware.
    pub lossless: bool,
}

/// Benchmark results.
#[derive(Debug, Serialize)]
pub struct BenchReport {
    /// Throughput trials at rising offered rates.
    pub trials: Vec<Trial>,
    /// Highest achieved rate of a lossless trial, frames/s.
    pub max_lossless_fps: f64,
    /// Steps timed for latency.
    pub latency_steps: usize,
    /// Median last-frame-to-detector-frame latency, µs.
    pub latency_p50_us: f64,
    /// 99th percentile, µs.
    pub latency_p99_us: f64,
    /// Worst, µs.
    pub latency_max_us: f64,
    /// Logical cores of the machine.
    pub cores: usize,
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let idx = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[idx.min(sorted.len() - 1)]
}

fn steps(n: usize, first: u8) -> Vec<Vec<RawFrame>> {
    (0..n)
        .map(|t| {
            let mut o = [0.0f32; OBS_DIM];
            for (i, v) in o.iter_mut().enumerate() {
                *v = 0.5 * ((t as f32) * 0.1 + i as f32).sin();
            }
            step_messages(first.wrapping_add(t as u8), t == 0, &o)
                .iter()
                .map(|m| m.to_raw())
                .collect()
        })
        .collect()
}

/// A server, a firmware loop and two clients (sensor, listener); `body` runs against them.
fn with_rig<T>(
    blob: &[u8],
    body: impl FnOnce(&mut SocketcandClient, &mut SocketcandClient) -> Result<T, BusError>,
) -> Result<(T, u64, u64), BusError> {
    let encoder =
        RewardEncoder::from_bytes(blob).map_err(|e| BusError::Protocol(format!("blob: {e}")))?;
    let hub = Hub::new();
    let addr = "127.0.0.1:0".parse().map_err(|_| BusError::Closed)?;
    let server = SocketcandServer::start(addr, Arc::clone(&hub))?;
    let stop = AtomicBool::new(false);
    let mut fw_port = hub.port();
    std::thread::scope(|s| {
        let fw = s.spawn(|| {
            // Step and silence timeouts longer than any pause here: this measures the path,
            // not the timers.
            let config = FirmwareConfig {
                step_timeout: Duration::from_secs(5),
                silence_timeout: Duration::from_secs(5),
                ..FirmwareConfig::default()
            };
            let mut fw = Firmware::new(encoder, config);
            let _ = run(&mut fw, &mut fw_port, &stop, RunLimits::default());
            fw_port.rx_overflow()
        });
        let result = (|| {
            let mut sensor = SocketcandClient::connect(server.local_addr(), "vcan0")?;
            let mut listener = SocketcandClient::connect(server.local_addr(), "vcan0")?;
            body(&mut sensor, &mut listener)
        })();
        stop.store(true, Ordering::Relaxed);
        let overflow = fw.join().unwrap_or(u64::MAX);
        let drops = server.counters().client_drops.load(Ordering::Relaxed);
        result.map(|r| (r, overflow, drops))
    })
}

/// Offers `fps` sensor frames per second for `duration`, in bursts of whole steps every 2 ms.
fn trial(blob: &[u8], fps: f64, duration: Duration) -> Result<Trial, BusError> {
    let n_steps = ((fps * duration.as_secs_f64()) / 6.0).ceil().max(1.0) as usize;
    let plan = steps(n_steps, 0);
    let tick = Duration::from_millis(2);
    let steps_per_tick = ((fps / 6.0) * tick.as_secs_f64()).max(1.0);
    let ((sent, received, detector, elapsed, listener_overflow), overflow, drops) =
        with_rig(blob, |sensor, listener| {
            let want = (plan.len() * 7) as u64;
            let start = Instant::now();
            let mut sent = 0u64;
            let (mut received, mut detector) = (0u64, 0u64);
            let mut last_rx = Instant::now();
            let mut next = 0usize;
            let mut batch = Vec::with_capacity(1024);
            while next < plan.len()
                || (received + detector < want && last_rx.elapsed() < Duration::from_millis(500))
            {
                // Send what is due by now.
                let due = ((start.elapsed().as_secs_f64() / tick.as_secs_f64()) * steps_per_tick)
                    as usize
                    + 1;
                if next < plan.len() && next < due {
                    let upto = due.min(plan.len());
                    batch.clear();
                    plan[next..upto]
                        .iter()
                        .for_each(|s| batch.extend_from_slice(s));
                    sensor.send_batch(&batch)?;
                    sent += batch.len() as u64;
                    next = upto;
                }
                // Drain what has arrived.
                while let Some(r) = listener.recv(Duration::ZERO)? {
                    last_rx = Instant::now();
                    match r.frame.standard_id() {
                        Some(ids::DETECTOR_OUTPUT) => detector += 1,
                        Some(ids::STATUS) => {}
                        _ => received += 1,
                    }
                }
                if next >= plan.len() {
                    std::thread::sleep(Duration::from_micros(200));
                }
            }
            Ok((
                sent,
                received,
                detector,
                start.elapsed(),
                listener.rx_overflow(),
            ))
        })?;
    let send_time = elapsed
        .as_secs_f64()
        .max(duration.as_secs_f64().min(elapsed.as_secs_f64()));
    Ok(Trial {
        offered_fps: fps,
        achieved_fps: sent as f64 / send_time,
        sent,
        received,
        detector_frames: detector,
        firmware_rx_overflow: overflow,
        server_client_drops: drops,
        listener_rx_overflow: listener_overflow,
        lossless: received == sent && overflow == 0 && detector == (sent / 6),
    })
}

/// Runs throughput trials at `rates` (frames/s, `trial_time` each) and a latency phase of
/// `latency_steps` steps `pace` apart.
pub fn run_bench(
    blob: &[u8],
    rates: &[f64],
    trial_time: Duration,
    latency_steps: usize,
    pace: Duration,
) -> Result<BenchReport, BenchError> {
    validate(rates, trial_time, latency_steps)?;
    let mut trials = Vec::new();
    for &fps in rates {
        trials.push(trial(blob, fps, trial_time)?);
    }
    let max_lossless_fps = trials
        .iter()
        .filter(|t| t.lossless)
        .map(|t| t.achieved_fps)
        .fold(0.0, f64::max);
    let (mut lat, _, _) = with_rig(blob, |sensor, listener| {
        let mut lat = Vec::with_capacity(latency_steps);
        for (t, step) in steps(latency_steps, 100).iter().enumerate() {
            let counter = 100u8.wrapping_add(t as u8);
            sensor.send_batch(&step[..5])?;
            sensor.send(&step[5])?;
            let t0 = Instant::now();
            let deadline = t0 + Duration::from_secs(2);
            while Instant::now() < deadline {
                match listener.recv(Duration::from_millis(50))? {
                    Some(r)
                        if r.frame.standard_id() == Some(ids::DETECTOR_OUTPUT)
                            && r.frame.data().first() == Some(&counter) =>
                    {
                        lat.push(t0.elapsed().as_secs_f64() * 1e6);
                        break;
                    }
                    _ => {}
                }
            }
            std::thread::sleep(pace);
        }
        Ok(lat)
    })?;
    lat.sort_by(f64::total_cmp);
    Ok(BenchReport {
        trials,
        max_lossless_fps,
        latency_steps: lat.len(),
        latency_p50_us: percentile(&lat, 0.50),
        latency_p99_us: percentile(&lat, 0.99),
        latency_max_us: lat.last().copied().unwrap_or(f64::NAN),
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
    })
}

use embedded_can::Frame;
