#!/usr/bin/env python3
"""Zenoh benchmark: latency from a simulation step to a Python subscriber, messages per second, and
the lockstep step rate with the Python controller (clients/examples) and the Rust one
(server/examples/lockstep_pd.rs), each beside its floor measured in the same run: a bare Zenoh
ping-pong between two processes with the lockstep link's configuration, QoS and payload sizes
(server/examples/zenoh_pingpong.rs as the server's side; the controller's side in Rust, or in
Python here), and the ratio of the two. Needs eclipse-zenoh (the test venv has it):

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


PINGPONG = BIN.parent / "examples" / "zenoh_pingpong"


def pong_python(endpoint: str, answer_bytes: int) -> None:
    """The controller's side of the floor in Python (`--pong`): each request answered at once."""
    with open_session(endpoint) as s:
        pub = s.declare_publisher("mluas/bench/pingpong/answer", congestion_control=zenoh.CongestionControl.BLOCK,
                                  priority=zenoh.Priority.REAL_TIME, express=True)
        payload = b"y" * answer_bytes
        s.declare_subscriber("mluas/bench/pingpong/request", lambda _sample: pub.put(payload))
        while True:
            time.sleep(3600)


def floor(seconds: float, pong: str, sizes: tuple[int, int]) -> dict:
    """Round trips per second of the bare ping-pong, its controller's side in `pong` (rust, python)."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    ping = subprocess.Popen([str(PINGPONG), "ping", ep, str(seconds), str(sizes[0])], stdout=subprocess.PIPE, text=True)
    time.sleep(0.3)
    cmd = [str(PINGPONG), "pong", ep, str(sizes[1])] if pong == "rust" else \
        [sys.executable, __file__, "--pong", ep, str(sizes[1])]
    answering = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    out, _ = ping.communicate(timeout=seconds + 60)
    answering.kill()
    answering.wait()
    return json.loads(out)


def lockstep(seconds: float, controller: str) -> tuple[float, tuple[int, int]]:
    """Lockstep steps per second with the `controller` (python, rust) answering every step, and the
    sizes of a request and of an answer, bytes, as the wire carries them."""
    p, http, ep = serve("--controller", "external", "--free-running")
    sizes = [0, 0]

    def seen(i: int):
        return lambda sample: sizes.__setitem__(i, max(sizes[i], len(sample.payload.to_bytes())))

    with open_session(ep) as s:
        watch = [s.declare_subscriber("mluas/v1/default/control/request", seen(0)),
                 s.declare_subscriber("mluas/v1/default/control/command", seen(1))]
        if controller == "python":
            ctl = Controller(s)
        else:
            ctl = subprocess.Popen([str(BIN.parent / "examples" / "lockstep_pd"), ep, "default", str(seconds + 2)],
                                   stdout=subprocess.DEVNULL)
        time.sleep(1.0)
        for w in watch:  # only a moment's sizes: watching every exchange would slow it
            w.undeclare()
        s0, t0 = state(http), time.monotonic()
        time.sleep(seconds)
        s1, t1 = state(http), time.monotonic()
        ctl.close() if controller == "python" else ctl.wait(timeout=30)
    stop(p)
    return (s1["steps"] - s0["steps"]) / (t1 - t0), (sizes[0], sizes[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--pong", nargs=2, metavar=("ENDPOINT", "BYTES"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.pong:
        return pong_python(a.pong[0], int(a.pong[1]))
    latency(a.seconds, 100.0)
    latency(a.seconds, 1000.0)
    for controller, name in (("python", "Python PD controller (clients/examples)"),
                             ("rust", "Rust PD controller (examples/lockstep_pd)")):
        rate, sizes = lockstep(a.seconds, controller)
        f = floor(a.seconds, controller, sizes)
        print(f"lockstep, {name}: {rate:.0f} steps/s (control every step); floor, a bare Zenoh ping-pong "
              f"with a {controller.capitalize()} answerer and the same sizes ({sizes[0]} B out, {sizes[1]} B back): "
              f"{f['round_trips_per_s']:.0f} round trips/s, p50 {f['p50_us']:.0f} us, p99 {f['p99_us']:.0f} us; "
              f"ratio floor/lockstep {f['round_trips_per_s'] / rate:.2f}")


if __name__ == "__main__":
    main()
