#!/usr/bin/env bash
# The project's whole test suite, as CI runs it (`.ci/run` calls exactly this).
# Needs only cargo and python3 (with venv); installs the pinned Python tools into .venv itself.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n== %s\n' "$*"; }

step "format and lints"
cargo fmt --all --check
cargo clippy --workspace --all-targets --quiet -- -D warnings

# candle runs single-threaded, as every host-trainer command does: the tests run in parallel
# already, and their float results then do not depend on the machine's core count.
export RAYON_NUM_THREADS="${RAYON_NUM_THREADS:-1}"

step "Rust tests (workspace)"
cargo build --workspace --all-targets --quiet
cargo test --workspace --quiet

step "fuzz campaign, short (FUZZ_CASES per target, default 20000; README: Fuzz campaign)"
# The dev build above already holds it (overflow checks on); a finding exits non-zero.
FUZZ_CASES="${FUZZ_CASES:-20000}" cargo run --quiet -p fuzz-campaign -- run --target all --seed "${FUZZ_SEED:-1}"

step "no_std proof: detector-core in a #![no_std] #![no_main] binary"
(cd nostd-check && CARGO_TARGET_DIR=target cargo rustc --quiet --release --bin nostd-check -- -C link-arg=-nostartfiles -C link-arg=-lc)
# Whatever the binary still needs from outside must be what a bare-metal runtime provides.
undefined=$(nm -u nostd-check/target/release/nostd-check | awk '{print $2}' | sed 's/@.*//' | sort -u | tr '\n' ' ')
for sym in $undefined; do
  case "$sym" in memcpy|memset|memmove|memcmp|bcmp) ;; *) echo "nostd-check links $sym: std crept in"; exit 1 ;; esac
done
echo "nostd-check links; external symbols: ${undefined:-none}"

step "the monitor on a Cortex-M4F in QEMU, and detector-core for a Cortex-M0 (scripts/mcu.sh; SKIPPED with the reason where it cannot provision)"
bash scripts/mcu.sh

step "Python tooling (python-can, cantools) in .venv"
if [ ! -x .venv/bin/python ]; then python3 -m venv .venv; fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r tools/requirements.txt
.venv/bin/python -m pytest -q -rs tools/tests

step "SocketCAN for real: vcan in a QEMU guest (scripts/vcan-vm.sh; SKIPPED with the reason where it cannot provision)"
bash scripts/vcan-vm.sh
