//! Command-line arguments shared by the binaries that simulate episodes (`sim-host` and
//! `sensor-stream`): fault kinds and their parameters, environment options, and a count that
//! must be at least 1. Each binary flattens them into its own commands.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::builder::{PossibleValue, StringValueParser, TypedValueParser};
use clap::{Args, ValueEnum};
use rand::SeedableRng;

use crate::error::CountError;
use crate::fault::{FaultDraw, ParamRanges, ValueRange};
use crate::sensor::{NoiseConfig, QuantConfig};
use crate::{EnvConfig, EnvPreset, FaultKind, FaultSpec, Task};

/// `--fault` on the command line: one of [`FaultKind::ALL`] by its `ValueEnum` name, or `none`
/// (fault-free episodes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultChoice(pub Option<FaultKind>);

impl FaultChoice {
    /// Fault-free episodes.
    pub const NONE: FaultChoice = FaultChoice(None);

    /// The fault kind, `None` for fault-free episodes.
    pub fn kind(self) -> Option<FaultKind> {
        self.0
    }
}

impl From<FaultKind> for FaultChoice {
    fn from(kind: FaultKind) -> Self {
        FaultChoice(Some(kind))
    }
}

/// `none`, then every kind in [`FaultKind::ALL`] order: the values `--help` lists.
const FAULT_CHOICES: [FaultChoice; FaultKind::ALL.len() + 1] = {
    let mut choices = [FaultChoice::NONE; FaultKind::ALL.len() + 1];
    let mut i = 0;
    while i < FaultKind::ALL.len() {
        choices[i + 1] = FaultChoice(Some(FaultKind::ALL[i]));
        i += 1;
    }
    choices
};

impl ValueEnum for FaultChoice {
    fn value_variants<'a>() -> &'a [Self] {
        &FAULT_CHOICES
    }

    fn to_possible_value(&self) -> Option<PossibleValue> {
        match self.0 {
            None => Some(PossibleValue::new("none").help("No fault")),
            Some(kind) => kind.to_possible_value(),
        }
    }
}

/// A [`FaultKind`] argument parsed with the kind's `FromStr`: any case, `-` or `_`, the
/// `zero`/`constant` short forms, as host-trainer's `--fault` and `--faults` took them before
/// the kind derived `ValueEnum` (which clap would otherwise pick: kebab-case names only);
/// `--help` lists the `ValueEnum` names. Use it as `#[arg(value_parser = FaultKindParser)]`.
#[derive(Clone, Copy, Debug)]
pub struct FaultKindParser;

impl TypedValueParser for FaultKindParser {
    type Value = FaultKind;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<FaultKind, clap::Error> {
        StringValueParser::new()
            .try_map(|s| s.parse::<FaultKind>())
            .parse_ref(cmd, arg, value)
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(
            FaultKind::value_variants()
                .iter()
                .filter_map(ValueEnum::to_possible_value),
        ))
    }
}

/// Fault parameters, each a value or a range LO..HI drawn per episode; unset = the default.
#[derive(Args, Debug, Clone, Default)]
pub struct ParamArgs {
    /// partial-torque-loss: torque gain g in (0, 1) [default: 0.5, half the torque].
    #[arg(long, value_name = "G|LO..HI")]
    gain: Option<ValueRange<f32>>,
    /// torque-offset: offset b in N·m, |b| ≤ 80, clipped to each joint's limit [default: 5].
    #[arg(long, value_name = "B|LO..HI", allow_hyphen_values = true)]
    offset: Option<ValueRange<f32>>,
    /// intermittent-stuck: k control steps stuck, then k released, ≥ 1 [default: 5 = 0.25 s].
    #[arg(long, value_name = "K|LO..HI")]
    period: Option<ValueRange<u32>>,
    /// actuation-delay: lag d in physics steps (2 ms each), 1..=1000 [default: 5 = 10 ms].
    #[arg(long, value_name = "D|LO..HI")]
    delay: Option<ValueRange<u32>>,
    /// joint-friction: viscous coefficient c in N·m·s/rad, 0..=50 [default: 5, 50× the joint's
    /// own damping].
    #[arg(long, value_name = "C|LO..HI")]
    viscous: Option<ValueRange<f32>>,
    /// joint-friction: Coulomb friction F in N·m, 0..=5 [default: 0].
    #[arg(long, value_name = "F|LO..HI")]
    coulomb: Option<ValueRange<f32>>,
    /// sensor-drift: bias growth r per control step (m on positions, rad/s on the rate),
    /// 0 < |r| ≤ 1 [default: 0.002, one noise σ per step].
    #[arg(long, value_name = "R|LO..HI", allow_hyphen_values = true)]
    drift: Option<ValueRange<f32>>,
}

