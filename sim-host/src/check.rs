//! Controller checks: the success rate per task of the scripted controller and, where a policy
//! file is at hand, of the SAC policy ([`SacPolicy`]), and how each fault kind on each joint
//! changes it. Episodes run in parallel on a local rayon pool, results in job order, one `Env`
//! per worker and task.

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rayon::prelude::*;
use serde::Serialize;

use crate::env::{Env, EnvConfig, ACTION_DIM};
use crate::error::{CheckError, ConfigError, PolicyError, PoolError};
use crate::fault::{FaultKind, FaultSpec, ParamRanges, ValueRange};
use crate::policy::{policy_path, SacPolicy};
use crate::reflex::EnvPreset;
use crate::robot::N_JOINTS;
use crate::scripted::{run_episode, run_episode_with};
use crate::tasks::Task;

/// One unit of work: an episode of `task` from `seed` with an optional fault.
#[derive(Clone, Debug)]
pub struct Job {
    /// Task.
    pub task: Task,
    /// Seed.
    pub seed: u64,
    /// Fault.
    pub fault: Option<FaultSpec>,
}

/// Who drives the arm in an episode of a check.
#[derive(Clone, Copy, Debug)]
pub enum Driver<'a> {
    /// The scripted waypoint controller ([`crate::scripted::Scripted`]).
    Scripted,
    /// A SAC policy, acting with its deterministic action.
    Sac(&'a SacPolicy),
}

/// Result of one episode.
#[derive(Clone, Debug, Serialize)]
pub struct JobResult {
    /// Success at the final step.
    pub success: bool,
    /// Final progress (hinge angle, rad, or lift height, m).
    pub progress: f32,
    /// Return.
    pub ret: f32,
    /// Ended in a protective stop (realistic preset).
    pub stopped: bool,
    /// Peak joint speed over the episode relative to the joint's velocity limit (the Panda's,
    /// whatever the preset: above 1 the realistic preset would have stopped).
    pub peak_speed_ratio: f32,
}

/// A local rayon pool of `threads` worker threads (at least 1): what `--threads` means for
/// the commands that run episodes in parallel.
pub fn thread_pool(threads: usize) -> Result<rayon::ThreadPool, PoolError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|error| PoolError { threads, error })
}

/// Per-worker cache of one `Env` per task (rayon's `map_init` state).
pub struct EnvCache<'a> {
    make_cfg: &'a (dyn Fn(Task) -> EnvConfig + Sync),
    envs: Vec<(Task, Env)>,
}

impl<'a> EnvCache<'a> {
    /// An empty cache building configs with `make_cfg`.
    pub fn new(make_cfg: &'a (dyn Fn(Task) -> EnvConfig + Sync)) -> Self {
        EnvCache {
            make_cfg,
            envs: Vec::new(),
        }
    }

    /// The `Env` of `task`, created on first use.
    pub fn get(&mut self, task: Task) -> Result<&mut Env, ConfigError> {
        let k = match self.envs.iter().position(|(t, _)| *t == task) {
            Some(k) => k,
            None => {
                self.envs.push((task, Env::new((self.make_cfg)(task))?));
                self.envs.len() - 1
            }
        };
        Ok(&mut self.envs[k].1)
    }
}

