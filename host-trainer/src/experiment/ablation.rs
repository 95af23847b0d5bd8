//! The AVRIL ablation: the same rounds and data as the pipeline, AVRIL alone, once per variant of
//! its configuration (the readings the paper leaves open: γ and λ, the TD mapping, the variance
//! regulariser's weight, the prior, training length).
//!
//! A variant file lists `[[variant]]` tables; each has a `name` and any keys of `[avril.train]`
//! (merged over the pipeline's AVRIL configuration), plus optional `door_prior` / `lift_prior`
//! tables. Beside AUC_a (which needs faulty data) every variant reports **normal-data-only**
//! diagnostics, the only evidence a zero-shot user may choose a configuration by: the best
//! validation loss and the spread of the reward over the validation episodes.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use sim_host::{FaultKind, Task};

use super::config::{merge, PipelineConfig};
use super::error::ExperimentError;
use super::evaluate::{assess, run_method, split, Method, TaskData};
use super::tables::Stats;
use crate::avril::Prior;
use crate::csv_text::{self, Fixed, Quoted};
use crate::error::ConfigError;
use crate::stats;

/// One variant: a name and the overrides of the pipeline's AVRIL section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Variant {
    /// Label in the tables.
    pub name: String,
    /// Keys of `[avril.train]` to override (and `door_prior` / `lift_prior`).
    #[serde(flatten)]
    pub overrides: toml::Table,
}

/// The variant file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantFile {
    /// The variants, in table order.
    pub variant: Vec<Variant>,
}

impl VariantFile {
    /// Parses a variant file and checks every variant resolves to a valid configuration.
    pub fn from_toml_str(text: &str, base: &PipelineConfig) -> Result<Self, ExperimentError> {
        let f: VariantFile =
            toml::from_str(text).map_err(|e| ConfigError::parse("variant file", e))?;
        if f.variant.is_empty() {
            return Err(ConfigError::domain("variant file: no [[variant]] table").into());
        }
        for v in &f.variant {
            v.apply(base)?;
        }
        Ok(f)
    }
}

impl Variant {
    /// The pipeline configuration with this variant's overrides applied.
    pub fn apply(&self, base: &PipelineConfig) -> Result<PipelineConfig, ExperimentError> {
        let mut train = self.overrides.clone();
        let mut avril = toml::Table::new();
        for key in ["door_prior", "lift_prior"] {
            if let Some(p) = train.remove(key) {
                avril.insert(key.into(), p);
            }
        }
        avril.insert("train".into(), toml::Value::Table(train));
        let mut over = toml::Table::new();
        over.insert("avril".into(), toml::Value::Table(avril));
        let mut value = toml::Value::try_from(base).map_err(ConfigError::from)?;
        merge(&mut value, toml::Value::Table(over));
        let cfg: PipelineConfig =
            value
                .try_into()
                .map_err(|error| ExperimentError::VariantShape {
                    name: self.name.clone(),
                    error: Box::new(error),
                })?;
        cfg.validate().map_err(|error| ExperimentError::Variant {
            name: self.name.clone(),
            error,
        })?;
        Ok(cfg)
    }
}

/// One variant × task × round.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AblationEntry {
    /// Variant name.
    pub variant: String,
    /// Task.
    pub task: String,
    /// Round.
    pub round: usize,
    /// AUC_a (all faulty joints) per fault kind.
    pub auc_a: BTreeMap<String, f64>,
    /// Standard deviation of the per-step reward over the validation episodes (normal data).
    pub val_reward_sd: f64,
    /// Mean per-step reward over the validation episodes (normal data).
    pub val_reward_mean: f64,
    /// Training note (best epoch, early stop).
    pub note: String,
    /// Training seconds.
    pub train_seconds: f64,
}

/// Mean and spread over rounds of a variant × task.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AblationRow {
    /// Variant name.
    pub variant: String,
    /// Task.
    pub task: String,
    /// AUC_a per fault kind.
    pub auc_a: BTreeMap<String, Stats>,
    /// Validation reward standard deviation.
    pub val_reward_sd: Stats,
}

