//! What a fault run draws per episode: a value or a range per parameter ([`ValueRange`],
//! [`ParamRanges`]) and the whole fault ([`FaultDraw`]: kind, joints, start step, parameters).

use rand::distr::uniform::SampleUniform;
use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{FaultError, FaultKind, FaultParams, FaultSpec};
use crate::error::RangeError;

/// A fixed value or an inclusive range to draw from uniformly: written `5` or `2..8`
/// (`2..=8` is accepted too).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ValueText<T>", into = "ValueText<T>")]
#[serde(bound(
    serialize = "T: Copy + Serialize",
    deserialize = "T: std::str::FromStr + PartialOrd + Copy + Deserialize<'de>, \
                   T::Err: std::fmt::Display"
))]
pub struct ValueRange<T> {
    /// Lower bound (inclusive).
    pub lo: T,
    /// Upper bound (inclusive); equal to `lo` for a fixed value.
    pub hi: T,
}

impl<T: Copy + PartialOrd + SampleUniform> ValueRange<T> {
    /// A fixed value.
    pub fn fixed(v: T) -> Self {
        ValueRange { lo: v, hi: v }
    }

    /// The value, or a uniform draw from the range (no draw for a fixed value).
    pub fn draw<R: Rng>(&self, rng: &mut R) -> T {
        if self.lo == self.hi {
            self.lo
        } else {
            rng.random_range(self.lo..=self.hi)
        }
    }
}

impl<T: std::str::FromStr + PartialOrd + Copy> std::str::FromStr for ValueRange<T>
where
    T::Err: std::fmt::Display,
{
    type Err = RangeError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let parse = |v: &str| {
            v.trim().parse::<T>().map_err(|e| RangeError::Value {
                text: v.trim().into(),
                message: e.to_string(),
            })
        };
        let (lo, hi) = match s.split_once("..") {
            Some((a, b)) => (parse(a)?, parse(b.strip_prefix('=').unwrap_or(b))?),
            None => {
                let v = parse(s)?;
                (v, v)
            }
        };
        // `!(lo <= hi)` also refuses NaN bounds.
        #[allow(clippy::neg_cmp_op_on_partial_ord)]
        if !(lo <= hi) {
            return Err(RangeError::Empty(s.into()));
        }
        Ok(ValueRange { lo, hi })
    }
}

/// A [`ValueRange`] in a config file: a number (`0.5`), the CLI's text (`"0.3..0.7"`) or the
/// written-out bounds (`{ lo = 0.3, hi = 0.7 }`, the form it is serialized in).
#[derive(Serialize, Deserialize)]
#[serde(untagged)]
enum ValueText<T> {
    Bounds { lo: T, hi: T },
    Value(T),
    Text(String),
}

impl<T: std::str::FromStr + PartialOrd + Copy> TryFrom<ValueText<T>> for ValueRange<T>
where
    T::Err: std::fmt::Display,
{
    type Error = RangeError;
    fn try_from(v: ValueText<T>) -> Result<Self, RangeError> {
        match v {
            ValueText::Value(v) => Ok(ValueRange { lo: v, hi: v }),
            ValueText::Text(t) => t.parse(),
            // `!(lo <= hi)` also refuses NaN bounds.
            #[allow(clippy::neg_cmp_op_on_partial_ord)]
            ValueText::Bounds { lo, hi } if !(lo <= hi) => Err(RangeError::EmptyBounds),
            ValueText::Bounds { lo, hi } => Ok(ValueRange { lo, hi }),
        }
    }
}

impl<T: Copy> From<ValueRange<T>> for ValueText<T> {
    fn from(r: ValueRange<T>) -> Self {
        ValueText::Bounds { lo: r.lo, hi: r.hi }
    }
}

impl<T: Copy> ValueRange<T> {
    /// The fixed value at one end of an optional range (`hi`: the upper one).
    fn end(r: Option<Self>, hi: bool) -> Option<Self> {
        r.map(|r| {
            let v = if hi { r.hi } else { r.lo };
            ValueRange { lo: v, hi: v }
        })
    }
}