/// Runs scripted episodes for `jobs` over `threads` threads; `make_cfg` builds each task's
/// config; `tick` is called once per finished episode (e.g. to advance a progress bar).
pub fn run_jobs(
    jobs: &[Job],
    threads: usize,
    make_cfg: &(dyn Fn(Task) -> EnvConfig + Sync),
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<JobResult>, CheckError> {
    let driven: Vec<(Driver<'_>, &Job)> = jobs.iter().map(|j| (Driver::Scripted, j)).collect();
    run_driven_jobs(&driven, threads, make_cfg, tick)
}

/// [`run_jobs`] with a driver per job: scripted and SAC episodes share one pool, so a check
/// keeps both cores busy to its end.
pub fn run_driven_jobs(
    jobs: &[(Driver<'_>, &Job)],
    threads: usize,
    make_cfg: &(dyn Fn(Task) -> EnvConfig + Sync),
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<JobResult>, CheckError> {
    thread_pool(threads)?.install(|| {
        jobs.par_iter()
            .map_init(
                || EnvCache::new(make_cfg),
                |cache, (driver, job)| {
                    let env = cache.get(job.task)?;
                    let (seed, fault) = (job.seed, job.fault.clone());
                    let o = match driver {
                        Driver::Scripted => run_episode(env, seed, fault, |_, _| {}),
                        Driver::Sac(policy) => {
                            // The policy's error (an observation of the wrong length) ends
                            // the episode's use: reported after it, never a silent zero action.
                            let mut failed = None;
                            let act = |e: &Env| {
                                policy.act(e).unwrap_or_else(|m| {
                                    failed.get_or_insert(m);
                                    [0.0; ACTION_DIM]
                                })
                            };
                            let o = run_episode_with(env, seed, fault, act, |_, _| {});
                            if let Some(m) = failed {
                                return Err(m.into());
                            }
                            o
                        }
                    }?;
                    tick();
                    Ok(JobResult {
                        success: o.success,
                        progress: o.progress,
                        ret: o.ret,
                        stopped: o.protective_stop.is_some(),
                        peak_speed_ratio: o.peak_speed.0,
                    })
                },
            )
            .collect()
    })
}

/// Settings of a check run.
#[derive(Clone, Debug, Serialize)]
pub struct CheckSettings {
    /// Fault-free episodes per task.
    pub episodes: usize,
    /// Episodes per (task, fault kind, joint) cell.
    pub fault_episodes: usize,
    /// First seed (episodes use seed0, seed0+1, …).
    pub seed0: u64,
    /// Fault injection step drawn uniformly in this inclusive range (paper: 1..=5).
    pub fault_start: (usize, usize),
    /// Worker threads.
    pub threads: usize,
    /// Horizon override (None = EnvConfig default).
    pub horizon: Option<usize>,
    /// Fault kinds to run, in report order.
    pub kinds: Vec<FaultKind>,
    /// Parameters of the kinds (unset = each kind's default), drawn per episode.
    pub params: ParamRanges,
    /// Environment preset.
    pub preset: EnvPreset,
}

impl CheckSettings {
    /// The paper's check: every kind at its default parameters, injection in 1..=5.
    pub fn new(episodes: usize, fault_episodes: usize, seed0: u64, threads: usize) -> Self {
        CheckSettings {
            episodes,
            fault_episodes,
            seed0,
            fault_start: (1, 5),
            threads,
            horizon: None,
            kinds: FaultKind::ALL.to_vec(),
            params: ParamRanges::default(),
            preset: EnvPreset::Paper,
        }
    }
}

/// What a set of episodes did: how many succeeded, how far they got, whether they stopped.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Outcome {
    /// Episodes run.
    pub episodes: usize,
    /// Successful episodes.
    pub successes: usize,
    /// successes / episodes.
    pub success_rate: f64,
    /// Mean final progress.
    pub mean_progress: f64,
    /// Episodes that ended in a protective stop (realistic preset; 0 otherwise).
    pub protective_stops: usize,
    /// Highest peak joint speed of these episodes relative to the joint's velocity limit.
    pub max_speed_ratio: f64,
}

impl Outcome {
    /// The outcome of the episodes `results` holds (zero rates when there are none).
    pub fn of<'a>(results: impl IntoIterator<Item = &'a JobResult>) -> Self {
        let mut o = Outcome::default();
        let mut progress = 0.0f64;
        for r in results {
            o.episodes += 1;
            o.successes += r.success as usize;
            progress += r.progress as f64;
            o.protective_stops += r.stopped as usize;
            o.max_speed_ratio = o.max_speed_ratio.max(r.peak_speed_ratio as f64);
        }
        let d = o.episodes.max(1) as f64;
        o.success_rate = o.successes as f64 / d;
        o.mean_progress = progress / d;
        o
    }
}

/// Success of the scripted controller on one task without faults.
#[derive(Clone, Debug, Serialize)]
pub struct TaskRow {
    /// Task name.
    pub task: String,
    /// What its fault-free episodes did.
    #[serde(flatten)]
    pub outcome: Outcome,
}

/// Success with a single-joint fault.
#[derive(Clone, Debug, Serialize)]
pub struct FaultRow {
    /// Task name.
    pub task: String,
    /// Fault kind.
    pub kind: FaultKind,
    /// Faulty joint, 1-indexed Panda joint number (sensor faults: the joint the IMU node is on).
    pub joint: usize,
    /// What its episodes did.
    #[serde(flatten)]
    pub outcome: Outcome,
}

/// Success under one fault kind, over all its single-joint cells: which faults break the task.
#[derive(Clone, Debug, Serialize)]
pub struct KindRow {
    /// Task name.
    pub task: String,
    /// Fault kind.
    pub kind: FaultKind,
    /// Parameters used ("g=0.5", a range when drawn per episode, "-" when the kind has none).
    pub params: String,
    /// Success of the fault-free episodes on the same seeds (None if they were not all run),
    /// so `fault-free − success_rate` is what the fault costs.
    pub fault_free_success_rate: Option<f64>,
    /// What its episodes (joints × fault episodes) did.
    #[serde(flatten)]
    pub outcome: Outcome,
}

/// The SAC policies a check runs beside the scripted controller, one per task that has a
/// policy file.
#[derive(Clone, Debug)]
pub struct SacPolicies {
    /// The folder they were looked for in.
    pub dir: PathBuf,
    /// The loaded policies.
    pub policies: Vec<(Task, SacPolicy)>,
    /// Why a task has none (its policy file does not exist): that task is checked scripted only.
    pub missing: Vec<String>,
}

impl SacPolicies {
    /// Loads `dir/<task>_policy.safetensors` for every task (host-trainer's names). A file that
    /// does not exist is noted in `missing`; one that exists but is not a usable policy for its
    /// task (truncated, foreign, wrong shapes, another task) is an error.
    pub fn load(dir: &Path) -> Result<Self, PolicyError> {
        let mut out = SacPolicies {
            dir: dir.to_path_buf(),
            policies: Vec::new(),
            missing: Vec::new(),
        };
        for task in Task::ALL {
            let path = policy_path(dir, task);
            if path.exists() {
                out.policies.push((task, SacPolicy::load_for(&path, task)?));
            } else {
                out.missing.push(format!(
                    "no SAC policy for {}: {} does not exist (scripted rows only)",
                    task.name(),
                    path.display()
                ));
            }
        }
        Ok(out)
    }

    /// The policy of `task`, if it has one.
    pub fn get(&self, task: Task) -> Option<&SacPolicy> {
        self.policies
            .iter()
            .find_map(|(t, p)| (*t == task).then_some(p))
    }
}

/// A policy a check ran: its task, file and hidden layer widths.
#[derive(Clone, Debug, Serialize)]
pub struct PolicyRow {
    /// Task name.
    pub task: String,
    /// The policy file.
    pub path: String,
    /// Hidden layer widths of its actor.
    pub hidden: Vec<usize>,
}

/// The rows of one controller: fault-free per task, per kind, per kind and joint.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ControllerRows {
    /// Fault-free rows.
    pub tasks: Vec<TaskRow>,
    /// Per-kind rows (task × kind).
    pub kinds: Vec<KindRow>,
    /// Fault rows (task × kind × joint).
    pub faults: Vec<FaultRow>,
}

/// The SAC policies' part of a report: the same episodes as the scripted rows (seeds, faults,
/// injection steps, parameters), driven by the policy of each task that has one.
#[derive(Clone, Debug, Serialize)]
pub struct SacRows {
    /// The folder the policies were looked for in.
    pub policy_dir: String,
    /// The policies run.
    pub policies: Vec<PolicyRow>,
    /// Tasks without a policy file, and why.
    pub missing: Vec<String>,
    /// Their rows (tasks without a policy have none).
    #[serde(flatten)]
    pub rows: ControllerRows,
}

/// Full check report.
#[derive(Clone, Debug, Serialize)]
pub struct CheckReport {
    /// Settings used.
    pub settings: CheckSettings,
    /// The scripted controller's rows (`tasks`, `kinds`, `faults` at the top of the JSON, where
    /// they were before the SAC rows).
    #[serde(flatten)]
    pub scripted: ControllerRows,
    /// The SAC policies' rows (None: not asked for).
    pub sac: Option<SacRows>,
    /// Wall time (s).
    pub elapsed_s: f64,
}

/// Builds the job list of a check: fault-free episodes, then every single-joint fault cell
/// (same seeds as the fault-free episodes; injection step and parameters drawn from a seeded
/// RNG). The paper's two kinds share one stream in their original order, so their cells are
/// those of the check before the fault library; every other kind has its own stream per task.
pub fn check_jobs(s: &CheckSettings) -> Vec<Job> {
    let mut jobs = Vec::new();
    for task in Task::ALL {
        for i in 0..s.episodes {
            jobs.push(Job {
                task,
                seed: s.seed0 + i as u64,
                fault: None,
            });
        }
    }
    let start = ValueRange {
        lo: s.fault_start.0,
        hi: s.fault_start.1,
    };
    let mut paper_rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed0 ^ 0x5eed_fa17);
    for (ti, task) in Task::ALL.into_iter().enumerate() {
        for &kind in &s.kinds {
            let paper = matches!(kind, FaultKind::StuckAtZero | FaultKind::StuckAtConstant);
            let mut own = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed0 ^ 0x5eed_fa17);
            own.set_stream(1 + (ti * FaultKind::ALL.len()) as u64 + kind as u64);
            let rng = if paper { &mut paper_rng } else { &mut own };
            for j in kind.joint_choices() {
                for i in 0..s.fault_episodes {
                    let start_step = if start.lo == start.hi {
                        start.lo
                    } else {
                        rng.random_range(start.lo..=start.hi)
                    };
                    let params = s.params.draw(kind, rng);
                    jobs.push(Job {
                        task,
                        seed: s.seed0 + i as u64,
                        fault: Some(FaultSpec {
                            kind,
                            joints: vec![j],
                            start_step,
                            params,
                        }),
                    });
                }
            }
        }
    }
    jobs
}

