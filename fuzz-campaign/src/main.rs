//! `fuzz-campaign`: the command line. `run` a campaign, `repro` one input, `list` the targets.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand};
use fuzz_campaign::runner::{self, install_quiet_panic_hook, CampaignReport, RunOptions};
use fuzz_campaign::{all_targets, Target};

#[derive(Parser)]
#[command(
    version,
    about = "Seeded, structure-aware fuzz campaign over the monitor's parsers (stable Rust)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// `run`'s options.
#[derive(Args)]
struct RunArgs {
    /// A target name (see `list`), or `all`.
    #[arg(long, default_value = "all")]
    target: String,
    /// Cases per target [env: FUZZ_CASES].
    #[arg(long, default_value_t = env_or("FUZZ_CASES", 10_000))]
    cases: u64,
    /// Campaign seed; with target and case index it fixes every input [env: FUZZ_SEED].
    #[arg(long, default_value_t = env_or("FUZZ_SEED", 1))]
    seed: u64,
    /// Worker threads [env: FUZZ_THREADS].
    #[arg(long, default_value_t = env_or("FUZZ_THREADS", 1))]
    threads: usize,
    /// Stop each target after this many seconds [env: FUZZ_MAX_SECONDS].
    #[arg(long)]
    max_seconds: Option<f64>,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Print every case index to stderr before running it (to locate an abort).
    #[arg(long)]
    trace: bool,
    /// Do not minimize the inputs of findings.
    #[arg(long)]
    no_minimize: bool,
    /// Also write each kept finding's input to DIR/<target>-<case>.hex.
    #[arg(long)]
    findings_dir: Option<PathBuf>,
}

#[derive(Subcommand)]
enum Command {
    /// Run a campaign: N cases per target; exits 1 if anything was found.
    Run(RunArgs),
    /// Run one input: a case of a campaign, or bytes given as hex.
    Repro {
        /// The target.
        #[arg(long)]
        target: String,
        /// The campaign seed of the case.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The case index.
        #[arg(long)]
        case: Option<u64>,
        /// The input as hex (instead of a case).
        #[arg(long)]
        hex: Option<String>,
        /// A file holding the input as hex.
        #[arg(long)]
        hex_file: Option<PathBuf>,
    },
    /// Write generated inputs as files (a seed corpus for `cargo fuzz run`).
    Corpus {
        /// The target.
        #[arg(long)]
        target: String,
        /// Inputs to write.
        #[arg(long, default_value_t = 1000)]
        cases: u64,
        /// Campaign seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Output folder (created).
        #[arg(long)]
        out: PathBuf,
    },
    /// The targets, what they exercise, and how many seeds they start from.
    List,
}

/// `name`'s value from the environment, or `default` (unset or unparsable).
fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.trim().replace('_', "").parse().ok())
        .unwrap_or(default)
}

fn find_target(name: &str) -> Result<Box<dyn Target>> {
    all_targets()
        .into_iter()
        .find(|t| t.name() == name)
        .with_context(|| {
            let names: Vec<_> = all_targets().iter().map(|t| t.name()).collect();
            format!("no target {name:?}; targets: {}", names.join(", "))
        })
}

fn print_human(report: &CampaignReport) {
    println!(
        "fuzz campaign, seed {}, overflow checks {}, debug assertions {}",
        report.seed,
        if report.overflow_checks { "on" } else { "OFF" },
        if report.debug_assertions { "on" } else { "off" }
    );
    println!(
        "{:<10} {:>12} {:>9} {:>9} {:>13}",
        "target", "cases", "findings", "seconds", "inputs/s"
    );
    for t in &report.targets {
        println!(
            "{:<10} {:>12} {:>9} {:>9.1} {:>13.0}",
            t.target, t.cases, t.findings, t.seconds, t.inputs_per_s
        );
    }
    for t in &report.targets {
        let total: u64 = t.outcomes.iter().map(|(_, n)| n).sum();
        let parts: Vec<String> = t
            .outcomes
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(name, n)| format!("{name} {:.1}%", 100.0 * *n as f64 / total.max(1) as f64))
            .collect();
        println!("  {}: {}", t.target, parts.join(", "));
    }
    for f in report.targets.iter().flat_map(|t| &t.kept) {
        println!(
            "\nFINDING {} case {} ({}): {}",
            f.target, f.case, f.kind, f.message
        );
        println!(
            "  repro: fuzz-campaign repro --target {} --seed {} --case {}",
            f.target, report.seed, f.case
        );
        if let Some(m) = &f.minimized_hex {
            println!("  minimized input ({} bytes): {m}", m.len() / 2);
        }
        if f.input_hex.len() <= 16 * 1024 {
            println!("  input ({} bytes): {}", f.input_hex.len() / 2, f.input_hex);
        } else {
            println!(
                "  input: {} bytes (in the --json report, or --findings-dir)",
                f.input_hex.len() / 2
            );
        }
    }
    println!(
        "\n{} cases, {} findings",
        report.total_cases, report.total_findings
    );
}

