#!/usr/bin/env python3
"""Foxglove view cost benchmark: does a Foxglove client move the real-time loop more than ten
dashboards do?

One `mluas-server serve --foxglove` in real time, measured side by side in one run, three phases of
SECONDS each: idle (this script's one poll a second), ten dashboards open (as
`benchmarks/dashboards.py` opens them: the page's files, its mission, one event stream at 25 Hz
each), then those closed and one Foxglove client subscribed to every topic at the view's default
50 Hz, reading all it is sent (the tests' own client of the protocol,
tests/python/foxglove_helpers.py). Printed per phase: the real-time factor of each second (min and
max), the overrun rate and the lateness p99; for the Foxglove phase, the messages and bytes a
second it received.

    cargo build --release --bin mluas-server
    target/test-venv/bin/python benchmarks/foxglove.py [--seconds 30]

Target (issue 29): with a Foxglove client, every second's RTF within 0.1 % of 1, and overruns no
worse than with ten dashboards.
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from dashboards import DASHBOARDS, RATE_HZ, open_page
from load import BINARY, phase, sse_reader

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "python"))
from foxglove_helpers import Foxglove  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def report(name: str, p: dict) -> None:
    print(f"{name}: RTF per second {p['rtf_min']:.5f}..{p['rtf_max']:.5f}, overruns {p['overruns']} of "
          f"{p['ticks']} ticks ({100 * p['overrun_rate']:.3f} %), lateness p99 since start {p['p99_us']:.0f} us")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=int, default=30, help="seconds measured in each phase")
    args = ap.parse_args()
    ws = f"127.0.0.1:{free_port()}"
    proc = subprocess.Popen([str(BINARY), "serve", "--http-listen", "127.0.0.1:0", "--no-zenoh", "--no-mavlink",
                             "--foxglove", ws], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = json.loads(proc.stdout.readline())["http"]
        time.sleep(2)  # past the start
        idle = phase(url, args.seconds)
        for _ in range(DASHBOARDS):
            open_page(url)
        stop, counts = threading.Event(), [0] * DASHBOARDS
        for k in range(DASHBOARDS):
            threading.Thread(target=sse_reader, args=(url, stop, counts, k, RATE_HZ), daemon=True).start()
        time.sleep(1)
        dashboards = phase(url, args.seconds)
        stop.set()
        time.sleep(1.5)  # the streams closed
        fg = Foxglove(f"ws://{ws}")
        fg.subscribe(*fg.channels)
        done, received = threading.Event(), {}

        def read() -> None:
            while not done.is_set():
                fg.read_for(0.2)
            received["messages"] = sum(len(v) for v in fg.messages.values())
            received["bytes"] = sum(len(p) for v in fg.messages.values() for _, p in v)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        time.sleep(1)
        foxglove = phase(url, args.seconds)
        done.set()
        reader.join(5)
        fg.close()
        report("idle", idle)
        report(f"{DASHBOARDS} dashboards", dashboards)
        report("1 Foxglove client, every topic", foxglove)
        seconds = args.seconds + 1
        print(f"the Foxglove client received {received['messages'] / seconds:.0f} messages/s, "
              f"{received['bytes'] / seconds / 1024:.0f} KiB/s")
        worst = max(abs(foxglove["rtf_min"] - 1), abs(foxglove["rtf_max"] - 1))
        verdict = "met" if worst <= 1e-3 and foxglove["overrun_rate"] <= max(dashboards["overrun_rate"], 1e-4) else "NOT met"
        print(f"target (RTF within 0.1 % each second, overruns no worse than ten dashboards): {verdict}")
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    main()
