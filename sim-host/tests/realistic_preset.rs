//! The `realistic` preset against the CAN contract and the protective stop's behaviour:
//!
//! * every exogenous value recorded in normal and faulty episodes (every kind of the fault
//!   library, scripted controller, both tasks) lies within the range `can/avril.dbc` gives its
//!   signal, read with the `can-dbc` parser (no range is written here);
//! * a violent fault (stuck-at-constant at the full torque limit) trips the protective stop,
//!   the applied torque is the brake's from then on, and the joints come to rest.

use can_dbc::{Dbc, NumericValue};
use rand::SeedableRng;
use rayon::prelude::*;
use sim_host::check::thread_pool;
use sim_host::dataset::{record_episode, EpisodeRecord};
use sim_host::reflex::{StopReason, VELOCITY_LIMITS};
use sim_host::scripted::Scripted;
use sim_host::{Env, EnvConfig, EnvPreset, FaultKind, FaultSpec, Task, EXO_DIM};

fn value(v: &NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => *u as f64,
        NumericValue::Int(i) => *i as f64,
        NumericValue::Double(d) => *d,
    }
}

/// (message, signal, min, max) of each of the 19 exogenous channels, from the DBC: the four
/// IMU frames (positions x, y, z of joints 4–7, then their rates) and the target tracker.
fn exo_ranges() -> Vec<(String, f64, f64)> {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../can/avril.dbc");
    let text = std::fs::read_to_string(path).expect("can/avril.dbc is readable");
    let dbc = Dbc::try_from(text.as_str()).expect("can/avril.dbc parses");
    let range = |msg: &str, sig: &str| {
        let m = dbc
            .messages
            .iter()
            .find(|m| m.name == msg)
            .unwrap_or_else(|| panic!("{msg} is not in the DBC"));
        let s = m
            .signals
            .iter()
            .find(|s| s.name == sig)
            .unwrap_or_else(|| panic!("{msg}.{sig} is not in the DBC"));
        (format!("{msg}.{sig}"), value(&s.min), value(&s.max))
    };
    let mut out = Vec::with_capacity(EXO_DIM);
    for node in 4..=7 {
        for axis in ["PositionX", "PositionY", "PositionZ"] {
            out.push(range(&format!("ImuLink{node}"), axis));
        }
    }
    for node in 4..=7 {
        out.push(range(&format!("ImuLink{node}"), "AngularVelocity"));
    }
    for axis in ["RelativeX", "RelativeY", "RelativeZ"] {
        out.push(range("TargetTracker", axis));
    }
    assert_eq!(out.len(), EXO_DIM);
    out
}

fn realistic(task: Task) -> EnvConfig {
    let mut cfg = EnvConfig::with_preset(task, EnvPreset::Realistic);
    cfg.sensor.noise = Some(sim_host::sensor::NoiseConfig::default());
    cfg
}

fn scripted(env: &mut Env, seed: u64, fault: Option<FaultSpec>) -> EpisodeRecord {
    let mut ctl = Scripted::new(env.config().task);
    record_episode(env, seed, fault, |e| ctl.act(&e.privileged())).unwrap()
}

#[test]
fn realistic_episodes_stay_within_the_dbc_ranges() {
    let ranges = exo_ranges();
    // Per task: 3 normal episodes and 3 of every kind (1–3 joints, start 1..=5, default
    // parameters, as the paper draws them), plus 3 stuck-at-constant on one joint at the full
    // torque limit, the violent end of the library.
    let mut jobs: Vec<(Task, u64, Option<FaultSpec>)> = Vec::new();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(14);
    for task in Task::ALL {
        for seed in 0..3 {
            jobs.push((task, seed, None));
        }
        for kind in FaultKind::ALL {
            for seed in 0..3 {
                jobs.push((
                    task,
                    100 + seed,
                    Some(FaultSpec::sample(&mut rng, kind, 1..=5)),
                ));
            }
        }
        for (seed, j) in [(200, 1usize), (201, 3), (202, 4)] {
            jobs.push((
                task,
                seed,
                Some(FaultSpec::new(FaultKind::StuckAtConstant, vec![j], 2)),
            ));
        }
    }
    let make = |t: Task| realistic(t);
    let records: Vec<EpisodeRecord> = thread_pool(2)
        .unwrap()
        .install(|| {
            jobs.par_iter()
                .map_init(
                    || sim_host::check::EnvCache::new(&make),
                    |cache, (task, seed, fault)| {
                        let env = cache.get(*task)?;
                        Ok::<_, sim_host::ConfigError>(scripted(env, *seed, fault.clone()))
                    },
                )
                .collect::<Result<_, _>>()
        })
        .unwrap();
    let mut worst = [0.0f64; EXO_DIM];
    let mut stops: std::collections::BTreeMap<String, (usize, usize)> = Default::default();
    for ((task, _, fault), rec) in jobs.iter().zip(&records) {
        let set = format!(
            "{} {}",
            task.name(),
            fault.as_ref().map_or("normal", |f| f.kind.name())
        );
        let e = stops.entry(set.clone()).or_default();
        e.0 += rec.protective_stop().is_some() as usize;
        e.1 += 1;
        let dropped = |c: usize| {
            fault.as_ref().is_some_and(|f| {
                f.kind == FaultKind::SensorDropout
                    && f.joints
                        .iter()
                        .any(|&j| sim_host::fault::node_channels(j - 3).contains(&c))
            })
        };
        for (t, o) in std::iter::once(&rec.exo_initial)
            .chain(&rec.exo)
            .enumerate()
        {
            for (c, &v) in o.iter().enumerate() {
                if v.is_nan() && dropped(c) {
                    continue; // a dropped node sends no frame
                }
                let (name, lo, hi) = &ranges[c];
                assert!(
                    (*lo..=*hi).contains(&(v as f64)),
                    "{set} seed {}: exo[{c}] = {v} at step {t} outside {name} [{lo}, {hi}]",
                    rec.seed
                );
                worst[c] = worst[c].max((v as f64).abs());
            }
        }
    }
    let group = |r: std::ops::Range<usize>| worst[r].iter().cloned().fold(0.0, f64::max);
    println!(
        "max |exo|: positions {:.3} m, joint rates {:.3} rad/s, target {:.3} m",
        group(0..12),
        group(12..16),
        group(16..19)
    );
    println!("protective stops (episodes): {stops:?}");
    // the scripted controller's normal episodes never trip the stop; the violent ones always do
    for task in ["door", "lift"] {
        assert_eq!(
            stops[&format!("{task} normal")].0,
            0,
            "{task}: normal episode stopped"
        );
    }
    for (i, rec) in records.iter().enumerate().rev().take(3) {
        assert!(
            rec.protective_stop().is_some(),
            "violent episode {i} did not stop"
        );
    }
}

