#!/usr/bin/env bash
# The monitor on a Cortex-M4F in QEMU (issue 12): builds firmware-m4f/ for thumbv7em-none-eabihf
# once per shipped blob (door_/lift_ f32, int8, int16x8), runs each image in QEMU's mps2-an386
# over a normal and a faulty episode's candump log embedded at build time, checks its detector
# frames equal `firmware-sim offline --alarm-reset per-episode` byte for byte, and reports flash,
# RAM, stack peak and instructions per inference / per MAC counted in the emulator. It also
# builds detector-core for thumbv6m-none-eabi (Cortex-M0: no FPU, no DSP) and runs the int8
# door image built for it on QEMU's microbit (Cortex-M0), checked the same way (`m0_door_int8`).
# Each build also makes the monitor-only image (firmware-m4f's `monitor` binary: the monitor
# without the test harness, frames pre-parsed at build time), run and checked the same way; its
# figures are the `monitor_*` fields (the goal's flash and RAM figures, see the README).
# The M4F images run the int8 layers on the DSP extension (SXTB16/SMLAD, detector-core's
# kernels::dsp); firmware-m4f's second binary, kernel-check, holds that kernel to the portable
# one and the i64 reference on the emulated M4 (random shapes, edge requantizations, the shipped
# int8 blobs' layers, the fused loop's corners, the whole encoder) and fails the run on any
# difference (`dsp_kernel_*` in the JSON).
#
#   scripts/mcu.sh                 table on stdout
#   scripts/mcu.sh --json          one JSON line on stdout (progress on stderr)
#   scripts/mcu.sh --trace-check   also re-counts one inference loop from QEMU's instruction
#                                  trace (-singlestep -d exec; ~30 s, ~2 GB through a pipe)
#
# Provisions the targets (rustup) and QEMU (apt-get, as root) when missing; where that is
# impossible it prints `SKIPPED: <reason>` and exits 0. Host binaries: $MCU_HOST_BIN/{sim-host,
# firmware-sim} if set, else `cargo build --workspace --all-targets` (scripts/test.sh's own build,
# so a no-op there) into ${CARGO_TARGET_DIR:-target}/debug. Method: docs/mcu.md and
# firmware-m4f/report.py.
set -euo pipefail
cd "$(dirname "$0")/.."
root_dir=$PWD

json=0
trace=0
for a in "$@"; do
  case "$a" in
    --json) json=1 ;;
    --trace-check) trace=1 ;;
    -h | --help) sed -n '2,27p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "mcu.sh: unknown argument $a (see --help)" >&2; exit 2 ;;
  esac
done
started=$SECONDS
say() { if [ "$json" = 1 ]; then echo "mcu: $*" >&2; else echo "mcu: $*"; fi; }
skip() { echo "SKIPPED: $*"; exit 0; }
is_root() { [ "$(id -u)" = 0 ]; }

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# --- provisioning -----------------------------------------------------------------------------
command -v python3 >/dev/null || skip "python3 is missing (the checker firmware-m4f/report.py needs it)"
command -v rustup >/dev/null || skip "no rustup: cannot install the thumbv7em-none-eabihf / thumbv6m-none-eabi standard libraries"
installed=$(rustup target list --installed)
for t in thumbv7em-none-eabihf thumbv6m-none-eabi; do
  if ! grep -qx "$t" <<<"$installed"; then
    say "installing the $t target (rustup target add)"
    rustup target add "$t" >"$work/rustup.log" 2>&1 ||
      { tail -5 "$work/rustup.log" >&2; skip "rustup target add $t failed (no network to rustup's dist server?)"; }
  fi
done
if ! command -v qemu-system-arm >/dev/null; then
  is_root || skip "qemu-system-arm is missing and installing it (apt-get install qemu-system-arm) needs root"
  command -v apt-get >/dev/null || skip "qemu-system-arm is missing and there is no apt-get to install it"
  say "installing qemu-system-arm (apt-get)"
  { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq qemu-system-arm; } >"$work/apt.log" 2>&1 ||
    { tail -5 "$work/apt.log" >&2; skip "apt-get could not install qemu-system-arm (no network to the Debian mirror?)"; }
