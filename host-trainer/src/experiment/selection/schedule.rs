//! The selection's schedule: one work list of every task's candidates (a signed OC-SVM
//! candidate and the |f| one on the same SVM as one unit, AVRIL candidates that differ in
//! their reading only as one), run on the worker pool, gathered back into each task's records.
//! With a [`Checkpoint`] each unit is written as it finishes and, resuming, read back.

use sim_host::Task;

use super::checkpoint::{Checkpoint, UnitResults};
use super::criterion::{
    assess_avril_readings, assess_candidate, assess_readings, best, CandidateResult, Holdout,
};
use super::grid::{candidates, Choice};
use super::SelectionRecord;
use crate::experiment::config::PipelineConfig;
use crate::experiment::error::ExperimentError;
use crate::experiment::evaluate::Method;
use crate::method::NormalEpisodes;

/// One task's selection inputs: its normal training episodes (the last `holdout_episodes`
/// held out) and its validation episodes.
pub struct TaskEpisodes<'a> {
    /// The task.
    pub task: Task,
    /// Normal training episodes.
    pub train: &'a NormalEpisodes,
    /// Normal validation episodes (early stopping).
    pub val: &'a NormalEpisodes,
}

/// One unit of the selection's work list (indices into the task's candidate list): a
/// candidate, or candidates that read one fit differently (a signed OC-SVM candidate with the
/// |f| one on the same SVM, or AVRIL candidates that differ in their reading only), the first
/// of them leading.
enum Unit {
    One(usize),
    SharedFit(Vec<usize>),
}

impl Unit {
    /// The candidates it serves, the leading one first.
    fn indices(&self) -> Vec<usize> {
        match self {
            Unit::One(i) => vec![*i],
            Unit::SharedFit(g) => g.clone(),
        }
    }
}

/// One task made ready: the episodes candidates are fitted on, the held-out ones with their
/// edits, and every (method, candidate) of the task in grid order.
type Prepared = (NormalEpisodes, Holdout, Vec<(Method, Choice)>);

/// The AVRIL candidates of `jobs` grouped by everything but their reading, each group in grid
/// order (only groups of two or more).
fn avril_reading_groups(jobs: &[(Method, Choice)]) -> Vec<Vec<usize>> {
    let key = |i: usize| -> Option<(Method, Choice)> {
        let (m, c) = &jobs[i];
        matches!(m, Method::AvrilBeta | Method::AvrilNormal).then(|| {
            (
                *m,
                Choice {
                    reading: None,
                    ..c.clone()
                },
            )
        })
    };
    let mut groups: Vec<((Method, Choice), Vec<usize>)> = Vec::new();
    for i in 0..jobs.len() {
        if let Some(k) = key(i) {
            match groups.iter_mut().find(|(gk, _)| *gk == k) {
                Some((_, g)) => g.push(i),
                None => groups.push((k, vec![i])),
            }
        }
    }
    groups
        .into_iter()
        .map(|(_, g)| g)
        .filter(|g| g.len() > 1)
        .collect()
}

/// Selects every method of `methods` on one task from its normal episodes: fitted on `train`
/// minus its last `holdout_episodes`, early-stopped on `val`, judged on those held out.
pub fn select_task(
    cfg: &PipelineConfig,
    task: Task,
    methods: &[Method],
    train: &NormalEpisodes,
    val: &NormalEpisodes,
) -> Result<Vec<SelectionRecord>, ExperimentError> {
    let mut out = select_tasks(
        cfg,
        methods,
        &[TaskEpisodes { task, train, val }],
        None,
        false,
    )?;
    Ok(out.pop().map(|(r, _)| r).unwrap_or_default())
}

