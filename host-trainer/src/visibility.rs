//! Fault visibility: how much a fault changes what the detector sees within the paper's
//! horizon, against the same episode without it.
//!
//! A faulty episode (seed s, fault from control step t₀) is replayed twice with the controller
//! and environment of its collection: once with its fault, which must give the recorded
//! observations bit for bit (the check that the comparison is against the right episode), and
//! once without it, the counterfactual: same initial state, same controller, same sensor noise
//! stream. In the detector's view ([`Episode::from_record`]) `exo[t₀ + 1]` is the first
//! observation a fault can change, and the windows that count for "detected within 3 steps"
//! end at t₀ … t₀ + 2, so at most `exo[t₀ + 1]` and `exo[t₀ + 2]` carry it.
//!
//! Visibility at lag k: `v_k = maxᵢ |x_fault[t₀ + k]ᵢ − x_none[t₀ + k]ᵢ| / sᵢ`, with sᵢ the
//! standard deviation of dimension i over every step of the task's **normal** set; `v_h =
//! max(v₁, v₂)` is what the horizon shows. The same is measured on the acceleration state
//! (o_t, o_t − o_{t−1}, its second difference: what the selected methods read), each of its 57
//! values scaled by its own normal spread: a frozen sensor frame barely moves o_t but zeroes
//! its differences. An analysis of the benchmark: nothing here feeds
//! selection, thresholds or what ships. [`detection`] joins it with a pipeline run's detections
//! (the final measurement).

pub mod detection;

use std::path::Path;

use rayon::prelude::*;
use serde::Serialize;
use sim_host::dataset::EpisodeRecord;
use sim_host::{Env, Task};

use crate::collect::{make_controller, run_one, thread_pool, ControllerKind};
use crate::dataset::{Episode, EpisodeSet};
use crate::error::{CollectError, ControllerError};
use crate::method::StateKind;
use crate::stats::ColumnMoments;

/// Lags after injection reported (v₁ … v₅).
pub const LAGS: usize = 5;
/// Lags the paper's horizon (3 steps) can see: the windows ending at t₀ + 2 hold x[t₀ + 1],
/// x[t₀ + 2].
pub const HORIZON_LAGS: usize = 2;
/// Upper edges of the v_h buckets the summaries use (the last bucket is open).
pub const BUCKET_EDGES: [f64; 4] = [0.1, 0.25, 0.5, 1.0];

/// Why a visibility analysis could not run.
#[derive(Debug, thiserror::Error)]
pub enum VisibilityError {
    /// The set's metadata names no controller this crate can build.
    #[error("episode set names controller {0:?}; expected \"sac\" or \"scripted\"")]
    UnknownController(String),
    /// The controller or environment could not be built.
    #[error(transparent)]
    Controller(#[from] ControllerError),
    /// The replay itself failed.
    #[error(transparent)]
    Collect(#[from] CollectError),
    /// A normal set without a single observation has no scale.
    #[error("the normal set of {0} has no observation")]
    EmptyNormal(&'static str),
}

/// One faulty episode's visibility.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeVisibility {
    /// Task.
    pub task: &'static str,
    /// Fault kind.
    pub fault: &'static str,
    /// Episode seed.
    pub seed: u64,
    /// Faulty joints, 1-based Panda numbers joined by `+`.
    pub joints: String,
    /// Injection step t₀.
    pub injection_step: usize,
    /// Whether the faulty replay gave the recorded observations bit for bit.
    pub reproduced: bool,
    /// Whether the recorded episode ended in task success.
    pub success: bool,
    /// v₁ … v₅ on the observation o_t (NaN past the episode's end).
    pub lags: [f64; LAGS],
    /// The dimension that attains each v_k (0-based).
    pub dims: [usize; LAGS],
    /// v₁ … v₅ on the acceleration state.
    pub state_lags: [f64; LAGS],
    /// The state dimension that attains each (0-based; 19 + i is o_t − o_{t−1}'s i).
    pub state_dims: [usize; LAGS],
}

/// Which view a visibility is measured on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Measure {
    /// The 19-value observation o_t.
    Observation,
    /// The acceleration state (o_t and its first and second differences).
    State,
}

impl Measure {
    /// Both, in report order.
    pub const ALL: [Measure; 2] = [Measure::Observation, Measure::State];

    /// The name in files.
    pub fn name(self) -> &'static str {
        match self {
            Measure::Observation => "observation",
            Measure::State => "state",
        }
    }

    /// The detector input it measures.
    pub fn state_kind(self) -> StateKind {
        match self {
            Measure::Observation => StateKind::Observation,
            Measure::State => StateKind::ObservationDelta2,
        }
    }
}

