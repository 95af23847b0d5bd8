#!/usr/bin/env bash
# SocketCAN for real: boots a Debian kernel with vcan in QEMU (TCG) and runs the SocketCAN
# scenarios there (scripts/vcan-vm/init.sh), because this machine kind's kernel has no CAN.
#
#   bash scripts/vcan-vm.sh
#
# Provisions through apt only (apt-get download of the kernel image linux-image-amd64 depends
# on, busybox-static and can-utils, unpacked with dpkg -x; qemu-system-x86 installed), cached in
# $AVRIL_VCAN_VM_CACHE (default /var/cache/avril-vcan-vm as root, else
# ${XDG_CACHE_HOME:-~/.cache}/avril-vcan-vm), never in the repository. Where that is impossible
# (no apt, no network to the archive, no root for the qemu install) it prints
# `SKIPPED: <reason>` and exits 0. Any scenario mismatch, a guest that hangs past the hard
# timeout, or a broken harness exits non-zero.
#
# The workspace's own binaries go into the guest: release or debug under $CARGO_TARGET_DIR
# (default target/; the newer of the two firmware-sim builds; $VCAN_VM_BIN_DIR overrides),
# built in release if neither exists.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
start_s=$(date +%s.%N)

skip() { echo "SKIPPED: $*"; exit 0; }
fail() { echo "vcan-vm: FAIL: $*" >&2; exit 1; }
log() { echo "vcan-vm: $*"; }

if [ -n "${AVRIL_VCAN_VM_CACHE:-}" ]; then
  CACHE=$AVRIL_VCAN_VM_CACHE
elif [ "$(id -u)" = 0 ]; then
  CACHE=/var/cache/avril-vcan-vm
else
  CACHE=${XDG_CACHE_HOME:-$HOME/.cache}/avril-vcan-vm
fi
mkdir -p "$CACHE" 2>/dev/null || skip "cannot create the cache folder $CACHE"
KROOT=$CACHE/root # every package unpacked here with dpkg -x
PACKAGES_STAMP=$KROOT/.unpacked

# ---- provisioning (apt only) -------------------------------------------------------------
command -v apt-get > /dev/null && command -v dpkg > /dev/null ||
  skip "no apt-get/dpkg on this machine (the harness provisions Debian packages)"

updated=0
apt_update() { # once per run; waits for another apt holding the lists lock
  [ $updated = 1 ] && return 0
  [ "$(id -u)" = 0 ] || return 0 # apt-get update needs root; use the lists there are
  local i out
  for i in $(seq 1 60); do
    if out=$(apt-get update -qq 2>&1); then updated=1; return 0; fi
    case "$out" in *"Could not get lock"*) sleep 5 ;; *) echo "$out" | tail -3 >&2; return 1 ;; esac
  done
  return 1
}

if [ ! -f "$PACKAGES_STAMP" ]; then
  apt_update || skip "apt-get update failed (no network to the Debian archive?)"
  kpkg=$(apt-cache depends linux-image-amd64 2> /dev/null | awk '/Depends: linux-image-/{print $2; exit}')
  [ -n "$kpkg" ] || skip "apt knows no linux-image-amd64 (not a Debian archive?)"
  # Built beside the cache and renamed into place: a concurrent or interrupted run never sees
  # half an unpacked tree.
  stage=$(mktemp -d "$CACHE/stage.XXXXXX")
  mkdir -p "$stage/debs" "$stage/root"
  (cd "$stage/debs" && apt-get download -q "$kpkg" busybox-static can-utils > ../download.log 2>&1) ||
    { msg=$(tail -1 "$stage/download.log"); rm -rf "$stage"; skip "apt-get download $kpkg busybox-static can-utils failed: $msg"; }
  for deb in "$stage"/debs/*.deb; do dpkg -x "$deb" "$stage/root" || fail "dpkg -x $deb failed"; done
  echo "$kpkg" > "$stage/root/.unpacked"
  rm -rf "$KROOT" "$CACHE/debs"
  mv "$stage/root" "$KROOT" && mv "$stage/debs" "$CACHE/debs" && rm -rf "$stage"
  log "provisioned $kpkg, busybox-static, can-utils into $CACHE"
fi

if ! command -v qemu-system-x86_64 > /dev/null; then
  [ "$(id -u)" = 0 ] || skip "qemu-system-x86_64 missing and not root to apt-get install qemu-system-x86"
  apt_update || skip "apt-get update failed (no network to the Debian archive?)"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
    -o DPkg::Lock::Timeout=600 qemu-system-x86 > "$CACHE/qemu-install.log" 2>&1 ||
    skip "apt-get install qemu-system-x86 failed: $(tail -1 "$CACHE/qemu-install.log")"
fi
command -v qemu-system-x86_64 > /dev/null || skip "qemu-system-x86_64 still missing after the install"

VMLINUZ=$(ls "$KROOT"/boot/vmlinuz-* 2> /dev/null | head -1)
[ -n "$VMLINUZ" ] || fail "no kernel in $KROOT/boot (remove $CACHE to provision again)"
KVER=${VMLINUZ##*/vmlinuz-}
MODDIR=$KROOT/lib/modules/$KVER
BUSYBOX=$KROOT/bin/busybox
[ -x "$BUSYBOX" ] || fail "no busybox in $KROOT (remove $CACHE to provision again)"

