//! Episodes as the sensor side puts them on the CAN bus (the frames of `can/avril.dbc`, encoded
//! by detector-core's codec): one step marker, four IMU frames and one target frame per control
//! step, 20 Hz, the step marker of each episode's first step flagged `episode_start`.
//!
//! The observation sent for control step `t` is o_t, the exogenous observation at the start of
//! that step (when the step marker opens it): `exo_initial` for t = 0, then `exo[t − 1]`
//! ([`observation_sequence`]). It is the sequence the offline detector scores, paired with the
//! action of step t.
//!
//! An IMU node whose channels are NaN in o_t (dropped by a sensor fault) sends no frame for that
//! step; the other frames keep their time slots, so the monitor sees a step with that node
//! missing.

use std::fmt::Write as _;

use detector_core::can::candump::write_line;
use detector_core::can::{step_messages, Message, RawFrame};

use crate::dataset::EpisodeRecord;
use crate::fault::node_channels;

/// Control period, µs (20 Hz).
pub const CONTROL_PERIOD_US: u64 = 50_000;
/// Spacing of the frames inside one step, µs (a 1 Mbit/s bus needs ~130 µs per frame).
pub const FRAME_SPACING_US: u64 = 150;

/// Time of one 8-byte classic frame on a saturated 1 Mbit/s bus, µs (~130 bits with stuffing).
pub const SATURATED_FRAME_US: u64 = 130;

/// One frame and its time offset from the start of the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TimedFrame {
    /// µs from the first frame.
    pub offset_us: u64,
    /// The frame.
    pub frame: RawFrame,
}

/// o_0 … o_{T−1} of an episode: the observation at the start of each control step.
pub fn observation_sequence(ep: &EpisodeRecord) -> Vec<[f32; crate::EXO_DIM]> {
    let n = ep.exo.len();
    std::iter::once(ep.exo_initial)
        .chain(ep.exo.iter().take(n.saturating_sub(1)).copied())
        .take(n)
        .collect()
}

/// The frames of `episodes`, back to back, step counters continuing across episodes from
/// `first_counter` (wrapping at 256).
pub fn episode_frames(episodes: &[EpisodeRecord], first_counter: u8) -> Vec<TimedFrame> {
    let mut out = Vec::new();
    let mut step_index = 0u64;
    for ep in episodes {
        for (t, exo) in observation_sequence(ep).iter().enumerate() {
            let counter = first_counter.wrapping_add(step_index as u8);
            for (k, m) in step_messages(counter, t == 0, exo).iter().enumerate() {
                if let Message::Imu { node, .. } = m {
                    let silent = node_channels(usize::from(*node))
                        .iter()
                        .any(|&i| exo[i].is_nan());
                    if silent {
                        continue;
                    }
                }
                out.push(TimedFrame {
                    offset_us: step_index * CONTROL_PERIOD_US + k as u64 * FRAME_SPACING_US,
                    frame: m.to_raw(),
                });
            }
            step_index += 1;
        }
    }
    out
}

