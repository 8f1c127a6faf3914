#!/usr/bin/env python3
"""Load benchmark: does the real-time loop keep real time while HTTP and streams are hammered?

One `mluas-server serve` in real time, measured side by side in one run: first IDLE seconds with
nothing but this script's one poll a second, then LOAD seconds of `wrk -c64` on GET /api/v1/state
together with 200 SSE streams of `GET /api/v1/events?rate=100` (the server allows 256 streams
for this run). Every second the loop's own counters are read; printed per phase: the real-time
factor of each second (min and max: sim seconds the loop advanced over wall seconds it ran, both
as the loop measures them), the overrun rate (ticks that started more than one period late, per
tick), the HTTP rate wrk reached and the SSE events received. Standard library and wrk (Debian).

    cargo build --release --bin mluas-server && python3 benchmarks/load.py [--idle 20] [--load 20]

Target (issue 13): under load, every second's RTF within 0.1 % of 1, and an overrun rate at most
2x the idle one.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BINARY = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))
STREAMS = 200


def loop_stats(url: str) -> dict:
    with urllib.request.urlopen(f"{url}/api/v1/state", timeout=5) as r:
        return json.load(r)["loop_stats"]


def read_events(url: str, rate: float, stop: threading.Event, on_lines) -> None:
    """Reads `GET /api/v1/events?rate=RATE` until `stop` or the server closes it, handing each block
    of whole lines to `on_lines` (bytes). Connection errors are the caller's."""
    host, port = url.removeprefix("http://").split(":")
    with socket.create_connection((host, int(port)), timeout=10) as s:
        s.sendall(f"GET /api/v1/events?rate={rate:g} HTTP/1.1\r\nHost: x\r\nAccept: text/event-stream\r\n\r\n".encode())
        s.settimeout(1)
        buf = b""
        while not stop.is_set():
            try:
                chunk = s.recv(65536)
            except socket.timeout:
                continue
            if not chunk:
                return
            buf += chunk
            end = buf.rfind(b"\n") + 1
            if end:
                on_lines(buf[:end])
                buf = buf[end:]


def sse_reader(url: str, stop: threading.Event, counts: list, k: int, rate: float = 100) -> None:
    """One event stream at `rate` Hz, read until `stop`; counts its events in `counts[k]`."""

    def count(lines: bytes) -> None:
        counts[k] += lines.count(b"event: ")

    read_events(url, rate, stop, count)


def phase(url: str, seconds: int) -> dict:
    """The loop's figures for each second of the next `seconds`."""
    rtfs, prev = [], loop_stats(url)
    first = prev
    for _ in range(seconds):
        time.sleep(1.0)
        s = loop_stats(url)
        dw = s["wall_time"] - prev["wall_time"]
        if dw > 0:
            rtfs.append((s["sim_time"] - prev["sim_time"]) / dw)
        prev = s
    ticks = prev["steps"] - first["steps"]
    return {"rtf_min": min(rtfs), "rtf_max": max(rtfs), "ticks": ticks,
            "overruns": prev["overruns"] - first["overruns"],
            "overrun_rate": (prev["overruns"] - first["overruns"]) / max(ticks, 1), "p99_us": prev["lateness"]["p99_us"]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--idle", type=int, default=20, help="seconds measured idle")
    ap.add_argument("--load", type=int, default=20, help="seconds measured under load")
    args = ap.parse_args()
    if not shutil.which("wrk"):
        raise SystemExit("wrk is needed (Debian: apt-get install wrk)")
    cfg = Path(tempfile.mkdtemp()) / "load.toml"
    cfg.write_text("[http]\nmax_event_streams = 256\nmax_connections = 512\n")
    proc = subprocess.Popen([str(BINARY), "serve", "--config", str(cfg), "--http-listen", "127.0.0.1:0", "--no-zenoh",
                             "--no-mavlink"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        url = json.loads(proc.stdout.readline())["http"]
        time.sleep(2)  # past the start
        idle = phase(url, args.idle)
        stop, counts = threading.Event(), [0] * STREAMS
        readers = [threading.Thread(target=sse_reader, args=(url, stop, counts, k), daemon=True) for k in range(STREAMS)]
        for t in readers:
            t.start()
        time.sleep(1)
        wrk = subprocess.Popen(["wrk", "-t2", "-c64", f"-d{args.load + 2}s", f"{url}/api/v1/state"],
                               stdout=subprocess.PIPE, text=True)
        time.sleep(1)
        events0 = sum(counts)
        load = phase(url, args.load)
        events = sum(counts) - events0
        out = wrk.communicate()[0]
        stop.set()
        rps = next((line.split()[1] for line in out.splitlines() if line.startswith("Requests/sec")), "?")
        for name, p in (("idle", idle), ("load", load)):
            print(f"{name}: RTF per second {p['rtf_min']:.5f}..{p['rtf_max']:.5f}, overruns {p['overruns']} of "
                  f"{p['ticks']} ticks ({100 * p['overrun_rate']:.3f} %), lateness p99 since start {p['p99_us']:.0f} us")
        print(f"load: wrk -c64 on /api/v1/state: {rps} requests/s; {STREAMS} SSE streams at 100 Hz: "
              f"{events / args.load:.0f} events/s received")
        worst = max(abs(load["rtf_min"] - 1), abs(load["rtf_max"] - 1))
        ratio = load["overrun_rate"] / idle["overrun_rate"] if idle["overrun_rate"] > 0 else float("inf")
        print(f"target: every second's RTF within 0.1 % of 1 under load: {'met' if worst <= 1e-3 else 'NOT met'} "
              f"(worst {100 * worst:.3f} %); overrun rate at most 2x idle: "
              f"{'met' if load['overrun_rate'] <= 2 * idle['overrun_rate'] or load['overruns'] == 0 else 'NOT met'} "
              f"({ratio:.2f}x)")
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    main()