/// The jobs of a check with their drivers: [`check_jobs`] for the scripted controller, then
/// the same jobs again for every task with a SAC policy in `sac`.
pub fn driven_check_jobs<'a>(
    jobs: &'a [Job],
    sac: Option<&'a SacPolicies>,
) -> Vec<(Driver<'a>, &'a Job)> {
    let scripted = jobs.iter().map(|j| (Driver::Scripted, j));
    let policy = |j: &'a Job| Some((Driver::Sac(sac?.get(j.task)?), j));
    scripted.chain(jobs.iter().filter_map(policy)).collect()
}

/// Runs the check: the scripted controller on every job and, with `sac`, each task's SAC
/// policy on the same jobs.
pub fn run_check(
    s: &CheckSettings,
    sac: Option<&SacPolicies>,
    tick: &(dyn Fn() + Sync),
) -> Result<CheckReport, CheckError> {
    let t0 = std::time::Instant::now();
    let jobs = check_jobs(s);
    for f in jobs.iter().filter_map(|j| j.fault.as_ref()) {
        f.validate().map_err(|error| CheckError::Fault {
            kind: f.kind,
            error,
        })?;
    }
    let horizon = s.horizon;
    let preset = s.preset;
    let make = move |task: Task| {
        let mut c = EnvConfig::with_preset(task, preset);
        if let Some(h) = horizon {
            c.horizon = h;
        }
        c
    };
    let driven = driven_check_jobs(&jobs, sac);
    let res = run_driven_jobs(&driven, s.threads, &make, tick)?;
    let (scripted_res, sac_res) = res.split_at(jobs.len());
    let scripted = controller_rows(s, &jobs, scripted_res, &Task::ALL);
    let sac = sac.map(|p| {
        let sac_jobs: Vec<Job> = driven[jobs.len()..]
            .iter()
            .map(|(_, j)| (*j).clone())
            .collect();
        let tasks: Vec<Task> = p.policies.iter().map(|(t, _)| *t).collect();
        SacRows {
            policy_dir: p.dir.display().to_string(),
            policies: p
                .policies
                .iter()
                .map(|(t, pol)| PolicyRow {
                    task: t.name().into(),
                    path: pol.source().into(),
                    hidden: pol.hidden(),
                })
                .collect(),
            missing: p.missing.clone(),
            rows: controller_rows(s, &sac_jobs, sac_res, &tasks),
        }
    });
    Ok(CheckReport {
        settings: s.clone(),
        scripted,
        sac,
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
}

/// The rows of `tasks` from the episodes `jobs` and their results `res` (same order).
fn controller_rows(
    s: &CheckSettings,
    jobs: &[Job],
    res: &[JobResult],
    tasks: &[Task],
) -> ControllerRows {
    let mut rows = ControllerRows::default();
    let outcome = |sel: &dyn Fn(&Job) -> bool| {
        Outcome::of(jobs.iter().zip(res).filter(|(j, _)| sel(j)).map(|(_, r)| r))
    };
    for &task in tasks {
        rows.tasks.push(TaskRow {
            task: task.name().into(),
            outcome: outcome(&|j: &Job| j.task == task && j.fault.is_none()),
        });
        let fault_free_same_seeds = (s.episodes >= s.fault_episodes).then(|| {
            let end = s.seed0 + s.fault_episodes as u64;
            outcome(&|j: &Job| j.task == task && j.fault.is_none() && j.seed < end).success_rate
        });
        for &kind in &s.kinds {
            let of_kind = outcome(&|j: &Job| {
                j.task == task && j.fault.as_ref().is_some_and(|f| f.kind == kind)
            });
            if of_kind.episodes > 0 {
                rows.kinds.push(KindRow {
                    task: task.name().into(),
                    kind,
                    params: s.params.describe(kind),
                    fault_free_success_rate: fault_free_same_seeds,
                    outcome: of_kind,
                });
            }
            for jn in 0..N_JOINTS {
                let cell = outcome(&|j: &Job| {
                    j.task == task
                        && j.fault
                            .as_ref()
                            .is_some_and(|f| f.kind == kind && f.joints == [jn])
                });
                if cell.episodes > 0 {
                    rows.faults.push(FaultRow {
                        task: task.name().into(),
                        kind,
                        joint: jn + 1,
                        outcome: cell,
                    });
                }
            }
        }
    }
    rows
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_do_not_depend_on_thread_count() {
        let jobs: Vec<Job> = (0..4)
            .map(|i| Job {
                task: if i % 2 == 0 { Task::Door } else { Task::Lift },
                seed: 20 + i,
                fault: (i == 2).then(|| FaultSpec::new(FaultKind::StuckAtConstant, vec![4], 2)),
            })
            .collect();
        let make = |t: Task| {
            let mut c = EnvConfig::new(t);
            c.horizon = 30;
            c
        };
        let key = |r: &Vec<JobResult>| -> Vec<(bool, u32, u32)> {
            r.iter()
                .map(|j| (j.success, j.progress.to_bits(), j.ret.to_bits()))
                .collect()
        };
        let one = run_jobs(&jobs, 1, &make, &|| {}).unwrap();
        let two = run_jobs(&jobs, 2, &make, &|| {}).unwrap();
        assert_eq!(key(&one), key(&two));
    }

    #[test]
    fn outcome_by_hand() {
        let r = |success, progress, stopped, peak_speed_ratio| JobResult {
            success,
            progress,
            ret: 0.0,
            stopped,
            peak_speed_ratio,
        };
        let o = Outcome::of(&[
            r(true, 1.0, false, 0.5),
            r(false, 0.5, true, 1.25),
            r(true, 0.0, false, 0.75),
            r(false, 0.5, false, 0.0),
        ]);
        assert_eq!((o.episodes, o.successes, o.protective_stops), (4, 2, 1));
        assert_eq!(
            (o.success_rate, o.mean_progress, o.max_speed_ratio),
            (0.5, 0.5, 1.25)
        );
        // No episodes: zero rates, not NaN.
        let none = Outcome::of(&[]);
        assert_eq!(
            (none.episodes, none.success_rate, none.mean_progress),
            (0, 0.0, 0.0)
        );
    }

    #[test]
    fn jobs_cover_every_cell() {
        let s = CheckSettings::new(2, 3, 0, 1);
        let jobs = check_jobs(&s);
        // 7 actuator kinds on 7 joints, 3 sensor kinds on the 4 IMU nodes
        assert_eq!(jobs.len(), 2 * 2 + 2 * (7 * 7 + 3 * 4) * 3);
        assert!(jobs
            .iter()
            .filter_map(|j| j.fault.as_ref())
            .all(|f| (1..=5).contains(&f.start_step) && f.validate().is_ok()));
        for kind in FaultKind::ALL {
            assert!(jobs
                .iter()
                .any(|j| j.fault.as_ref().is_some_and(|f| f.kind == kind)));
        }
    }

    /// The paper kinds' cells are those of the check before the fault library (one stream,
    /// task → kind → joint → episode), whatever other kinds run alongside.
    #[test]
    fn paper_cells_keep_their_draws() {
        let mut s = CheckSettings::new(0, 4, 7, 1);
        s.kinds = vec![FaultKind::StuckAtZero, FaultKind::StuckAtConstant];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7 ^ 0x5eed_fa17);
        let mut old = Vec::new();
        for task in Task::ALL {
            for kind in [FaultKind::StuckAtZero, FaultKind::StuckAtConstant] {
                for j in 0..N_JOINTS {
                    for i in 0..4u64 {
                        old.push((task, kind, j, 7 + i, rng.random_range(1..=5usize)));
                    }
                }
            }
        }
        let key = |jobs: Vec<Job>| -> Vec<(Task, FaultKind, usize, u64, usize)> {
            jobs.into_iter()
                .filter_map(|j| {
                    let f = j.fault?;
                    let paper =
                        matches!(f.kind, FaultKind::StuckAtZero | FaultKind::StuckAtConstant);
                    paper.then(|| (j.task, f.kind, f.joints[0], j.seed, f.start_step))
                })
                .collect()
        };
        assert_eq!(key(check_jobs(&s)), old);
        s.kinds = FaultKind::ALL.to_vec();
        assert_eq!(key(check_jobs(&s)), old);
        // a start range beyond 1..5 and a parameter range are honoured
        s.fault_start = (20, 30);
        s.params.gain = Some(ValueRange { lo: 0.2, hi: 0.3 });
        for f in check_jobs(&s).iter().filter_map(|j| j.fault.as_ref()) {
            assert!((20..=30).contains(&f.start_step));
            if let crate::fault::FaultParams::Gain(g) = f.params {
                assert!((0.2..=0.3).contains(&g));
            }
        }
    }

    /// The SAC rows run the scripted rows' episodes with the shipped policies and leave the
    /// scripted rows as they are; a folder without policies gives notes and no SAC rows.
    #[test]
    fn sac_rows_run_beside_unchanged_scripted_rows() {
        let mut s = CheckSettings::new(2, 1, 0, 2);
        s.horizon = Some(15);
        s.kinds = vec![FaultKind::StuckAtZero, FaultKind::SensorFreeze];
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
        let sac = SacPolicies::load(&models).unwrap();
        assert!(sac.missing.is_empty(), "{:?}", sac.missing);
        let with = run_check(&s, Some(&sac), &|| {}).unwrap();
        let alone = run_check(&s, None, &|| {}).unwrap();
        let json = |r: &CheckReport| serde_json::to_string(&r.scripted).unwrap();
        assert_eq!(json(&with), json(&alone));
        assert!(alone.sac.is_none());
        let rows = with.sac.as_ref().unwrap();
        assert_eq!(rows.policies.len(), 2);
        assert_eq!(rows.rows.tasks.len(), 2);
        assert_eq!(rows.rows.kinds.len(), with.scripted.kinds.len());
        for (a, b) in rows.rows.kinds.iter().zip(&with.scripted.kinds) {
            assert_eq!(
                (&a.task, a.kind, a.outcome.episodes),
                (&b.task, b.kind, b.outcome.episodes)
            );
        }
        let v = serde_json::to_value(&with).unwrap();
        assert!(
            v["sac"]["kinds"].as_array().is_some_and(|k| k.len() == 4),
            "{v}"
        );
        // no policy files: a note per task and the scripted rows only
        let empty = std::env::temp_dir().join(format!("no-policies-{}", std::process::id()));
        let none = SacPolicies::load(&empty).unwrap();
        assert_eq!(none.missing.len(), 2);
        assert!(none.missing[0].contains("door_policy.safetensors does not exist"));
        let r = run_check(&s, Some(&none), &|| {}).unwrap();
        assert_eq!(json(&r), json(&alone));
        assert!(r.sac.as_ref().is_some_and(|x| x.rows.kinds.is_empty()));
    }
}