fi
qemu_version=$(qemu-system-arm --version | head -1)
qemu() { # ELF MACHINE [extra QEMU args...]: runs it to its semihosting exit
  local elf=$1 machine=$2
  shift 2
  timeout 120 qemu-system-arm $machine -nographic -monitor none \
    -semihosting-config enable=on,target=native -icount shift=0 "$@" -kernel "$elf"
}
# The boards: a Cortex-M4F (SysTick at its 25 MHz core clock: one tick is 40 instructions of 1 ns
# under -icount shift=0) and a Cortex-M0 (16 MHz: 62.5 instructions per tick).
m4=(thumbv7em-none-eabihf "-machine mps2-an386 -cpu cortex-m4" 40)
m0=(thumbv6m-none-eabi "-machine microbit" 62.5)
# Reproducible images: the harness and kernel-check images' panic locations name their source
# files, by absolute path for detector-core (a path dependency outside firmware-m4f's workspace)
# and the registry crates. Remapped to fixed names (/repo, /cargo), the images are the same
# bytes wherever the repository and cargo's home are (the toolchain's own files are /rustc/<hash>
# already). Passed as --config, they join firmware-m4f/.cargo/config.toml's target rustflags
# (RUSTFLAGS would replace them). The more specific prefix goes last: rustc applies the last match.
remap_prefixes() { # TARGET: the --config argument
  local cargo_home=${CARGO_HOME:-$HOME/.cargo}
  local first="$root_dir=/repo" last="$cargo_home=/cargo"
  if [ "${#root_dir}" -gt "${#cargo_home}" ]; then first="$cargo_home=/cargo" last="$root_dir=/repo"; fi
  printf 'target.%s.rustflags=["--remap-path-prefix=%s", "--remap-path-prefix=%s"]' "$1" "$first" "$last"
}

# --- host side: the logs and the reference frames ---------------------------------------------
if [ -n "${MCU_HOST_BIN:-}" ]; then
  bin=$MCU_HOST_BIN
else
  say "host binaries: cargo build --workspace --all-targets (no-op after scripts/test.sh's build)"
  cargo build --quiet --workspace --all-targets >&2
  bin=${CARGO_TARGET_DIR:-target}/debug
fi
episode() { # TASK normal|faulty [sim-host flags...]
  local task=$1 ep=$2
  shift 2
  "$bin/sim-host" run --task "$task" --episodes 1 --seed 4242 --threads 1 "$@" \
    --out "$work/$task.$ep.safetensors" --candump "$work/$task.$ep.log" >"$work/sim.log" 2>&1 ||
    { cat "$work/sim.log" >&2; exit 1; }
}
for task in door lift; do
  episode "$task" normal
  episode "$task" faulty --fault stuck-at-constant --joints 4 --start-step 3
done

# --- the images -------------------------------------------------------------------------------
build_and_run() { # TARGET MACHINE INSTRUCTIONS_PER_TICK TASK SCHEME IMAGE_NAME
  local target=$1 machine=$2 per_tick=$3 task=$4 scheme=$5 image=$6
  local blob=$root_dir/models/detector/${task}_$scheme.blob
  # The int8 M4F images (DSP kernels: the hot loops are inline assembly) build at the release
  # profile's opt-level "z": with the 57-input blobs and the fused loop, "s" gave a 33,064 B
  # monitor image (over 32 KiB) and 13,213 instructions, "z" 32,468 B and 13,415. The others
  # build at 2, their layers being the portable kernels, which "s"/"z" leave rolled (int16x8
  # 1.65x, f32 1.11x, the Cortex-M0's int8 1.27x the instructions under "s").
  local opt=2
  if [ "$scheme" = int8 ] && [ "$target" = thumbv7em-none-eabihf ]; then opt=z; fi
  (cd firmware-m4f && FW_BLOB="$blob" FW_LOGS="normal=$work/$task.normal.log,faulty=$work/$task.faulty.log" \
    CARGO_PROFILE_RELEASE_OPT_LEVEL="$opt" CARGO_TARGET_DIR=target cargo build --quiet --release --target "$target" \
    --config "$(remap_prefixes "$target")" >&2)
  cp "firmware-m4f/target/$target/release/firmware-m4f" "$work/$image.elf"
  # The kernel check runs as the int8 images are built.
  if [ "$image" = door_int8 ]; then cp "firmware-m4f/target/$target/release/kernel-check" "$work/kernel-check.elf"; fi
  cp "firmware-m4f/target/$target/release/monitor" "$work/$image.monitor.elf"
  local rc=0
  qemu "$work/$image.elf" "$machine" >"$work/$image.out" 2>"$work/$image.err" || rc=$?
  echo "$rc" >"$work/$image.rc"
  rc=0
  qemu "$work/$image.monitor.elf" "$machine" >"$work/$image.monitor.out" 2>"$work/$image.monitor.err" || rc=$?
  echo "$rc" >"$work/$image.monitor.rc"
  echo "$per_tick" >"$work/$image.per_tick"
  for ep in normal faulty; do
    "$bin/firmware-sim" offline --blob "$blob" --log "$work/$task.$ep.log" --alarm-reset per-episode \
      >"$work/$image.$ep.host"
  done
}

