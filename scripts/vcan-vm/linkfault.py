"""Link-fault episodes for the vcan VM (scripts/vcan-vm.sh), written on the host from the
recorded candump logs, so the damage and what it must cost are known before the guest runs.

usage: linkfault.py NORMAL_LOG FAULTY_LOG OUT_DIR

For each scenario NAME it writes OUT_DIR/NAME.play.log (what can-utils' canplayer plays in the
guest; log interface `clean` goes to vcan1, `lossy` to vcan2, both routed to vcan0 by cangw),
OUT_DIR/NAME.arrive.log (what must reach vcan0 after the gateway, in order: the harness runs
`firmware-sim offline` on it for the expected detector frames) and OUT_DIR/NAME.plan.json (the
frames played per interface, what the gateway must forward and drop, the link counters
firmware-sim must end with, the damaged steps and which frame each lacks).

- link-drop (the normal episode): the frames of steps 30-49 go out on vcan2, whose gateway
  rules forward everything but IMU node 2 (0x183) to vcan0 and send 0x183 to vcan3, an
  interface that is down, so cangw counts those 20 frames as dropped. Steps 30-49 lack node 2.
- link-reorder (the faulty episode, one interface, a forward-everything rule): every odd step
  is sent backwards (target first, step marker last: its other frames arrive early); every
  even step has IMU nodes 0 and 1 swapped; in steps 7, 17, ..., 97 one IMU frame is held back
  and sent after the next step's first frame (late: that step lacks it); steps 4, 14, ..., 94
  repeat their node-0 frame (duplicate); steps 2, 27, 52, 77 carry a frame of an id the link
  does not define (0x7F0) and step 50 a short node-0 frame (malformed).
Standard library only.
"""
import json
import pathlib
import sys

MARKER, IMU, TARGET = 0x080, (0x181, 0x182, 0x183, 0x184), 0x185
STEP_IDS = (MARKER, *IMU, TARGET)
DROP_WINDOW = range(30, 50)
DROP_NODE = 2


def read_steps(path):
    """The log's frames as steps: lists of (id, data hex) in step order, each checked."""
    steps = []
    for line in pathlib.Path(path).read_text().splitlines():
        parts = line.split()
        if len(parts) != 3:
            continue
        ident, data = parts[2].split("#", 1)
        ident = int(ident, 16)
        if ident == MARKER:
            steps.append([])
        if not steps:
            raise SystemExit(f"{path}: a frame before the first step marker: {line}")
        steps[-1].append((ident, data.upper()))
    for k, step in enumerate(steps):
        if sorted(i for i, _ in step) != sorted(STEP_IDS) or len({d[:2] for _, d in step}) != 1:
            raise SystemExit(f"{path}: step {k} is not one frame of each id with one counter: {step}")
    return steps


def write_log(path, frames):
    """candump -L lines, 1 ms apart (canplayer -t ignores the timestamps)."""
    with open(path, "w") as f:
        for n, (iface, ident, data) in enumerate(frames):
            f.write(f"({1700000000 + n // 1000}.{(n % 1000) * 1000:06d}) {iface} {ident:03X}#{data}\n")


def counters():
    return dict(accepted=0, duplicate=0, late=0, unknown_id=0, malformed=0, early=0,
                steps_complete=0, steps_degraded=0, frames_missing=0, steps_lost=0)


def link_drop(steps):
    play, arrive, c, damaged = [], [], counters(), {}
    per_iface = {"vcan1": 0, "vcan2": 0}
    forwarded = dropped = 0
    for k, step in enumerate(steps):
        lossy = k in DROP_WINDOW
        for ident, data in step:
            play.append(("lossy" if lossy else "clean", ident, data))
            per_iface["vcan2" if lossy else "vcan1"] += 1
            if lossy and ident == IMU[DROP_NODE]:
                dropped += 1
                continue
            forwarded += 1
            arrive.append(("vcan0", ident, data))
            c["accepted"] += 1
        if lossy:
            damaged[k] = 1 << DROP_NODE
            c["steps_degraded"] += 1
            c["frames_missing"] += 1
        else:
            c["steps_complete"] += 1
    return play, arrive, dict(played=per_iface, forwarded=forwarded, gateway_dropped=dropped,
                              link=c, damaged=damaged)


def link_reorder(steps):
    out, c, damaged = [], counters(), {}
    held = None  # (id, data) of the previous step, sent after this step's first frame
    for k, step in enumerate(steps):
        by_id = dict(step)
        m, t = (MARKER, by_id[MARKER]), (TARGET, by_id[TARGET])
        imu = [(i, by_id[i]) for i in IMU]
        extra_dup = k % 10 == 4
        if k % 2:
            order = [t, imu[3], imu[2], imu[1], imu[0], m]
        else:
            order = [m, imu[1], imu[0], imu[2], imu[3], t]
        hold = None
        if k % 10 == 7 and k + 1 < len(steps):
            hold = imu[(k // 10) % 4]
            order.remove(hold)
            damaged[k] = 1 << IMU.index(hold[0])
        seq = []
        for f in order:
            seq.append(f)
            if extra_dup and f == imu[0]:
                seq.append(f)
                c["duplicate"] += 1
        if held is not None:
            seq.insert(1, held)
            c["late"] += 1
        if k % 25 == 2:
            seq.insert(1, (0x7F0, f"{k:02X}A5"))
            c["unknown_id"] += 1
        if k == 50:
            seq.insert(1, (IMU[0], by_id[IMU[0]][:2]))
            c["malformed"] += 1
        mine = [f for f in order]  # this step's own frames, each accepted once
        c["accepted"] += len(mine)
        c["early"] += mine.index(m)
        if hold is None:
            c["steps_complete"] += 1
        else:
            c["steps_degraded"] += 1
            c["frames_missing"] += 1
        out.extend(seq)
        held = hold
    play = [("clean", i, d) for i, d in out]
    arrive = [("vcan0", i, d) for i, d in out]
    return play, arrive, dict(played={"vcan1": len(out), "vcan2": 0}, forwarded=len(out),
                              gateway_dropped=0, link=c, damaged=damaged)


def main():
    normal, faulty, out = sys.argv[1], sys.argv[2], pathlib.Path(sys.argv[3])
    for name, (play, arrive, plan) in (("link-drop", link_drop(read_steps(normal))),
                                       ("link-reorder", link_reorder(read_steps(faulty)))):
        write_log(out / f"{name}.play.log", play)
        write_log(out / f"{name}.arrive.log", arrive)
        plan["damaged"] = {str(k): v for k, v in plan["damaged"].items()}
        (out / f"{name}.plan.json").write_text(json.dumps(plan, indent=1))


if __name__ == "__main__":
    main()
