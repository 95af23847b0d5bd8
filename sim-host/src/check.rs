//! Scripted-controller checks: success rate per task, and how each fault kind on each joint
//! changes it. Episodes run in parallel on std threads, one `Env` per thread and task.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::env::{Env, EnvConfig};
use crate::fault::{FaultKind, FaultSpec};
use crate::robot::N_JOINTS;
use crate::scene::Task;
use crate::scripted::run_episode;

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

/// Result of one scripted episode.
#[derive(Clone, Debug, Serialize)]
pub struct JobResult {
    /// Success at the final step.
    pub success: bool,
    /// Final progress (hinge angle, rad, or lift height, m).
    pub progress: f32,
    /// Return.
    pub ret: f32,
}

/// Maps `f` over `items` on `threads` worker threads. Each thread owns a state made by `init`
/// (e.g. its `Env`s). `tick` is called after each item. Results keep the input order.
pub fn par_map<T: Sync, R: Send, S>(
    items: &[T],
    threads: usize,
    init: &(dyn Fn() -> S + Sync),
    f: &(dyn Fn(&mut S, &T) -> Result<R, String> + Sync),
    tick: &(dyn Fn() + Sync),
) -> Result<Vec<R>, String> {
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<R>>> = Mutex::new((0..items.len()).map(|_| None).collect());
    let error: Mutex<Option<String>> = Mutex::new(None);
    std::thread::scope(|s| {
        for _ in 0..threads.max(1) {
            s.spawn(|| {
                let mut state = init();
                loop {
                    if error.lock().map(|e| e.is_some()).unwrap_or(true) {
                        break;
                    }
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(item) = items.get(i) else { break };
                    match f(&mut state, item) {
                        Ok(r) => {
                            if let Ok(mut v) = results.lock() {
                                v[i] = Some(r);
                            }
                            tick();
                        }
                        Err(e) => {
                            if let Ok(mut slot) = error.lock() {
                                *slot = Some(e);
                            }
                            break;
                        }
                    }
                }
            });
        }
    });
    if let Some(e) = error.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }
    results
        .into_inner()
        .unwrap_or_else(|p| p.into_inner())
        .into_iter()
        .map(|r| r.ok_or_else(|| "an item did not run".to_string()))
        .collect()
}

/// Per-thread cache of one `Env` per task.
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
    pub fn get(&mut self, task: Task) -> Result<&mut Env, String> {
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
) -> Result<Vec<JobResult>, String> {
    par_map(
        jobs,
        threads,
        &|| EnvCache::new(make_cfg),
        &|cache: &mut EnvCache<'_>, job: &Job| {
            let env = cache.get(job.task)?;
            let o = run_episode(env, job.seed, job.fault.clone(), |_, _| {})
                .map_err(|e| e.to_string())?;
            Ok(JobResult {
                success: o.success,
                progress: o.progress,
                ret: o.ret,
            })
        },
        tick,
    )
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
}

/// Success of the scripted controller on one task without faults.
#[derive(Clone, Debug, Serialize)]
pub struct TaskRow {
    /// Task name.
    pub task: String,
    /// Episodes run.
    pub episodes: usize,
    /// Successful episodes.
    pub successes: usize,
    /// successes / episodes.
    pub success_rate: f64,
    /// Mean final progress.
    pub mean_progress: f64,
}

/// Success with a single-joint fault.
#[derive(Clone, Debug, Serialize)]
pub struct FaultRow {
    /// Task name.
    pub task: String,
    /// Fault kind.
    pub kind: FaultKind,
    /// Faulty joint, 1-indexed Panda joint number.
    pub joint: usize,
    /// Episodes run.
    pub episodes: usize,
    /// Successful episodes.
    pub successes: usize,
    /// successes / episodes.
    pub success_rate: f64,
    /// Mean final progress.
    pub mean_progress: f64,
}

/// Full check report.
#[derive(Clone, Debug, Serialize)]
pub struct CheckReport {
    /// Settings used.
    pub settings: CheckSettings,
    /// Fault-free rows.
    pub tasks: Vec<TaskRow>,
    /// Fault rows (task × kind × joint).
    pub faults: Vec<FaultRow>,
    /// Wall time (s).
    pub elapsed_s: f64,
}

