"""End to end with the shipped, trained detector (models/detector/door_int8.blob, written by
`host-trainer pipeline` + `host-trainer export`): `host-trainer record` records a normal and a
faulty Door episode driven by the shipped SAC policy (what the monitor watches when deployed;
the scripted controller's episodes are not the detector's normal) as candump logs, python-can
replays each onto firmware-sim's bus, and

- every detector frame equals, byte for byte, what detector-core computes offline
  (`firmware-sim offline`, the same firmware logic without a bus);
- the normal episode raises no alarm;
- the faulty episode raises its alarm within 3 control steps of the injection (the offline
  detector does, for this episode; the online frames equal the offline ones), never before.

Two transports: firmware-sim's socketcand server (always), and kernel SocketCAN on vcan0
(where the interface exists; skipped with a message elsewhere). Where host-trainer cannot run
(the vcan VM's guest), $E2E_TRAINED_LOGS names a folder with the two logs recorded by the same
command on the host (scripts/vcan-vm.sh does this).
"""
import json
import os
import pathlib
import signal
import subprocess
import sys
import threading
import time

import can
import pytest

from conftest import ROOT, rust_binary

BLOB = ROOT / "models" / "detector" / "door_int8.blob"
DETECTOR_OUTPUT = 0x090
INJECTION_STEP = 3
HORIZON = 3


# A fresh seed (the pipeline's episodes use others) on which the shipped detector stays quiet on
# the normal episode; it alarms on 1 of 40 such normal episodes, clean or realistic (README,
# "What ships").
SEED = "20000"
FAULT = ("--fault", "stuck_at_constant", "--joints", "4", "--start-step", str(INJECTION_STEP))


def record(tmp, name, *fault):
    recorded = os.environ.get("E2E_TRAINED_LOGS")
    if recorded:
        log = pathlib.Path(recorded) / f"{name}.log"
        assert log.exists(), f"$E2E_TRAINED_LOGS has no {log.name}"
        return log
    log = tmp / f"{name}.log"
    subprocess.run([str(rust_binary("host-trainer")), "record", "--task", "door", "--seed", SEED,
                    "--models", str(ROOT / "models"), "--out", str(tmp / f"{name}.safetensors"),
                    "--candump", str(log), *fault],
                   check=True, capture_output=True, timeout=300)
    return log


def offline(log):
    out = subprocess.run([str(rust_binary("firmware-sim")), "offline", "--blob", str(BLOB), "--log", str(log), "--json"],
                         check=True, capture_output=True, text=True, timeout=60).stdout
    return [json.loads(l) for l in out.splitlines()]


def online(log, steps, transport):
    bus = "socketcand://127.0.0.1:0" if transport == "socketcand" else "vcan0"
    proc = subprocess.Popen([str(rust_binary("firmware-sim")), "run", "--blob", str(BLOB), "--bus", bus, "--json",
                             # python-can writes frame by frame with Nagle on: a step can stall for a
                             # delayed ACK (40 ms), so the step and silence timers get room here;
                             # the policy is `offline`'s, so the frames compare one to one.
                             "--step-timeout-ms", "2000", "--silence-timeout-ms", "2000",
                             "--alarm-reset", "per-episode"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    ready = json.loads(proc.stdout.readline())
    if transport == "socketcand":
        host, port = ready["addr"].rsplit(":", 1)
        bus_args = dict(interface="socketcand", channel="vcan0", host=host, port=int(port))
        replay_args = ["--host", host, "--port", port]
    else:
        bus_args = dict(interface="socketcan", channel="vcan0")
        replay_args = ["--interface", "socketcan", "--channel", "vcan0"]
    got = []
    try:
        listener = can.Bus(**bus_args)

        def collect():
            deadline = time.time() + 60
            while len(got) < steps and time.time() < deadline:
                m = listener.recv(0.2)
                if m is not None and m.arbitration_id == DETECTOR_OUTPUT:
                    got.append(bytes(m.data).hex().upper())

        t = threading.Thread(target=collect)
        t.start()
        # tools/replay.py (python-can) rather than can.player: the player closes its socket with
        # unread frames queued, and the reset that follows can cut its last frames off.
        subprocess.run([sys.executable, str(ROOT / "tools" / "replay.py"), *replay_args, "--fast", str(log)],
                       check=True, capture_output=True, timeout=120)
        t.join()
        listener.shutdown()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    return got


def first_alarm(frames):
    return next((i for i, f in enumerate(frames) if f["state"] == "Alarm"), None)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("trained")
    return record(tmp, "normal"), record(tmp, "faulty", *FAULT)


def test_offline_detector_separates_the_two_episodes(logs):
    assert BLOB.exists(), f"{BLOB} is shipped by the project (host-trainer export)"
    normal_log, faulty_log = logs
    assert first_alarm(offline(normal_log)) is None, "the normal episode raises no alarm"
    alarm = first_alarm(offline(faulty_log))
    assert alarm is not None, "the faulty episode raises an alarm"
    assert alarm >= INJECTION_STEP, f"alarm at step {alarm}, before the injection at {INJECTION_STEP}"
    assert alarm - INJECTION_STEP < HORIZON, f"alarm {alarm - INJECTION_STEP} steps after the injection"


@pytest.mark.parametrize("transport", ["socketcand", "socketcan"])
def test_trained_detector_end_to_end(logs, transport):
    if transport == "socketcan" and not pathlib.Path("/sys/class/net/vcan0").exists():
        pytest.skip("no vcan0 on this machine (modprobe vcan; ip link add dev vcan0 type vcan; "
                    "ip link set up vcan0); the socketcand transport covers the same path")
    for log in logs:
        expected = offline(log)
        got = online(log, len(expected), transport)
        assert got == [f["data"] for f in expected], f"{log.name} over {transport}: firmware frames differ from detector-core offline"
    # The frames are identical, so the alarms are: none for the normal episode, the faulty one's
    # within the horizon (test_offline_detector_separates_the_two_episodes).


if __name__ == "__main__":
    # python3 tools/tests/test_e2e_trained.py DIR: the two logs into DIR, for a machine that
    # replays them without host-trainer (scripts/vcan-vm.sh, then $E2E_TRAINED_LOGS=DIR).
    out = pathlib.Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    record(out, "normal")
    record(out, "faulty", *FAULT)
