#!/usr/bin/env python3
"""Watch the monitor's output on the bus: decode detector and status frames with cantools from
can/avril.dbc and print them (text or JSON lines), optionally plotting the reward to an SVG.

    python tools/monitor.py                               # socketcand on 127.0.0.1:29536
    python tools/monitor.py --json --count 100
    python tools/monitor.py --plot reward.svg             # Ctrl-C to stop and write the plot
"""
import argparse
import json
import pathlib
import sys

import can
import cantools

ROOT = pathlib.Path(__file__).resolve().parents[1]
DETECTOR_OUTPUT, STATUS = 0x090, 0x7A0


def write_svg(path, rewards, windows, alarms, width=800, height=240):
    """A plain reward-trace plot (no plotting library needed)."""
    n = max(len(rewards), 2)
    x = lambda i: 40 + i * (width - 60) / (n - 1)
    y = lambda v: height - 30 - max(0.0, min(1.0, v)) * (height - 50)
    def line(vals, colour):
        pts = " ".join(f"{x(i):.1f},{y(v):.1f}" for i, v in enumerate(vals) if v is not None)
        return f'<polyline fill="none" stroke="{colour}" stroke-width="1.5" points="{pts}"/>'
    marks = "".join(f'<rect x="{x(i) - 2:.1f}" y="20" width="4" height="{height - 50}" fill="#fdd"/>'
                    for i, a in enumerate(alarms) if a)
    axes = (f'<line x1="40" y1="{y(0)}" x2="{width - 20}" y2="{y(0)}" stroke="black"/>'
            f'<line x1="40" y1="{y(0)}" x2="40" y2="{y(1)}" stroke="black"/>'
            f'<text x="5" y="{y(1) + 4}" font-size="11">1.0</text><text x="5" y="{y(0) + 4}" font-size="11">0.0</text>'
            f'<text x="{width / 2 - 80}" y="{height - 8}" font-size="12">control step (red: alarm)</text>')
    legend = ('<text x="60" y="15" font-size="12" fill="#1f77b4">reward R_AVRIL</text>'
              '<text x="200" y="15" font-size="12" fill="#d62728">window mean r_a</text>')
    svg = (f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}">'
           f'<rect width="100%" height="100%" fill="white"/>{marks}{axes}{legend}'
           f'{line(rewards, "#1f77b4")}{line(windows, "#d62728")}</svg>')
    pathlib.Path(path).write_text(svg)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--interface", default="socketcand", help="python-can interface (socketcand, socketcan)")
    p.add_argument("--channel", default="vcan0")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=29536)
    p.add_argument("--dbc", default=str(ROOT / "can" / "avril.dbc"), help="DBC describing the frames")
    p.add_argument("--json", action="store_true", help="one JSON object per frame")
    p.add_argument("--count", type=int, default=0, help="stop after this many detector frames (0: until Ctrl-C)")
    p.add_argument("--timeout", type=float, default=0, help="stop after this many idle seconds (0: never)")
    p.add_argument("--plot", help="write an SVG reward trace here on exit")
    args = p.parse_args(argv)
    try:
        db = cantools.database.load_file(args.dbc)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as e:
        print(f"error: cannot load {args.dbc}: {e}", file=sys.stderr)
        return 2
    try:
        if args.interface == "socketcand":
            bus = can.Bus(interface="socketcand", channel=args.channel, host=args.host, port=args.port)
        else:
            bus = can.Bus(interface=args.interface, channel=args.channel)
    except (OSError, can.CanError) as e:
        print(f"error: cannot open the bus ({args.interface} {args.channel}): {e}", file=sys.stderr)
        return 2
    rewards, windows, alarms, seen = [], [], [], 0
    try:
        while args.count == 0 or seen < args.count:
            msg = bus.recv(args.timeout or None)
            if msg is None:
                break
            if msg.arbitration_id not in (DETECTOR_OUTPUT, STATUS):
                continue
            try:
                sig = db.decode_message(msg.arbitration_id, msg.data)
            except Exception as e:  # a malformed frame must not stop the monitor
                print(f"warning: undecodable frame {msg.arbitration_id:03X}#{msg.data.hex()}: {e}", file=sys.stderr)
                continue
            record = {"id": msg.arbitration_id, **{k: (str(v) if not isinstance(v, (int, float)) else v)
                                                  for k, v in sig.items()}}
            if msg.arbitration_id == DETECTOR_OUTPUT:
                seen += 1
                rewards.append(sig["Reward"] if sig["RewardValid"] else None)
                windows.append(sig["WindowMean"] if sig["WindowValid"] else None)
                alarms.append(str(sig["State"]) == "Alarm")
            if args.json:
                print(json.dumps(record), flush=True)
            elif msg.arbitration_id == DETECTOR_OUTPUT:
                print(f"step {sig['Counter']:3d}  {str(sig['State']):9s}  reward {sig['Reward']:.4f}  "
                      f"window {sig['WindowMean']:.4f}  latched {sig['AlarmLatched']}", flush=True)
            else:
                print(f"status model {sig['ModelId']:#06x}  bad {sig['BadFrames']}  missing {sig['MissingFrames']}  "
                      f"late {sig['LateFrames']}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        bus.shutdown()
        if args.plot:
            write_svg(args.plot, rewards, windows, alarms)
            print(f"wrote {args.plot}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
