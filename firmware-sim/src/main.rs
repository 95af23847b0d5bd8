//! `firmware-sim`: run the fault monitor firmware on a host CAN bus.
//!
//! Every numeric flag is checked by clap before anything runs: a threshold must be finite, a
//! period, timeout or count that would be meaningless at zero must be at least 1, rates must
//! be finite and positive, and every value has an upper bound that keeps the program's memory
//! and timers sane (`firmware-sim run --threshold NaN` or `bench --rates inf` is a usage
//! error, exit code 2, naming the flag).
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, Context, Result};
use can_link::bus::{Bus, BusSpec};
use can_link::hub::Hub;
use can_link::socketcan_bus::SocketCanBus;
use can_link::socketcand::server::{ServerConfig, SocketcandServer};
use clap::{Parser, Subcommand};
use detector_core::blob::{ModelBlob, Numeric};
use detector_core::{AlarmReset, RewardEncoder};
use firmware_sim::args::{finite_f32, rate};
use firmware_sim::firmware::{run, settle, Firmware, FirmwareConfig, RunLimits};

#[derive(Parser)]
#[command(
    name = "firmware-sim",
    version,
    about = "The AVRIL fault-monitor firmware on a host CAN bus"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Load a detector blob, join the bus and monitor until Ctrl-C (prints the counters).
    Run {
        /// Detector blob written by `host-trainer export`.
        #[arg(long)]
        blob: PathBuf,
        /// `vcan0`/`can0` (SocketCAN) or `socketcand://HOST:PORT` (serve the userspace bus;
        /// loopback unless a non-loopback HOST is given; port 0 picks a free port).
        #[arg(long, default_value = "socketcand://127.0.0.1:29536")]
        bus: String,
        /// Period of the status frame, ms.
        #[arg(long, default_value_t = 1000, value_parser = millis(), allow_negative_numbers = true)]
        status_period_ms: u64,
        /// A step still incomplete after this long is reported degraded, ms.
        #[arg(long, default_value_t = 75, value_parser = millis(), allow_negative_numbers = true)]
        step_timeout_ms: u64,
        /// With an episode open, no step for this long is reported as a degraded frame (and
        /// again every this long), ms.
        #[arg(long, default_value_t = 250, value_parser = millis(), allow_negative_numbers = true)]
        silence_timeout_ms: u64,
        /// What an episode start does to a latched alarm: `latched` keeps it until restart (a
        /// deployed monitor); `per-episode` clears it (replays of several episodes).
        #[arg(long, value_enum, default_value_t = ResetPolicy::Latched)]
        alarm_reset: ResetPolicy,
        #[command(flatten)]
        policy: PolicyArgs,
        /// Override the blob's alarm threshold (a finite number).
        #[arg(long, value_parser = finite_f32, allow_hyphen_values = true)]
        threshold: Option<f32>,
        /// Stop after this many detector frames.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..), allow_negative_numbers = true)]
        max_steps: Option<u64>,
        /// Stop once no frame has arrived for this long (after the first), ms.
        #[arg(long, value_parser = millis(), allow_negative_numbers = true)]
        idle_exit_ms: Option<u64>,
        /// Print events and the final counters as JSON lines.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        server: ServerArgs,
    },
    /// Measure the socketcand path: lossless frames/s at rising rates and step latency (JSON).
    Bench {
        /// Detector blob to run (any valid blob).
        #[arg(long)]
        blob: PathBuf,
        /// Offered sensor rates to try, frames/s (each finite, > 0, at most 10,000,000).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "8000,40000,80000,120000,160000",
            value_parser = rate,
            allow_negative_numbers = true
        )]
        rates: Vec<f64>,
        /// Length of each rate trial, ms (1 to 600,000).
        #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(1..=600_000), allow_negative_numbers = true)]
        trial_ms: u64,
        /// Paced steps timed for latency (1 to 1,000,000).
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(1..=1_000_000), allow_negative_numbers = true)]
        latency_steps: u32,
        /// Pause between latency steps, µs (0: flat out; at most 10 s).
        #[arg(long, default_value_t = 2000, value_parser = clap::value_parser!(u64).range(0..=10_000_000), allow_negative_numbers = true)]
        pace_us: u64,
    },
    /// Run the firmware logic offline over a candump log (no bus, no timers): the detector
    /// frames it would send, one per step, as candump lines or JSON.
    Offline {
        /// Detector blob.
        #[arg(long)]
        blob: PathBuf,
        /// candump `.log` of sensor frames (e.g. `sim-host run --candump`).
        #[arg(long)]
        log: PathBuf,
        /// Override the blob's alarm threshold (a finite number).
        #[arg(long, value_parser = finite_f32, allow_hyphen_values = true)]
        threshold: Option<f32>,
        /// What an episode start does to a latched alarm: `per-episode` clears it (each
        /// episode of the log judged on its own); `latched` keeps it, as a deployed monitor.
        #[arg(long, value_enum, default_value_t = ResetPolicy::PerEpisode)]
        alarm_reset: ResetPolicy,
        #[command(flatten)]
        policy: PolicyArgs,
        /// One JSON object per detector frame (decoded) instead of candump lines.
        #[arg(long)]
        json: bool,
    },
    /// Check a blob and print what it holds.
    Inspect {
        /// The blob file.
        blob: PathBuf,
        /// JSON output.
        #[arg(long)]
        json: bool,
    },
}

