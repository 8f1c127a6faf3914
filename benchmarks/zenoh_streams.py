#!/usr/bin/env python3
"""Zenoh benchmark: latency from a simulation step to a Python subscriber, messages per second, and
the lockstep step rate with the Python controller (clients/examples) and the Rust one
(server/examples/lockstep_pd.rs). Needs eclipse-zenoh (the test venv has it):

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
from external_pd_controller import Controller, open_session  # noqa: E402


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
          f"step -> Python subscriber latency (MAV streams, includes the wait for the next publication tick): "
          f"p50 {pct(lat, 0.5):.0f} us, p99 {pct(lat, 0.99):.0f} us")


def lockstep_python(seconds: float) -> None:
    p, http, ep = serve("--controller", "external", "--free-running")
    with open_session(ep) as s:
        ctl = Controller(s)
        s0, t0 = state(http), time.monotonic()
        time.sleep(seconds)
        s1, t1 = state(http), time.monotonic()
        ctl.close()
    stop(p)
    steps = s1["steps"] - s0["steps"]
    print(f"lockstep, Python PD controller: {steps / (t1 - t0):.0f} steps/s (control every step), "
          f"RTF {(s1['sim_time'] - s0['sim_time']) / (t1 - t0):.2f}")


def lockstep_rust(seconds: float) -> None:
    p, http, ep = serve("--controller", "external", "--free-running")
    c = subprocess.Popen([str(BIN.parent / "examples" / "lockstep_pd"), ep, "default", str(seconds + 2)],
                         stdout=subprocess.DEVNULL)
    time.sleep(1.0)
    s0, t0 = state(http), time.monotonic()
    time.sleep(seconds)
    s1, t1 = state(http), time.monotonic()
    c.wait(timeout=30)
    stop(p)
    steps = s1["steps"] - s0["steps"]
    print(f"lockstep, Rust PD controller (examples/lockstep_pd): {steps / (t1 - t0):.0f} steps/s, "
          f"RTF {(s1['sim_time'] - s0['sim_time']) / (t1 - t0):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    latency(a.seconds, 100.0)
    latency(a.seconds, 1000.0)
    lockstep_python(a.seconds)
    lockstep_rust(a.seconds)


if __name__ == "__main__":
    main()