/// The normal set's per-dimension spread of both views.
#[derive(Debug, Clone, PartialEq)]
pub struct Scales {
    /// Of o_t (19 values).
    pub observation: Vec<f64>,
    /// Of the acceleration state (57 values).
    pub state: Vec<f64>,
}

impl Scales {
    /// The spreads of `normal`'s episodes, every step.
    pub fn of(normal: &[Episode]) -> Self {
        Self {
            observation: normal_scales(normal, Measure::Observation.state_kind()),
            state: normal_scales(normal, Measure::State.state_kind()),
        }
    }
}

fn horizon_of(lags: &[f64; LAGS]) -> f64 {
    lags[..HORIZON_LAGS]
        .iter()
        .copied()
        .fold(0.0, |m, v| if v > m || v.is_nan() { v } else { m })
}

impl EpisodeVisibility {
    /// v_h = max(v₁, v₂) on the measure's view: what the 3-step horizon can see.
    pub fn horizon_on(&self, m: Measure) -> f64 {
        match m {
            Measure::Observation => horizon_of(&self.lags),
            Measure::State => horizon_of(&self.state_lags),
        }
    }
}

/// The v_h bucket of a value: index into [`BUCKET_EDGES`], or its length for the open one.
pub fn bucket(v: f64) -> usize {
    BUCKET_EDGES
        .iter()
        .position(|&e| v < e)
        .unwrap_or(BUCKET_EDGES.len())
}

/// A bucket's label: `[0, 0.1)`, …, `[1, inf)`.
pub fn bucket_label(b: usize) -> String {
    let lo = if b == 0 { 0.0 } else { BUCKET_EDGES[b - 1] };
    match BUCKET_EDGES.get(b) {
        Some(hi) => format!("[{lo}, {hi})"),
        None => format!("[{lo}, inf)"),
    }
}

/// Population standard deviation of each dimension of `kind`'s state over every step of the
/// normal episodes.
pub fn normal_scales(normal: &[Episode], kind: StateKind) -> Vec<f64> {
    let m = ColumnMoments::from_rows(normal.iter().flat_map(|e| kind.states(e)));
    m.population_variances()
        .into_iter()
        .map(f64::sqrt)
        .collect()
}

/// v_k and its dimension for k = 1 … [`LAGS`]: the largest scaled difference between the two
/// views at step t₀ + k. A dimension of zero spread counts as infinitely visible when it
/// differs and not at all when it does not.
pub fn lag_visibility<R: AsRef<[f32]>>(
    fault: &[R],
    none: &[R],
    t0: usize,
    scales: &[f64],
) -> ([f64; LAGS], [usize; LAGS]) {
    let mut v = [f64::NAN; LAGS];
    let mut dims = [0; LAGS];
    for k in 1..=LAGS {
        let (Some(a), Some(b)) = (fault.get(t0 + k), none.get(t0 + k)) else {
            break;
        };
        let mut best = (0.0, 0);
        for (i, ((x, y), s)) in a.as_ref().iter().zip(b.as_ref()).zip(scales).enumerate() {
            let d = (f64::from(*x) - f64::from(*y)).abs();
            let scaled = if *s > 0.0 {
                d / s
            } else if d > 0.0 {
                f64::INFINITY
            } else {
                0.0
            };
            if scaled > best.0 {
                best = (scaled, i);
            }
        }
        v[k - 1] = best.0;
        dims[k - 1] = best.1;
    }
    (v, dims)
}

/// The controller a set was collected with, from its `controller` attribute.
pub fn set_controller(set: &EpisodeSet) -> Result<ControllerKind, VisibilityError> {
    let name = set.attrs.get("controller").cloned().unwrap_or_default();
    serde_json::from_value(serde_json::Value::String(name.clone()))
        .map_err(|_| VisibilityError::UnknownController(name))
}

