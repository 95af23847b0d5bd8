"""Judges the vcan VM's serial console (scripts/vcan-vm.sh): the detector frames can-utils'
candump captured on the guest's vcan0 against `firmware-sim offline` on the same log and blob,
byte for byte; the alarms (the rule of tools/tests/test_e2e_trained.py); interface loss.

usage: check.py SERIAL_LOG EXPECTED_DIR   (EXPECTED_DIR/{normal,faulty}.offline.json, .log)
Prints one line per check and exits 1 on any failure. Standard library only.
"""
import base64
import json
import pathlib
import re
import sys

INJECTION_STEP = 3
HORIZON = 3
LOSS_DEADLINE_CS = 300  # interface loss must end the run within 3 s


def parse_console(text):
    blocks, facts, cur, buf = {}, [], None, []
    for raw in text.splitlines():
        line = raw.strip("\r\n ")
        if cur is not None:
            if line == f"@@END {cur}":
                blocks[cur] = base64.b64decode("".join(buf)).decode(errors="replace")
                cur, buf = None, []
            elif re.fullmatch(r"[A-Za-z0-9+/=]*", line):
                buf.append(line)
            continue  # anything else inside a block is console noise
        if line.startswith("@@BEGIN "):
            cur = line.split(" ", 1)[1]
        elif line.startswith("@@ "):
            facts.append(line[3:])
    return blocks, facts


def first_alarm(states):
    return next((i for i, s in enumerate(states) if s == "Alarm"), None)


def captured_data(cap):
    # candump -L: "(1700000000.000000) vcan0 090#0011223344556677"
    out = []
    for line in cap.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[2].upper().startswith("090#"):
            out.append(parts[2][4:].upper())
    return out


def stopped(fw_text):
    for line in fw_text.splitlines():
        try:
            v = json.loads(line)
        except ValueError:
            continue
        if v.get("event") == "stopped":
            return v
    return None


def main():
    console = pathlib.Path(sys.argv[1]).read_text(errors="replace")
    expected_dir = pathlib.Path(sys.argv[2])
    blocks, facts = parse_console(console)
    failures = []

    def check(ok, what):
        print(("ok   " if ok else "FAIL ") + what)
        if not ok:
            failures.append(what)

    check("DONE" in facts, "the guest ran to the end of its scenarios")
    for f in facts:
        if f.startswith("FAIL"):
            check(False, f"guest: {f}")
        elif f.startswith(("boot_cs", "guest_uptime_cs", "vcan0 up", "sender", "pycan absent")):
            print(f"     guest: {f}")

    for ep in ("normal", "faulty"):
        expected = [json.loads(l) for l in (expected_dir / f"{ep}.offline.json").read_text().splitlines()]
        want = [e["data"] for e in expected]
        alarm = first_alarm([e["state"] for e in expected])
        sent = sum(1 for l in (expected_dir / f"{ep}.log").read_text().splitlines() if l.strip())
        if ep == "normal":
            check(alarm is None, f"{ep}: offline detector raises no alarm ({len(want)} frames)")
        else:
            check(alarm is not None and INJECTION_STEP <= alarm < INJECTION_STEP + HORIZON,
                  f"{ep}: offline alarm at step {alarm} (fault from step {INJECTION_STEP}, within {HORIZON})")
        pycan = not any(f.startswith("pycan absent") for f in facts)
        for sender in ("player", "stream") + (("pycan",) if pycan else ()):
            name = f"{sender}-{ep}"
            cap = blocks.get(f"{name}.cap")
            if cap is None:
                check(False, f"{name}: no capture came back")
                continue
            got = captured_data(cap)
            same = got == want
            detail = ""
            if not same:
                k = next((i for i, (a, b) in enumerate(zip(got, want)) if a != b), min(len(got), len(want)))
                detail = f"; first difference at frame {k}"
            check(same, f"{name}: candump captured {len(got)} detector frames, offline {len(want)}, "
                        f"{'byte-identical' if same else 'DIFFERENT'}{detail}")
            rc = next((f.split()[2] for f in facts if f.startswith(f"rc {name} ")), None)
            s = stopped(blocks.get(f"{name}.fw", ""))
            check(rc == "0" and s is not None, f"{name}: firmware-sim stopped on SIGINT with rc {rc} and its counters")
            if s is not None:
                link, fw, mon = s["link"], s["firmware"], s["monitor"]
                print(f"     {name}: {sent} sensor frames sent, link accepted {link['accepted']}, "
                      f"steps complete {link['steps_complete']} degraded {link['steps_degraded']} lost {link['steps_lost']}, "
                      f"frames missing {link['frames_missing']}, alarms raised {mon['alarms_raised']}, "
                      f"detector frames sent {fw.get('detector_frames_sent')}, rx overflow {fw.get('rx_overflow')}")
                check(link["accepted"] == sent and link["steps_degraded"] == 0 and link["frames_missing"] == 0,
                      f"{name}: every one of the {sent} sensor frames accepted, no step degraded")
                check((mon["alarms_raised"] == 0) == (alarm is None),
                      f"{name}: {mon['alarms_raised']} alarm(s) raised online")

    for name in ("loss-busy", "loss-idle"):
        exited = next((f.split() for f in facts if f.startswith(f"loss {name} exited_rc")), None)
        hung = next((f for f in facts if f.startswith(f"loss {name} still_running")), None)
        err = blocks.get(f"{name}.fw.err", "").strip().splitlines()
        last = err[-1] if err else "(nothing on stderr)"
        if exited is not None:
            rc, cs = int(exited[3]), int(exited[5])
            check(rc != 0 and "vcan0" in last and cs <= LOSS_DEADLINE_CS,
                  f"{name}: vcan0 down ended firmware-sim after {cs * 10} ms with rc {rc}: {last}")
        else:
            after = [f for f in facts if f.startswith(f"loss {name} ")]
            check(False, f"{name}: firmware-sim still running after vcan0 went down ({hung}); "
                         f"{'; '.join(after)}; stderr: {last}")

    # c. reported only: does firmware-sim account for a flood it could not keep up with?
    s = stopped(blocks.get("burst.fw", ""))
    burst = next((f.split() for f in facts if f.startswith("burst sent ")), None)
    sent = int(burst[2]) if burst else None
    backlog = burst[4] if burst and len(burst) > 4 else "?"
    if s is not None and sent is not None:
        link = s["link"]
        seen = sum(link[k] for k in ("accepted", "duplicate", "late", "unknown_id", "malformed", "ignored", "early"))
        over = s["firmware"].get("rx_overflow", 0)
        lost = sent - link["unknown_id"]
        print(f"note burst: cangen sent {sent} frames of an unused ID at the default socket buffer; "
              f"firmware-sim counted unknown_id {link['unknown_id']} (all frames seen {seen}), rx overflow {over}"
              + f", kernel backlog drops {backlog}"
              + (f": {lost} frames lost in the kernel before firmware-sim read them appear in no counter of its"
                 if lost > over else ": every frame accounted"))
    else:
        print("note burst: no result came back")
    phases = [f.split() for f in facts if f.startswith("phase ")]
    if phases:
        print("     guest timeline (s since boot): " + ", ".join(
            f"{p[1]} {p[2].replace('_cs', '')} {int(p[3]) / 100:.1f}" for p in phases))

    print(f"{len(failures)} failure(s)" if failures else "all vcan VM checks passed")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