/// [`select_task`] for several tasks at once, with each task's records (in `tasks`' order)
/// and the worker seconds its candidates took. One work list over all tasks keeps both
/// workers busy to the end (no idle tail between tasks); the results do not depend on the
/// order (every candidate is seeded alone). With `checkpoint`, every finished unit is written
/// (and units an interrupted run finished are reloaded); `progress` draws a bar over the units.
pub fn select_tasks(
    cfg: &PipelineConfig,
    methods: &[Method],
    tasks: &[TaskEpisodes],
    checkpoint: Option<&Checkpoint>,
    progress: bool,
) -> Result<Vec<(Vec<SelectionRecord>, f64)>, ExperimentError> {
    let h = cfg.selection.holdout_episodes;
    let mut prepared: Vec<Prepared> = Vec::new();
    for t in tasks {
        if t.train.len() < h + 2 {
            return Err(ExperimentError::SelectionTooFew {
                holdout: h,
                train: t.train.len(),
            });
        }
        let (fit, hold) = t.train.split_at(t.train.len() - h);
        let fit = NormalEpisodes::new(fit.to_vec())?;
        let hold = Holdout::new(cfg, NormalEpisodes::new(hold.to_vec())?, t.val);
        let jobs: Vec<(Method, Choice)> = methods
            .iter()
            .flat_map(|&m| candidates(cfg, t.task, m).into_iter().map(move |c| (m, c)))
            .collect();
        prepared.push((fit, hold, jobs));
    }
    // The work list: tasks in order, each task's candidates in grid order, an |f| candidate
    // folded into the signed one with the same SVM section, AVRIL readings into the first.
    let mut units: Vec<(usize, Unit)> = Vec::new();
    for (ti, (_, _, jobs)) in prepared.iter().enumerate() {
        let task = tasks[ti].task;
        let shared = |i: usize| -> Option<usize> {
            let (m, c) = &jobs[i];
            (*m == Method::OcSvm).then_some(())?;
            jobs.iter().position(|(jm, jc)| {
                *jm == Method::OcSvmAbs
                    && jc == c
                    && jc.apply(cfg, task, Method::OcSvmAbs).ocsvm
                        == c.apply(cfg, task, Method::OcSvm).ocsvm
            })
        };
        let mut groups: Vec<Vec<usize>> = (0..jobs.len())
            .filter_map(|i| shared(i).map(|j| vec![i, j]))
            .collect();
        groups.extend(avril_reading_groups(jobs));
        for i in 0..jobs.len() {
            if let Some(g) = groups.iter().find(|g| g[0] == i) {
                units.push((ti, Unit::SharedFit(g.clone())));
            } else if !groups.iter().any(|g| g.contains(&i)) {
                units.push((ti, Unit::One(i)));
            }
        }
    }
    let bar = progress::bar(units.len() as u64, "select", "fits", progress);
    let done: Vec<Result<UnitResults, ExperimentError>> =
        crate::collect::map_in_order(cfg.protocol.threads, &units, |(ti, unit)| {
            let (fit, hold, jobs) = &prepared[*ti];
            let (task, val) = (tasks[*ti].task, tasks[*ti].val);
            checkpointed(checkpoint, task, &unit.indices(), &bar, || match unit {
                Unit::One(i) => {
                    let (m, c) = &jobs[*i];
                    vec![(*i, assess_candidate(cfg, task, *m, c, fit, val, hold))]
                }
                Unit::SharedFit(group) => {
                    let (method, lead) = &jobs[group[0]];
                    let rs = if *method == Method::OcSvm {
                        assess_readings(cfg, task, lead, fit, hold).to_vec()
                    } else {
                        let choices: Vec<&Choice> = group.iter().map(|&i| &jobs[i].1).collect();
                        assess_avril_readings(cfg, task, *method, &choices, fit, val, hold)
                    };
                    group.iter().copied().zip(rs).collect()
                }
            })
        })?;
    let done: Vec<UnitResults> = done.into_iter().collect::<Result<_, _>>()?;
    let mut out = Vec::new();
    for (ti, (_, _, jobs)) in prepared.iter().enumerate() {
        let mut results: Vec<Option<CandidateResult>> = vec![None; jobs.len()];
        let mut seconds = 0.0;
        for ((uti, _), (rs, s)) in units.iter().zip(&done) {
            if *uti == ti {
                seconds += s;
                for (i, r) in rs {
                    results[*i] = Some(r.clone());
                }
            }
        }
        let mut records = Vec::new();
        for &m in methods {
            let candidates: Vec<CandidateResult> = jobs
                .iter()
                .zip(&results)
                .filter(|((jm, _), _)| *jm == m)
                .map(|(_, r)| r.clone().ok_or(ExperimentError::NotAssessed))
                .collect::<Result<_, _>>()?;
            records.push(SelectionRecord {
                task: tasks[ti].task.name().into(),
                method: m,
                chosen: best(&candidates),
                candidates,
            });
        }
        out.push((records, seconds));
    }
    let step = Step {
        cfg,
        tasks,
        prepared: &prepared,
        checkpoint,
        bar: &bar,
    };
    second_step(&step, &mut out)?;
    bar.finish_and_clear();
    Ok(out)
}

/// One unit of work, the candidates `indices` of `task`: reloaded from `checkpoint` when an
/// earlier run finished it, else computed, timed and written there; the bar counts it either
/// way. Named by task and leading candidate, so a resumed run with fewer tasks or another
/// thread count finds the same files.
fn checkpointed(
    checkpoint: Option<&Checkpoint>,
    task: Task,
    indices: &[usize],
    bar: &progress::ProgressBar,
    compute: impl FnOnce() -> Vec<(usize, CandidateResult)>,
) -> Result<UnitResults, ExperimentError> {
    let name = format!("{}-{}", task.name(), indices[0]);
    let earlier = checkpoint.map(|c| c.load(&name, indices)).transpose()?;
    if let Some(earlier) = earlier.flatten() {
        bar.inc(1);
        return Ok(earlier);
    }
    let t0 = std::time::Instant::now();
    let results = compute();
    let seconds = t0.elapsed().as_secs_f64();
    if let Some(c) = checkpoint {
        c.save(&name, &results, seconds)?;
    }
    bar.inc(1);
    Ok((results, seconds))
}

/// What the second step's fits read: the configuration, each task's episodes and prepared
/// candidates, the checkpoint and the progress bar.
#[derive(Clone, Copy)]
struct Step<'a> {
    cfg: &'a PipelineConfig,
    tasks: &'a [TaskEpisodes<'a>],
    prepared: &'a [Prepared],
    checkpoint: Option<&'a Checkpoint>,
    bar: &'a progress::ProgressBar,
}

