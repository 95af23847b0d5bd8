//! Issue 11, item 3: the monitor never goes quiet, and an episode start cannot silently clear
//! an alarm.
//! - a bare `episode_start` step marker (any bus node can send `0x080 [n, 0x01]`) does not
//!   reset the detector or clear a latched alarm;
//! - a sensor that falls silent after a step reads `Degraded` on the bus within the silence
//!   timeout, and keeps reading so while the silence lasts;
//! - a sensor that restarts its counter below the last step is followed again within two
//!   steps (it used to be dropped as late for up to 128 steps, with no frame out);
//! - the alarm-reset policy is an option (`latched` until restart, or `per-episode`), resets
//!   are rate-limited and counted, and an alarm frame the bus refuses is sent again.

mod common;

use std::collections::VecDeque;
use std::sync::atomic::AtomicBool;
use std::time::{Duration, Instant};

use can_link::bus::{Bus, BusError};
use can_link::hub::Hub;
use can_link::rx_queue::Received;
use common::*;
use detector_core::can::{ids, RawFrame};
use detector_core::{AlarmReset, DetectorState, RewardEncoder};
use embedded_can::Frame;
use firmware_sim::firmware::{run, Firmware, FirmwareConfig, RunLimits};

/// Pushes `frames` at `now`; the detector frames that came out.
fn push(fw: &mut Firmware<'_>, frames: &[RawFrame], now: Instant) -> Vec<RawFrame> {
    frames.iter().filter_map(|f| fw.on_frame(f, now)).collect()
}

/// Steps 0–2 at reward 0.9, 3–`last` at 0.1: the alarm latches at step 4.
fn alarm_episode(fw: &mut Firmware<'_>, last: u8, now: Instant) -> Vec<RawFrame> {
    (0..=last)
        .flat_map(|k| reward_step(k, k == 0, if k < 3 { 0.9 } else { 0.1 }))
        .filter_map(|f| fw.on_frame(&f, now))
        .collect()
}

#[test]
fn a_bare_episode_start_marker_does_not_clear_a_latched_alarm() {
    let blob = identity_blob();
    let policies = [
        FirmwareConfig::default(), // the library default: latched
        FirmwareConfig {
            alarm_reset: AlarmReset::PerEpisode,
            ..FirmwareConfig::default()
        },
    ];
    for config in policies {
        let mut fw = Firmware::new(RewardEncoder::from_bytes(&blob).unwrap(), config);
        let now = Instant::now();
        let out = alarm_episode(&mut fw, 19, now);
        assert_eq!(out.len(), 20);
        assert_eq!(decode(&out[4]).state, DetectorState::Alarm);
        assert!(decode(&out[19]).alarm_latched);
        // Some node sends a bare step marker: counter 20, flags 0x01 (episode start).
        let bare = RawFrame::standard(ids::STEP_MARKER, &[0x14, 0x01]).unwrap();
        assert!(fw.on_frame(&bare, now).is_none());
        // The sensor's next step (21, reward 0.9) closes it.
        let out = push(&mut fw, &reward_step(21, false, 0.9), now);
        assert_eq!(out.len(), 2);
        let (marker_step, next) = (decode(&out[0]), decode(&out[1]));
        assert_eq!(
            (marker_step.counter, marker_step.state, marker_step.missing),
            (20, DetectorState::Degraded, 0x1F)
        );
        // The alarm is still latched, and the window was not reset (no warm-up).
        assert!(
            marker_step.alarm_latched && next.alarm_latched,
            "{config:?}"
        );
        assert_eq!(next.state, DetectorState::Alarm); // (0.1 + 0.1 + 0.9) / 3 < 0.5
        let m = fw.monitor_counters();
        assert_eq!((m.resets, m.resets_refused, m.alarms_cleared), (1, 1, 0));
    }
}

#[test]
fn per_episode_policy_clears_the_alarm_only_at_a_real_episode_start_and_rate_limits() {
    let blob = identity_blob();
    let config = FirmwareConfig {
        alarm_reset: AlarmReset::PerEpisode,
        ..FirmwareConfig::default()
    };
    let mut fw = Firmware::new(RewardEncoder::from_bytes(&blob).unwrap(), config);
    let now = Instant::now();
    let first = alarm_episode(&mut fw, 5, now);
    // Too soon (6 steps after the last reset): refused, the alarm stays.
    let early = push(&mut fw, &reward_step(6, true, 0.9), now);
    assert!(decode(&early[0]).alarm_latched);
    for k in 7..12 {
        push(&mut fw, &reward_step(k, false, 0.9), now);
    }
    // A real episode start 12 steps after the first: the alarm was sent (steps 4 and 5) and
    // is now cleared.
    assert!(first[4..].iter().all(|f| decode(f).alarm_latched));
    let second = push(&mut fw, &reward_step(12, true, 0.9), now);
    let o = decode(&second[0]);
    assert_eq!(
        (o.state, o.alarm_latched),
        (DetectorState::WarmingUp, false)
    );
    let m = fw.monitor_counters();
    assert_eq!(
        (
            m.resets,
            m.resets_refused,
            m.alarms_raised,
            m.alarms_cleared
        ),
        (2, 1, 1, 1)
    );
}