/// The alarm-reset policy on the command line.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ResetPolicy {
    /// An episode start clears a latched alarm (replays).
    PerEpisode,
    /// The alarm stays latched until restart (a deployed monitor).
    Latched,
}

impl From<ResetPolicy> for AlarmReset {
    fn from(p: ResetPolicy) -> Self {
        match p {
            ResetPolicy::PerEpisode => AlarmReset::PerEpisode,
            ResetPolicy::Latched => AlarmReset::Latched,
        }
    }
}

/// How episode starts and counter restarts are followed (`run` and `offline`).
#[derive(clap::Args)]
struct PolicyArgs {
    /// At most one episode reset per this many steps; an episode start sooner is refused and
    /// counted (1: no limit).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u16).range(1..), allow_negative_numbers = true)]
    min_steps_between_resets: u16,
    /// Consecutive late frames after which the monitor follows their stream (a sensor that
    /// restarted its counter); 0: only on an episode-start marker.
    #[arg(long, default_value_t = 8, allow_negative_numbers = true)]
    resync_after_late: u8,
}

/// The socketcand server's limits (`--bus socketcand://…` only).
#[derive(clap::Args)]
struct ServerArgs {
    /// socketcand clients served at once (1 to 4096); one more gets `< error … >` and is
    /// closed.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u16).range(1..=4096), allow_negative_numbers = true)]
    max_clients: u16,
    /// A socketcand client must reach raw mode within this long, ms.
    #[arg(long, default_value_t = 10_000, value_parser = millis(), allow_negative_numbers = true)]
    handshake_timeout_ms: u64,
    /// A raw client with no traffic either way for this long is closed, ms (0: never).
    #[arg(long, default_value_t = 300_000, value_parser = clap::value_parser!(u64).range(0..=MAX_MS), allow_negative_numbers = true)]
    idle_timeout_ms: u64,
    /// A client whose socket accepts nothing for this long is evicted, ms.
    #[arg(long, default_value_t = 5_000, value_parser = millis(), allow_negative_numbers = true)]
    write_timeout_ms: u64,
}

impl ServerArgs {
    fn config(&self) -> ServerConfig {
        ServerConfig {
            max_clients: usize::from(self.max_clients),
            handshake_timeout: Duration::from_millis(self.handshake_timeout_ms),
            idle_timeout: (self.idle_timeout_ms > 0)
                .then(|| Duration::from_millis(self.idle_timeout_ms)),
            write_timeout: Duration::from_millis(self.write_timeout_ms),
        }
    }
}

/// The longest period or timeout a flag takes, ms: one day (the monitor's millisecond tick
/// needs intervals below 2³¹ ms).
const MAX_MS: u64 = 86_400_000;

/// A period or timeout in ms: 1 to [`MAX_MS`].
fn millis() -> clap::builder::RangedU64ValueParser<u64> {
    clap::value_parser!(u64).range(1..=MAX_MS)
}

fn read_blob(path: &Path) -> Result<Vec<u8>> {
    let bytes =
        std::fs::read(path).with_context(|| format!("cannot read blob {}", path.display()))?;
    ModelBlob::parse(&bytes)
        .map_err(|e| anyhow!("{} is not a usable detector blob: {e}", path.display()))?;
    Ok(bytes)
}

fn inspect(path: &Path, json: bool) -> Result<()> {
    let bytes = read_blob(path)?;
    let blob = ModelBlob::parse(&bytes).map_err(|e| anyhow!("{e}"))?;
    let m = &blob.meta;
    let dims: Vec<u16> = std::iter::once(m.input_dim)
        .chain(blob.layers.iter().map(|l| l.out_dim))
        .collect();
    let activations: Vec<String> = blob
        .layers
        .iter()
        .map(|l| format!("{:?}", l.activation))
        .collect();
    let numeric = match m.numeric {
        Numeric::F32 => "f32",
        Numeric::Int8 => "int8",
        Numeric::Int16x8 => "int16x8",
    };
    if json {
        let v = serde_json::json!({
            "file": path.display().to_string(), "bytes": bytes.len(), "model_id": m.model_id,
            "numeric": numeric, "input_kind": m.input_kind.name(), "head": format!("{:?}", m.head),
            "dims": dims, "activations": activations,
            "window_len": m.window_len, "alarm_threshold": m.alarm_threshold, "macs": blob.mac_count(),
        });
        println!("{v}");
    } else {
        println!(
            "{}: {} bytes, model {:#010x}",
            path.display(),
            bytes.len(),
            m.model_id
        );
        println!(
            "  input {} ({} values), {numeric} MLP {dims:?}, activations {activations:?}, head {:?}",
            m.input_kind, m.input_dim, m.head
        );
        println!(
            "  window {} steps, alarm below {}, {} MACs per inference",
            m.window_len,
            m.alarm_threshold,
            blob.mac_count()
        );
    }
    Ok(())
}