/// One fit of the second step: a candidate of `record` (an index into its task's records)
/// numbered `number` in its task's list, and the candidate it refits at another seed (`base`).
struct Extra {
    task: usize,
    record: usize,
    number: usize,
    choice: Choice,
    base: Option<usize>,
}

/// The second step, after the grid, for AVRIL Beta and AVRIL N(0, 1). First each method's
/// chosen candidate again with one setting changed: at every other hidden width of
/// `selection.avril_hidden` (the width step), at every other contrast share of
/// `selection.avril_contrast_dim_share`, at every other smallest contrast scale of
/// `selection.avril_contrast_noise_min_refine`, at every other weight-average decay of
/// `selection.avril_weight_average`, at every other locally scaled contrast k of
/// `selection.avril_contrast_local_k`; each judged by the same criterion and
/// appended to the record, which chooses again (a tie keeps the grid's choice). One fit per
/// value, not one per grid point. Then the seed-averaged choice: the grid's
/// `avril_seed_refit_top` best candidates, and each second-step candidate that ranks among that
/// many best of all ([`refit_bases`]), are each fitted at `avril_seed_refits` more seeds,
/// and the record chooses the one whose fits score best on average (a tie keeps the better
/// single fit): an AVRIL fit's criterion moves with its seed by more than candidates differ.
/// Checkpoint names continue each task's candidate numbering.
fn second_step(
    step: &Step,
    out: &mut [(Vec<SelectionRecord>, f64)],
) -> Result<(), ExperimentError> {
    let (cfg, prepared) = (step.cfg, step.prepared);
    let avril = |r: &SelectionRecord| matches!(r.method, Method::AvrilBeta | Method::AvrilNormal);
    let mut next: Vec<usize> = prepared.iter().map(|p| p.2.len()).collect();
    // Each record's grid size: candidates past it are the second step's.
    let grid_len: Vec<Vec<usize>> = (out.iter())
        .map(|(records, _)| records.iter().map(|r| r.candidates.len()).collect())
        .collect();
    let mut units = Vec::new();
    for (ti, (records, _)) in out.iter().enumerate() {
        for (ri, r) in records.iter().enumerate() {
            let Some(lead) = r.candidates.get(r.chosen).filter(|c| c.criterion.is_some()) else {
                continue;
            };
            if !avril(r) {
                continue;
            }
            let widths = (cfg.selection.avril_hidden.iter())
                .filter(|h| **h != cfg.avril.train.hidden)
                .map(|h| Choice {
                    avril_hidden: Some(h.clone()),
                    ..lead.choice.clone()
                });
            let shares = (cfg.selection.avril_contrast_dim_share.iter())
                .filter(|f| **f != cfg.avril.train.contrast_dim_share)
                .map(|&f| Choice {
                    contrast_dim_share: Some(f),
                    ..lead.choice.clone()
                });
            let floor =
                (lead.choice.contrast_noise_min).unwrap_or(cfg.avril.train.contrast_noise_min);
            let floors = (cfg.selection.avril_contrast_noise_min_refine.iter())
                .filter(|&&m| floor != Some(m))
                .map(|&m| Choice {
                    contrast_noise_min: Some(Some(m)),
                    ..lead.choice.clone()
                });
            let averages = (cfg.selection.avril_weight_average.iter())
                .filter(|&&d| d != cfg.avril.train.weight_average)
                .map(|&d| Choice {
                    weight_average: Some(d),
                    ..lead.choice.clone()
                });
            let locals = (cfg.selection.avril_contrast_local_k.iter())
                .filter(|&&k| k != cfg.avril.train.contrast_local_k)
                .map(|&k| Choice {
                    contrast_local_k: Some(k),
                    ..lead.choice.clone()
                });
            for choice in (widths.chain(shares).chain(floors))
                .chain(averages)
                .chain(locals)
            {
                units.push(Extra {
                    task: ti,
                    record: ri,
                    number: next[ti],
                    choice,
                    base: None,
                });
                next[ti] += 1;
            }
        }
    }
    run_extra(step, out, &units)?;
    let mut touched: Vec<(usize, usize)> = units.iter().map(|e| (e.task, e.record)).collect();
    touched.dedup();
    for (ti, ri) in touched {
        let record = &mut out[ti].0[ri];
        record.chosen = best(&record.candidates);
    }

    let (top, seeds) = (
        cfg.selection.avril_seed_refit_top,
        cfg.selection.avril_seed_refits as u32,
    );
    let mut units = Vec::new();
    for (ti, (records, _)) in out.iter().enumerate() {
        for (ri, r) in records.iter().enumerate().filter(|(_, r)| avril(r)) {
            for base in refit_bases(&r.candidates, grid_len[ti][ri], top) {
                for s in 1..=seeds {
                    units.push(Extra {
                        task: ti,
                        record: ri,
                        number: next[ti],
                        choice: Choice {
                            seed_refit: Some(s),
                            ..r.candidates[base].choice.clone()
                        },
                        base: Some(base),
                    });
                    next[ti] += 1;
                }
            }
        }
    }
    let refits = run_extra(step, out, &units)?;
    // Per record, each refitted candidate with where its refits landed, in rank order.
    let mut groups: Vec<((usize, usize, usize), Vec<usize>)> = Vec::new();
    for (e, &at) in units.iter().zip(&refits) {
        let Some(base) = e.base else { continue };
        let key = (e.task, e.record, base);
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, ats)) => ats.push(at),
            None => groups.push((key, vec![at])),
        }
    }
    // The seed ensembles (a measurement only): appended after the choice below, never chosen.
    let mut ensembles = Vec::new();
    for &((ti, ri, base), _) in groups.iter().filter(|_| cfg.selection.avril_seed_ensemble) {
        ensembles.push(Extra {
            task: ti,
            record: ri,
            number: next[ti],
            choice: Choice {
                seed_ensemble: Some(seeds + 1),
                ..out[ti].0[ri].candidates[base].choice.clone()
            },
            base: Some(base),
        });
        next[ti] += 1;
    }
    let mut chosen: Vec<((usize, usize), usize, f64)> = Vec::new();
    for ((ti, ri, base), ats) in groups {
        let record = &mut out[ti].0[ri];
        let fits: Option<Vec<f64>> = std::iter::once(base)
            .chain(ats)
            .map(|i| record.candidates[i].criterion)
            .collect();
        let Some(fits) = fits else { continue };
        let mean = crate::stats::mean(&fits);
        record.candidates[base].seed_mean = Some(mean);
        match chosen.iter_mut().find(|(k, _, _)| *k == (ti, ri)) {
            Some(c) if mean > c.2 => *c = ((ti, ri), base, mean),
            Some(_) => {}
            None => chosen.push(((ti, ri), base, mean)),
        }
    }
    for ((ti, ri), base, _) in chosen {
        out[ti].0[ri].chosen = base;
    }
    run_extra(step, out, &ensembles)?;
    Ok(())
}