#[test]
fn latched_policy_keeps_the_alarm_into_the_next_episode() {
    let blob = identity_blob();
    let mut fw = Firmware::new(
        RewardEncoder::from_bytes(&blob).unwrap(),
        FirmwareConfig::default(),
    );
    assert_eq!(fw.config().alarm_reset, AlarmReset::Latched);
    let now = Instant::now();
    alarm_episode(&mut fw, 11, now);
    let out = push(&mut fw, &reward_step(12, true, 0.9), now);
    let o = decode(&out[0]);
    // A new episode: the window restarts, the alarm stays until restart.
    assert_eq!((o.state, o.alarm_latched), (DetectorState::WarmingUp, true));
    assert_eq!(fw.monitor_counters().resets, 2);
}

#[test]
fn a_silent_sensor_reads_degraded_within_the_silence_timeout() {
    let blob = int8_blob();
    let mut fw = Firmware::new(
        RewardEncoder::from_bytes(&blob).unwrap(),
        FirmwareConfig::default(),
    );
    let t0 = Instant::now();
    // Before any step there is no episode: no detector frame, only status.
    assert!(fw.on_tick(t0)[0].is_none());
    let frames = episode_frames(&episode(1, 0.0), 41).remove(0);
    assert_eq!(push(&mut fw, &frames, t0).len(), 1);
    assert!(fw.on_tick(t0 + Duration::from_millis(249))[0].is_none());
    // 250 ms without a step: a degraded frame for step 42, every frame missing.
    let silent = fw.on_tick(t0 + Duration::from_millis(250))[0].expect("a degraded frame");
    assert_eq!(silent.standard_id(), Some(ids::DETECTOR_OUTPUT));
    assert_eq!(silent.data(), &[0x2A, 0, 0, 0, 0, 0x03, 0x3F, 0x00]);
    // And again every 250 ms while the silence lasts.
    assert!(fw.on_tick(t0 + Duration::from_millis(499))[0].is_none());
    assert!(fw.on_tick(t0 + Duration::from_millis(500))[0].is_some());
    let c = fw.counters();
    assert_eq!(
        (c.steps_silent, c.steps_degraded, c.steps_complete),
        (2, 0, 1)
    );
    assert_eq!(fw.monitor_counters().silent_steps, 2);
}

#[test]
fn a_restarted_counter_is_followed_within_two_steps() {
    let blob = int8_blob();
    let mut fw = Firmware::new(
        RewardEncoder::from_bytes(&blob).unwrap(),
        FirmwareConfig::default(),
    );
    let now = Instant::now();
    let obs = episode(8, 0.5);
    let before: Vec<RawFrame> = episode_frames(&obs[..3], 100).concat();
    assert_eq!(push(&mut fw, &before, now).len(), 3);
    // The sensor restarts at counter 0 with no episode-start flag (marker bytes [0x00, 0x00]):
    // behind 102, so late; the ninth frame re-anchors.
    let mut after: Vec<RawFrame> = episode_frames(&obs[3..], 0).concat();
    after[0] = RawFrame::standard(ids::STEP_MARKER, &[0x00, 0x00]).unwrap();
    let out: Vec<_> = push(&mut fw, &after, now).iter().map(decode).collect();
    let got: Vec<_> = out.iter().map(|o| (o.counter, o.missing)).collect();
    assert_eq!(got, vec![(1, 0x21), (2, 0), (3, 0), (4, 0)]);
    assert_eq!(out[0].state, DetectorState::Degraded);
    assert_ne!(out[2].state, DetectorState::Degraded);
    let l = fw.link_counters();
    assert_eq!((l.late, l.resyncs), (8, 1));
    // A restart flagged as an episode start (marker [0x00, 0x01]) is followed at once.
    let again: Vec<RawFrame> = episode_frames(&obs[..3], 0).concat();
    assert_eq!(again[0].data(), &[0x00, 0x01]);
    let out: Vec<_> = push(&mut fw, &again, now).iter().map(decode).collect();
    let got: Vec<_> = out.iter().map(|o| (o.counter, o.missing)).collect();
    assert_eq!(got, vec![(0, 0), (1, 0), (2, 0)]);
    assert_eq!(
        (fw.link_counters().late, fw.link_counters().resyncs),
        (8, 2)
    );
}