fn run(args: RunArgs) -> Result<ExitCode> {
    let RunArgs {
        target,
        cases,
        seed,
        threads,
        max_seconds,
        json,
        trace,
        no_minimize,
        findings_dir,
    } = args;
    let minimize = !no_minimize;
    let targets: Vec<Box<dyn Target>> = if target == "all" {
        all_targets()
    } else {
        vec![find_target(&target)?]
    };
    let max_seconds = max_seconds.or_else(|| {
        std::env::var("FUZZ_MAX_SECONDS")
            .ok()
            .and_then(|v| v.parse().ok())
    });
    let overflow_checks = fuzz_campaign::overflow_checks_enabled();
    install_quiet_panic_hook();
    let options = RunOptions {
        cases,
        seed,
        threads,
        max_seconds,
        trace,
        minimize,
    };
    let bar = progress::bar(cases * targets.len() as u64, "fuzz", "cases", true);
    let mut reports = Vec::new();
    for t in &targets {
        bar.set_message(t.name());
        let r = runner::run_target(t.as_ref(), &options, &bar);
        let line = format!(
            "{}: {} cases, {} findings, {:.1} s, {:.0} inputs/s",
            r.target, r.cases, r.findings, r.seconds, r.inputs_per_s
        );
        if bar.is_hidden() {
            // No terminal (CI, nohup): the per-target line goes to stderr as it finishes.
            eprintln!("{line}");
        } else if !json {
            bar.println(line);
        }
        reports.push(r);
    }
    bar.finish_and_clear();
    let _ = std::panic::take_hook();
    let report = CampaignReport {
        seed,
        overflow_checks,
        debug_assertions: cfg!(debug_assertions),
        total_findings: reports.iter().map(|r| r.findings).sum(),
        total_cases: reports.iter().map(|r| r.cases).sum(),
        targets: reports,
    };
    if let Some(dir) = findings_dir {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        for f in report.targets.iter().flat_map(|t| &t.kept) {
            let path = dir.join(format!("{}-{}.hex", f.target, f.case));
            std::fs::write(&path, &f.input_hex)
                .with_context(|| format!("writing {}", path.display()))?;
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print_human(&report);
    }
    Ok(if report.total_findings == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

fn main() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Run(args) => run(args),
        Command::Repro {
            target,
            seed,
            case,
            hex,
            hex_file,
        } => {
            let t = find_target(&target)?;
            let input = match (case, hex, hex_file) {
                (Some(c), None, None) => runner::case_input(t.as_ref(), seed, c),
                (None, Some(h), None) => fuzz_campaign::from_hex(&h).context("bad --hex")?,
                (None, None, Some(p)) => fuzz_campaign::from_hex(
                    &std::fs::read_to_string(&p)
                        .with_context(|| format!("reading {}", p.display()))?,
                )
                .context("bad hex in the file")?,
                _ => bail!("give exactly one of --case, --hex, --hex-file"),
            };
            println!(
                "input ({} bytes): {}",
                input.len(),
                fuzz_campaign::to_hex(&input)
            );
            install_quiet_panic_hook();
            match runner::run_one(t.as_ref(), &input) {
                Ok(o) => {
                    println!("ok: {}", t.outcomes()[o.min(t.outcomes().len() - 1)]);
                    Ok(ExitCode::SUCCESS)
                }
                Err((kind, message)) => {
                    println!("FINDING ({kind}): {message}");
                    Ok(ExitCode::FAILURE)
                }
            }
        }
        Command::Corpus {
            target,
            cases,
            seed,
            out,
        } => {
            let t = find_target(&target)?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            for case in 0..cases {
                let path = out.join(format!("{target}-{seed}-{case}"));
                std::fs::write(&path, runner::case_input(t.as_ref(), seed, case))
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            println!("{cases} inputs in {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::List => {
            for t in all_targets() {
                println!("{:<10} {}", t.name(), t.describe());
            }
            let seeds = fuzz_campaign::corpus::seed_blobs();
            let shipped = seeds
                .iter()
                .filter(|s| !s.name.starts_with("synthetic"))
                .count();
            println!(
                "blob seeds: {} ({} shipped of {}, {} synthetic)",
                seeds.len(),
                shipped,
                fuzz_campaign::corpus::SHIPPED_BLOBS.len(),
                seeds.len() - shipped
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