/// The candidates the seed-averaged choice refits, in rank order: the `top` best of the grid
/// (the first `grid_len` candidates), and each second-step candidate that ranks among the `top`
/// best of all. An extra thus competes for a refit without pushing a grid candidate out of
/// them; with no extras these are the `top` best.
fn refit_bases(candidates: &[CandidateResult], grid_len: usize, top: usize) -> Vec<usize> {
    let all = ranked(candidates);
    let grid_top: Vec<usize> = (all.iter().copied())
        .filter(|&i| i < grid_len)
        .take(top)
        .collect();
    (all.iter().enumerate())
        .filter(|&(rank, &i)| grid_top.contains(&i) || (i >= grid_len && rank < top))
        .map(|(_, &i)| i)
        .collect()
}

/// The candidates with a criterion that are not seed refits, best first (on ties the earlier).
fn ranked(candidates: &[CandidateResult]) -> Vec<usize> {
    let mut order: Vec<usize> = (0..candidates.len())
        .filter(|&i| {
            let c = &candidates[i];
            c.criterion.is_some()
                && c.choice.seed_refit.is_none()
                && c.choice.seed_ensemble.is_none()
        })
        .collect();
    order.sort_by(|&a, &b| {
        let (x, y) = (candidates[a].criterion, candidates[b].criterion);
        y.partial_cmp(&x).unwrap_or(std::cmp::Ordering::Equal)
    });
    order
}