#[test]
fn a_violent_fault_trips_the_stop_and_the_arm_comes_to_rest() {
    for task in Task::ALL {
        let mut env = Env::new(realistic(task)).unwrap();
        let spec = FaultSpec::new(FaultKind::StuckAtConstant, vec![1], 2);
        env.reset_with_fault(7, Some(spec)).unwrap();
        let mut ctl = Scripted::new(task);
        let mut infos = Vec::new();
        loop {
            let s = env.step(&ctl.act(&env.privileged()));
            infos.push(s.info);
            if s.done {
                break;
            }
        }
        let stop = *env.protective_stop().expect("the fault trips the stop");
        assert_eq!(stop.reason, StopReason::JointVelocityViolation);
        assert!(stop.velocity.abs() > stop.limit && stop.limit == VELOCITY_LIMITS[stop.joint]);
        assert!(stop.step >= 2, "{task:?}: stopped before the fault");
        // the event is in the StepInfo of its step, and only there
        for (t, i) in infos.iter().enumerate() {
            assert_eq!(
                i.protective_stop.is_some(),
                t == stop.step,
                "{task:?} step {t}"
            );
        }
        // from the step after the stop, the brake drives the arm: what is applied is what the
        // reflex commands (the stuck torque no longer reaches joint 2), within the limits
        for i in &infos[stop.step + 1..] {
            assert_eq!(i.tau_applied, i.tau_cmd);
            assert!(i.fault_active);
            for (j, tau) in i.tau_applied.iter().enumerate() {
                assert!(tau.abs() <= sim_host::robot::TORQUE_LIMITS[j]);
            }
        }
        // the arm comes to rest within a second (20 control steps) and stays there
        let rest = stop.step + 20;
        assert!(
            rest < infos.len(),
            "{task:?}: stop at {} too late",
            stop.step
        );
        for i in &infos[rest..] {
            let fastest = i.peak_joint_speed.iter().cloned().fold(0.0, f32::max);
            assert!(
                fastest < 0.05,
                "{task:?} step {}: joints at {fastest} rad/s",
                i.t
            );
        }
        // the stop's record survives the episode file
        let rec = scripted(
            &mut env,
            7,
            Some(FaultSpec::new(FaultKind::StuckAtConstant, vec![1], 2)),
        );
        assert_eq!(rec.protective_stop(), Some(&stop));
        let cfg = realistic(task);
        let bytes = sim_host::dataset::episodes_to_bytes(&cfg, std::slice::from_ref(&rec)).unwrap();
        let (cfg2, back) = sim_host::dataset::read_episodes(&bytes).unwrap();
        assert_eq!(cfg2, cfg);
        assert_eq!(back[0].protective_stop(), Some(&stop));
    }
}

#[test]
fn paper_preset_never_stops() {
    // The same violent fault in the paper preset: no stop, and the joint runs past the Panda's
    // velocity limit.
    let mut env = Env::new(EnvConfig::new(Task::Lift)).unwrap();
    let spec = FaultSpec::new(FaultKind::StuckAtConstant, vec![1], 2);
    env.reset_with_fault(7, Some(spec.clone())).unwrap();
    let mut ctl = Scripted::new(Task::Lift);
    let mut over = false;
    loop {
        let s = env.step(&ctl.act(&env.privileged()));
        assert!(s.info.protective_stop.is_none());
        over |= s.info.peak_joint_speed[1] > VELOCITY_LIMITS[1];
        if s.done {
            break;
        }
    }
    assert!(over, "the fault drives joint 2 past its limit");
    assert!(env.protective_stop().is_none());
    assert!(scripted(&mut env, 7, Some(spec)).events.is_empty());
}
