"""Judges the vcan VM's serial console (scripts/vcan-vm.sh): the detector frames can-utils'
candump captured on the guest's vcan0 against `firmware-sim offline` on the same log and blob,
byte for byte; the alarms (the rule of tools/tests/test_e2e_trained.py); link faults through
the kernel's CAN gateway, every frame accounted; the pytest run of test_e2e_trained.py's
SocketCAN case; interface loss; every frame of an overload accounted.

usage: check.py SERIAL_LOG EXPECTED_DIR   (EXPECTED_DIR/{normal,faulty}.offline.json, .log;
                                           link-{drop,reorder}.offline.json, .plan.json)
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
DEGRADED = 3  # detector frame state (flags bits 0-1)
ALARM = 2
# The link counters each pushed frame lands in exactly one of (detector-core's LinkCounters).
LINK_KINDS = ("accepted", "duplicate", "late", "unknown_id", "malformed", "ignored")
GW_RULE = re.compile(r"-s (\S+) -d (\S+)(.*?)#\s*(\d+) handled (\d+) dropped (\d+) deleted")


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


def fact(facts, prefix):
    """The words of the first fact starting with `prefix`, or None."""
    return next((f.split() for f in facts if f.startswith(prefix)), None)


def received_on_vcan0(s):
    """Every frame firmware-sim's receive socket got, by where it ended: processed (the link
    counters), dropped by its queue, dropped by the kernel on its socket, unread at the stop."""
    link, fw = s["link"], s["firmware"]
    parts = {k: link[k] for k in LINK_KINDS}
    for k in ("rx_overflow", "kernel_dropped", "rx_unread_at_stop"):
        parts[k] = fw.get(k)
    return parts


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
        elif f.startswith(("boot_cs", "guest_uptime_cs", "vcan0 up", "sender", "pycan absent", "pytest absent",
                           "bus ", "pytest rc")):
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
        for sender in ("player", "stream") + (("pycan",) if pycan and ep == "normal" else ()):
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

    # d. link faults through the kernel's CAN gateway: every frame accounted.
    for name in ("link-drop", "link-reorder"):
        plan = json.loads((expected_dir / f"{name}.plan.json").read_text())
        expected = [json.loads(l) for l in (expected_dir / f"{name}.offline.json").read_text().splitlines()]
        want = [e["data"] for e in expected]
        cap = blocks.get(f"{name}.cap")
        s = stopped(blocks.get(f"{name}.fw", ""))
        rc = fact(facts, f"rc {name} ")
        check(rc is not None and rc[2] == "0" and s is not None,
              f"{name}: firmware-sim stopped on SIGINT with rc {rc[2] if rc else None} and its counters")
        if cap is None or s is None:
            check(False, f"{name}: no capture or no counters came back")
            continue
        got = captured_data(cap)
        same = got == want
        check(same, f"{name}: candump captured {len(got)} detector frames, offline on the frames that must "
                    f"reach vcan0 {len(want)}, {'byte-identical' if same else 'DIFFERENT'}")
        played = sum(plan["played"].values())
        sender = fact(facts, f"sender {name} ")
        bus = fact(facts, f"bus {name} ")
        check(sender is not None and sender[3] == "0" and int(sender[5]) == played,
              f"{name}: canplayer played the {played} frames (rc {sender[3] if sender else None})")
        tx = {k.replace("_tx", ""): int(v) for k, v in zip(bus[2::2], bus[3::2])} if bus else {}
        check(all(tx.get(i) == n for i, n in plan["played"].items()),
              f"{name}: sent on the sensor side {', '.join(f'{i} {tx.get(i)}' for i in plan['played'])} "
              f"(tx_packets), the plan {', '.join(f'{i} {n}' for i, n in plan['played'].items())}")
        rules = [m.groups() for m in map(GW_RULE.search, blocks.get(f"{name}.gw", "").splitlines()) if m]
        for src, dst, opts, h, dr, de in rules:
            print(f"     {name}: cangw {src} -> {dst}{opts.rstrip()}: handled {h} dropped {dr} deleted {de}")
        handled = sum(int(r[3]) for r in rules if r[1] == "vcan0")
        gw_dropped = sum(int(r[4]) for r in rules)
        gw_deleted = sum(int(r[5]) for r in rules)
        gw_seen = sum(int(r[3]) + int(r[4]) + int(r[5]) for r in rules)
        check(bool(rules) and gw_seen == played and handled == plan["forwarded"]
              and gw_dropped == plan["gateway_dropped"] and gw_deleted == 0,
              f"{name}: gateway: {played} played = {handled} forwarded to vcan0 + {gw_dropped} dropped "
              f"+ {gw_deleted} deleted (plan: {plan['forwarded']} forwarded, {plan['gateway_dropped']} dropped)")
        link, fw = s["link"], s["firmware"]
        own = fw["detector_frames_sent"] + fw["status_frames_sent"]
        on_bus = tx.get("vcan0")
        check(on_bus == handled + own,
              f"{name}: vcan0 carried {on_bus} frames = {handled} from the gateway + {own} of firmware-sim's own "
              f"({fw['detector_frames_sent']} detector, {fw['status_frames_sent']} status)")
        parts = received_on_vcan0(s)
        total = sum(v for v in parts.values() if v is not None)
        check(None not in parts.values() and total == on_bus and fw["frames_received"] == sum(link[k] for k in LINK_KINDS),
              f"{name}: all {on_bus} accounted by firmware-sim: "
              + ", ".join(f"{k} {v}" for k, v in parts.items()))
        wrong = {k: (link.get(k), v) for k, v in plan["link"].items() if link.get(k) != v}
        check(not wrong, f"{name}: link counters as the plan says ("
              + ", ".join(f"{k} {v}" for k, v in plan["link"].items() if v)
              + (f"); differ (got, want): {wrong}" if wrong else ")"))
        check(link["ignored"] <= own,
              f"{name}: ignored {link['ignored']} are firmware-sim's own frames read back (at most {own})")
        frames = [bytes.fromhex(d) for d in got]
        damaged = {int(k): v for k, v in plan["damaged"].items()}
        bad = [k for k, f in enumerate(frames) if k in damaged and not (f[5] & 3 == DEGRADED and f[6] & damaged[k])]
        bad += [k for k, f in enumerate(frames) if k not in damaged and f[5] & 3 == DEGRADED]
        check(len(frames) == len(want) and all(f[0] == k % 256 for k, f in enumerate(frames)) and not bad,
              f"{name}: the {len(damaged)} damaged steps' detector frames are Degraded with the missing frame's "
              f"bit (steps {sorted(damaged)[:3]}…), no other step degraded" + (f"; wrong at steps {bad}" if bad else ""))
        alarm = next((k for k, f in enumerate(frames) if f[5] & 3 == ALARM), None)
        if name == "link-drop":
            check(alarm is None and s["monitor"]["alarms_raised"] == 0,
                  f"{name}: no alarm on the normal episode with node 2 lost for {len(damaged)} steps")
        else:
            check(alarm is not None and INJECTION_STEP <= alarm < INJECTION_STEP + HORIZON,
                  f"{name}: alarm at step {alarm} (fault from step {INJECTION_STEP}, within {HORIZON})")

    # e. tools/tests/test_e2e_trained.py's SocketCAN case under pytest in the guest.
    py = fact(facts, "pytest rc ")
    if py is None:
        absent = next((f for f in facts if f.startswith(("pytest absent", "pycan absent"))), None)
        if absent is None:
            check(False, "pytest: not run, and the guest gave no reason")
        else:
            print(f"note pytest: not run ({absent})")
    else:
        out = blocks.get("pytest.txt", "")
        summary = next((l for l in reversed(out.strip().splitlines()) if " in " in l and ("passed" in l or "failed" in l
                                                                                            or "skipped" in l or "error" in l)), "")
        ok = py[2] == "0" and re.search(r"\b1 passed\b", summary) and not re.search(r"skipped|failed|error", summary)
        check(bool(ok), f"pytest tools/tests/test_e2e_trained.py::test_trained_detector_end_to_end[socketcan] in the guest: "
                        f"rc {py[2]}, {summary.strip('= ') or '(no summary)'} ({int(py[4]) / 100:.1f} s, {' '.join(py[5:])})")
        if not ok:
            print("\n".join("     | " + l for l in out.splitlines()[-30:]))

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

    # c. every frame of a flood accounted: on vcan0 = firmware-sim's counters + backlog drops.
    s = stopped(blocks.get("burst.fw", ""))
    burst = fact(facts, "burst sent ")
    if s is not None and burst is not None and len(burst) >= 7:
        sent, backlog, on_bus = int(burst[2]), int(burst[4]), int(burst[6])
        fw = s["firmware"]
        own = fw["detector_frames_sent"] + fw["status_frames_sent"]
        check(on_bus == sent + own, f"burst: vcan0 carried {on_bus} frames = cangen's {sent} + firmware-sim's own {own}")
        parts = received_on_vcan0(s)
        total = sum(v for v in parts.values() if v is not None) + backlog
        check(None not in parts.values() and total == on_bus,
              f"burst: all {on_bus} accounted at the default socket buffer: "
              + ", ".join(f"{k} {v}" for k, v in parts.items() if v) + f", kernel input backlog drops {backlog}"
              + ("" if total == on_bus else f"; {on_bus - total} in no counter"))
    else:
        check(False, "burst: no result came back")
    phases = [f.split() for f in facts if f.startswith("phase ")]
    if phases:
        print("     guest timeline (s since boot): " + ", ".join(
            f"{p[1]} {p[2].replace('_cs', '')} {int(p[3]) / 100:.1f}" for p in phases))

    print(f"{len(failures)} failure(s)" if failures else "all vcan VM checks passed")
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