impl<T: std::fmt::Display + PartialEq> std::fmt::Display for ValueRange<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.lo == self.hi {
            write!(f, "{}", self.lo)
        } else {
            write!(f, "{}..{}", self.lo, self.hi)
        }
    }
}

/// Per-kind parameter values or ranges (`None` = the kind's default), drawn once per episode.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParamRanges {
    /// g of [`FaultKind::PartialTorqueLoss`].
    pub gain: Option<ValueRange<f32>>,
    /// b (N·m) of [`FaultKind::TorqueOffset`].
    pub offset_nm: Option<ValueRange<f32>>,
    /// k (control steps) of [`FaultKind::IntermittentStuck`].
    pub period_steps: Option<ValueRange<u32>>,
    /// d (physics steps) of [`FaultKind::ActuationDelay`].
    pub delay_physics_steps: Option<ValueRange<u32>>,
    /// c (N·m·s/rad) of [`FaultKind::JointFriction`].
    pub viscous: Option<ValueRange<f32>>,
    /// F (N·m) of [`FaultKind::JointFriction`].
    pub coulomb_nm: Option<ValueRange<f32>>,
    /// r (per control step) of [`FaultKind::SensorDrift`].
    pub drift_per_step: Option<ValueRange<f32>>,
}

impl ParamRanges {
    /// Names of the set fields that `kind` does not read (a CLI flag given for the wrong kind).
    pub fn unused_by(&self, kind: FaultKind) -> Vec<&'static str> {
        let used: &[&str] = match kind {
            FaultKind::PartialTorqueLoss => &["gain"],
            FaultKind::TorqueOffset => &["offset"],
            FaultKind::IntermittentStuck => &["period"],
            FaultKind::ActuationDelay => &["delay"],
            FaultKind::JointFriction => &["viscous", "coulomb"],
            FaultKind::SensorDrift => &["drift"],
            _ => &[],
        };
        let set = [
            ("gain", self.gain.is_some()),
            ("offset", self.offset_nm.is_some()),
            ("period", self.period_steps.is_some()),
            ("delay", self.delay_physics_steps.is_some()),
            ("viscous", self.viscous.is_some()),
            ("coulomb", self.coulomb_nm.is_some()),
            ("drift", self.drift_per_step.is_some()),
        ];
        set.into_iter()
            .filter(|(name, on)| *on && !used.contains(name))
            .map(|(name, _)| name)
            .collect()
    }

    /// Parameters of `kind`: the configured value or a draw from the configured range, else the
    /// default. Kinds without parameters, and fixed values, draw nothing from `rng`.
    pub fn draw<R: Rng>(&self, kind: FaultKind, rng: &mut R) -> FaultParams {
        let f = |r: &Option<ValueRange<f32>>, d: f32, rng: &mut R| r.map_or(d, |r| r.draw(rng));
        let u = |r: &Option<ValueRange<u32>>, d: u32, rng: &mut R| r.map_or(d, |r| r.draw(rng));
        match kind.default_params() {
            FaultParams::None => FaultParams::None,
            FaultParams::Gain(d) => FaultParams::Gain(f(&self.gain, d, rng)),
            FaultParams::OffsetNm(d) => FaultParams::OffsetNm(f(&self.offset_nm, d, rng)),
            FaultParams::PeriodSteps(d) => FaultParams::PeriodSteps(u(&self.period_steps, d, rng)),
            FaultParams::DelayPhysicsSteps(d) => {
                FaultParams::DelayPhysicsSteps(u(&self.delay_physics_steps, d, rng))
            }
            FaultParams::Friction { viscous, coulomb } => FaultParams::Friction {
                viscous: f(&self.viscous, viscous, rng),
                coulomb: f(&self.coulomb_nm, coulomb, rng),
            },
            FaultParams::DriftPerStep(d) => {
                FaultParams::DriftPerStep(f(&self.drift_per_step, d, rng))
            }
        }
    }

    /// Checks that `kind`'s parameters at both ends of their ranges make a valid fault (the
    /// fields `kind` does not read are not looked at: see [`ParamRanges::unused_by`]).
    pub fn check(&self, kind: FaultKind) -> Result<(), FaultError> {
        use rand::SeedableRng;
        for hi in [false, true] {
            let fixed = ParamRanges {
                gain: ValueRange::end(self.gain, hi),
                offset_nm: ValueRange::end(self.offset_nm, hi),
                period_steps: ValueRange::end(self.period_steps, hi),
                delay_physics_steps: ValueRange::end(self.delay_physics_steps, hi),
                viscous: ValueRange::end(self.viscous, hi),
                coulomb_nm: ValueRange::end(self.coulomb_nm, hi),
                drift_per_step: ValueRange::end(self.drift_per_step, hi),
            };
            let mut spec = FaultSpec::new(kind, vec![kind.joint_choices().start], 1);
            // Fixed values draw nothing: the seed is never used.
            spec.params = fixed.draw(kind, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0));
            spec.validate()?;
        }
        Ok(())
    }

    /// What `kind` gets, for reports: "g=0.5", "g=0.3..0.7", "c=5, F=0" or "-".
    pub fn describe(&self, kind: FaultKind) -> String {
        let show = |r: &Option<ValueRange<f32>>, d: f32| r.map_or(d.to_string(), |r| r.to_string());
        let show_u =
            |r: &Option<ValueRange<u32>>, d: u32| r.map_or(d.to_string(), |r| r.to_string());
        match kind.default_params() {
            FaultParams::None => "-".into(),
            FaultParams::Gain(d) => format!("g={}", show(&self.gain, d)),
            FaultParams::OffsetNm(d) => format!("b={} N·m", show(&self.offset_nm, d)),
            FaultParams::PeriodSteps(d) => format!("k={} steps", show_u(&self.period_steps, d)),
            FaultParams::DelayPhysicsSteps(d) => {
                format!("d={} physics steps", show_u(&self.delay_physics_steps, d))
            }
            FaultParams::Friction { viscous, coulomb } => format!(
                "c={} N·m·s/rad, F={} N·m",
                show(&self.viscous, viscous),
                show(&self.coulomb_nm, coulomb)
            ),
            FaultParams::DriftPerStep(d) => format!("r={}/step", show(&self.drift_per_step, d)),
        }
    }
}

