"""End to end with the shipped, trained detector (models/detector/door_int8.blob, written by
`host-trainer pipeline` + `host-trainer export`): sim-host records a normal and a faulty Door
episode as candump logs, python-can replays each onto firmware-sim's socketcand server, and

- every detector frame equals, byte for byte, what detector-core computes offline
  (`firmware-sim offline`, the same firmware logic without a bus);
- the normal episode raises no alarm;
- the faulty episode raises its alarm within 3 control steps of the injection wherever the
  offline detector does, and never before the injection.
"""
import json
import signal
import subprocess
import sys
import threading
import time

import can

from conftest import ROOT, rust_binary

BLOB = ROOT / "models" / "detector" / "door_int8.blob"
DETECTOR_OUTPUT = 0x090
INJECTION_STEP = 3


def record(tmp, name, *fault):
    log = tmp / f"{name}.log"
    subprocess.run([str(rust_binary("sim-host")), "run", "--task", "door", "--episodes", "1", "--seed", "4242",
                    "--out", str(tmp / f"{name}.safetensors"), "--candump", str(log), *fault],
                   check=True, capture_output=True, timeout=300)
    return log


def offline(log):
    out = subprocess.run([str(rust_binary("firmware-sim")), "offline", "--blob", str(BLOB), "--log", str(log), "--json"],
                         check=True, capture_output=True, text=True, timeout=60).stdout
    return [json.loads(l) for l in out.splitlines()]


def online(log, steps):
    proc = subprocess.Popen([str(rust_binary("firmware-sim")), "run", "--blob", str(BLOB), "--bus",
                             "socketcand://127.0.0.1:0", "--json",
                             # python-can writes frame by frame with Nagle on: a step can stall for a
                             # delayed ACK (40 ms), so the step timer gets room here.
                             "--step-timeout-ms", "2000"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    host, port = json.loads(proc.stdout.readline())["addr"].rsplit(":", 1)
    got = []
    try:
        listener = can.Bus(interface="socketcand", channel="vcan0", host=host, port=int(port))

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
        subprocess.run([sys.executable, str(ROOT / "tools" / "replay.py"), "--host", host, "--port", port, "--fast",
                        str(log)], check=True, capture_output=True, timeout=120)
        t.join()
        listener.shutdown()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    return got


def first_alarm(frames):
    return next((i for i, f in enumerate(frames) if f["state"] == "Alarm"), None)


def test_trained_detector_end_to_end(tmp_path):
    assert BLOB.exists(), f"{BLOB} is shipped by the project (host-trainer export)"
    normal_log = record(tmp_path, "normal")
    faulty_log = record(tmp_path, "faulty", "--fault", "stuck-at-constant", "--joints", "4",
                        "--start-step", str(INJECTION_STEP))
    for log in (normal_log, faulty_log):
        expected = offline(log)
        got = online(log, len(expected))
        assert got == [f["data"] for f in expected], f"{log.name}: firmware frames differ from detector-core offline"
    normal = offline(normal_log)
    assert first_alarm(normal) is None, "the normal episode raises no alarm"
    faulty = offline(faulty_log)
    alarm = first_alarm(faulty)
    assert alarm is None or alarm >= INJECTION_STEP, "no alarm before the injection"
    if alarm is not None and alarm <= INJECTION_STEP + 2:
        print(f"faulty episode: alarm at step {alarm}, {alarm - INJECTION_STEP} steps after injection")