fn offline(
    blob_path: &Path,
    log: &Path,
    threshold: Option<f32>,
    config: FirmwareConfig,
    json: bool,
) -> Result<()> {
    use detector_core::can::candump::{parse_line, write_line};
    use detector_core::can::{ids, Message};
    let bytes = read_blob(blob_path)?;
    let encoder = RewardEncoder::from_bytes(&bytes).map_err(|e| anyhow!("{e}"))?;
    let mut fw = Firmware::new(encoder, config);
    if let Some(t) = threshold {
        fw.detector_mut().set_threshold(t);
    }
    let text =
        std::fs::read_to_string(log).with_context(|| format!("cannot read {}", log.display()))?;
    let now = std::time::Instant::now();
    let mut outputs = Vec::new();
    let mut bad_lines = 0usize;
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        match parse_line(line) {
            Ok(l) => outputs.extend(fw.on_frame(&l.frame, now).map(|f| (l.timestamp_us, f))),
            Err(_) => bad_lines += 1,
        }
    }
    if let Some(f) = fw.flush_step() {
        outputs.push((0, f));
    }
    use std::io::Write as _;
    let mut out = std::io::stdout().lock();
    for (ts, frame) in &outputs {
        // A closed pipe (`| head`) ends the output quietly.
        let written = if json {
            if let Ok(Message::DetectorOutput(o)) =
                Message::parse(ids::DETECTOR_OUTPUT, embedded_can::Frame::data(frame))
            {
                let hex: String = embedded_can::Frame::data(frame)
                    .iter()
                    .map(|b| format!("{b:02X}"))
                    .collect();
                writeln!(
                    out,
                    "{}",
                    serde_json::json!({"counter": o.counter, "state": format!("{:?}", o.state), "reward": o.reward,
                        "window_mean": o.window_mean, "alarm_latched": o.alarm_latched, "missing": o.missing, "data": hex})
                )
            } else {
                Ok(())
            }
        } else {
            let mut line = String::new();
            let _ = write_line(&mut line, *ts, "vcan0", frame);
            writeln!(out, "{line}")
        };
        if written.is_err() {
            return Ok(());
        }
    }
    if bad_lines > 0 {
        eprintln!("firmware-sim: skipped {bad_lines} lines that are not classic candump frames");
    }
    let m = fw.monitor_counters();
    let l = fw.link_counters();
    if m.resets_refused > 0 || l.resyncs > 0 || m.alarms_cleared > 0 {
        eprintln!(
            "firmware-sim: {} episode resets ({} refused, {} alarms cleared, policy {}), {} resyncs",
            m.resets,
            m.resets_refused,
            m.alarms_cleared,
            fw.config().alarm_reset.name(),
            l.resyncs
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn run_firmware(
    blob_path: &Path,
    bus: &str,
    config: FirmwareConfig,
    threshold: Option<f32>,
    limits: RunLimits,
    json: bool,
    server_config: ServerConfig,
) -> Result<()> {
    let bytes = read_blob(blob_path)?;
    let encoder = RewardEncoder::from_bytes(&bytes).map_err(|e| anyhow!("{e}"))?;
    let model_id = encoder.blob().meta.model_id;
    let mut firmware = Firmware::new(encoder, config);
    if let Some(t) = threshold {
        firmware.detector_mut().set_threshold(t);
    }
    let policy = firmware.config().alarm_reset.name();
    let spec: BusSpec = bus.parse().map_err(|e| anyhow!("{e}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = Arc::clone(&stop);
        ctrlc::set_handler(move || stop.store(true, Ordering::Relaxed))
            .context("cannot install the Ctrl-C handler")?;
    }
    // Keep the server (and its hub, for the counters) alive for the whole run.
    let mut served: Option<(SocketcandServer, Arc<Hub>)> = None;
    let mut port: Box<dyn Bus> = match spec {
        BusSpec::SocketCan(iface) => {
            let bus = SocketCanBus::open(&iface).map_err(|e| anyhow!("{e}"))?;
            if json {
                println!(
                    "{}",
                    serde_json::json!({"event": "listening", "bus": iface, "model_id": model_id, "alarm_reset": policy})
                );
            }
            Box::new(bus)
        }
        BusSpec::Socketcand(addr) => {
            let hub = Hub::new();
            let server = SocketcandServer::start_with(addr, Arc::clone(&hub), server_config)
                .with_context(|| format!("cannot serve socketcand on {addr}"))?;
            let local = server.local_addr();
            eprintln!("firmware-sim: serving socketcand on {local} (python-can: interface socketcand, host {}, port {}, channel vcan0)", local.ip(), local.port());
            if json {
                println!(
                    "{}",
                    serde_json::json!({"event": "listening", "addr": local.to_string(), "model_id": model_id, "alarm_reset": policy})
                );
            }
            let port = hub.port();
            served = Some((server, hub));
            Box::new(port)
        }
    };
    eprintln!(
        "firmware-sim: model {model_id:#010x} on {}, alarm reset {policy}; Ctrl-C to stop",
        port.describe()
    );
    let result = run(&mut firmware, port.as_mut(), &stop, limits);
    // Frames that arrived but were not processed are counted, not lost from the summary.
    settle(
        &mut firmware,
        port.as_mut(),
        Duration::from_millis(150),
        Duration::from_secs(2),
    );
    let c = firmware.counters();
    let l = firmware.link_counters();
    let link = serde_json::json!({
        "accepted": l.accepted, "duplicate": l.duplicate, "late": l.late, "unknown_id": l.unknown_id,
        "malformed": l.malformed, "ignored": l.ignored, "early": l.early, "steps_complete": l.steps_complete,
        "steps_degraded": l.steps_degraded, "steps_lost": l.steps_lost, "frames_missing": l.frames_missing,
        "target_lost": l.target_lost, "resyncs": l.resyncs,
    });
    let m = firmware.monitor_counters();
    let monitor = serde_json::json!({
        "alarm_reset": firmware.config().alarm_reset.name(), "steps": m.steps,
        "steps_timed_out": m.steps_timed_out, "silent_steps": m.silent_steps, "resets": m.resets,
        "resets_refused": m.resets_refused, "alarms_raised": m.alarms_raised,
        "alarms_cleared": m.alarms_cleared,
    });
    let mut summary =
        serde_json::json!({"event": "stopped", "firmware": c, "link": link, "monitor": monitor});
    if let Some((server, hub)) = &served {
        let h = hub.counters();
        summary["server"] = serde_json::json!(server.counters().snapshot());
        summary["bus"] = serde_json::json!({
            "frames": h.frames.load(Ordering::Relaxed),
            "delivered": h.delivered.load(Ordering::Relaxed),
            "dropped": h.dropped.load(Ordering::Relaxed),
        });
    }
    if json {
        println!("{summary}");
    } else {
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).unwrap_or_default()
        );
    }
    let bus_name = port.describe();
    drop(port);
    drop(served);
    result.map_err(|e| anyhow!("the bus ({bus_name}) failed, the monitor stopped: {e}"))
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Inspect { blob, json } => inspect(&blob, json),
        Command::Offline {
            blob,
            log,
            threshold,
            alarm_reset,
            policy,
            json,
        } => {
            let config = FirmwareConfig {
                alarm_reset: alarm_reset.into(),
                min_steps_between_resets: policy.min_steps_between_resets,
                resync_after_late: policy.resync_after_late,
                ..FirmwareConfig::default()
            };
            offline(&blob, &log, threshold, config, json)
        }
        Command::Bench {
            blob,
            rates,
            trial_ms,
            latency_steps,
            pace_us,
        } => read_blob(&blob).and_then(|bytes| {
            let trial = Duration::from_millis(trial_ms);
            let report = firmware_sim::bench::run_bench(
                &bytes,
                &rates,
                trial,
                latency_steps as usize,
                Duration::from_micros(pace_us),
            )
            .map_err(|e| anyhow!("{e}"))?;
            println!("{}", serde_json::to_string_pretty(&report)?);
            Ok(())
        }),
        Command::Run {
            blob,
            bus,
            status_period_ms,
            step_timeout_ms,
            silence_timeout_ms,
            alarm_reset,
            policy,
            threshold,
            max_steps,
            idle_exit_ms,
            json,
            server,
        } => {
            let config = FirmwareConfig {
                status_period: Duration::from_millis(status_period_ms),
                step_timeout: Duration::from_millis(step_timeout_ms),
                silence_timeout: Duration::from_millis(silence_timeout_ms),
                alarm_reset: alarm_reset.into(),
                min_steps_between_resets: policy.min_steps_between_resets,
                resync_after_late: policy.resync_after_late,
            };
            let limits = RunLimits {
                max_steps,
                idle_exit: idle_exit_ms.map(Duration::from_millis),
            };
            run_firmware(
                &blob,
                &bus,
                config,
                threshold,
                limits,
                json,
                server.config(),
            )
        }
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
