//! What `host-trainer sweep` reads from its `--config` TOML (the swept axes) and the severity
//! points it makes of them: the run's fault parameters with one key set.

use serde::{Deserialize, Serialize};
use sim_host::{FaultKind, ParamRanges, Task};

use crate::error::ConfigError;
use crate::experiment::error::{ExperimentError, SweepValueError};
use crate::experiment::evaluate::Method;

/// What `host-trainer sweep` reads from its `--config` TOML.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepConfig {
    /// Faulty episodes per task and severity value (absent: the run's `collect.episodes`, so the
    /// default-value point reproduces the run's set).
    #[serde(default)]
    pub episodes: Option<usize>,
    /// The run's first `rounds` rounds are refitted (absent: all of them).
    #[serde(default)]
    pub rounds: Option<usize>,
    /// Tasks (empty: the run's).
    #[serde(default)]
    pub tasks: Vec<Task>,
    /// Methods (empty: the run's `protocol.methods`).
    #[serde(default)]
    pub methods: Vec<Method>,
    /// The swept parameters, one `[[axis]]` table each.
    pub axis: Vec<Axis>,
}

/// One swept parameter of one fault kind.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// Fault kind.
    pub kind: FaultKind,
    /// The `[collect.params]` key it sets (`gain`, `offset_nm`, `delay_physics_steps`,
    /// `viscous`, `coulomb_nm`, `period_steps`, `drift_per_step`).
    pub param: String,
    /// Its values, in plotting order.
    pub values: Vec<f64>,
}

impl SweepConfig {
    /// Reads and checks a sweep configuration.
    pub fn from_toml(text: &str) -> Result<SweepConfig, ConfigError> {
        let c: SweepConfig =
            toml::from_str(text).map_err(|e| ConfigError::parse("sweep config", e))?;
        if c.axis.is_empty() {
            return Err(ConfigError::domain("sweep config: no [[axis]]"));
        }
        if c.episodes == Some(0) || c.rounds == Some(0) {
            return Err(ConfigError::domain(
                "sweep config: episodes and rounds must be at least 1",
            ));
        }
        for (i, a) in c.axis.iter().enumerate() {
            if a.values.is_empty() {
                return Err(ConfigError::domain(format!(
                    "sweep config: axis {} has no values",
                    i + 1
                )));
            }
            if c.axis[..i]
                .iter()
                .any(|b| b.kind == a.kind && b.param == a.param)
            {
                return Err(ConfigError::domain(format!(
                    "sweep config: {} {} is swept twice",
                    a.kind.name(),
                    a.param
                )));
            }
        }
        Ok(c)
    }
}

/// One severity value of one axis: the parameters every episode of its set is drawn with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeverityPoint {
    /// Fault kind.
    pub kind: FaultKind,
    /// The swept key.
    pub param: String,
    /// Its value.
    pub value: f64,
    /// The run's parameters with the swept key set to `value`.
    pub params: ParamRanges,
}

/// `base` with `param` set to the fixed `value`, checked by sim-host (the key exists, `kind`
/// reads it, the value makes a valid fault).
pub fn severity_point(
    base: &ParamRanges,
    kind: FaultKind,
    param: &str,
    value: f64,
) -> Result<SeverityPoint, ExperimentError> {
    let refused = |error: SweepValueError| ExperimentError::SweepValue {
        kind,
        param: param.into(),
        value,
        error,
    };
    let with = |p: &ParamRanges| -> Result<ParamRanges, ExperimentError> {
        let mut t = toml::Value::try_from(p).map_err(ConfigError::from)?;
        if let toml::Value::Table(t) = &mut t {
            // sim-host parses the text form, so an integer key refuses a fractional value.
            t.insert(param.into(), toml::Value::String(format!("{value}")));
        }
        t.try_into()
            .map_err(|e: toml::de::Error| refused(Box::new(e).into()))
    };
    if !with(&ParamRanges::default())?.unused_by(kind).is_empty() {
        return Err(ExperimentError::SweepUnread {
            kind,
            param: param.into(),
        });
    }
    let params = with(base)?;
    params.check(kind).map_err(|e| refused(e.into()))?;
    Ok(SeverityPoint {
        kind,
        param: param.into(),
        value,
        params,
    })
}

/// The axis label of a swept key, with its unit.
pub fn param_label(param: &str) -> String {
    match param {
        "gain" => "torque gain g (command × g)".into(),
        "offset_nm" => "torque offset b (N·m)".into(),
        "delay_physics_steps" => "actuation delay d (physics steps of 2 ms)".into(),
        "viscous" => "added viscous friction c (N·m·s/rad)".into(),
        "coulomb_nm" => "added Coulomb friction F (N·m)".into(),
        "period_steps" => "stuck half period k (control steps)".into(),
        "drift_per_step" => "sensor drift r (per control step)".into(),
        other => other.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_point_sets_only_the_swept_key_and_sim_host_checks_it() {
        let base = ParamRanges {
            coulomb_nm: Some(sim_host::fault::ValueRange::fixed(1.0)),
            ..ParamRanges::default()
        };
        let p = severity_point(&base, FaultKind::JointFriction, "viscous", 12.5).unwrap();
        assert_eq!(
            p.params.viscous,
            Some(sim_host::fault::ValueRange::fixed(12.5))
        );
        assert_eq!(p.params.coulomb_nm, base.coulomb_nm, "the other key stays");
        let d = severity_point(
            &base,
            FaultKind::ActuationDelay,
            "delay_physics_steps",
            25.0,
        );
        assert_eq!(
            d.unwrap().params.delay_physics_steps,
            Some(sim_host::fault::ValueRange::fixed(25))
        );
        for (kind, param, value, why) in [
            (FaultKind::PartialTorqueLoss, "gain", 1.5, "gain"),
            (
                FaultKind::PartialTorqueLoss,
                "offset_nm",
                2.0,
                "does not read",
            ),
            (FaultKind::ActuationDelay, "delay_physics_steps", 2.5, "2.5"),
            (FaultKind::TorqueOffset, "bogus", 1.0, "bogus"),
        ] {
            let e = severity_point(&base, kind, param, value)
                .unwrap_err()
                .to_string();
            assert!(e.contains(why), "{param} = {value}: {e}");
        }
    }

    #[test]
    fn the_shipped_sweep_config_is_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        let short = dir.join("sweep-fault-library-short.toml");
        SweepConfig::from_toml(&std::fs::read_to_string(short).unwrap()).unwrap();
        let path = dir.join("sweep-fault-library.toml");
        let c = SweepConfig::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
        let kinds: Vec<FaultKind> = c.axis.iter().map(|a| a.kind).collect();
        for k in [
            FaultKind::PartialTorqueLoss,
            FaultKind::TorqueOffset,
            FaultKind::ActuationDelay,
            FaultKind::JointFriction,
        ] {
            assert!(kinds.contains(&k), "{}", k.name());
        }
        for a in &c.axis {
            for &v in &a.values {
                severity_point(&ParamRanges::default(), a.kind, &a.param, v).unwrap();
            }
        }
        assert!(SweepConfig::from_toml("episodes = 3\n").is_err());
        assert!(SweepConfig::from_toml(
            "[[axis]]\nkind = \"torque_offset\"\nparam = \"offset_nm\"\nvalues = []\n"
        )
        .is_err());
    }
}
