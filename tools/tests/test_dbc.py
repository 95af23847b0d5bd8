"""cantools decodes the bytes the Rust codec emits and gets the Rust codec's physical values."""
import json
import subprocess

import cantools

from conftest import rust_binary


def load_vectors():
    out = subprocess.run([str(rust_binary("can-vectors"))], check=True, capture_output=True, text=True)
    return [json.loads(line) for line in out.stdout.splitlines() if line.strip()]


def test_cantools_decodes_rust_frames(dbc_path):
    db = cantools.database.load_file(str(dbc_path))
    vectors = load_vectors()
    assert len(vectors) > 60
    seen = set()
    for v in vectors:
        msg = db.get_message_by_frame_id(v["id"])
        data = bytes.fromhex(v["data"])
        assert msg.length == len(data), msg.name
        decoded = msg.decode(data, decode_choices=False, scaling=True)
        assert set(decoded) == set(v["signals"]), msg.name
        for name, want in v["signals"].items():
            got = float(decoded[name])
            assert abs(got - want) <= 1e-6 * (1 + abs(want)), f"{msg.name}.{name}: cantools {got} vs Rust {want}"
        seen.add(msg.name)
    assert seen == {m.name for m in db.messages}, "every DBC message is exercised"


def test_cantools_encodes_the_rust_bytes(dbc_path):
    """The other direction: cantools encoding the physical values gives the Rust bytes."""
    db = cantools.database.load_file(str(dbc_path))
    for v in load_vectors():
        msg = db.get_message_by_frame_id(v["id"])
        encoded = msg.encode(v["signals"], scaling=True, strict=False)
        assert encoded.hex().upper() == v["data"], f"{msg.name}: {encoded.hex()} vs {v['data']}"


def test_state_names(dbc_path):
    db = cantools.database.load_file(str(dbc_path))
    state = db.get_message_by_name("DetectorOutput").get_signal_by_name("State")
    assert {int(k): str(v) for k, v in state.choices.items()} == {
        0: "WarmingUp", 1: "Normal", 2: "Alarm", 3: "Degraded"}