/// A candump `.log` of `frames` on `interface`, starting at `start_us` (µs since the epoch).
pub fn candump_text(frames: &[TimedFrame], interface: &str, start_us: u64) -> String {
    let mut s = String::with_capacity(frames.len() * 40);
    for f in frames {
        // Writing into a String cannot fail.
        let _ = write_line(&mut s, start_us + f.offset_us, interface, &f.frame);
        let _ = writeln!(s);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::record_episode;
    use crate::scripted::Scripted;
    use crate::{Env, EnvConfig, Task};
    use detector_core::can::{quantize_observation, StepAssembler};

    #[test]
    fn frames_reassemble_into_the_episode_observations() {
        let mut cfg = EnvConfig::new(Task::Lift);
        cfg.horizon = 12;
        let mut env = Env::new(cfg).unwrap();
        let mut ctl = Scripted::new(Task::Lift);
        let eps: Vec<_> = (0..2)
            .map(|s| record_episode(&mut env, s, None, |e| ctl.act(&e.privileged())).unwrap())
            .collect();
        let frames = episode_frames(&eps, 250);
        assert_eq!(frames.len(), 6 * 24);
        let mut asm = StepAssembler::new();
        let steps: Vec<_> = frames.iter().filter_map(|f| asm.push(&f.frame)).collect();
        assert_eq!(steps.len(), 24);
        let expected: Vec<_> = eps
            .iter()
            .flat_map(|e| {
                observation_sequence(e)
                    .iter()
                    .map(quantize_observation)
                    .collect::<Vec<_>>()
            })
            .collect();
        assert_eq!(observation_sequence(&eps[0])[0], eps[0].exo_initial);
        assert_eq!(observation_sequence(&eps[0])[5], eps[0].exo[4]);
        for (i, (s, want)) in steps.iter().zip(&expected).enumerate() {
            assert_eq!(s.observation.as_ref(), Some(want), "step {i}");
            assert_eq!(s.episode_start, i % 12 == 0);
        }
        let log = candump_text(&frames[..2], "vcan0", 1_700_000_000_000_000);
        assert!(
            log.starts_with("(1700000000.000000) vcan0 080#FA01\n(1700000000.000150) vcan0 181#")
        );
    }

    /// A sensor fault reaches the bus as it reaches the record: the frames reassemble into the
    /// recorded observations (drift, freeze), and a dropped node's frames are absent.
    #[test]
    fn sensor_faults_on_the_bus_match_the_record() {
        use crate::fault::{FaultKind, FaultSpec};
        use detector_core::can::assembler::slot;
        let mut cfg = EnvConfig::new(Task::Door);
        cfg.horizon = 10;
        let mut env = Env::new(cfg).unwrap();
        let rec = |env: &mut Env, fault: Option<FaultSpec>| {
            let mut ctl = Scripted::new(Task::Door);
            record_episode(env, 3, fault, |e| ctl.act(&e.privileged())).unwrap()
        };
        let normal = rec(&mut env, None);
        // IMU node 2 = Panda joint 6 (0-based 5), from control step 4: o_5 is the first faulty
        for kind in [
            FaultKind::SensorFreeze,
            FaultKind::SensorDrift,
            FaultKind::SensorDropout,
        ] {
            let ep = rec(&mut env, Some(FaultSpec::new(kind, vec![5], 4)));
            let obs = observation_sequence(&ep);
            let healthy = observation_sequence(&normal);
            // the physics is untouched, so only node 2's channels differ, from o_5 on
            assert_eq!(ep.joint_pos, normal.joint_pos, "{kind}");
            for (t, (o, h)) in obs.iter().zip(&healthy).enumerate() {
                for i in 0..crate::EXO_DIM {
                    let faulty = t >= 5 && node_channels(2).contains(&i);
                    if !faulty {
                        assert_eq!(o[i].to_bits(), h[i].to_bits(), "{kind} o_{t}[{i}]");
                    } else if kind == FaultKind::SensorFreeze {
                        assert_eq!(o[i], healthy[4][i], "{kind} o_{t}[{i}]");
                    } else if kind == FaultKind::SensorDropout {
                        assert!(o[i].is_nan(), "{kind} o_{t}[{i}]");
                    } else {
                        let bias = 0.002 * (t - 4) as f32;
                        assert_eq!(o[i], h[i] + bias, "{kind} o_{t}[{i}]");
                    }
                }
            }
            let frames = episode_frames(std::slice::from_ref(&ep), 0);
            let dropped = if kind == FaultKind::SensorDropout {
                5
            } else {
                0
            };
            assert_eq!(frames.len(), 6 * 10 - dropped, "{kind}");
            let mut asm = StepAssembler::new();
            let mut steps: Vec<_> = frames.iter().filter_map(|f| asm.push(&f.frame)).collect();
            steps.extend(asm.flush());
            assert_eq!(steps.len(), 10, "{kind}");
            for (t, s) in steps.iter().enumerate() {
                if kind == FaultKind::SensorDropout && t >= 5 {
                    assert_eq!(s.observation, None, "{kind} step {t}");
                    assert_eq!(s.missing, 1 << 2, "{kind} step {t}");
                } else {
                    assert_eq!(s.missing & slot::ALL, 0, "{kind} step {t}");
                    assert_eq!(
                        s.observation,
                        Some(quantize_observation(&obs[t])),
                        "{kind} step {t}"
                    );
                }
            }
        }
    }
}