/// Replays every faulty record of `faulty` with and without its fault (on `threads` workers,
/// results in file order) and measures its visibility against `scales`. `tick` is called once
/// per episode.
pub fn replay_set(
    task: Task,
    faulty: &EpisodeSet,
    scales: &Scales,
    models_dir: &Path,
    threads: usize,
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<EpisodeVisibility>, VisibilityError> {
    let controller = set_controller(faulty)?;
    make_controller(controller, task, models_dir)?;
    let init = || -> Result<_, ControllerError> {
        Ok((
            Env::new(faulty.config.clone())?,
            make_controller(controller, task, models_dir)?,
        ))
    };
    let pool = thread_pool(threads).map_err(CollectError::from)?;
    pool.install(|| {
        faulty
            .records
            .par_iter()
            .filter(|r| r.fault.is_some())
            .map_init(init, |w, rec| {
                let (env, ctl) = w.as_mut().map_err(|e| e.clone())?;
                let again = run_one(env, ctl.as_mut(), rec.seed, rec.fault.clone())
                    .map_err(CollectError::from)?;
                let none =
                    run_one(env, ctl.as_mut(), rec.seed, None).map_err(CollectError::from)?;
                tick();
                Ok(visibility_of(task, rec, &again, &none, scales))
            })
            .collect()
    })
}

/// The visibility of `rec` given its faulty replay `again` and the counterfactual `none`.
pub fn visibility_of(
    task: Task,
    rec: &EpisodeRecord,
    again: &EpisodeRecord,
    none: &EpisodeRecord,
    scales: &Scales,
) -> EpisodeVisibility {
    let recorded = Episode::from_record(rec);
    let replayed = Episode::from_record(again);
    let counterfactual = Episode::from_record(none);
    let fault = rec.fault.as_ref();
    let t0 = fault.map_or(0, |f| f.start_step);
    let (lags, dims) = lag_visibility(&recorded.exo, &counterfactual.exo, t0, &scales.observation);
    let kind = Measure::State.state_kind();
    let (state_lags, state_dims) = lag_visibility(
        &kind.states(&recorded),
        &kind.states(&counterfactual),
        t0,
        &scales.state,
    );
    EpisodeVisibility {
        task: task.name(),
        fault: fault.map_or("normal", |f| f.kind.name()),
        seed: rec.seed,
        joints: fault.map_or_else(String::new, |f| {
            f.joints
                .iter()
                .map(|j| (j + 1).to_string())
                .collect::<Vec<_>>()
                .join("+")
        }),
        injection_step: t0,
        reproduced: replayed.exo == recorded.exo,
        success: recorded.success,
        lags,
        dims,
        state_lags,
        state_dims,
    }
}

/// Quantile q of the finite values of `v` (linear interpolation between order statistics;
/// `None` when there is none).
pub fn quantile(v: &[f64], q: f64) -> Option<f64> {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    if s.is_empty() {
        return None;
    }
    s.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (s.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    let w = pos - lo as f64;
    Some(if lo == hi {
        s[lo]
    } else {
        s[lo] * (1.0 - w) + s[hi] * w
    })
}

/// The per task × kind summary of a visibility table.
#[derive(Debug, Clone, Serialize)]
pub struct KindSummary {
    /// Task.
    pub task: &'static str,
    /// Fault kind.
    pub fault: &'static str,
    /// Episodes.
    pub n: usize,
    /// Episodes whose faulty replay matched the record.
    pub reproduced: usize,
    /// 10, 50 and 90 % quantiles of v₁, v₂, v₃.
    pub quantiles: [[Option<f64>; 3]; 3],
    /// Share of episodes with v_h below each of [`BUCKET_EDGES`].
    pub share_below: [f64; BUCKET_EDGES.len()],
    /// The same on the acceleration state.
    pub state_share_below: [f64; BUCKET_EDGES.len()],
    /// Episodes that end in task failure.
    pub failed: usize,
    /// Of those, the ones with v_h < 1 (no observed value moved by one normal spread).
    pub failed_below_one: usize,
    /// The same on the acceleration state.
    pub state_failed_below_one: usize,
}

fn share_below(of: &[&EpisodeVisibility], m: Measure) -> [f64; BUCKET_EDGES.len()] {
    BUCKET_EDGES
        .map(|e| of.iter().filter(|r| r.horizon_on(m) < e).count() as f64 / of.len().max(1) as f64)
}

/// The visibility levels a reach curve is drawn at: 10^(−2 + i/10), i = 0 … 30 (0.01 … 10).
pub fn reach_grid() -> Vec<f64> {
    (0..=30)
        .map(|i| 10f64.powf(-2.0 + f64::from(i) / 10.0))
        .collect()
}

/// The reach curve of a task × kind: at each level x of `grid`, the share of its episodes that
/// end in task failure whose v_h on `m`'s view is at least x: the most a detector needing a
/// change of x normal spreads could catch within the horizon. `None` without a failing episode.
pub fn reach(
    rows: &[EpisodeVisibility],
    task: &str,
    fault: &str,
    m: Measure,
    grid: &[f64],
) -> Option<Vec<f64>> {
    let v: Vec<f64> = rows
        .iter()
        .filter(|r| r.task == task && r.fault == fault && !r.success)
        .map(|r| r.horizon_on(m))
        .collect();
    if v.is_empty() {
        return None;
    }
    Some(
        grid.iter()
            .map(|x| v.iter().filter(|h| **h >= *x).count() as f64 / v.len() as f64)
            .collect(),
    )
}

fn failed_below_one(of: &[&EpisodeVisibility], m: Measure) -> usize {
    of.iter()
        .filter(|r| !r.success && r.horizon_on(m) < 1.0)
        .count()
}

/// Summaries per task × kind, in first-seen order.
pub fn summarise(rows: &[EpisodeVisibility]) -> Vec<KindSummary> {
    let mut keys: Vec<(&'static str, &'static str)> = Vec::new();
    for r in rows {
        if !keys.contains(&(r.task, r.fault)) {
            keys.push((r.task, r.fault));
        }
    }
    keys.into_iter()
        .map(|(task, fault)| {
            let of: Vec<&EpisodeVisibility> = rows
                .iter()
                .filter(|r| r.task == task && r.fault == fault)
                .collect();
            let lag = |k: usize| of.iter().map(|r| r.lags[k]).collect::<Vec<_>>();
            let q = |k: usize| {
                let l = lag(k);
                [0.1, 0.5, 0.9].map(|p| quantile(&l, p))
            };
            let n = of.len();
            KindSummary {
                task,
                fault,
                n,
                reproduced: of.iter().filter(|r| r.reproduced).count(),
                quantiles: [q(0), q(1), q(2)],
                share_below: share_below(&of, Measure::Observation),
                state_share_below: share_below(&of, Measure::State),
                failed: of.iter().filter(|r| !r.success).count(),
                failed_below_one: failed_below_one(&of, Measure::Observation),
                state_failed_below_one: failed_below_one(&of, Measure::State),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collect::{collect_faulty, to_episode_set, CollectConfig};
    use crate::dataset::OBS_DIM;
    use sim_host::FaultKind;

    #[test]
    fn replays_reproduce_a_real_collection_and_the_counterfactual_differs_after_t0() {
        let cfg = CollectConfig {
            horizon: Some(12),
            threads: 1,
            progress: false,
            controller: ControllerKind::Scripted,
            ..CollectConfig::new(Task::Door, 3)
        };
        let set = to_episode_set(
            &cfg,
            &collect_faulty(&cfg, FaultKind::StuckAtConstant).unwrap(),
        );
        let scales = Scales {
            observation: vec![1.0; OBS_DIM],
            state: vec![1.0; 3 * OBS_DIM],
        };
        let rows = replay_set(Task::Door, &set, &scales, Path::new("models"), 2, &|| {}).unwrap();
        assert_eq!(rows.len(), 3);
        for (r, rec) in rows.iter().zip(&set.records) {
            assert!(r.reproduced, "seed {}", r.seed);
            assert_eq!(r.seed, rec.seed);
            assert_eq!(r.fault, "stuck_at_constant");
            // A random constant torque on 1-3 joints moves the arm within two steps.
            assert!(
                r.horizon_on(Measure::Observation) > 0.0,
                "seed {}: {:?}",
                r.seed,
                r.lags
            );
            // o[t0 + 1] differs, so its first difference does too: the state sees at least as
            // much at unit scales (it holds o_t itself).
            assert!(r.state_lags[0] >= r.lags[0]);
            assert!(r.horizon_on(Measure::State).is_finite());
        }
        // A record whose replay differs is flagged, not hidden.
        let mut tampered = set.records[0].clone();
        tampered.exo[0][0] += 1.0;
        let again = set.records[0].clone();
        let v = visibility_of(Task::Door, &tampered, &again, &again, &scales);
        assert!(!v.reproduced);
        // The wrong controller name is refused with its name.
        let mut bad = set.clone();
        bad.attrs.insert("controller".into(), "pid".into());
        let err = replay_set(Task::Door, &bad, &scales, Path::new("models"), 1, &|| {});
        assert!(err.unwrap_err().to_string().contains("\"pid\""));
    }

    fn obs(v: f32) -> [f32; OBS_DIM] {
        [v; OBS_DIM]
    }

    #[test]
    fn lag_visibility_by_hand() {
        let scales: Vec<f64> = (0..OBS_DIM)
            .map(|i| if i == 3 { 0.5 } else { 1.0 })
            .collect();
        let none = vec![obs(0.0); 6];
        let mut fault = none.clone();
        // t0 = 2: steps 3, 4 differ; dim 3 has half the spread, so it wins at lag 1.
        fault[3][3] = 0.25;
        fault[3][7] = 0.4;
        fault[4][0] = -2.0;
        let (v, d) = lag_visibility(&fault, &none, 2, &scales);
        assert_eq!(v[0], 0.5);
        assert_eq!(d[0], 3);
        assert_eq!(v[1], 2.0);
        assert_eq!(d[1], 0);
        assert_eq!(v[2], 0.0);
        // past the episode's end
        assert!(v[3].is_nan() && v[4].is_nan());
    }

    #[test]
    fn zero_spread_dimensions() {
        let mut scales = vec![1.0; OBS_DIM];
        scales[5] = 0.0;
        let none = vec![obs(1.0); 3];
        let (v, _) = lag_visibility(&none, &none, 0, &scales);
        assert_eq!(v[0], 0.0);
        let mut fault = none.clone();
        fault[1][5] = 1.5;
        let (v, d) = lag_visibility(&fault, &none, 0, &scales);
        assert_eq!((v[0], d[0]), (f64::INFINITY, 5));
    }

    #[test]
    fn reach_counts_failing_episodes_at_or_above_each_level() {
        let grid = reach_grid();
        assert_eq!(grid.len(), 31);
        assert!((grid[0] - 0.01).abs() < 1e-12 && (grid[20] - 1.0).abs() < 1e-12);
        let row = |v: f64, success: bool| EpisodeVisibility {
            task: "lift",
            fault: "joint_friction",
            seed: 0,
            joints: "1".into(),
            injection_step: 1,
            reproduced: true,
            success,
            lags: [0.0; LAGS],
            dims: [0; LAGS],
            state_lags: [v, 0.0, 0.0, 0.0, 0.0],
            state_dims: [0; LAGS],
        };
        // The successful episode does not count; of the failing ones, 0.5 and 2.0.
        let rows = [row(0.5, false), row(2.0, false), row(9.0, true)];
        let r = reach(
            &rows,
            "lift",
            "joint_friction",
            Measure::State,
            &[0.1, 0.5, 1.0, 5.0],
        )
        .unwrap();
        assert_eq!(r, vec![1.0, 1.0, 0.5, 0.0]);
        assert_eq!(
            reach(&rows, "door", "joint_friction", Measure::State, &grid),
            None
        );
    }

    #[test]
    fn buckets_and_quantiles() {
        assert_eq!(bucket(0.0), 0);
        assert_eq!(bucket(0.1), 1);
        assert_eq!(bucket(0.99), 3);
        assert_eq!(bucket(1.0), 4);
        assert_eq!(bucket(f64::INFINITY), 4);
        assert_eq!(bucket_label(0), "[0, 0.1)");
        assert_eq!(bucket_label(4), "[1, inf)");
        let v = [3.0, 1.0, 2.0, f64::NAN, 4.0];
        assert_eq!(quantile(&v, 0.5), Some(2.5));
        assert_eq!(quantile(&v, 0.0), Some(1.0));
        assert_eq!(quantile(&v, 1.0), Some(4.0));
        assert_eq!(quantile(&[f64::NAN], 0.5), None);
    }

    #[test]
    fn horizon_is_the_larger_of_the_first_two_lags() {
        let mut e = EpisodeVisibility {
            task: "door",
            fault: "stuck_at_zero",
            seed: 1,
            joints: "2".into(),
            injection_step: 3,
            reproduced: true,
            success: false,
            lags: [0.2, 0.7, 9.0, 9.0, 9.0],
            dims: [0; LAGS],
            state_lags: [3.0, 0.1, 0.0, 0.0, 0.0],
            state_dims: [0; LAGS],
        };
        assert_eq!(e.horizon_on(Measure::State), 3.0);
        assert_eq!(e.horizon_on(Measure::Observation), 0.7);
        e.lags[1] = f64::NAN;
        assert!(e.horizon_on(Measure::Observation).is_nan());
        let s = summarise(std::slice::from_ref(&e));
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].share_below, [0.0, 0.0, 0.0, 0.0]);
        assert_eq!((s[0].failed, s[0].failed_below_one), (1, 0));
        // A NaN horizon counts as below nothing; v_h = 0.5 is below 1 only (edges are open).
        e.lags = [0.05, 0.5, 0.0, 0.0, 0.0];
        let s2 = summarise(&[e]);
        assert_eq!(s2[0].share_below, [0.0, 0.0, 0.0, 1.0]);
        assert_eq!((s2[0].failed, s2[0].failed_below_one), (1, 1));
        assert_eq!(s2[0].state_failed_below_one, 0);
    }
}
