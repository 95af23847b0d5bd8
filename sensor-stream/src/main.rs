//! `sensor-stream`: the sensor side on a CAN bus. Plays sim-host's episodes (simulated live
//! by the scripted controller, or read from an episode file of `sim-host run`) as the IMU nodes'
//! frames (sim-host's `can_log`, detector-core's codec) onto a socketcand server or a SocketCAN
//! interface (can-link), at the 20 Hz control rate or as fast as a saturated bus carries them.

use std::path::PathBuf;

use anyhow::{Context, Result};
use can_link::bus::{Bus, BusSpec};
use can_link::socketcan_bus::SocketCanBus;
use can_link::socketcand::client::SocketcandClient;
use clap::Parser;

use sim_host::cli::{at_least_one, exit_code, EpisodeArgs};
use sim_host::dataset::{read_episodes, record_episode, EpisodeRecord};
use sim_host::scripted::Scripted;
use sim_host::{Env, Task};

/// Play episodes onto a CAN bus as the sensor nodes would (live simulation or a file).
#[derive(Parser, Debug)]
#[command(name = "sensor-stream", long_about = None)]
// The shared episode options, worded for the live episodes they apply to here.
#[command(mut_arg("seed", |a| a.help("First seed of the live episodes")))]
#[command(mut_arg("fault", |a| a.help("Fault injected into the live episodes")))]
struct StreamArgs {
    /// `socketcand://HOST:PORT` (e.g. firmware-sim's server) or a SocketCAN interface (`vcan0`).
    #[arg(long, default_value = "socketcand://127.0.0.1:29536")]
    bus: String,
    /// Episodes recorded by `sim-host run` to play; without it, episodes are simulated live.
    #[arg(long)]
    episodes: Option<PathBuf>,
    /// Task to simulate live.
    #[arg(long, value_enum, default_value_t = Task::Door)]
    task: Task,
    /// Live episodes to simulate.
    #[arg(long, value_parser = at_least_one, default_value_t = 1)]
    count: usize,
    #[command(flatten)]
    episode: EpisodeArgs,
    /// Send as fast as a saturated 1 Mbit/s classic CAN bus carries frames (~7.7k frames/s)
    /// instead of at the 20 Hz control rate.
    #[arg(long)]
    fast: bool,
}

fn cmd_stream(a: StreamArgs) -> Result<()> {
    let episodes: Vec<EpisodeRecord> = match &a.episodes {
        Some(path) => {
            let bytes =
                std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
            read_episodes(&bytes)
                .with_context(|| format!("{} is not an episode file", path.display()))?
                .1
        }
        None => {
            let task: Task = a.task;
            let cfg = a.episode.env.build(task)?;
            // Before the world is built: `Env::new` only re-checks what `build` validated.
            let jobs = a.episode.jobs(cfg.horizon, a.count)?;
            let mut env = Env::new(cfg).map_err(anyhow::Error::msg)?;
            let mut out = Vec::with_capacity(a.count);
            for (seed, fault) in jobs {
                let mut ctl = Scripted::new(task);
                out.push(
                    record_episode(&mut env, seed, fault, |e| ctl.act(&e.privileged()))
                        .map_err(|e| anyhow::anyhow!("{e}"))?,
                );
            }
            out
        }
    };
    let frames = sim_host::can_log::episode_frames(&episodes, 0);
    let spec: BusSpec = a.bus.parse().map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut bus: Box<dyn Bus> = match spec {
        BusSpec::Socketcand(addr) => Box::new(
            SocketcandClient::connect(addr, "vcan0")
                .map_err(|e| anyhow::anyhow!("cannot join socketcand at {addr}: {e}"))?,
        ),
        BusSpec::SocketCan(iface) => {
            Box::new(SocketCanBus::open(&iface).map_err(|e| anyhow::anyhow!("{e}"))?)
        }
    };
    let start = std::time::Instant::now();
    for (i, f) in frames.iter().enumerate() {
        let due_us = if a.fast {
            i as u64 * sim_host::can_log::SATURATED_FRAME_US
        } else {
            f.offset_us
        };
        if let Some(wait) = std::time::Duration::from_micros(due_us).checked_sub(start.elapsed()) {
            std::thread::sleep(wait);
        }
        bus.send(&f.frame).map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    eprintln!(
        "streamed {} episodes, {} frames to {} in {:.2} s",
        episodes.len(),
        frames.len(),
        bus.describe(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn main() -> std::process::ExitCode {
    exit_code(cmd_stream(StreamArgs::parse()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        StreamArgs::command().debug_assert();
    }
}
