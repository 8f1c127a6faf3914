#!/usr/bin/env python3
"""MAVLink benchmark: frames per second the server sends at the default rates, and the latency from
a simulation step to its GLOBAL_POSITION_INT arriving in a pymavlink client, with 1 and with 10
ground stations connected (each one a UDP peer that has sent the server a heartbeat).

Latency: in real time, a step's wall time is wall_clock0 + (time_boot_ms/1000 − sim_time0), from one
(sim_time, wall_clock) pair of GET /api/v1/state; the latency is the arrival time minus that.

    cargo build --release --bin mluas-server
    target/test-venv/bin/python server/benches/mavlink_streams.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(v: list[float], q: float) -> float:
    v = sorted(v)
    return v[min(len(v) - 1, int(len(v) * q))] if v else float("nan")


def run(gcs_count: int, seconds: float) -> None:
    srv_port = free_udp_port()
    cfg = ROOT / "target" / "mavlink-bench.toml"
    cfg.write_text("[mavlink]\noutputs = []\n")  # only the ground stations below get frames
    p = subprocess.Popen([str(BIN), "serve", "--config", str(cfg), "--http-listen", "127.0.0.1:0", "--no-zenoh",
                          "--mavlink-listen", f"127.0.0.1:{srv_port}", "--no-mavlink-tcp"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    http = json.loads(p.stdout.readline())["http"]
    clients = [mavutil.mavlink_connection(f"udpout:127.0.0.1:{srv_port}", source_system=200 + k) for k in range(gcs_count)]
    for c in clients:  # a heartbeat makes each a peer
        c.mav.heartbeat_send(6, 8, 0, 0, 0)
    time.sleep(0.5)
    with urllib.request.urlopen(f"{http}/api/v1/state") as r:
        st = json.load(r)
    sim0, wall0 = st["sim_time"], st["wall_clock"]
    lat: list[float] = []
    frames = [0] * gcs_count
    stop = threading.Event()

    def reader(k: int) -> None:
        c = clients[k]
        while not stop.is_set():
            m = c.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            frames[k] += 1
            if k == 0 and m.get_type() == "GLOBAL_POSITION_INT":
                lat.append((time.time() - (wall0 + m.time_boot_ms / 1000 - sim0)) * 1e6)

    threads = [threading.Thread(target=reader, args=(k,), daemon=True) for k in range(gcs_count)]
    for t in threads:
        t.start()
    time.sleep(seconds)
    stop.set()
    for t in threads:
        t.join()
    p.send_signal(signal.SIGINT)
    p.wait(timeout=10)
    print(f"{gcs_count} ground station(s), {seconds:.0f} s: {frames[0] / seconds:.0f} frames/s to each "
          f"({sum(frames) / seconds:.0f}/s in all); step -> GLOBAL_POSITION_INT latency p50 {pct(lat, 0.5):.0f} us, "
          f"p99 {pct(lat, 0.99):.0f} us ({len(lat)} samples)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    run(1, a.seconds)
    run(10, a.seconds)


if __name__ == "__main__":
    main()
