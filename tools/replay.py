#!/usr/bin/env python3
"""Replay a candump .log onto a CAN bus: firmware-sim's socketcand server or a SocketCAN interface.

    python tools/replay.py episode.log                                  # socketcand on 127.0.0.1:29536
    python tools/replay.py --interface socketcan --channel vcan0 episode.log
    python tools/replay.py --fast episode.log                           # ignore the log's timing

The same as `python -m can.player -i socketcand -c vcan0 --bus-kwargs host=127.0.0.1 port=29536 -- episode.log`,
with the project's defaults and a count of what was sent.
"""
import argparse
import sys
import time

import can


def open_bus(args) -> can.BusABC:
    if args.interface == "socketcand":
        return can.Bus(interface="socketcand", channel=args.channel, host=args.host, port=args.port)
    return can.Bus(interface=args.interface, channel=args.channel)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="candump .log file (python-can's LogReader reads it)")
    p.add_argument("--interface", default="socketcand", help="python-can interface (socketcand, socketcan)")
    p.add_argument("--channel", default="vcan0", help="bus channel (default vcan0)")
    p.add_argument("--host", default="127.0.0.1", help="socketcand host")
    p.add_argument("--port", type=int, default=29536, help="socketcand port")
    p.add_argument("--fast", action="store_true", help="send as fast as possible instead of at the log's timing")
    args = p.parse_args(argv)
    try:
        reader = can.LogReader(args.log)
    except (OSError, ValueError) as e:
        print(f"error: cannot read {args.log}: {e}", file=sys.stderr)
        return 2
    try:
        bus = open_bus(args)
    except (OSError, can.CanError) as e:
        print(f"error: cannot open the bus ({args.interface} {args.channel}): {e}", file=sys.stderr)
        return 2
    sent = 0
    start = time.monotonic()
    first = None
    try:
        for msg in reader:
            if not args.fast:
                first = msg.timestamp if first is None else first
                delay = (msg.timestamp - first) - (time.monotonic() - start)
                if delay > 0:
                    time.sleep(delay)
            bus.send(msg)
            sent += 1
    finally:
        # This client never reads the frames the bus sends it; closing with them unread makes the
        # kernel reset the connection, which can discard our last frames before the server has
        # read them. Give the server a moment to read everything first.
        time.sleep(0.5)
        bus.shutdown()
    print(f"sent {sent} frames in {time.monotonic() - start:.3f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
