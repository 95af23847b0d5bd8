"""`host-trainer export` calibrates the alarm threshold on what the device computes, end to end:
`host-trainer record` writes 20 normal SAC-driven Door episodes (realistic sensor) as an episode
file and a candump log, `export` sets the threshold on the episode file at a 10 % per-episode
false-alarm rate, and `firmware-sim offline` replays the log through the exported f32 blob.

The policy (`export::ThresholdPolicy::EpisodeMinimum`) puts θ at the (k+1)-th lowest episode
minimum of the window mean, k = ⌊0.1 · 20⌋ = 2, and the device alarms when the window mean falls
strictly below θ: so on its own calibration episodes the firmware must alarm on exactly k of
them. A threshold set on anything else (the candle model's rewards of the exact observations,
as before session 8) misses that count; so would a device that rounds the window mean or θ
differently from the exporter.
"""
import json
import subprocess

from conftest import ROOT, rust_binary

EPISODES = 20
FAR = 0.1
SEED = "30000"  # fresh: the pipeline's episodes and the other tests' use others


def run(*args, timeout=600):
    return subprocess.run([str(a) for a in args], check=True, capture_output=True, text=True,
                          timeout=timeout).stdout


def alarmed_episodes(frames):
    """Episodes (of a back-to-back log, alarm reset per episode) with a latched alarm."""
    episodes, alarmed, previous = [], False, None
    for f in frames:
        if f["state"] == "WarmingUp" and previous not in (None, "WarmingUp"):
            episodes.append(alarmed)
            alarmed = False
        alarmed |= f["alarm_latched"]
        previous = f["state"]
    episodes.append(alarmed)
    return episodes


def test_export_threshold_gives_the_device_its_false_alarm_rate(tmp_path):
    normal, log = tmp_path / "normal.safetensors", tmp_path / "normal.log"
    run(rust_binary("host-trainer"), "record", "--task", "door", "--seed", SEED, "--episodes",
        EPISODES, "--sensor", "realistic", "--models", ROOT / "models", "--out", normal,
        "--candump", log)
    summary = json.loads(run(rust_binary("host-trainer"), "export", "--checkpoint",
                             ROOT / "models" / "detector" / "door_avril.safetensors", "--normal",
                             normal, "--far", FAR, "--out", tmp_path, "--prefix", "door", "--json"))
    assert summary["calibration_episodes"] == EPISODES
    out = run(rust_binary("firmware-sim"), "offline", "--blob", tmp_path / "door_f32.blob", "--log",
              log, "--alarm-reset", "per-episode", "--json")
    frames = [json.loads(line) for line in out.splitlines()]
    assert len(frames) == 100 * EPISODES, "one detector frame per control step"
    episodes = alarmed_episodes(frames)
    assert len(episodes) == EPISODES
    assert sum(episodes) == int(FAR * EPISODES), (summary["threshold"], episodes)
    # θ is the lowest window mean of a quiet episode, and the alarmed ones went below it (the
    # frames carry the window mean rounded to the DBC's 2^-13 step, so within half a step).
    half_step = 2.0 ** -14
    lowest = [min(f["window_mean"] for f in frames[i * 100:(i + 1) * 100] if f["window_mean"] is not None)
              for i in range(EPISODES)]
    quiet = [m for m, a in zip(lowest, episodes) if not a]
    assert abs(min(quiet) - summary["threshold"]) <= half_step
    assert all(m <= summary["threshold"] + half_step for m, a in zip(lowest, episodes) if a)
