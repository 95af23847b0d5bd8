#!/usr/bin/env python3
"""scripts/mcu.sh's checker: compares the firmware's frames (QEMU) with firmware-sim offline's,
and turns the firmware's raw measurements into the figures of `scripts/mcu.sh --json`.

Usage: report.py WORKDIR IMAGE... [--json] [--meta=JSON_OBJECT] [--kernel-check=NAME]
For each IMAGE (e.g. door_int8, or m0_door_int8) WORKDIR holds IMAGE.elf (the image),
IMAGE.out (what it printed in QEMU), IMAGE.rc (QEMU's exit status), IMAGE.per_tick (the
board's instructions per SysTick tick) and IMAGE.<log>.host (firmware-sim offline's frames for
each log the image replayed).

Instruction counts: with `-icount shift=0` QEMU's virtual clock advances exactly 1 ns per
executed instruction, and the board's SysTick (core clock: 25 MHz on mps2-an386, 16 MHz on
microbit) reads that clock, so one tick is 40 (62.5) instructions. The factor is not assumed:
each image measures it on a loop of known
length (2 instructions per iteration, two lengths, the difference taken so the timer reads'
own cost cancels) and the run fails unless it is the board's within 0.01 %; counts are then
ticks × that factor (one tick of quantisation per reading: ±40 instructions over the 64 timed
inferences).

Each IMAGE may come with IMAGE.monitor.elf/.out/.rc: the monitor-only image (firmware-m4f's
`monitor` binary, the same blob and logs without the test harness), whose frames are checked
against the same host frames and whose figures are the `monitor_*` fields: `monitor_flash_bytes`
(the same sections as `flash_bytes`), `monitor_ram_bytes`, `monitor_stack_peak_bytes` and their
sum `monitor_ram_plus_stack_bytes`. Issue 12's flash and RAM goal is measured on these.

--kernel-check=NAME: WORKDIR holds NAME.out and NAME.rc of firmware-m4f's kernel-check binary
(the DSP int8 kernel against the portable kernel and the i64 reference, on the emulated M4); the
run fails unless it exited 0, ran the DSP kernel and found no mismatch.
"""
import json
import struct
import sys

FLASH_SECTIONS = (".vector_table", ".text", ".rodata", ".data")
RAM_SECTIONS = (".data", ".bss", ".uninit")


def sections(path):
    """{name: size} of an ELF32 little-endian file's allocated sections."""
    with open(path, "rb") as f:
        elf = f.read()
    if elf[:4] != b"\x7fELF" or elf[4] != 1 or elf[5] != 1:
        raise ValueError(f"{path}: not a 32-bit little-endian ELF")
    shoff, = struct.unpack_from("<I", elf, 0x20)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", elf, 0x2E)
    heads = [struct.unpack_from("<IIIIIIIIII", elf, shoff + k * shentsize) for k in range(shnum)]
    strtab = heads[shstrndx]
    names = elf[strtab[4]:strtab[4] + strtab[5]]
    out = {}
    for name, _type, flags, _addr, _off, size, *_ in heads:
        if flags & 2:  # SHF_ALLOC
            out[names[name:names.index(b"\0", name)].decode()] = size
    return out


def fields(line):
    return dict(kv.split("=", 1) for kv in line.split()[1:] if "=" in kv)


def logged_frames(out):
    """{log name: [frame lines]} and the steps counted from the `#log`/`#end` lines."""
    logs, current, steps = {}, None, 0
    for line in out:
        if line.startswith("#log "):
            current = line.split()[1]
            logs[current] = []
        elif line.startswith("#end "):
            steps += int(fields(line)["frames"])
            current = None
        elif current is not None and not line.startswith("#"):
            logs[current].append(line)
    return logs, steps


def compare(work, image, logs):
    """Whether every log's frames equal firmware-sim offline's, and the differences."""
    matches, problems = bool(logs), []
    for name, frames in logs.items():
        host = [l for l in open(f"{work}/{image}.{name}.host").read().splitlines() if l.strip()]
        if not frames or frames != host:
            matches = False
            diff = next((k for k, (a, b) in enumerate(zip(frames, host)) if a != b), min(len(frames), len(host)))
            problems.append(f"{name}: {len(frames)} frames on target, {len(host)} on the host, first difference at frame {diff}")
    return matches, problems