images=()
for task in door lift; do
  for scheme in f32 int8 int16x8; do
    say "thumbv7em-none-eabihf: ${task}_$scheme"
    build_and_run "${m4[@]}" "$task" "$scheme" "${task}_$scheme"
    images+=("${task}_$scheme")
  done
done

# The DSP kernel's bit-exactness on the emulated M4 (kernel-check: built with the images above).
say "thumbv7em-none-eabihf: kernel-check (DSP int8 kernel vs portable kernel vs i64 reference)"
kc_rc=0
qemu "$work/kernel-check.elf" "${m4[1]}" >"$work/kernel-check.out" 2>"$work/kernel-check.err" || kc_rc=$?
echo "$kc_rc" >"$work/kernel-check.rc"

# Cortex-M0: detector-core alone (the main workspace's lock file), then the int8 door image,
# run on QEMU's microbit (nRF51822; memory-microbit.x).
say "thumbv6m-none-eabi: detector-core, then the door_int8 image on a Cortex-M0"
CARGO_TARGET_DIR=firmware-m4f/target cargo build --quiet --release --manifest-path detector-core/Cargo.toml \
  --target thumbv6m-none-eabi --config "$(remap_prefixes thumbv6m-none-eabi)" >&2
build_and_run "${m0[@]}" door int8 m0_door_int8
images+=(m0_door_int8)

# --- optional: the instruction count re-counted from QEMU's instruction trace -------------------
trace_json=null
if [ "$trace" = 1 ]; then
  say "trace check: counting the door_int8 inference loop's instructions in QEMU's exec trace"
  addr() { printf '%08x' $((0x$(nm "$work/door_int8.elf" | awk -v s="$1" '$3 == s {print $1}') & ~1)); }
  begin=$(addr marker_begin)
  end=$(addr marker_end)
  mkfifo "$work/trace"
  awk -F'[][/]' -v b="$begin" -v e="$end" '$3 == b && !nb {nb = NR} $3 == e && !ne {ne = NR} END {print ne - nb}' \
    "$work/trace" >"$work/trace.count" &
  qemu "$work/door_int8.elf" "${m4[1]}" -singlestep -d exec,nochain -D "$work/trace" >/dev/null
  wait
  traced=$(cat "$work/trace.count")
  ticks=$(awk '/^#infer / {for (i = 2; i <= NF; i++) if ($i ~ /^ticks=/) print substr($i, 7)}' "$work/door_int8.out")
  timed=$((ticks * ${m4[2]}))
  # The trace also holds the marker call itself and the two SysTick reads (a few dozen).
  if [ $((traced - timed)) -lt 0 ] || [ $((traced - timed)) -gt 200 ]; then
    echo "mcu: trace check failed: $traced instructions traced, $timed from SysTick" >&2
    exit 1
  fi
  trace_json="{\"traced_instructions\": $traced, \"systick_instructions\": $timed}"
  say "trace check: $traced instructions traced between the markers, $timed from SysTick (×40)"
fi

meta=$(printf '{"target": "thumbv7em-none-eabihf, m0_*: thumbv6m-none-eabi", "machine": "qemu -icount shift=0, mps2-an386 cortex-m4; m0_*: microbit cortex-m0", "qemu": "%s", "thumbv6m_detector_core_builds": true, "trace_check": %s, "seconds": %d}' \
  "$qemu_version" "$trace_json" $((SECONDS - started)))
args=("$work" "${images[@]}" "--meta=$meta" "--kernel-check=kernel-check")
[ "$json" = 1 ] && args+=(--json)
python3 firmware-m4f/report.py "${args[@]}"
