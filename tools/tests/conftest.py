"""Shared fixtures: where the repository and the built Rust binaries are."""
import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def rust_binary(name: str, example: bool = False) -> pathlib.Path:
    """A workspace binary (or example), from $CARGO_TARGET_DIR or target/, debug build first."""
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
    for profile in ("debug", "release"):
        path = target / profile / ("examples" if example else "") / name
        if path.exists():
            return path
    pytest.fail(f"{name} is not built: run `cargo build --workspace` first (scripts/test.sh does)")


@pytest.fixture(scope="session")
def dbc_path() -> pathlib.Path:
    return ROOT / "can" / "avril.dbc"