impl ParamArgs {
    pub fn ranges(&self) -> ParamRanges {
        ParamRanges {
            gain: self.gain,
            offset_nm: self.offset,
            period_steps: self.period,
            delay_physics_steps: self.delay,
            viscous: self.viscous,
            coulomb_nm: self.coulomb,
            drift_per_step: self.drift,
        }
    }

    /// Refuses a parameter flag that none of `kinds` reads.
    pub fn check_used_by(&self, kinds: &[FaultKind]) -> Result<()> {
        let r = self.ranges();
        let unused: Vec<&str> = [
            "gain", "offset", "period", "delay", "viscous", "coulomb", "drift",
        ]
        .into_iter()
        .filter(|name| kinds.iter().all(|k| r.unused_by(*k).contains(name)))
        .collect();
        if let Some(name) = unused.first() {
            let names: Vec<&str> = kinds.iter().map(|k| k.name()).collect();
            bail!(
                "--{name} is not a parameter of {}",
                if names.is_empty() {
                    "a fault-free run".to_string()
                } else {
                    names.join(", ")
                }
            );
        }
        Ok(())
    }
}

/// Environment options shared by `sim-host run`, `sim-host render` and `sensor-stream`.
#[derive(Args, Debug, Clone)]
pub struct EnvArgs {
    /// Control steps per episode (default: the EnvConfig default, 100).
    #[arg(long)]
    horizon: Option<usize>,
    /// Add the default IMU-like sensor noise (2 mm, 0.01 rad/s).
    #[arg(long)]
    noise: bool,
    /// Quantize the exogenous observation (0.1 mm, 0.001 rad/s).
    #[arg(long)]
    quantize: bool,
    /// Environment preset: `paper` (default) or `realistic` (the Panda's joint velocity
    /// limits, a protective stop when one is exceeded, a floor).
    #[arg(long, value_enum)]
    preset: Option<EnvPreset>,
    /// Optional JSON file with a full EnvConfig (overrides the task's defaults; the flags
    /// above still apply on top).
    #[arg(long)]
    config: Option<PathBuf>,
}

impl EnvArgs {
    pub fn build(&self, task: Task) -> Result<EnvConfig> {
        let mut cfg = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read config file {}", p.display()))?;
                let c: EnvConfig = serde_json::from_str(&text).with_context(|| {
                    format!("config file {} is not a valid EnvConfig", p.display())
                })?;
                if c.task != task {
                    bail!(
                        "config file {} is for task {}, but --task is {}",
                        p.display(),
                        c.task.name(),
                        task.name()
                    );
                }
                c
            }
            None => EnvConfig::new(task),
        };
        if let Some(h) = self.horizon {
            cfg.horizon = h;
        }
        if self.noise {
            cfg.sensor.noise = Some(NoiseConfig::default());
        }
        if self.quantize {
            cfg.sensor.quant = Some(QuantConfig::default());
        }
        if let Some(p) = self.preset {
            cfg.preset = p;
        }
        cfg.validate().map_err(anyhow::Error::msg)?;
        Ok(cfg)
    }
}

/// Fault options shared by `sim-host run` and `sensor-stream`.
#[derive(Args, Debug, Clone)]
pub struct FaultArgs {
    /// Faulty joints as 1-indexed Panda joint numbers, comma separated (1–3 distinct of 1..7;
    /// sensor faults: the joints 4..7 whose IMU node fails). Omitted with a fault: 1–3 random
    /// joints per episode, as in the paper.
    #[arg(long, value_delimiter = ',')]
    joints: Option<Vec<usize>>,
    /// First faulty control step, or a range LO..HI drawn per episode (0 = from the first
    /// step). Omitted: uniform in 1..=5, as in the paper.
    #[arg(long, value_name = "S|LO..HI")]
    start_step: Option<ValueRange<usize>>,
    #[command(flatten)]
    params: ParamArgs,
}

impl FaultArgs {
    fn draw(&self, kind: FaultKind) -> Result<FaultDraw> {
        self.params.check_used_by(&[kind])?;
        let joints = match &self.joints {
            Some(j) => {
                if j.iter().any(|&v| v == 0 || v > 7) {
                    bail!("--joints takes Panda joint numbers 1..7, got {j:?}");
                }
                Some(j.iter().map(|v| v - 1).collect())
            }
            None => None,
        };
        Ok(FaultDraw {
            kind,
            joints,
            start_step: self.start_step,
            params: self.params.ranges(),
        })
    }

