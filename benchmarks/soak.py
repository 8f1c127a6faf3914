#!/usr/bin/env python3
"""Soak: one `mluas-server serve` for an hour (or --minutes) under a steady mix of every kind of
client, watching for growth and gaps:

- a MAVLink ground station (pymavlink, UDP, HEARTBEAT every second) counting the frames of each
  vehicle and the gaps in each vehicle's sequence numbers;
- ten SSE streams at 10 Hz, counting events and `lagged` notices;
- a Zenoh subscriber to the four MAV telemetry streams, counting samples and gaps in `seq`;
- a wrk burst (-c16, 5 s) on /api/v1/state every 5 minutes;
- a mission every minute (alternating cruise speeds; the run restarts whenever it has ended).

Every 10 s it samples the server's resident memory (VmRSS) and the loop's real-time factor. At the
end it prints the memory at the start (after 2 minutes of warm-up) and at the end, its slope, the
gaps on each stream, task restarts and panics, and the RTF range. Needs the test venv (pymavlink,
eclipse-zenoh) and wrk:

    target/test-venv/bin/python benchmarks/soak.py [--minutes 60]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
import zenoh  # noqa: E402
from load import read_events  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BINARY = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def get(url: str, path: str):
    with urllib.request.urlopen(f"{url}{path}", timeout=10) as r:
        return json.load(r) if "json" in r.headers.get("content-type", "") else r.read().decode()


def post(url: str, path: str, body: dict) -> int:
    req = urllib.request.Request(f"{url}{path}", data=json.dumps(body).encode(), method="POST",
                                 headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status
    except urllib.error.HTTPError as e:
        return e.code


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


class GroundStation(threading.Thread):
    def __init__(self, port: int, stop: threading.Event):
        super().__init__(daemon=True)
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        self.stop, self.frames, self.gaps, self.last = stop, 0, 0, {}

    def run(self):
        beat = 0.0
        while not self.stop.is_set():
            if time.monotonic() - beat > 1:
                self.conn.mav.heartbeat_send(6, 8, 0, 0, 0)
                beat = time.monotonic()
            m = self.conn.recv_match(blocking=True, timeout=0.5)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            self.frames += 1
            sysid, seq = m.get_srcSystem(), m.get_seq()
            if sysid in self.last and seq != (self.last[sysid] + 1) % 256:
                self.gaps += (seq - self.last[sysid] - 1) % 256
            self.last[sysid] = seq


def sse(url: str, stop: threading.Event, out: dict, k: int) -> None:
    """One event stream at 10 Hz, reconnected when it drops; counts events, lagged notices and reconnects."""

    def count(lines: bytes) -> None:
        out["events"][k] += lines.count(b"event: ")
        out["lagged"][k] += lines.count(b"event: lagged")

    while not stop.is_set():
        try:
            read_events(url, 10, stop, count)
        except OSError:
            out["reconnects"][k] += 1
            time.sleep(1)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=60.0)
    args = ap.parse_args()
    zport, mport, tcp = free_port(), free_port(socket.SOCK_DGRAM), free_port()
    proc = subprocess.Popen(
        [str(BINARY), "serve", "--http-listen", "127.0.0.1:0", "--zenoh-listen", f"tcp/127.0.0.1:{zport}",
         "--mavlink-listen", f"127.0.0.1:{mport}", "--mavlink-output", "127.0.0.1:9", "--mavlink-tcp-listen",
         f"127.0.0.1:{tcp}"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    url = json.loads(proc.stdout.readline())["http"]
    stop = threading.Event()
    gs = GroundStation(mport, stop)
    gs.start()
    streams = {"events": [0] * 10, "lagged": [0] * 10, "reconnects": [0] * 10}
    for k in range(10):
        threading.Thread(target=sse, args=(url, stop, streams, k), daemon=True).start()
    zconf = zenoh.Config()
    zconf.insert_json5("mode", '"client"')
    zconf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zport}"]))
    zconf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(zconf)
    z = {"samples": 0, "gaps": 0, "last": {}}

    def on_sample(sample):
        m = json.loads(sample.payload.to_bytes())
        key = str(sample.key_expr)
        z["samples"] += 1
        if key in z["last"] and m["seq"] != z["last"][key] + 1:
            z["gaps"] += m["seq"] - z["last"][key] - 1
        z["last"][key] = m["seq"]

    sub = session.declare_subscriber("mluas/v1/default/mav/*/telemetry", on_sample)
    t0 = time.monotonic()
    end = t0 + args.minutes * 60
    samples, rtf, missions, bursts = [], [], 0, 0
    next_mission, next_burst, speed = t0 + 60, t0 + 300, 0.25
    while time.monotonic() < end:
        time.sleep(10)
        now = time.monotonic()
        samples.append((now - t0, rss_kib(proc.pid)))
        rtf.append(get(url, "/api/v1/state")["loop_stats"]["real_time_factor"])
        if now >= next_mission:
            speed = 0.3 if speed == 0.25 else 0.25
            post(url, "/api/v1/mission", {"cruise_speed": speed})
            missions, next_mission = missions + 1, now + 60
        if now >= next_burst and shutil.which("wrk"):
            subprocess.run(["wrk", "-t1", "-c16", "-d5s", f"{url}/api/v1/state"], capture_output=True)
            bursts, next_burst = bursts + 1, now + 300
    health = get(url, "/api/v1/health")
    stop.set()
    sub.undeclare()
    session.close()
    proc.terminate()
    proc.wait(10)
    warm = [kib for t, kib in samples if t >= 120] or [kib for _, kib in samples]
    n = len(warm)
    slope = 0.0
    if n > 2:
        ts = [t for t, _ in samples if t >= 120][:n]
        mt, mk = sum(ts) / n, sum(warm) / n
        slope = sum((t - mt) * (k - mk) for t, k in zip(ts, warm)) / max(sum((t - mt) ** 2 for t in ts), 1e-9)
    print(f"soak: {args.minutes:.0f} min, {missions} missions, {bursts} wrk bursts")
    print(f"memory (VmRSS): {warm[0] / 1024:.1f} MiB after warm-up, {warm[-1] / 1024:.1f} MiB at the end, "
          f"max {max(warm) / 1024:.1f} MiB, slope {slope * 3600 / 1024:+.2f} MiB/h")
    print(f"mavlink: {gs.frames} frames, {gs.gaps} sequence gaps")
    print(f"sse: {sum(streams['events'])} events on 10 streams, {sum(streams['lagged'])} lagged, "
          f"{sum(streams['reconnects'])} reconnects")
    print(f"zenoh: {z['samples']} samples, {z['gaps']} seq gaps")
    print(f"loop: RTF (last second, every 10 s) {min(rtf):.5f}..{max(rtf):.5f}; health {health['status']}; "
          f"task restarts {sum(t['restarts'] for t in health['tasks'])}, panics {sum(t['panics'] for t in health['tasks'])}")


if __name__ == "__main__":
    main()