def monitor_report(work, image):
    """The `monitor_*` fields of IMAGE.monitor.elf (the monitor-only image), and its problems."""
    out = open(f"{work}/{image}.monitor.out").read().splitlines()
    rc = int(open(f"{work}/{image}.monitor.rc").read().strip() or 1)
    problems = [] if rc == 0 else [f"monitor image: QEMU exit status {rc}"]
    problems += [f"monitor image: {l}" for l in out if l.startswith("#error")]
    logs, steps = logged_frames(out)
    matches, diffs = compare(work, image, logs)
    problems += [f"monitor image: {d}" for d in diffs]
    stack = next((fields(l) for l in out if l.startswith("#stack ")), None)
    if stack is None:
        problems.append("monitor image: no stack peak printed")
    secs = sections(f"{work}/{image}.monitor.elf")
    ram = sum(secs.get(s, 0) for s in RAM_SECTIONS)
    peak = int(stack["peak"]) if stack else None
    report = {
        "monitor_matches_host": matches and rc == 0,
        "monitor_steps_checked": steps,
        "monitor_flash_bytes": sum(secs.get(s, 0) for s in FLASH_SECTIONS),
        "monitor_ram_bytes": ram,
        "monitor_stack_peak_bytes": peak,
        "monitor_ram_plus_stack_bytes": ram + peak if peak is not None else None,
    }
    return report, problems


def image_report(work, image):
    out = open(f"{work}/{image}.out").read().splitlines()
    rc = int(open(f"{work}/{image}.rc").read().strip() or 1)
    problems = [] if rc == 0 else [f"QEMU exit status {rc}"]
    problems += [l for l in out if l.startswith(("#panic", "#error"))]
    blob = next((fields(l) for l in out if l.startswith("#blob ")), {})
    logs, steps = logged_frames(out)
    monitor_ticks = sum(int(fields(l)["monitor_ticks"]) for l in out if l.startswith("#end "))
    matches, diffs = compare(work, image, logs)
    problems += diffs
    cal = [fields(l) for l in out if l.startswith("#cal ")]
    per_tick = None
    if len(cal) == 2:
        d_insn = int(cal[1]["instructions"]) - int(cal[0]["instructions"])
        d_ticks = int(cal[1]["ticks"]) - int(cal[0]["ticks"])
        per_tick = d_insn / d_ticks if d_ticks else None
    expected = float(open(f"{work}/{image}.per_tick").read().strip())
    if per_tick is None or abs(per_tick - expected) > expected * 1e-4:
        problems.append(f"calibration: {per_tick} instructions per SysTick tick, expected {expected}")
    measured_per_tick, per_tick = per_tick or 0.0, expected
    infer = next((fields(l) for l in out if l.startswith("#infer ")), None)
    stack = next((fields(l) for l in out if l.startswith("#stack ")), None)
    if infer is None or stack is None:
        problems.append("no measurements printed")
    secs = sections(f"{work}/{image}.elf")
    macs = int(blob.get("macs", 0))
    per_inference = (int(infer["ticks"]) - int(infer["empty_ticks"])) * per_tick / int(infer["n"]) if infer else 0
    report = {
        "matches_host": matches and rc == 0,
        "steps_checked": steps,
        "flash_bytes": sum(secs.get(s, 0) for s in FLASH_SECTIONS),
        "ram_bytes": sum(secs.get(s, 0) for s in RAM_SECTIONS),
        "stack_peak_bytes": int(stack["peak"]) if stack else None,
        "blob_bytes": int(blob.get("bytes", 0)),
        "test_log_bytes": secs.get(".canlog", 0),
        "instructions_per_inference": round(per_inference),
        "instructions_per_mac": round(per_inference / macs, 3) if macs else None,
        "instructions_per_step": round(monitor_ticks * per_tick / steps) if steps else None,
        "macs_per_inference": macs,
        "instructions_per_systick_tick_measured": round(measured_per_tick, 5),
    }
    try:
        monitor, monitor_problems = monitor_report(work, image)
    except (OSError, ValueError, KeyError, IndexError) as e:
        monitor, monitor_problems = {"monitor_matches_host": False}, [f"monitor image: cannot read its results: {e}"]
    report.update(monitor)
    return report, problems + monitor_problems