# ---- the workspace's binaries ------------------------------------------------------------
if [ -n "${VCAN_VM_BIN_DIR:-}" ]; then
  BIN=$VCAN_VM_BIN_DIR
else
  BIN=
  TGT=${CARGO_TARGET_DIR:-target} # where cargo puts the workspace's builds
  for d in "$TGT/release" "$TGT/debug"; do
    [ -x "$d/firmware-sim" ] && [ -x "$d/sim-host" ] && [ -x "$d/sensor-stream" ] && [ -x "$d/host-trainer" ] || continue
    if [ -z "$BIN" ] || [ "$d/firmware-sim" -nt "$BIN/firmware-sim" ]; then BIN=$d; fi
  done
  if [ -z "$BIN" ]; then
    log "building firmware-sim, sim-host, sensor-stream and host-trainer (release)"
    cargo build --release --quiet -p firmware-sim -p sim-host -p sensor-stream -p host-trainer
    BIN=$TGT/release
  fi
fi
BIN=$(cd "$BIN" && pwd)
for b in firmware-sim sim-host sensor-stream host-trainer; do [ -x "$BIN/$b" ] || fail "no $BIN/$b"; done
log "kernel $KVER, binaries from $BIN"

WORK=$(mktemp -d "${TMPDIR:-/tmp}/vcan-vm.XXXXXX")
RM_PID= # the initramfs tree's removal, in the background while the guest runs
trap 'if [ -n "$RM_PID" ]; then wait "$RM_PID" 2> /dev/null || true; fi; rm -rf "$WORK"' EXIT
BLOB=$ROOT/models/detector/door_int8.blob
[ -f "$BLOB" ] || fail "no $BLOB"

# ---- the episodes, recorded and judged offline on the host -------------------------------
EXP=$WORK/expected
mkdir -p "$EXP"
# SAC-driven episodes (the shipped policy), what the detector was trained on and watches when
# deployed: the scripted controller's episodes are not its normal. Seed 20000 is
# tools/tests/test_e2e_trained.py's.
record() { # name, fault args...
  local name=$1
  shift
  "$BIN/host-trainer" record --task door --seed 20000 --models "$ROOT/models" --out "$EXP/$name.safetensors" \
    --candump "$EXP/$name.log" "$@" > "$EXP/$name.run.txt" 2>&1 || fail "host-trainer record ($name): $(tail -2 "$EXP/$name.run.txt")"
  "$BIN/firmware-sim" offline --blob "$BLOB" --log "$EXP/$name.log" --json > "$EXP/$name.offline.json" ||
    fail "firmware-sim offline ($name)"
  wc -l < "$EXP/$name.offline.json" | tr -d ' ' > "$EXP/$name.n"
}
record normal
record faulty --fault stuck_at_constant --joints 4 --start-step 3
iface=$(awk 'NF {print $2; exit}' "$EXP/normal.log")
[ "$iface" = vcan0 ] || fail "the candump log names interface '$iface', the guest replays vcan0=vcan0"

# The link-fault episodes (scripts/vcan-vm/linkfault.py): what the guest plays through cangw,
# what must reach vcan0, and the expected detector frames (offline on the latter).
python3 scripts/vcan-vm/linkfault.py "$EXP/normal.log" "$EXP/faulty.log" "$EXP" || fail "linkfault.py failed"
for name in link-drop link-reorder; do
  "$BIN/firmware-sim" offline --blob "$BLOB" --log "$EXP/$name.arrive.log" --json > "$EXP/$name.offline.json" ||
    fail "firmware-sim offline ($name)"
  wc -l < "$EXP/$name.offline.json" | tr -d ' ' > "$EXP/$name.n"
done

# ---- the initramfs -----------------------------------------------------------------------
IR=$WORK/initrd
mkdir -p "$IR"/{bin,sbin,usr/bin,usr/sbin,proc,sys,dev,tmp,modules,data}
cp "$BUSYBOX" "$IR/bin/busybox"
ln -s busybox "$IR/bin/sh"