/// How to draw one fault per episode: kind, fixed joints or 1–3 random ones, start step and
/// parameters as fixed values or ranges.
#[derive(Clone, Debug, PartialEq)]
pub struct FaultDraw {
    /// Fault kind.
    pub kind: FaultKind,
    /// Fixed joints (0-based); `None` = 1–3 random ones of [`FaultKind::joint_choices`].
    pub joints: Option<Vec<usize>>,
    /// Start step; `None` = uniform in 1..=5 as in the paper.
    pub start_step: Option<ValueRange<usize>>,
    /// Parameters.
    pub params: ParamRanges,
}

impl FaultDraw {
    /// Draws a validated spec. Draw order: [`FaultSpec::sample`] (with the start range when one
    /// is given, else 1..=5, overridden afterwards by a fixed start or joints), then the
    /// parameters, so the paper kinds consume the RNG exactly as before the library existed.
    pub fn sample<R: Rng>(&self, rng: &mut R) -> Result<FaultSpec, FaultError> {
        let range = match self.start_step {
            Some(r) if r.lo != r.hi => r.lo..=r.hi,
            _ => 1..=5,
        };
        let mut spec = FaultSpec::sample(rng, self.kind, range);
        if let Some(j) = &self.joints {
            spec.joints = j.clone();
        }
        if let Some(r) = self.start_step.filter(|r| r.lo == r.hi) {
            spec.start_step = r.lo;
        }
        spec.params = self.params.draw(self.kind, rng);
        spec.validate()?;
        Ok(spec)
    }
}
