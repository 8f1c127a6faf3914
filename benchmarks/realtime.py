#!/usr/bin/env python3
"""Real-time loop benchmark: runs `mluas-server serve` in real time for DURATION seconds while a
client polls GET /api/v1/state at 100 Hz, then (optionally) loads /api/v1/state with wrk, and
prints the loop's own figures: tick lateness p50/p99/max, overruns, real-time factor over the
window, and the server's CPU use. Standard library only.

    cargo build --release && python3 benchmarks/realtime.py [--duration 60] [--wrk 10]

Targets (issue 4): p99 <= 200 us, max <= 2 ms, RTF 1.000 +- 0.001, CPU < 5 % of a core.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BINARY = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))
TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def get_state(url: str) -> dict:
    with urllib.request.urlopen(f"{url}/api/v1/state", timeout=5) as r:
        return json.load(r)


def poll(url: str, hz: float, stop: threading.Event, counts: dict) -> None:
    period, next_t = 1.0 / hz, time.monotonic()
    while not stop.is_set():
        get_state(url)
        counts["polls"] += 1
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))


def window(url: str, pid: int, seconds: float, hz: float) -> dict:
    counts = {"polls": 0}
    stop = threading.Event()
    s0, c0, w0 = get_state(url)["loop_stats"], cpu_seconds(pid), time.monotonic()
    poller = threading.Thread(target=poll, args=(url, hz, stop, counts), daemon=True)
    poller.start()
    time.sleep(seconds)
    stop.set()
    poller.join()
    s1, c1, w1 = get_state(url)["loop_stats"], cpu_seconds(pid), time.monotonic()
    return {
        "rtf": (s1["sim_time"] - s0["sim_time"]) / (s1["wall_time"] - s0["wall_time"]),
        "cpu_percent": 100.0 * (c1 - c0) / (w1 - w0),
        "overruns": s1["overruns"] - s0["overruns"],
        "steps": s1["steps"] - s0["steps"],
        "polls": counts["polls"],
        "lateness": s1["lateness"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=60.0, help="real-time window, s")
    ap.add_argument("--hz", type=float, default=100.0, help="state polling rate")
    ap.add_argument("--wrk", type=float, default=10.0, help="seconds of wrk load afterwards (0: skip)")
    ap.add_argument("--port", type=int, default=18080)
    args = ap.parse_args()
    url = f"http://127.0.0.1:{args.port}"
    proc = subprocess.Popen([str(BINARY), "serve", "--http-listen", f"127.0.0.1:{args.port}"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        json.loads(proc.stdout.readline())
        time.sleep(1.0)  # let start-up settle
        w = window(url, proc.pid, args.duration, args.hz)
        lat = w["lateness"]
        print(f"real time, {args.duration:.0f} s, polling /api/v1/state at {args.hz:.0f} Hz ({w['polls']} polls):")
        print(f"  tick lateness p50 {lat['p50_us']:.0f} us, p99 {lat['p99_us']:.0f} us, max {lat['max_us']:.0f} us "
              "(since start; 1 us buckets below 10 ms, 1 ms buckets to 1 s)")
        print(f"  overruns {w['overruns']} of {w['steps']} steps; RTF over the window {w['rtf']:.5f}; "
              f"server CPU {w['cpu_percent']:.1f} % of a core")
        if args.wrk > 0 and shutil.which("wrk"):
            c0, s0 = cpu_seconds(proc.pid), get_state(url)["loop_stats"]
            out = subprocess.run(["wrk", "-t1", "-c8", f"-d{args.wrk:.0f}s", f"{url}/api/v1/state"],
                                 capture_output=True, text=True).stdout
            s1 = get_state(url)["loop_stats"]
            rps = next((line.split()[1] for line in out.splitlines() if line.startswith("Requests/sec")), "?")
            rtf = (s1["sim_time"] - s0["sim_time"]) / (s1["wall_time"] - s0["wall_time"])
            print(f"wrk -t1 -c8 {args.wrk:.0f} s on /api/v1/state: {rps} requests/s; during it: "
                  f"overruns {s1['overruns'] - s0['overruns']}, RTF {rtf:.5f}, "
                  f"lateness max so far {s1['lateness']['max_us']:.0f} us, "
                  f"server CPU {100 * (cpu_seconds(proc.pid) - c0) / args.wrk:.0f} %")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=5)


if __name__ == "__main__":
    main()
