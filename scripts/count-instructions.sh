#!/usr/bin/env bash
# Instructions per inference of the 19→64→64→2 encoder, f32, int8 and int16x8, counted by callgrind
# (deterministic, unlike timings). Each numeric runs N inferences and 0 inferences; the difference
# over N is the per-inference count, printed as JSON beside the model's MAC count.
set -euo pipefail
cd "$(dirname "$0")/.."
N=${N:-2000}
cargo build -q --release -p detector-core --example infer_count
bin=${CARGO_TARGET_DIR:-target}/release/examples/infer_count
count() { # numeric n -> total instructions (Ir)
  local out; out=$(mktemp)
  valgrind --tool=callgrind --callgrind-out-file="$out" "$bin" "$1" "$2" >/dev/null 2>&1
  awk '/^summary:/ {print $2}' "$out"; rm -f "$out"
}
macs=$((19 * 64 + 64 * 64 + 64 * 2))
json="{\"inferences\": $N, \"macs_per_inference\": $macs"
for numeric in f32 int8 int16x8; do
  base=$(count "$numeric" 0)
  full=$(count "$numeric" "$N")
  per=$(( (full - base) / N ))
  json+=", \"${numeric}_instructions_per_inference\": $per, \"${numeric}_instructions_per_mac\": $(awk -v p="$per" -v m="$macs" 'BEGIN {printf "%.3f", p / m}')"
done
echo "$json}"