def kernel_check_report(work, name):
    """The `dsp_kernel_*` fields from kernel-check's output, and the problems found."""
    try:
        out = open(f"{work}/{name}.out").read().splitlines()
        rc = int(open(f"{work}/{name}.rc").read().strip() or 1)
    except (OSError, ValueError) as e:
        return {"dsp_kernel_bit_exact": False}, [f"kernel-check: cannot read its results: {e}"]
    line = next((fields(l) for l in out if l.startswith("#kernel-check ")), None)
    problems = [] if rc == 0 else [f"kernel-check: QEMU exit status {rc}"]
    problems += [f"kernel-check: {l}" for l in out if l.startswith(("#mismatch", "#panic", "#error"))][:5]
    if line is None:
        return {"dsp_kernel_bit_exact": False}, problems + ["kernel-check: no summary printed"]
    in_use = line.get("dsp") == "1"
    if not in_use:
        problems.append("kernel-check: the M4F build does not run the DSP kernel")
    mismatches = int(line["mismatches"])
    report = {
        "dsp_kernel_in_use": in_use,
        "dsp_kernel_bit_exact": rc == 0 and mismatches == 0 and in_use,
        "dsp_kernel_cases": int(line["cases"]),
        "dsp_kernel_outputs_checked": int(line["outputs"]),
        "dsp_kernel_mismatches": mismatches,
        "dsp_kernel_fused_cases": int(line.get("fused", 0)),
    }
    return report, problems


def main():
    meta = {}
    for a in sys.argv[1:]:
        if a.startswith("--meta="):
            meta.update(json.loads(a[len("--meta="):]))
    kernel_check = next((a.split("=", 1)[1] for a in sys.argv[1:] if a.startswith("--kernel-check=")), None)
    args = [a for a in sys.argv[1:] if a != "--json" and not a.startswith(("--meta=", "--kernel-check="))]
    as_json = "--json" in sys.argv
    work, images = args[0], args[1:]
    result, failed = {}, []
    for image in images:
        try:
            result[image], problems = image_report(work, image)
        except (OSError, ValueError, KeyError, IndexError) as e:
            result[image], problems = {"matches_host": False}, [f"cannot read its results: {e}"]
        failed += [f"{image}: {p}" for p in problems]
    kc = {}
    if kernel_check:
        kc, problems = kernel_check_report(work, kernel_check)
        failed += problems
    if as_json:
        print(json.dumps({**meta, **kc, "schemes": result, "ok": not failed}, separators=(", ", ": ")))
    else:
        print(f"{'image':<22} {'host':>5} {'flash B':>8} {'RAM B':>6} {'stack B':>7} {'insn/inference':>14} {'insn/MAC':>8} {'insn/step':>9} {'monitor flash B':>15} {'RAM+stack B':>11}")
        for image, r in result.items():
            if "flash_bytes" not in r:
                print(f"{image:<22} {'no':>5}")
                continue
            print(f"{image:<22} {'yes' if r['matches_host'] else 'NO':>5} {r['flash_bytes']:>8} {r['ram_bytes']:>6} "
                  f"{r['stack_peak_bytes']:>7} {r['instructions_per_inference']:>14} {r['instructions_per_mac']:>8} "
                  f"{r['instructions_per_step']:>9} {r.get('monitor_flash_bytes', '-'):>15} {r.get('monitor_ram_plus_stack_bytes', '-'):>11}")
        if kc:
            print(f"DSP int8 kernel (kernel-check on the M4): bit-exact {'yes' if kc.get('dsp_kernel_bit_exact') else 'NO'}, "
                  f"{kc.get('dsp_kernel_cases', 0)} layers, {kc.get('dsp_kernel_outputs_checked', 0)} outputs, "
                  f"{kc.get('dsp_kernel_mismatches', '?')} mismatches")
    for f in failed:
        print(f"mcu: {f}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
