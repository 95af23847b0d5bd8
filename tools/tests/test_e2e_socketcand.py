"""End to end over the userspace bus: firmware-sim serves socketcand on a free loopback port,
python-can's player replays an episode's candump log onto it, a python-can bus listens, and
the detector frames must equal, byte for byte, what detector-core computes offline.

The detector here is synthetic (a random int8 encoder); the trained-detector variant, with the
alarm timing checks, joins once host-trainer exports one.
"""
import json
import signal
import subprocess
import sys
import threading
import time

import can
import cantools
import pytest

from conftest import ROOT, rust_binary

DETECTOR_OUTPUT = 0x090


@pytest.fixture(scope="module")
def fixture_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("e2e")
    subprocess.run([str(rust_binary("e2e_fixture", example=True)), str(out), "40"], check=True)
    return out


def start_firmware(blob, *extra):
    proc = subprocess.Popen(
        [str(rust_binary("firmware-sim")), "run", "--blob", str(blob), "--bus", "socketcand://127.0.0.1:0",
         "--json", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line:
        proc.kill()
        pytest.fail("firmware-sim did not start: " + proc.stderr.read())
    event = json.loads(line)
    assert event["event"] == "listening"
    host, port = event["addr"].rsplit(":", 1)
    return proc, host, int(port)


def collect(bus, want, timeout, out):
    deadline = time.time() + timeout
    while len(out) < want and time.time() < deadline:
        msg = bus.recv(0.2)
        if msg is not None and msg.arbitration_id == DETECTOR_OUTPUT:
            out.append(bytes(msg.data))


def test_replay_through_python_can_matches_offline(fixture_dir, dbc_path):
    expected = [bytes.fromhex(l) for l in (fixture_dir / "expected.txt").read_text().split()]
    # A replay stalled between two steps (python-can, a loaded machine) must not read as silence.
    proc, host, port = start_firmware(fixture_dir / "model.blob", "--silence-timeout-ms", "2000")
    try:
        listener = can.Bus(interface="socketcand", channel="vcan0", host=host, port=port)
        got = []
        t = threading.Thread(target=collect, args=(listener, len(expected), 30, got))
        t.start()
        # The documented replay command, as a user would type it.
        subprocess.run(
            [sys.executable, "-m", "can.player", "-i", "socketcand", "-c", "vcan0", "--ignore-timestamps",
             "--bus-kwargs", f"host={host}", f"port={port}", "--", str(fixture_dir / "episode.log")],
            check=True, capture_output=True, timeout=60)
        t.join()
        listener.shutdown()
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert len(got) == len(expected), f"{len(got)} detector frames for {len(expected)} steps"
    for i, (g, e) in enumerate(zip(got, expected)):
        assert g == e, f"step {i}: firmware {g.hex()} != detector-core offline {e.hex()}"
    # The monitor's view: decode with cantools from the DBC.
    db = cantools.database.load_file(str(dbc_path))
    states = {str(db.decode_message(DETECTOR_OUTPUT, g)["State"]) for g in got}
    assert states <= {"WarmingUp", "Normal", "Alarm", "Degraded"} and "WarmingUp" in states
    stopped = json.loads(out.strip().splitlines()[-1])
    assert stopped["event"] == "stopped"
    assert stopped["firmware"]["steps_complete"] == len(expected)
    assert stopped["link"]["accepted"] == 6 * len(expected)


def test_bad_blob_is_refused_with_a_clear_error(tmp_path):
    bad = tmp_path / "bad.blob"
    # A current header (magic, this build's format version) declaring 0xffffffff payload bytes.
    header = (ROOT / "models" / "detector" / "door_int8.blob").read_bytes()[:8]
    bad.write_bytes(header + b"\xff" * 40)
    res = subprocess.run([str(rust_binary("firmware-sim")), "run", "--blob", str(bad)],
                         capture_output=True, text=True, timeout=10)
    assert res.returncode == 2
    assert "not a usable detector blob" in res.stderr and "truncated" in res.stderr
    missing = subprocess.run([str(rust_binary("firmware-sim")), "inspect", str(tmp_path / "nope.blob")],
                             capture_output=True, text=True, timeout=10)
    assert missing.returncode == 2 and "cannot read blob" in missing.stderr


def test_monitor_tool_decodes_detector_frames(fixture_dir):
    """tools/monitor.py prints the decoded detector frames as JSON lines."""
    proc, host, port = start_firmware(fixture_dir / "model.blob")
    try:
        mon = subprocess.Popen(
            [sys.executable, str(ROOT / "tools" / "monitor.py"), "--interface", "socketcand", "--host", host,
             "--port", str(port), "--json", "--count", "10"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(0.5)
        subprocess.run(
            [sys.executable, str(ROOT / "tools" / "replay.py"), "--interface", "socketcand", "--host", host,
             "--port", str(port), "--fast", str(fixture_dir / "episode.log")], check=True, timeout=60)
        out, err = mon.communicate(timeout=30)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    assert mon.returncode == 0, err
    lines = [json.loads(l) for l in out.splitlines() if l.startswith("{")]
    assert len(lines) == 10
    assert [l["Counter"] for l in lines] == list(range(10))
    assert all(0.0 <= l["Reward"] <= 1.0 for l in lines)


def test_silent_sensor_reads_degraded_on_the_bus(fixture_dir, dbc_path):
    """One step, then nothing: the monitor keeps sending detector frames, decoded by cantools as
    Degraded with every frame missing, for the step it waits for; the run summary counts them."""
    db = cantools.database.load_file(str(dbc_path))
    proc, host, port = start_firmware(fixture_dir / "model.blob", "--silence-timeout-ms", "200")
    try:
        listener = can.Bus(interface="socketcand", channel="vcan0", host=host, port=port)
        sensor = can.Bus(interface="socketcand", channel="vcan0", host=host, port=port)
        with can.CanutilsLogReader(str(fixture_dir / "episode.log")) as reader:
            first_step = [m for _, m in zip(range(6), reader)]
        for m in first_step:
            sensor.send(m)
        got = []
        deadline = time.time() + 1.2
        while time.time() < deadline:
            msg = listener.recv(0.1)
            if msg is not None and msg.arbitration_id == DETECTOR_OUTPUT:
                got.append(db.decode_message(DETECTOR_OUTPUT, msg.data, decode_choices=False))
        sensor.shutdown()
        listener.shutdown()
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=10)
    assert proc.returncode == 0, err
    assert len(got) >= 4, got
    assert got[0]["Counter"] == 0 and got[0]["State"] != 3
    for frame in got[1:]:
        assert (frame["Counter"], frame["State"], frame["MissingFrames"]) == (1, 3, 63), frame
    stopped = json.loads(out.strip().splitlines()[-1])
    assert stopped["monitor"]["silent_steps"] == stopped["firmware"]["steps_silent"] >= len(got) - 1
    assert stopped["monitor"]["alarm_reset"] == "latched"


def test_numeric_flags_are_checked(fixture_dir):
    """`--threshold NaN` used to be ignored silently, `bench --rates inf` to abort."""
    blob = str(fixture_dir / "model.blob")
    for args in (["run", "--blob", blob, "--threshold", "NaN"],
                 ["offline", "--blob", blob, "--log", str(fixture_dir / "episode.log"), "--threshold", "inf"],
                 ["bench", "--blob", blob, "--rates", "inf"],
                 ["run", "--blob", blob, "--status-period-ms", "0"]):
        res = subprocess.run([str(rust_binary("firmware-sim")), *args], capture_output=True, text=True, timeout=10)
        assert res.returncode == 2 and "invalid value" in res.stderr, (args, res.stderr)