fn sd_mean(v: &[Vec<f64>]) -> (f64, f64) {
    let all: Vec<f64> = v.iter().flatten().copied().collect();
    (stats::population_std(&all), stats::mean(&all))
}

/// Trains and scores one variant on one task in one round.
pub fn run_variant(
    cfg: &PipelineConfig,
    variant: &Variant,
    data: &TaskData,
    round: usize,
) -> Result<AblationEntry, ExperimentError> {
    let vcfg = variant.apply(cfg)?;
    let sp = split(&vcfg, data.normal.len(), round)?;
    let method = match task_prior(&vcfg, data.task) {
        Prior::Normal { .. } => Method::AvrilNormal,
        Prior::Beta { .. } => Method::AvrilBeta,
    };
    let mut vcfg = vcfg;
    // AvrilNormal reads the ablation prior: make it the variant's prior for this task.
    vcfg.avril.ablation_prior = task_prior(&vcfg, data.task);
    let (scores, _) = run_method(&vcfg, data, &sp, method, round, false)?;
    // The pipeline's own assessment, keeping the all-joints AUC_a of each fault kind.
    let auc: BTreeMap<String, f64> = assess(&vcfg, data, round, method, &scores)?
        .auc
        .into_iter()
        .filter(|e| e.joints == "all")
        .map(|e| (e.fault.name().to_string(), e.auc_a))
        .collect();
    let (sd, mean) = sd_mean(&scores.val);
    Ok(AblationEntry {
        variant: variant.name.clone(),
        task: data.task.name().into(),
        round,
        auc_a: auc,
        val_reward_sd: sd,
        val_reward_mean: mean,
        note: scores.note,
        train_seconds: scores.train_seconds,
    })
}

/// The prior a configuration gives a task.
pub fn task_prior(cfg: &PipelineConfig, task: Task) -> Prior {
    match task {
        Task::Door => cfg.avril.door_prior,
        Task::Lift => cfg.avril.lift_prior,
    }
}

/// Mean ± sd over rounds, in variant order.
pub fn summarise(entries: &[AblationEntry], variants: &[Variant]) -> Vec<AblationRow> {
    let mut rows = Vec::new();
    for v in variants {
        let mut tasks: Vec<&str> = Vec::new();
        for e in entries.iter().filter(|e| e.variant == v.name) {
            if !tasks.contains(&e.task.as_str()) {
                tasks.push(&e.task);
            }
        }
        for task in tasks {
            let mine: Vec<&AblationEntry> = entries
                .iter()
                .filter(|e| e.variant == v.name && e.task == task)
                .collect();
            let mut auc = BTreeMap::new();
            for kind in [FaultKind::StuckAtZero, FaultKind::StuckAtConstant] {
                let vals: Vec<f64> = mine
                    .iter()
                    .filter_map(|e| e.auc_a.get(kind.name()).copied())
                    .collect();
                if let Some(s) = Stats::of(&vals) {
                    auc.insert(kind.name().to_string(), s);
                }
            }
            let sds: Vec<f64> = mine.iter().map(|e| e.val_reward_sd).collect();
            if let Some(sd) = Stats::of(&sds) {
                rows.push(AblationRow {
                    variant: v.name.clone(),
                    task: task.to_string(),
                    auc_a: auc,
                    val_reward_sd: sd,
                });
            }
        }
    }
    rows
}

/// The ablation as a Markdown table.
pub fn markdown(rows: &[AblationRow]) -> String {
    let mut s = String::from(
        "| variant | task | AUC_a stuck-at-zero | AUC_a stuck-at-constant | validation reward sd |\n\
         |---|---|---|---|---|\n",
    );
    let cell = |x: Option<&Stats>| {
        x.map_or("–".to_string(), |s| {
            format!("{:.3} ± {:.3}", s.mean, s.std)
        })
    };
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {} | {:.4} |\n",
            r.variant,
            r.task,
            cell(r.auc_a.get(FaultKind::StuckAtZero.name())),
            cell(r.auc_a.get(FaultKind::StuckAtConstant.name())),
            r.val_reward_sd.mean
        ));
    }
    s
}