copy_lib() { # a shared object, at the path the loader resolves it to
  [ -e "$IR$1" ] && return 0
  mkdir -p "$IR$(dirname "$1")"
  cp -L "$1" "$IR$1"
}
copy_bin() { # binary, destination; with the shared libraries and loader ldd names
  cp "$1" "$2"
  if command -v strip > /dev/null; then strip --strip-debug "$2" 2> /dev/null || true; fi
  local lib
  for lib in $(ldd "$1" 2> /dev/null | awk '/=> \//{print $3} /^[[:space:]]*\/[^ ]*ld-linux/{print $1}'); do
    copy_lib "$lib"
  done
}
copy_bin "$BIN/firmware-sim" "$IR/usr/bin/firmware-sim"
copy_bin "$BIN/sim-host" "$IR/usr/bin/sim-host"
copy_bin "$BIN/sensor-stream" "$IR/usr/bin/sensor-stream"
for t in candump canplayer cangen cansend cangw; do
  [ -x "$KROOT/usr/bin/$t" ] && copy_bin "$KROOT/usr/bin/$t" "$IR/usr/bin/$t"
done

# Kernel modules in dependency order (read from each module's depends=), for insmod.
order=()
find_module() { find "$MODDIR/kernel" -name "$1.ko" -o -name "$1.ko.xz" -o -name "$1.ko.zst" | head -1; }
add_module() { # name, required (1/0)
  local m=$1 f dep
  for dep in "${order[@]:-}"; do [ "$dep" = "$m" ] && return 0; done
  f=$(find_module "$m")
  if [ -z "$f" ]; then
    [ "$2" = 1 ] && fail "kernel $KVER has no module $m"
    return 0
  fi
  case "$f" in
    *.xz) xz -dc "$f" > "$IR/modules/$m.ko" ;;
    *.zst) zstd -qdc "$f" > "$IR/modules/$m.ko" ;;
    *) cp "$f" "$IR/modules/$m.ko" ;;
  esac
  for dep in $(grep -a -o 'depends=[^[:cntrl:]]*' "$IR/modules/$m.ko" | head -1 | sed 's/^depends=//; s/,/ /g'); do
    add_module "${dep//_/-}" 1
  done
  order+=("$m")
}
for m in can can-raw can-dev vcan can-gw; do add_module "$m" 1; done
printf '%s\n' "${order[@]}" > "$IR/modules/order"

