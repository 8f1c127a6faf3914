#!/usr/bin/env python3
"""Zenoh benchmark: latency from a simulation step to a Python subscriber, and messages per second
(the lockstep figures are benchmarks/lockstep.py's). Needs eclipse-zenoh (the test venv has it):

    cargo build --release --bin mluas-server --examples
    target/test-venv/bin/python benchmarks/zenoh_streams.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))
sys.path.insert(0, str(ROOT / "clients" / "examples"))
from external_pd_controller import open_session  # noqa: E402


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(*args: str) -> tuple[subprocess.Popen, str, str]:
    zp = free_port()
    p = subprocess.Popen([str(BIN), "serve", "--http-listen", "127.0.0.1:0", "--zenoh-listen", f"tcp/127.0.0.1:{zp}", "--no-mavlink", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ready = json.loads(p.stdout.readline())
    return p, ready["http"], f"tcp/127.0.0.1:{zp}"


def stop(p: subprocess.Popen) -> None:
    p.send_signal(signal.SIGINT)
    p.wait(timeout=10)


def state(http: str) -> dict:
    with urllib.request.urlopen(f"{http}/api/v1/state") as r:
        return json.load(r)


def pct(v: list[float], q: float) -> float:
    v = sorted(v)
    return v[min(len(v) - 1, int(len(v) * q))]


def latency(seconds: float, rate: float) -> None:
    cfg = ROOT / "target" / f"zenoh-bench-{rate:.0f}.toml"
    cfg.write_text(f"[zenoh]\ntelemetry_rate = {rate}\n")
    p, http, ep = serve("--config", str(cfg))
    lat: list[float] = []
    count = [0]
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        now = time.time()
        msg = json.loads(sample.payload.to_bytes())
        with lock:
            count[0] += 1
            if "wall_clock" in msg:
                lat.append((now - msg["wall_clock"]) * 1e6)

    with open_session(ep) as s:
        time.sleep(0.5)
        sub = s.declare_subscriber("mluas/v1/default/**", on)
        time.sleep(seconds)
        sub.undeclare()
    stop(p)
    print(f"telemetry at {rate:.0f} Hz per stream (9 streams), {seconds:.0f} s: {count[0] / seconds:.0f} messages/s received; "
          f"step -> Python subscriber latency (MAV streams): "
          f"p50 {pct(lat, 0.5):.0f} us, p99 {pct(lat, 0.99):.0f} us")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    latency(a.seconds, 100.0)
    latency(a.seconds, 1000.0)


if __name__ == "__main__":
    main()
