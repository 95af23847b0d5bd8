#!/usr/bin/env python3
"""python-can against firmware-sim's socketcand server: sensor frames/s with zero loss, and
last-frame-to-detector-frame latency (p50, p99), printed as JSON.

    python tools/bench_python.py --firmware target/release/firmware-sim --blob model.blob

It starts the firmware itself on a free loopback port. The step frames come from a candump log
(`--log`, e.g. the one `firmware-sim`'s e2e fixture or `sim-host run --candump` writes).
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

import logging

import can

# python-can logs a warning for every read that ends inside a message: normal on a busy stream.
logging.getLogger("can.interfaces.socketcand.socketcand").setLevel(logging.ERROR)

DETECTOR_OUTPUT = 0x090


def start_firmware(binary, blob):
    proc = subprocess.Popen([binary, "run", "--blob", blob, "--bus", "socketcand://127.0.0.1:0", "--json"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    event = json.loads(proc.stdout.readline())
    host, port = event["addr"].rsplit(":", 1)
    return proc, host, int(port)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--firmware", default="target/release/firmware-sim", help="firmware-sim binary")
    p.add_argument("--blob", required=True, help="detector blob")
    p.add_argument("--log", required=True, help="candump log of whole steps (6 frames each)")
    p.add_argument("--repeat", type=int, default=50, help="times the log is sent for the throughput figure")
    p.add_argument("--latency-steps", type=int, default=300)
    args = p.parse_args(argv)
    frames = list(can.LogReader(args.log))
    if len(frames) < 6 or not os.path.exists(args.firmware):
        print("error: need a log of whole steps and a built firmware-sim", file=sys.stderr)
        return 2
    proc, host, port = start_firmware(args.firmware, args.blob)
    try:
        # tcp_tune sets TCP_NODELAY: without it Nagle's algorithm holds a step's last frame back
        # until the previous write is acknowledged (a 40 ms delayed ACK on Linux).
        sensor = can.Bus(interface="socketcand", channel="vcan0", host=host, port=port, tcp_tune=True)
        listener = can.Bus(interface="socketcand", channel="vcan0", host=host, port=port, tcp_tune=True)
        counts = {"sensor": 0, "detector": 0}
        done = threading.Event()

        def drain(want):
            last = time.time()
            while counts["sensor"] + counts["detector"] < want and time.time() - last < 2:
                m = listener.recv(0.2)
                if m is None or m.arbitration_id == 0x7A0:  # status frames keep coming: not progress
                    continue
                last = time.time()
                if m.arbitration_id == DETECTOR_OUTPUT:
                    counts["detector"] += 1
                else:
                    counts["sensor"] += 1
            done.set()

        sent = len(frames) * args.repeat
        t = threading.Thread(target=drain, args=(sent + sent // 6,))
        t.start()
        start = time.perf_counter()
        # Every sensor frame carries the step counter in byte 0: advance it on each repetition,
        # or the monitor rightly drops the repeated steps as late.
        steps_per_log = len(frames) // 6
        for rep in range(args.repeat):
            for m in frames:
                data = bytearray(m.data)
                data[0] = (data[0] + rep * steps_per_log) % 256
                sensor.send(can.Message(arbitration_id=m.arbitration_id, data=data, is_extended_id=False))
        send_time = time.perf_counter() - start
        t.join()
        # Latency: one step at a time.
        lat = []
        for i in range(args.latency_steps):
            counter = (steps_per_log * args.repeat + i) % 256
            step = []
            for m in frames[:6]:
                data = bytearray(m.data)
                data[0] = counter
                step.append(can.Message(arbitration_id=m.arbitration_id, data=data, is_extended_id=False))
            for m in step[:5]:
                sensor.send(m)
            t0 = time.perf_counter()
            sensor.send(step[5])
            deadline = t0 + 2
            while time.perf_counter() < deadline:
                m = listener.recv(0.5)
                if m is not None and m.arbitration_id == DETECTOR_OUTPUT and m.data[0] == counter:
                    lat.append((time.perf_counter() - t0) * 1e6)
                    break
            time.sleep(0.002)
        lat.sort()
        pct = lambda q: lat[min(len(lat) - 1, round((len(lat) - 1) * q))] if lat else float("nan")
        report = {  # noqa: the firmware's own counters are added after it stops
            "client": "python-can " + can.__version__, "frames_sent": sent, "frames_received": counts["sensor"],
            "detector_frames": counts["detector"], "frames_per_second": sent / send_time,
            "lossless": counts["sensor"] == sent and counts["detector"] == sent // 6, "latency_steps": len(lat),
            "latency_p50_us": pct(0.5), "latency_p99_us": pct(0.99), "cores": os.cpu_count(),
        }
        sensor.shutdown()
        listener.shutdown()
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=10)
    stopped = json.loads(out.strip().splitlines()[-1])
    report["firmware"] = stopped["firmware"]
    print(json.dumps(report, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