/// The ablation as CSV, one line per variant × task × round.
pub fn csv(entries: &[AblationEntry]) -> String {
    let header = [
        "variant",
        "task",
        "round",
        "auc_a_stuck_at_zero",
        "auc_a_stuck_at_constant",
        "val_reward_sd",
        "val_reward_mean",
        "train_seconds",
        "note",
    ];
    let rows = entries.iter().map(|e| {
        let a = |k: FaultKind| e.auc_a.get(k.name()).map(|&v| Fixed(v));
        AblationCsvRow {
            variant: Quoted(e.variant.replace('"', "'")),
            task: &e.task,
            round: e.round,
            auc_a_stuck_at_zero: a(FaultKind::StuckAtZero),
            auc_a_stuck_at_constant: a(FaultKind::StuckAtConstant),
            val_reward_sd: Fixed(e.val_reward_sd),
            val_reward_mean: Fixed(e.val_reward_mean),
            train_seconds: Fixed(e.train_seconds),
            note: Quoted(e.note.replace('"', "'")),
        }
    });
    csv_text::to_string_unquoted(header, rows)
}

/// A row of `ablation.csv`: the variant and the note always quoted.
#[derive(Serialize)]
struct AblationCsvRow<'a> {
    variant: Quoted<String>,
    task: &'a str,
    round: usize,
    auc_a_stuck_at_zero: Option<Fixed<6>>,
    auc_a_stuck_at_constant: Option<Fixed<6>>,
    val_reward_sd: Fixed<6>,
    val_reward_mean: Fixed<6>,
    train_seconds: Fixed<1>,
    note: Quoted<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn variants_merge_over_the_profile() {
        let base = PipelineConfig::quick();
        let f = VariantFile::from_toml_str(
            "[[variant]]\nname = \"paper\"\n\
             [[variant]]\nname = \"AVRIL code\"\ngamma = 1.0\nlambda = 1.0\n\
             [[variant]]\nname = \"flat prior\"\ndoor_prior = { kind = \"beta\", a = 1.0, b = 1.0 }\n",
            &base,
        )
        .unwrap();
        assert_eq!(f.variant[0].apply(&base).unwrap(), base);
        let c = f.variant[1].apply(&base).unwrap();
        assert_eq!((c.avril.train.gamma, c.avril.train.lambda), (1.0, 1.0));
        assert_eq!(c.protocol, base.protocol);
        let c = f.variant[2].apply(&base).unwrap();
        assert_eq!(c.avril.door_prior, Prior::Beta { a: 1.0, b: 1.0 });
        assert_eq!(c.avril.lift_prior, base.avril.lift_prior);
    }

    #[test]
    fn bad_variants_are_named() {
        let base = PipelineConfig::quick();
        let e = VariantFile::from_toml_str("[[variant]]\nname = \"x\"\ngama = 1.0\n", &base)
            .unwrap_err()
            .to_string();
        assert!(e.contains("\"x\""), "{e}");
        let e = VariantFile::from_toml_str("[[variant]]\nname = \"y\"\npsi = -1.0\n", &base)
            .unwrap_err()
            .to_string();
        assert!(e.contains("psi"), "{e}");
        assert!(VariantFile::from_toml_str("", &base).is_err());
    }

    #[test]
    fn shipped_variant_file_parses() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/ablation.toml");
        let text = std::fs::read_to_string(path).unwrap();
        for base in [PipelineConfig::quick(), PipelineConfig::paper()] {
            let f = VariantFile::from_toml_str(&text, &base).unwrap();
            let pipeline = f
                .variant
                .iter()
                .find(|v| v.name.contains("(pipeline)"))
                .unwrap();
            assert_eq!(pipeline.apply(&base).unwrap(), base);
            let paper = f.variant[0].apply(&base).unwrap();
            assert_eq!(paper.avril.train.contrast_weight, 0.0);
        }
    }

    #[test]
    fn sd_mean_of_constant_is_zero() {
        assert_eq!(sd_mean(&[vec![2.0, 2.0], vec![2.0]]), (0.0, 2.0));
        let (sd, m) = sd_mean(&[vec![0.0, 2.0]]);
        assert_eq!((sd, m), (1.0, 1.0));
    }
}