/// Builds the job list of a check: fault-free episodes, then every single-joint fault cell
/// (same seeds as the fault-free episodes, injection step drawn from a seeded RNG).
pub fn check_jobs(s: &CheckSettings) -> Vec<Job> {
    let mut jobs = Vec::new();
    for task in [Task::Door, Task::Lift] {
        for i in 0..s.episodes {
            jobs.push(Job {
                task,
                seed: s.seed0 + i as u64,
                fault: None,
            });
        }
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(s.seed0 ^ 0x5eed_fa17);
    for task in [Task::Door, Task::Lift] {
        for kind in [FaultKind::StuckAtZero, FaultKind::StuckAtConstant] {
            for j in 0..N_JOINTS {
                for i in 0..s.fault_episodes {
                    jobs.push(Job {
                        task,
                        seed: s.seed0 + i as u64,
                        fault: Some(FaultSpec {
                            kind,
                            joints: vec![j],
                            start_step: rng.random_range(s.fault_start.0..=s.fault_start.1),
                        }),
                    });
                }
            }
        }
    }
    jobs
}

/// Runs the check.
pub fn run_check(s: &CheckSettings, tick: &(dyn Fn() + Sync)) -> Result<CheckReport, String> {
    let t0 = std::time::Instant::now();
    let jobs = check_jobs(s);
    let horizon = s.horizon;
    let make = move |task: Task| {
        let mut c = EnvConfig::new(task);
        if let Some(h) = horizon {
            c.horizon = h;
        }
        c
    };
    let res = run_jobs(&jobs, s.threads, &make, tick)?;
    let mut tasks = Vec::new();
    let mut faults = Vec::new();
    let summarize = |sel: &dyn Fn(&Job) -> bool| {
        let (mut n, mut ok, mut prog) = (0usize, 0usize, 0.0f64);
        for (j, r) in jobs.iter().zip(&res) {
            if sel(j) {
                n += 1;
                ok += r.success as usize;
                prog += r.progress as f64;
            }
        }
        let d = n.max(1) as f64;
        (n, ok, ok as f64 / d, prog / d)
    };
    for task in [Task::Door, Task::Lift] {
        let (n, ok, rate, prog) = summarize(&|j: &Job| j.task == task && j.fault.is_none());
        tasks.push(TaskRow {
            task: task.name().into(),
            episodes: n,
            successes: ok,
            success_rate: rate,
            mean_progress: prog,
        });
        for kind in [FaultKind::StuckAtZero, FaultKind::StuckAtConstant] {
            for jn in 0..N_JOINTS {
                let (n, ok, rate, prog) = summarize(&|j: &Job| {
                    j.task == task
                        && j.fault
                            .as_ref()
                            .is_some_and(|f| f.kind == kind && f.joints == [jn])
                });
                if n > 0 {
                    faults.push(FaultRow {
                        task: task.name().into(),
                        kind,
                        joint: jn + 1,
                        episodes: n,
                        successes: ok,
                        success_rate: rate,
                        mean_progress: prog,
                    });
                }
            }
        }
    }
    Ok(CheckReport {
        settings: s.clone(),
        tasks,
        faults,
        elapsed_s: t0.elapsed().as_secs_f64(),
    })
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
                fault: (i == 2).then(|| FaultSpec {
                    kind: FaultKind::StuckAtConstant,
                    joints: vec![4],
                    start_step: 2,
                }),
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
    fn jobs_cover_every_cell() {
        let s = CheckSettings {
            episodes: 2,
            fault_episodes: 3,
            seed0: 0,
            fault_start: (1, 5),
            threads: 1,
            horizon: None,
        };
        let jobs = check_jobs(&s);
        assert_eq!(jobs.len(), 2 * 2 + 2 * 2 * 7 * 3);
        assert!(jobs
            .iter()
            .filter_map(|j| j.fault.as_ref())
            .all(|f| (1..=5).contains(&f.start_step) && f.validate().is_ok()));
    }
}