# python-can in the guest: the interpreter of the test .venv (scripts/test.sh's Python step made
# it; $VCAN_VM_VENV overrides), its standard library and the venv's packages.
VENV=${VCAN_VM_VENV:-$ROOT/.venv}
PYNOTE=
if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import can' 2> /dev/null; then
  read -r pybase pyver pyexe < <("$VENV/bin/python" -c 'import sys, os; print(sys.base_prefix, "python%d.%d" % sys.version_info[:2], os.path.realpath(sys.executable))')
  pysite=$("$VENV/bin/python" -c 'import can, os; print(os.path.dirname(os.path.dirname(can.__file__)))')
  mkdir -p "$IR/py/bin" "$IR/py/lib" "$IR/py/site-packages"
  copy_bin "$pyexe" "$IR/py/bin/python3"
  tar -C "$pybase/lib" -cf - --exclude="$pyver/site-packages" --exclude="$pyver/test" --exclude="$pyver/idlelib" \
    --exclude="$pyver/tkinter" --exclude="$pyver/turtledemo" --exclude="$pyver/ensurepip" --exclude="$pyver/lib2to3" \
    --exclude="$pyver/config-*" --exclude='*.opt-1.pyc' --exclude='*.opt-2.pyc' "$pyver" | tar -C "$IR/py/lib" -xf -
  for so in "$IR/py/lib/$pyver/lib-dynload"/*.so; do
    for lib in $(ldd "$so" 2> /dev/null | awk '/=> \//{print $3}'); do copy_lib "$lib"; done
  done
  tar -C "$pysite" -cf - --exclude='pip' --exclude='pip-*' --exclude='setuptools*' --exclude='pkg_resources' \
    --exclude='_distutils_hack' --exclude='*.pth' . | tar -C "$IR/py/site-packages" -xf -
  cp tools/replay.py "$IR/data/replay.py"
  echo "$("$VENV/bin/python" -c 'import can, sys; print("python %d.%d.%d, python-can" % sys.version_info[:3], can.__version__)')" > "$IR/py/version"
  # tools/tests/test_e2e_trained.py as it is, in a workspace-shaped tree: conftest.py's ROOT is
  # /ws, its rust_binary finds the guest's binaries under $CARGO_TARGET_DIR=/ws/target.
  if "$VENV/bin/python" -c 'import pytest' 2> /dev/null; then
    mkdir -p "$IR/ws/models/detector" "$IR/ws/target/release"
    cp -r tools can "$IR/ws/"
    find "$IR/ws" -name __pycache__ -prune -exec rm -rf {} +
    cp "$BLOB" "$IR/ws/models/detector/door_int8.blob"
    # The test's SAC-driven episodes, recorded here by the test itself (the guest has no
    # host-trainer); the guest's run reads them from $E2E_TRAINED_LOGS.
    CARGO_TARGET_DIR=$(dirname "$BIN") "$VENV/bin/python" tools/tests/test_e2e_trained.py "$WORK/e2e-logs" \
      > "$WORK/e2e-logs.txt" 2>&1 || fail "recording the trained-detector episodes: $(tail -3 "$WORK/e2e-logs.txt")"
    mkdir -p "$IR/ws/e2e-logs"
    cp "$WORK/e2e-logs/normal.log" "$WORK/e2e-logs/faulty.log" "$IR/ws/e2e-logs/"
    ln -s /usr/bin/firmware-sim "$IR/ws/target/release/firmware-sim"
    ln -s /usr/bin/sim-host "$IR/ws/target/release/sim-host"
    "$VENV/bin/python" -c 'import pytest; print("pytest", pytest.__version__)' > "$IR/ws/pytest-version"
  else
    echo "no pytest in $VENV (tools/requirements.txt pins it)" > "$IR/data/no-pytest"
  fi
else
  PYNOTE="no $VENV with python-can (scripts/test.sh's Python step creates it)"
  echo "$PYNOTE" > "$IR/data/no-python"
fi

cp "$BLOB" "$IR/data/door_int8.blob"
for ep in normal faulty; do cp "$EXP/$ep.log" "$EXP/$ep.safetensors" "$EXP/$ep.n" "$IR/data/"; done
for name in link-drop link-reorder; do cp "$EXP/$name.play.log" "$EXP/$name.n" "$IR/data/"; done
cp scripts/vcan-vm/init.sh "$IR/init"
chmod +x "$IR/init"
if command -v cpio > /dev/null; then CPIO=(cpio --quiet -o -H newc); else CPIO=("$BUSYBOX" cpio -o -H newc); fi
(cd "$IR" && find . | "${CPIO[@]}" 2> /dev/null) | gzip -1 > "$WORK/initrd.gz"
log "initramfs $(du -m "$WORK/initrd.gz" | cut -f1) MiB: modules ${order[*]}"
# Thousands of files (the python's standard library): removed while the guest runs, not after.
rm -rf "$IR" &
RM_PID=$!

# ---- boot (TCG: KVM hung at boot on this machine kind), hard timeout ----------------------
vm_start=$(date +%s.%N)
set +e
timeout "${VCAN_VM_TIMEOUT:-120}" qemu-system-x86_64 -accel tcg -m 1024 -smp 1 -nographic -no-reboot \
  -kernel "$VMLINUZ" -initrd "$WORK/initrd.gz" -append 'console=ttyS0 panic=-1 quiet' \
  < /dev/null > "$WORK/console.log" 2>&1
qrc=$?
set -e
vm_s=$(awk -v a="$vm_start" -v b="$(date +%s.%N)" 'BEGIN {printf "%.1f", b - a}')
if [ -n "${VCAN_VM_CONSOLE:-}" ]; then cp "$WORK/console.log" "$VCAN_VM_CONSOLE"; fi
if [ $qrc = 124 ]; then
  tail -20 "$WORK/console.log" | tr -d '\r' >&2
  fail "the guest did not finish within ${VCAN_VM_TIMEOUT:-120} s (console tail above)"
fi
[ $qrc = 0 ] || { tail -20 "$WORK/console.log" >&2; fail "qemu exited with $qrc"; }

set +e
python3 scripts/vcan-vm/check.py "$WORK/console.log" "$EXP"
crc=$?
set -e
wait "$RM_PID" 2> /dev/null || true
RM_PID=
total_s=$(awk -v a="$start_s" -v b="$(date +%s.%N)" 'BEGIN {printf "%.1f", b - a}')
log "VM ${vm_s} s, whole harness ${total_s} s"
[ $crc = 0 ] || { [ -n "${VCAN_VM_CONSOLE:-}" ] || echo "(VCAN_VM_CONSOLE=FILE keeps the guest console)"; exit 1; }