#[test]
fn the_loop_sends_degraded_frames_while_the_sensor_is_silent() {
    let blob = int8_blob();
    let hub = Hub::new();
    let stop = AtomicBool::new(false);
    let (blob, stop) = (&blob, &stop);
    std::thread::scope(|s| {
        let mut port = hub.port();
        let fw = s.spawn(move || {
            let mut fw = Firmware::new(
                RewardEncoder::from_bytes(blob).unwrap(),
                FirmwareConfig::default(),
            );
            run(&mut fw, &mut port, stop, RunLimits::default()).unwrap();
            (fw.counters(), fw.monitor_counters())
        });
        let mut sensor = hub.port();
        let mut listener = hub.port();
        for f in episode_frames(&episode(1, 0.0), 7).concat() {
            sensor.send(&f).unwrap();
        }
        let deadline = Instant::now() + Duration::from_millis(900);
        let mut frames = Vec::new();
        while Instant::now() < deadline {
            if let Ok(Some(r)) = listener.recv(Duration::from_millis(20)) {
                if r.frame.standard_id() == Some(ids::DETECTOR_OUTPUT) {
                    frames.push(decode(&r.frame));
                }
            }
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let (counters, monitor) = fw.join().unwrap();
        assert!(frames.len() >= 3, "{frames:?}");
        assert_eq!(frames[0].counter, 7);
        for o in &frames[1..] {
            assert_eq!(
                (o.counter, o.state, o.missing),
                (8, DetectorState::Degraded, 0x3F)
            );
        }
        assert!(counters.steps_silent >= 2, "{counters:?}");
        assert_eq!(u64::from(monitor.silent_steps), counters.steps_silent);
    });
}

/// A bus that plays a script of frames and refuses the first send of an alarm frame.
struct FlakyBus {
    script: VecDeque<RawFrame>,
    sent: Vec<RawFrame>,
    refused_alarm: bool,
}

impl Bus for FlakyBus {
    fn send(&mut self, frame: &RawFrame) -> Result<(), BusError> {
        let alarm = frame.standard_id() == Some(ids::DETECTOR_OUTPUT)
            && decode(frame).state == DetectorState::Alarm;
        if alarm && !self.refused_alarm {
            self.refused_alarm = true;
            return Err(BusError::Io(std::io::Error::other("tx queue full")));
        }
        self.sent.push(*frame);
        Ok(())
    }
    fn recv(&mut self, _: Duration) -> Result<Option<Received>, BusError> {
        std::thread::sleep(Duration::from_micros(200));
        Ok(self.script.pop_front().map(|frame| Received {
            frame,
            timestamp_us: 0,
        }))
    }
    fn rx_overflow(&self) -> u64 {
        0
    }
    fn describe(&self) -> String {
        "flaky".into()
    }
}

#[test]
fn an_alarm_frame_the_bus_refused_is_sent_again_before_newer_frames() {
    let blob = identity_blob();
    let rewards = [0.9, 0.9, 0.9, 0.9, 0.1, 0.1, 0.1];
    let script: VecDeque<RawFrame> = rewards
        .iter()
        .enumerate()
        .flat_map(|(k, r)| reward_step(k as u8, k == 0, *r))
        .collect();
    let mut bus = FlakyBus {
        script,
        sent: Vec::new(),
        refused_alarm: false,
    };
    let mut fw = Firmware::new(
        RewardEncoder::from_bytes(&blob).unwrap(),
        FirmwareConfig::default(),
    );
    let stop = AtomicBool::new(false);
    let limits = RunLimits {
        max_steps: Some(rewards.len() as u64),
        idle_exit: None,
    };
    run(&mut fw, &mut bus, &stop, limits).unwrap();
    let detector: Vec<_> = bus
        .sent
        .iter()
        .filter(|f| f.standard_id() == Some(ids::DETECTOR_OUTPUT))
        .map(decode)
        .collect();
    let counters: Vec<u8> = detector.iter().map(|o| o.counter).collect();
    // Step 5 raised the alarm ((0.9 + 0.1 + 0.1) / 3); its frame was refused once and went
    // out again at the next loop turn, before step 6's.
    assert_eq!(counters, vec![0, 1, 2, 3, 4, 5, 6]);
    assert_eq!(detector[5].state, DetectorState::Alarm);
    let c = fw.counters();
    assert_eq!(
        (c.send_errors, c.alarm_resends, c.alarm_frames_sent),
        (1, 1, 2)
    );
}
