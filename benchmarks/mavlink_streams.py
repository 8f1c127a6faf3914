#!/usr/bin/env python3
"""MAVLink benchmark: frames per second the server sends at the default rates, and the latency from
a simulation step to its GLOBAL_POSITION_INT arriving in a pymavlink client (p50/p99), with 1 and
with 10 ground stations connected (each one a UDP peer that has sent the server a heartbeat; the measuring one in this process, the
other nine draining in a second process, so that they do not share its interpreter lock), and the
real-time loop's own lateness and real-time factor meanwhile.

Each configuration runs three times as long as --seconds: first the frame rate at the default rates,
then the latency in pymavlink, then the latency at the socket. For the latency SYSTEM_TIME is asked
for (SET_MESSAGE_INTERVAL) at GLOBAL_POSITION_INT's rate: the server sends both from the same state,
whose SYSTEM_TIME.time_unix_usec is the wall time at which the loop captured it; a
GLOBAL_POSITION_INT's latency is its arrival time minus the time_unix_usec of the SYSTEM_TIME with the
same vehicle and time_boot_ms (the server's and the client's clocks are the same clock: loopback).
"In pymavlink": when `recv_match` hands it over, so it includes pymavlink's parse of every frame
before it in the burst of that tick; "at the socket": when its datagram is read from the same
socket, the two messages' fields read with `struct` (what the server's side costs alone).

    cargo build --release --bin mluas-server
    target/test-venv/bin/python benchmarks/mavlink_streams.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import select
import signal
import socket
import struct
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pct(v: list[float], q: float) -> float:
    v = sorted(v)
    return v[min(len(v) - 1, int(len(v) * q))] if v else float("nan")


def get_state(http: str) -> dict:
    with urllib.request.urlopen(f"{http}/api/v1/state") as r:
        return json.load(r)


def ground_station(srv_port: int, k: int):
    """A pymavlink ground station that the server knows as a peer (it has sent a heartbeat)."""
    c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{srv_port}", source_system=200 + k)
    c.mav.heartbeat_send(6, 8, 0, 0, 0)
    return c


def drain(srv_port: int, n: int, counting, stop, counts) -> None:
    """Ground stations 1..n in one loop: frames are read and parsed; counted while `counting`."""
    conns = [ground_station(srv_port, 1 + k) for k in range(n)]
    by_fd = {c.port.fileno(): k for k, c in enumerate(conns)}
    while not stop.is_set():
        ready, _, _ = select.select(list(by_fd), [], [], 0.2)
        for fd in ready:
            k = by_fd[fd]
            while (m := conns[k].recv_match(blocking=False)) is not None:
                if counting.is_set():
                    counts[k] += 1


def run(gcs_count: int, seconds: float) -> None:
    srv_port = free_udp_port()
    cfg = ROOT / "target" / "mavlink-bench.toml"
    cfg.write_text("[mavlink]\noutputs = []\n")  # only the ground stations below get frames
    p = subprocess.Popen([str(BIN), "serve", "--config", str(cfg), "--http-listen", "127.0.0.1:0", "--no-zenoh",
                          "--mavlink-listen", f"127.0.0.1:{srv_port}", "--no-mavlink-tcp"],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    http = json.loads(p.stdout.readline())["http"]
    gcs = ground_station(srv_port, 0)
    counting, stop, counts = mp.Event(), mp.Event(), mp.Array("q", max(gcs_count - 1, 1))
    others = mp.Process(target=drain, args=(srv_port, gcs_count - 1, counting, stop, counts), daemon=True)
    if gcs_count > 1:
        others.start()
    time.sleep(0.5)
    frames = 0
    arrived: dict[tuple[int, int], float] = {}  # (vehicle, time_boot_ms) -> GLOBAL_POSITION_INT arrival, s
    captured: dict[tuple[int, int], float] = {}  # (vehicle, time_boot_ms) -> SYSTEM_TIME.time_unix_usec, s

    def until(t_end: float, count: bool) -> None:
        nonlocal frames
        while time.monotonic() < t_end:
            m = gcs.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            now = time.time()
            if count:
                frames += 1
            elif m.get_type() == "GLOBAL_POSITION_INT":
                arrived[(m.get_srcSystem(), m.time_boot_ms)] = now
            elif m.get_type() == "SYSTEM_TIME":
                captured[(m.get_srcSystem(), m.time_boot_ms)] = m.time_unix_usec / 1e6

    def at_socket(t_end: float) -> list[float]:
        """Latencies, us, read off the raw datagrams (one MAVLink 2 frame each, its payload at byte 10)."""
        got: dict[tuple[int, int], float] = {}
        cap: dict[tuple[int, int], float] = {}
        sock = gcs.port
        while time.monotonic() < t_end:
            if not select.select([sock], [], [], 0.2)[0]:
                continue
            frame = sock.recv(4096)
            now = time.time()
            if len(frame) < 10 or frame[0] != 0xFD:
                continue
            msgid = int.from_bytes(frame[7:10], "little")
            payload = frame[10:10 + frame[1]] + bytes(16)  # MAVLink 2 trims trailing zeros
            if msgid == mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
                got[(frame[5], struct.unpack_from("<I", payload)[0])] = now
            elif msgid == mavutil.mavlink.MAVLINK_MSG_ID_SYSTEM_TIME:
                usec, boot = struct.unpack_from("<QI", payload)
                cap[(frame[5], boot)] = usec / 1e6
        return [(got[k] - cap[k]) * 1e6 for k in got.keys() & cap.keys()]

    counting.set()
    until(time.monotonic() + seconds, count=True)
    counting.clear()
    loop0 = get_state(http)["loop_stats"]
    # SYSTEM_TIME at GLOBAL_POSITION_INT's interval (the same for the four vehicles): the scheduler sends
    # messages of equal interval on the same ticks, from the same state.
    gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                              mavutil.mavlink.MAVLINK_MSG_ID_SYSTEM_TIME, 100_000, 0, 0, 0, 0, 0)
    until(time.monotonic() + seconds, count=False)
    raw = at_socket(time.monotonic() + seconds)
    loop = get_state(http)["loop_stats"]
    stop.set()
    if gcs_count > 1:
        others.join(timeout=5)
    p.send_signal(signal.SIGINT)
    p.wait(timeout=10)
    total = frames + (sum(counts) if gcs_count > 1 else 0)
    lat = [(arrived[k] - captured[k]) * 1e6 for k in arrived.keys() & captured.keys()]
    late = loop["lateness"]
    overruns = loop["overruns"] - loop0["overruns"]
    print(f"{gcs_count} ground station(s), 3 x {seconds:.0f} s: {frames / seconds:.0f} frames/s to the "
          f"measuring one ({total / seconds:.0f}/s in all); step -> GLOBAL_POSITION_INT latency p50 {pct(lat, 0.5):.0f} us, "
          f"p99 {pct(lat, 0.99):.0f} us ({len(lat)} of {len(arrived)} paired); at the socket p50 {pct(raw, 0.5):.0f} us, "
          f"p99 {pct(raw, 0.99):.0f} us ({len(raw)} paired); loop: RTF {loop['real_time_factor']:.5f}, "
          f"lateness p50 {late['p50_us']:.0f} us, p99 {late['p99_us']:.0f} us, max {late['max_us']:.0f} us "
          f"(since start), {overruns} overruns in the latency phases")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    a = ap.parse_args()
    run(1, a.seconds)
    run(10, a.seconds)


if __name__ == "__main__":
    main()
