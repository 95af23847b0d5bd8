//! `sim-host render`: plot a normal and a faulty episode with the same seed (SVG or PNG).

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, ValueEnum};
use rand::SeedableRng;

use plotting::load_font;
use sim_host::cli::{EnvArgs, FaultChoice, ParamArgs};
use sim_host::dataset::record_episode;
use sim_host::plot::{render_comparison, Signals};
use sim_host::scripted::Scripted;
use sim_host::{FaultKind, FaultSpec, Task};

use super::ensure_parent;

#[derive(Clone, Copy, Debug, ValueEnum)]
enum SignalArg {
    Joints,
    Exo,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    /// Task to run.
    #[arg(long, value_enum, default_value_t = Task::Door)]
    task: Task,
    /// Seed of both episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Fault kind of the faulty episode.
    #[arg(long, value_enum, default_value_t = FaultChoice(Some(FaultKind::StuckAtZero)))]
    fault: FaultChoice,
    /// Faulty joints (1-indexed, comma separated).
    #[arg(long, value_delimiter = ',', default_value = "2")]
    joints: Vec<usize>,
    /// First faulty control step.
    #[arg(long, default_value_t = 3)]
    start_step: usize,
    #[command(flatten)]
    params: ParamArgs,
    /// What to plot.
    #[arg(long, value_enum, default_value_t = SignalArg::Joints)]
    signals: SignalArg,
    #[command(flatten)]
    env: EnvArgs,
    /// TrueType font for the labels (default: DejaVu Sans from the system).
    #[arg(long)]
    font: Option<PathBuf>,
    /// Output file, .svg or .png.
    #[arg(long)]
    out: PathBuf,
}

/// Runs `sim-host render`.
pub fn run(a: RenderArgs) -> Result<()> {
    let task: Task = a.task;
    let cfg = a.env.build(task)?;
    ensure_parent(&a.out)?;
    let Some(kind) = a.fault.kind() else {
        bail!("render compares against a faulty episode: pick a --fault kind");
    };
    a.params.check_used_by(&[kind])?;
    if a.joints.iter().any(|&v| v == 0 || v > 7) {
        bail!(
            "--joints takes Panda joint numbers 1..7, got {:?}",
            a.joints
        );
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(a.seed ^ 0xfa17_5eed);
    let spec = FaultSpec {
        kind,
        joints: a.joints.iter().map(|v| v - 1).collect(),
        start_step: a.start_step,
        params: a.params.ranges().draw(kind, &mut rng),
    };
    spec.validate()
        .map_err(|e| anyhow::anyhow!("invalid fault: {e}"))?;
    load_font(a.font.as_deref()).map_err(anyhow::Error::msg)?;
    let mut env = sim_host::Env::new(cfg).map_err(anyhow::Error::msg)?;
    let mut ctl = Scripted::new(task);
    let normal = record_episode(&mut env, a.seed, None, |e| ctl.act(&e.privileged()))?;
    let mut ctl = Scripted::new(task);
    let faulty = record_episode(&mut env, a.seed, Some(spec.clone()), |e| {
        ctl.act(&e.privileged())
    })?;
    let joints: Vec<String> = spec.joints.iter().map(|j| (j + 1).to_string()).collect();
    let caption = format!(
        "{} seed {}: normal (blue, {}) vs {} on joint {} from step {} (red, {})",
        task.name(),
        a.seed,
        if normal.final_success() {
            "success"
        } else {
            "failure"
        },
        match spec.params {
            sim_host::fault::FaultParams::None => kind.name().to_string(),
            p => format!("{} ({p})", kind.name()),
        },
        joints.join("+"),
        spec.start_step,
        if faulty.final_success() {
            "success"
        } else {
            "failure"
        },
    );
    let progress_name = match task {
        Task::Door => "door hinge angle (rad)",
        Task::Lift => "cube height above rest (m)",
    };
    let signals = match a.signals {
        SignalArg::Joints => Signals::Joints,
        SignalArg::Exo => Signals::Exo,
    };
    render_comparison(&a.out, &caption, &normal, &faulty, progress_name, signals)
        .map_err(anyhow::Error::msg)?;
    eprintln!("{caption}\nwrote {}", a.out.display());
    Ok(())
}