    /// Whether any fault option is set (they need a fault kind).
    fn any(&self) -> bool {
        self.joints.is_some()
            || self.start_step.is_some()
            || self.params.ranges() != ParamRanges::default()
    }

    /// Refuses a start step at or past the horizon: the fault would never be injected.
    pub fn check_fits(&self, horizon: usize) -> Result<()> {
        if let Some(r) = self.start_step.filter(|r| r.hi >= horizon) {
            bail!("--start-step {r} does not fit a horizon of {horizon} control steps");
        }
        Ok(())
    }

    /// One fault spec per episode, drawn in episode order from a seeded RNG.
    pub fn specs(&self, fault: FaultChoice, seed: u64, n: usize) -> Result<Vec<Option<FaultSpec>>> {
        let Some(kind) = fault.kind() else {
            if self.any() {
                bail!("--joints/--start-step and the fault parameters need a --fault kind");
            }
            return Ok(vec![None; n]);
        };
        let draw = self.draw(kind)?;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0xfa17_5eed);
        (0..n)
            .map(|_| {
                draw.sample(&mut rng)
                    .map(Some)
                    .map_err(|e| anyhow::anyhow!("invalid fault: {e}"))
            })
            .collect()
    }
}

/// The scripted episodes a command records (`sim-host run`) or simulates live
/// (`sensor-stream`): the first seed, the fault injected and its options, the environment.
/// The help wording is `sim-host run`'s; a binary that words `--seed` or `--fault` for itself
/// does so with `mut_arg`.
#[derive(Args, Debug, Clone)]
pub struct EpisodeArgs {
    /// First seed (episode i uses seed + i).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fault kind injected into every episode.
    #[arg(long, value_enum, default_value_t = FaultChoice::NONE)]
    pub fault: FaultChoice,
    #[command(flatten)]
    pub fault_args: FaultArgs,
    #[command(flatten)]
    pub env: EnvArgs,
}

impl EpisodeArgs {
    /// The seed and fault spec of each of `n` episodes, once a fault start at or past
    /// `horizon` is refused. The specs are drawn up front from a seeded RNG, so a run is
    /// reproducible.
    pub fn jobs(&self, horizon: usize, n: usize) -> Result<Vec<(u64, Option<FaultSpec>)>> {
        self.fault_args.check_fits(horizon)?;
        Ok(self
            .fault_args
            .specs(self.fault, self.seed, n)?
            .into_iter()
            .enumerate()
            .map(|(i, f)| (self.seed + i as u64, f))
            .collect())
    }
}

/// A command's result as the process's: `Ok` exits 0; an error is one `error: …` line on stderr
/// (with its causes) and exit code 1.
pub fn exit_code(r: Result<()>) -> std::process::ExitCode {
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// A count that must be at least 1 (episodes, steps, threads): 0 is refused by the parser.
pub fn at_least_one(s: &str) -> Result<usize, CountError> {
    match s.parse::<usize>()? {
        0 => Err(CountError::Zero),
        n => Ok(n),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_has_a_cli_name_that_parses_back() {
        assert_eq!(
            FaultChoice::value_variants().len(),
            FaultKind::ALL.len() + 1
        );
        assert_eq!(FaultChoice::from_str("none", false), Ok(FaultChoice::NONE));
        for kind in FaultKind::ALL {
            let value = kind.to_possible_value().unwrap();
            let name = value.get_name();
            assert_eq!(name.parse::<FaultKind>(), Ok(kind));
            assert_eq!(FaultChoice::from_str(name, false), Ok(kind.into()));
            assert!(value.get_help().is_some(), "{kind} is documented in --help");
        }
    }

    /// A `FaultKindParser` argument takes every spelling `FromStr` takes.
    #[test]
    fn a_fault_kind_parser_argument_parses_like_from_str() {
        #[derive(clap::Parser, Debug)]
        struct Cli {
            #[arg(long, value_delimiter = ',', value_parser = FaultKindParser)]
            faults: Vec<FaultKind>,
        }
        use clap::Parser;
        let cli = Cli::try_parse_from([
            "x",
            "--faults",
            "stuck-at-zero,stuck_at_constant,ZERO,constant,Sensor-Drift",
        ])
        .unwrap();
        assert_eq!(
            cli.faults,
            vec![
                FaultKind::StuckAtZero,
                FaultKind::StuckAtConstant,
                FaultKind::StuckAtZero,
                FaultKind::StuckAtConstant,
                FaultKind::SensorDrift,
            ]
        );
        assert!(Cli::try_parse_from(["x", "--faults", "none"]).is_err());
    }
}