/// Fits `units` (checkpointed, on the worker pool), appends each result to its record and
/// returns where each landed in its record's candidates.
fn run_extra(
    step: &Step,
    out: &mut [(Vec<SelectionRecord>, f64)],
    units: &[Extra],
) -> Result<Vec<usize>, ExperimentError> {
    let Step {
        cfg,
        tasks,
        prepared,
        checkpoint,
        bar,
    } = *step;
    bar.inc_length(units.len() as u64);
    let records: &[(Vec<SelectionRecord>, f64)] = out;
    let done = crate::collect::map_in_order(cfg.protocol.threads, units, |e| {
        let (fit, hold, _) = &prepared[e.task];
        let (task, val) = (tasks[e.task].task, tasks[e.task].val);
        let method = records[e.task].0[e.record].method;
        checkpointed(checkpoint, task, &[e.number], bar, || {
            let r = assess_candidate(cfg, task, method, &e.choice, fit, val, hold);
            vec![(e.number, r)]
        })
    })?;
    let mut at = Vec::with_capacity(units.len());
    for (e, unit) in units.iter().zip(done) {
        let (results, seconds) = unit?;
        let (records, task_seconds) = &mut out[e.task];
        *task_seconds += seconds;
        let record = &mut records[e.record];
        at.push(record.candidates.len());
        record
            .candidates
            .extend(results.into_iter().map(|(_, r)| r));
    }
    Ok(at)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::selection::{selection_csv, Edit};
    use crate::method::StateKind;

    /// The quick profile with a small AVRIL Beta grid (the observation state, one prior, these
    /// contrast weights, one scale), 4 held-out episodes, 2-epoch trainings and no seed refits.
    fn small_avril_grid(contrast_weights: &[f64]) -> PipelineConfig {
        let mut cfg = PipelineConfig::quick();
        cfg.selection.holdout_episodes = 4;
        cfg.selection.states = vec![StateKind::Observation];
        cfg.selection.avril_beta_priors = vec![(5.0, 1.5)];
        cfg.selection.avril_contrast_weights = contrast_weights.to_vec();
        cfg.selection.avril_contrast_noise_min = Vec::new();
        cfg.selection.avril_seed_refits = 0;
        cfg.avril.train.max_epochs = 2;
        cfg.avril.train.contrast_weight = 1.0;
        cfg
    }

    /// `got`, an AVRIL Beta candidate on Door, has the criterion its choice gets assessed alone
    /// on (fit, validation, held-out), bit for bit.
    fn assert_as_alone(
        cfg: &PipelineConfig,
        got: &CandidateResult,
        (fit, val, hold): (&NormalEpisodes, &NormalEpisodes, &Holdout),
    ) {
        let alone = assess_candidate(
            cfg,
            Task::Door,
            Method::AvrilBeta,
            &got.choice,
            fit,
            val,
            hold,
        );
        assert_eq!(
            got.criterion.map(f64::to_bits),
            alone.criterion.map(f64::to_bits),
            "{}",
            got.label
        );
    }

    /// Synthetic normal training (10) and validation (3) episodes.
    fn synthetic_sets() -> (NormalEpisodes, NormalEpisodes) {
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(10, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(3, 50)).unwrap();
        (train, val)
    }

    /// `train` split as the selection splits it: the episodes fitted on and the held-out ones.
    fn fit_and_holdout(cfg: &PipelineConfig, train: &NormalEpisodes) -> (NormalEpisodes, Holdout) {
        let (fit, hold) = train.split_at(train.len() - cfg.selection.holdout_episodes);
        let fit = NormalEpisodes::new(fit.to_vec()).unwrap();
        (
            fit,
            Holdout::new(
                cfg,
                NormalEpisodes::new(hold.to_vec()).unwrap(),
                &NormalEpisodes::default(),
            ),
        )
    }

    #[test]
    fn selection_on_synthetic_normal_episodes_records_every_candidate() {
        let mut cfg = PipelineConfig::quick();
        cfg.selection.holdout_episodes = 4;
        cfg.protocol.threads = 1;
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(12, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(3, 50)).unwrap();
        let rec = select_task(
            &cfg,
            Task::Door,
            &[Method::Knn, Method::Mahalanobis],
            &train,
            &val,
        )
        .unwrap();
        assert_eq!(rec.len(), 2);
        for r in &rec {
            assert_eq!(
                r.candidates.len(),
                candidates(&cfg, Task::Door, r.method).len()
            );
            assert!(r.candidates.iter().all(|c| c.criterion.is_some()), "{r:?}");
            let v = r.candidates[r.chosen].criterion.unwrap();
            assert!(r.candidates.iter().all(|c| c.criterion.unwrap() <= v));
        }
        let csv = selection_csv(&rec, &cfg.selection.edits);
        assert_eq!(csv.lines().count(), 1 + 9 + 3);
        assert_eq!(csv.matches(",true,").count(), 2);
    }

    #[test]
    fn an_interrupted_selection_resumes_from_its_finished_units() {
        let mut cfg = PipelineConfig::quick();
        cfg.selection.holdout_episodes = 4;
        cfg.protocol.threads = 2;
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(12, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(3, 50)).unwrap();
        let tasks = [TaskEpisodes {
            task: Task::Door,
            train: &train,
            val: &val,
        }];
        let methods = [Method::Knn, Method::Mahalanobis];
        let dir = std::env::temp_dir().join(format!("sel-resume-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let first = Checkpoint::new(&dir, "key".into(), false);
        let full = select_tasks(&cfg, &methods, &tasks, Some(&first), false).unwrap();
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        let n_candidates: usize = full[0].0.iter().map(|r| r.candidates.len()).sum();
        assert_eq!(
            files.len(),
            n_candidates,
            "one unit per k-NN / Mahalanobis candidate"
        );
        // The interruption: one unit never finished, and one finished unit's value is marked
        // so that its reload (rather than a recomputation) shows.
        std::fs::remove_file(&files[1]).unwrap();
        let text = std::fs::read_to_string(&files[0]).unwrap();
        let v = full[0].0[0].candidates[0].criterion.unwrap();
        let marked = text.replace(&format!("\"criterion\":{v}"), "\"criterion\":0.125");
        assert_ne!(marked, text);
        std::fs::write(&files[0], marked).unwrap();
        let resumed = Checkpoint::new(&dir, "key".into(), true);
        let again = select_tasks(&cfg, &methods, &tasks, Some(&resumed), false).unwrap();
        assert!(
            files[1].exists(),
            "the missing unit is computed and written"
        );
        let (a, b) = (&full[0].0, &again[0].0);
        assert_eq!(b[0].candidates[0].criterion, Some(0.125));
        for (ra, rb) in a.iter().zip(b) {
            for (i, (ca, cb)) in ra.candidates.iter().zip(&rb.candidates).enumerate() {
                assert_eq!(ca.label, cb.label);
                if !(ra.method == Method::Knn && i == 0) {
                    assert_eq!(
                        ca.criterion.map(f64::to_bits),
                        cb.criterion.map(f64::to_bits)
                    );
                }
            }
        }
        // Units of another configuration are refused, not mixed in.
        let other = Checkpoint::new(&dir, "another key".into(), true);
        assert!(select_tasks(&cfg, &methods, &tasks, Some(&other), false).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_second_step_candidate_in_the_top_adds_a_refit_and_displaces_no_grid_candidate() {
        let with = |criterion: Option<f64>| CandidateResult {
            choice: Choice::default(),
            label: String::new(),
            criterion,
            per_edit: Vec::new(),
            per_edit_detection: Vec::new(),
            error: None,
            seed_mean: None,
        };
        // Four grid candidates, then two extras: 0.97 ranks second of all, 0.90 last.
        let c: Vec<CandidateResult> = [0.98, 0.95, 0.96, f64::NAN, 0.97, 0.90]
            .iter()
            .map(|&v| with((!v.is_nan()).then_some(v)))
            .collect();
        // The grid's best two (0 and 2) keep their refits, the extra 4 gets its own.
        assert_eq!(refit_bases(&c, 4, 2), vec![0, 4, 2]);
        // Without extras the bases are the best `top`, as `ranked` gives them.
        assert_eq!(refit_bases(&c[..4], 4, 2), ranked(&c[..4])[..2].to_vec());
        assert_eq!(refit_bases(&c, 4, 0), Vec::<usize>::new());
        // An extra below the top gets none.
        assert_eq!(refit_bases(&c, 5, 2), vec![0, 4]);
    }

    #[test]
    fn a_seed_ensemble_is_measured_per_refitted_candidate_and_never_chosen() {
        let mut cfg = small_avril_grid(&[1.0, 10.0, 30.0]);
        cfg.selection.avril_seed_refit_top = 2;
        cfg.selection.avril_seed_refits = 2;
        cfg.selection.avril_seed_ensemble = true;
        cfg.protocol.threads = 2;
        let (train, val) = synthetic_sets();
        let rec = select_task(&cfg, Task::Door, &[Method::AvrilBeta], &train, &val).unwrap();
        let c = &rec[0].candidates;
        assert_eq!(
            c.len(),
            3 + 2 * 2 + 2,
            "the grid, the refits, two ensembles"
        );
        let top = ranked(&c[..3]);
        let (fit, hold) = fit_and_holdout(&cfg, &train);
        for (k, e) in c[7..].iter().enumerate() {
            let base = &c[top[k]];
            assert_eq!(
                e.choice,
                Choice {
                    seed_ensemble: Some(3),
                    ..base.choice.clone()
                }
            );
            assert!(e.label.ends_with("seed-ensemble=3"), "{}", e.label);
            assert_as_alone(&cfg, e, (&fit, &val, &hold));
        }
        // The choice is the seed-averaged one, as without the ensembles.
        assert!(rec[0].chosen < 3);
        assert_eq!(c[rec[0].chosen].choice.seed_ensemble, None);
        // An ensemble of one is its candidate's own fit.
        let one = Choice {
            seed_ensemble: Some(1),
            ..c[top[0]].choice.clone()
        };
        let alone = assess_candidate(&cfg, Task::Door, Method::AvrilBeta, &one, &fit, &val, &hold);
        assert_eq!(alone.per_edit, c[top[0]].per_edit);
    }

    #[test]
    fn the_seed_averaged_choice_refits_the_best_candidates_and_takes_the_best_mean() {
        let mut cfg = small_avril_grid(&[1.0, 10.0, 30.0]);
        cfg.selection.avril_seed_refit_top = 2;
        cfg.selection.avril_seed_refits = 2;
        cfg.protocol.threads = 2;
        let (train, val) = synthetic_sets();
        let rec = select_task(&cfg, Task::Door, &[Method::AvrilBeta], &train, &val).unwrap();
        let grid = candidates(&cfg, Task::Door, Method::AvrilBeta);
        assert_eq!(grid.len(), 3);
        let c = &rec[0].candidates;
        assert_eq!(
            c.len(),
            3 + 2 * 2,
            "the grid, then two refits of the best two"
        );
        let top = ranked(&c[..3]);
        let (fit, hold) = fit_and_holdout(&cfg, &train);
        for (k, &base) in top[..2].iter().enumerate() {
            let mut fits = vec![c[base].criterion.unwrap()];
            for s in 1..=2u32 {
                let refit = &c[3 + 2 * k + (s as usize - 1)];
                let choice = Choice {
                    seed_refit: Some(s),
                    ..grid[base].clone()
                };
                assert_eq!(refit.choice, choice);
                assert!(refit.label.ends_with(&format!("seed-refit={s}")));
                assert_as_alone(&cfg, refit, (&fit, &val, &hold));
                fits.push(refit.criterion.unwrap());
            }
            assert_eq!(c[base].seed_mean, Some(crate::stats::mean(&fits)));
        }
        assert_eq!(c[top[2]].seed_mean, None, "the third is not refitted");
        let means: Vec<f64> = top[..2].iter().map(|&b| c[b].seed_mean.unwrap()).collect();
        let expect = if means[1] > means[0] { top[1] } else { top[0] };
        assert_eq!(rec[0].chosen, expect);
        // A refit changes the fit's seed only: the rounds run the base candidate's settings.
        let applied = c[3].choice.apply(&cfg, Task::Door, Method::AvrilBeta);
        assert_eq!(
            applied,
            grid[top[0]].apply(&cfg, Task::Door, Method::AvrilBeta)
        );
        let csv = selection_csv(&rec, &cfg.selection.edits);
        assert!(csv.lines().next().unwrap().contains(",seed_mean,"));
    }

    #[test]
    fn the_second_step_tries_the_chosen_candidate_at_each_other_width_share_floor_average_and_k() {
        let mut cfg = small_avril_grid(&[1.0, 10.0]);
        // The configured width is skipped; the other one is tried once.
        cfg.selection.avril_hidden = vec![cfg.avril.train.hidden.clone(), vec![16, 16]];
        // Likewise the configured contrast share (all components).
        cfg.selection.avril_contrast_dim_share = vec![1.0, 0.5];
        // And a contrast floor the candidate already has.
        cfg.selection.avril_contrast_noise_min_refine = vec![0.05, 0.01];
        cfg.avril.train.contrast_noise_min = Some(0.05);
        // And a weight average beside the configured raw weights.
        cfg.selection.avril_weight_average = vec![0.9];
        // And a locally scaled contrast.
        cfg.selection.avril_contrast_local_k = vec![3];
        cfg.protocol.threads = 2;
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(10, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(3, 50)).unwrap();
        let methods = [Method::AvrilBeta, Method::Knn];
        let rec = select_task(&cfg, Task::Door, &methods, &train, &val).unwrap();
        let grid = candidates(&cfg, Task::Door, Method::AvrilBeta);
        assert_eq!(grid.len(), 2);
        let avril = &rec[0];
        assert_eq!(
            avril.candidates.len(),
            7,
            "the grid, one width, one share, one floor, one average, one k"
        );
        let (fit, hold) = fit_and_holdout(&cfg, &train);
        let first: Vec<f64> = avril.candidates[..2]
            .iter()
            .map(|c| c.criterion.unwrap())
            .collect();
        let lead = if first[1] > first[0] { 1 } else { 0 };
        // Each extra is the lead grid candidate with one setting changed, and says so.
        let extra = |i: usize, choice: Choice, label: Option<&str>| {
            let c = &avril.candidates[i];
            assert_eq!(c.choice, choice);
            if let Some(l) = label {
                assert!(c.label.ends_with(l), "{}", c.label);
            }
            (c, c.choice.apply(&cfg, Task::Door, Method::AvrilBeta))
        };
        let from_lead = || grid[lead].clone();
        let (wide, applied) = extra(
            2,
            Choice {
                avril_hidden: Some(vec![16, 16]),
                ..from_lead()
            },
            Some("width=16×16"),
        );
        assert_as_alone(&cfg, wide, (&fit, &val, &hold));
        assert_eq!(avril.chosen, best(&avril.candidates));
        assert_eq!(applied.avril.train.hidden, vec![16, 16]);
        let (_, applied) = extra(
            3,
            Choice {
                contrast_dim_share: Some(0.5),
                ..from_lead()
            },
            Some("dim-share=0.5"),
        );
        assert_eq!(applied.avril.train.contrast_dim_share, 0.5);
        assert_eq!(applied.avril.train.hidden, cfg.avril.train.hidden);
        let (_, applied) = extra(
            4,
            Choice {
                contrast_noise_min: Some(Some(0.01)),
                ..from_lead()
            },
            None,
        );
        assert_eq!(applied.avril.train.contrast_noise_min, Some(0.01));
        let (averaged, applied) = extra(
            5,
            Choice {
                weight_average: Some(0.9),
                ..from_lead()
            },
            Some("weight-average=0.9"),
        );
        assert_as_alone(&cfg, averaged, (&fit, &val, &hold));
        assert_eq!(applied.avril.train.weight_average, 0.9);
        let (local, applied) = extra(
            6,
            Choice {
                contrast_local_k: Some(3),
                ..from_lead()
            },
            Some("local-k=3"),
        );
        assert_as_alone(&cfg, local, (&fit, &val, &hold));
        assert_eq!(applied.avril.train.contrast_local_k, 3);
        // Only AVRIL has a second step.
        assert_eq!(
            rec[1].candidates.len(),
            candidates(&cfg, Task::Door, Method::Knn).len()
        );
    }

    #[test]
    fn avril_readings_share_one_training_and_give_each_candidates_own_result() {
        use crate::avril::RewardReading;
        let mut cfg = small_avril_grid(&[1.0]);
        cfg.selection.avril_readings = vec![RewardReading::Mean, RewardReading::MeanMinusSd];
        cfg.protocol.threads = 1;
        let (train, val) = synthetic_sets();
        let rec = select_task(&cfg, Task::Door, &[Method::AvrilBeta], &train, &val).unwrap();
        let grid = candidates(&cfg, Task::Door, Method::AvrilBeta);
        assert_eq!(grid.len(), 2);
        assert_eq!(grid[1].reading, Some(RewardReading::MeanMinusSd));
        let (fit, hold) = fit_and_holdout(&cfg, &train);
        let mut values = Vec::new();
        for (got, choice) in rec[0].candidates.iter().zip(&grid) {
            let alone = assess_candidate(
                &cfg,
                Task::Door,
                Method::AvrilBeta,
                choice,
                &fit,
                &val,
                &hold,
            );
            assert_eq!(got.label, alone.label);
            assert_eq!(got.per_edit, alone.per_edit);
            values.push(got.criterion.expect("assessed"));
        }
        // Two readings, two criteria: the lower bound is not the mean under another name.
        assert_ne!(values[0].to_bits(), values[1].to_bits());
    }

    #[test]
    fn shared_svm_fits_and_one_work_list_give_each_candidates_own_result() {
        let mut cfg = PipelineConfig::quick();
        cfg.selection.holdout_episodes = 4;
        cfg.selection.states = vec![StateKind::Observation, StateKind::ObservationDelta];
        cfg.selection.ocsvm_nu = vec![0.1, 0.5];
        cfg.ocsvm.max_points = 150;
        cfg.protocol.threads = 2;
        let task = crate::synthetic::SyntheticTask::default();
        let train = NormalEpisodes::new(task.normal(10, 0)).unwrap();
        let val = NormalEpisodes::new(task.normal(3, 50)).unwrap();
        let methods = [Method::OcSvm, Method::Mahalanobis, Method::OcSvmAbs];
        let tasks = [Task::Door, Task::Lift].map(|task| TaskEpisodes {
            task,
            train: &train,
            val: &val,
        });
        let both = select_tasks(&cfg, &methods, &tasks, None, false).unwrap();
        let (fit, hold) = fit_and_holdout(&cfg, &train);
        for ((records, _), t) in both.iter().zip(&tasks) {
            assert_eq!(records.len(), methods.len());
            for r in records {
                let grid = candidates(&cfg, t.task, r.method);
                assert_eq!(r.candidates.len(), grid.len());
                for (got, choice) in r.candidates.iter().zip(&grid) {
                    // Each candidate alone, fitted for itself.
                    let alone = assess_candidate(&cfg, t.task, r.method, choice, &fit, &val, &hold);
                    assert_eq!(got.label, alone.label);
                    assert_eq!(
                        got.criterion.map(f64::to_bits),
                        alone.criterion.map(f64::to_bits)
                    );
                    assert_eq!(got.per_edit, alone.per_edit);
                    assert!(got.criterion.is_some(), "{got:?}");
                }
            }
        }
    }

    #[test]
    fn the_operating_point_term_blends_detection_into_the_criterion_and_keeps_the_auc() {
        let mut cfg = PipelineConfig::quick();
        cfg.selection.holdout_episodes = 4;
        cfg.protocol.threads = 1;
        let (train, val) = synthetic_sets();
        let methods = [Method::Knn, Method::Mahalanobis];
        let off = select_task(&cfg, Task::Door, &methods, &train, &val).unwrap();
        cfg.selection.operating_point_weight = 0.5;
        let on = select_task(&cfg, Task::Door, &methods, &train, &val).unwrap();
        let mut detected = Vec::new();
        for (a, b) in off.iter().zip(&on) {
            for (x, y) in a.candidates.iter().zip(&b.candidates) {
                // The AUC part is untouched, bit for bit; the term is measured per edit.
                assert_eq!(x.per_edit, y.per_edit, "{}", x.label);
                assert!(x.per_edit_detection.is_empty());
                assert_eq!(y.per_edit_detection.len(), cfg.selection.edits.len());
                let mean = |v: &[(Edit, f64)]| v.iter().map(|p| p.1).sum::<f64>() / v.len() as f64;
                let d = mean(&y.per_edit_detection);
                assert!((0.0..=1.0).contains(&d), "{d}");
                let want = 0.5 * mean(&y.per_edit) + 0.5 * d;
                assert!((y.criterion.unwrap() - want).abs() < 1e-12, "{y:?}");
                detected.push(d);
            }
        }
        // The synthetic edits are not all missed at a 1 % threshold: the term says something.
        assert!(detected.iter().any(|&d| d > 0.0), "{detected:?}");
        // The CSV gains the term's columns only when it was measured.
        let edits = &cfg.selection.edits;
        let header =
            |r: &[SelectionRecord]| selection_csv(r, edits).lines().next().unwrap().to_string();
        assert!(!header(&off).contains("edit_detection"));
        let h = header(&on);
        assert!(
            h.contains("detection_mix_0.2") && h.ends_with("edit_auc,edit_detection,chosen,error"),
            "{h}"
        );
        // A written configuration at the defaults does not name the term (resume keys hold).
        let text = toml::to_string(&PipelineConfig::quick().selection).unwrap();
        assert!(!text.contains("operating_point"), "{text}");
    }
}
