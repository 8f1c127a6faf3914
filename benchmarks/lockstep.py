#!/usr/bin/env python3
"""Lockstep benchmark: the exchanges per second an external controller sustains, over each transport
(Zenoh, UDP) with the Python controllers (clients/examples) and the Rust ones (server/examples), in
each encoding (JSON, and the binary layout), each beside its floor measured in the same run: a bare
ping-pong between two processes over the same transport with the same payload sizes
(server/examples/pingpong.rs as the server's side; the controller's side in Rust, or in Python
here), and the ratio of the two. Then control slower than physics: the physics steps per second
with the Rust controllers answering at 100 Hz over the 1 kHz physics (binary). Needs eclipse-zenoh
(the test venv has it):

    cargo build --release --bin mluas-server --examples
    target/test-venv/bin/python benchmarks/lockstep.py [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import zenoh

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))
EXAMPLES = BIN.parent / "examples"
sys.path.insert(0, str(ROOT / "clients" / "examples"))
from external_pd_controller import Controller as ZenohController, open_session  # noqa: E402
from udp_pd_controller import Controller as UdpController  # noqa: E402
from zenoh_streams import state, stop  # noqa: E402  (this folder: the server's stop and state)


def free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def serve(*args: str) -> tuple[subprocess.Popen, str, str, tuple[str, int]]:
    """A lockstep server, free-running: (process, HTTP URL, Zenoh endpoint, UDP lockstep address)."""
    zp = free_port()
    p = subprocess.Popen([str(BIN), "serve", "--http-listen", "127.0.0.1:0", "--zenoh-listen", f"tcp/127.0.0.1:{zp}",
                          "--lockstep-udp-listen", "127.0.0.1:0", "--no-mavlink", "--controller", "external",
                          "--free-running", "--duration", "100000", *args],
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    ready = json.loads(p.stdout.readline())
    host, port = ready["lockstep_udp"].removeprefix("udp://").rsplit(":", 1)
    return p, ready["http"], f"tcp/127.0.0.1:{zp}", (host, int(port))


def rust_controller(transport: str, zenoh_ep: str, udp: tuple[str, int], seconds: float,
                    encoding: str) -> subprocess.Popen:
    cmd = [str(EXAMPLES / "lockstep_pd"), zenoh_ep, "default", str(seconds), encoding] if transport == "zenoh" else \
        [str(EXAMPLES / "lockstep_udp_pd"), f"{udp[0]}:{udp[1]}", str(seconds), encoding]
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL)


def request_sizes(zenoh_ep: str, encoding: str) -> tuple[int, int]:
    """The sizes of a request and of an answer in `encoding`, bytes, as the wire carries them (a
    moment's worth: watching every exchange would slow it)."""
    sizes = [0, 0]

    def seen(i: int):
        return lambda sample: sizes.__setitem__(i, max(sizes[i], len(sample.payload.to_bytes())))

    requests = "mluas/v1/default/control/request" + ("/binary" if encoding == "binary" else "")
    with open_session(zenoh_ep) as s:
        watch = [s.declare_subscriber(requests, seen(0)),
                 s.declare_subscriber("mluas/v1/default/control/command", seen(1))]
        time.sleep(0.5)
        for w in watch:
            w.undeclare()
    return sizes[0], sizes[1]


def lockstep(seconds: float, transport: str, language: str, encoding: str,
             control_period: float | None = None) -> dict:
    """Steps and exchanges per second with the controller of `language` over `transport` in
    `encoding`, and the wire sizes (Zenoh: measured; UDP: the same messages)."""
    args = []
    if control_period is not None:
        cfg = ROOT / "target" / f"lockstep-bench-{control_period}.toml"
        cfg.write_text(f"control_period = {control_period}\n")
        args = ["--config", str(cfg)]
    p, http, ep, udp = serve(*args)
    session = open_session(ep) if language == "python" and transport == "zenoh" else None
    binary = encoding == "binary"
    if language == "rust":
        ctl = rust_controller(transport, ep, udp, seconds + 3, encoding)
    elif transport == "zenoh":
        ctl = ZenohController(session, binary=binary)
    else:
        ctl = UdpController(udp, binary=binary)
    time.sleep(1.0)
    sizes = request_sizes(ep, encoding) if transport == "zenoh" else (0, 0)
    s0, t0 = state(http), time.monotonic()
    time.sleep(seconds)
    s1, t1 = state(http), time.monotonic()
    ctl.kill() if language == "rust" else ctl.close()
    if session is not None:
        session.close()
    stop(p)
    steps = (s1["steps"] - s0["steps"]) / (t1 - t0)
    period = control_period or 0.001
    return {"steps_per_s": steps, "exchanges_per_s": steps * 0.001 / period, "sizes": sizes,
            "rtf": (s1["sim_time"] - s0["sim_time"]) / (t1 - t0)}


def pong_python(endpoint: str, answer_bytes: int) -> None:
    """The controller's side of the floor in Python (`--pong`): each request answered at once."""
    payload = b"y" * answer_bytes
    if endpoint.startswith("udp://"):
        host, port = endpoint.removeprefix("udp://").rsplit(":", 1)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((host, int(port)))
            while True:
                _, peer = s.recvfrom(65536)
                s.sendto(payload, peer)
    with open_session(endpoint) as s:
        pub = s.declare_publisher("mluas/bench/pingpong/answer", congestion_control=zenoh.CongestionControl.BLOCK,
                                  priority=zenoh.Priority.REAL_TIME, express=True)
        s.declare_subscriber("mluas/bench/pingpong/request", lambda _sample: pub.put(payload))
        while True:
            time.sleep(3600)


def floor(seconds: float, transport: str, language: str, sizes: tuple[int, int]) -> dict:
    """Round trips per second of the bare ping-pong over `transport`, its controller's side in
    `language`."""
    ep = f"tcp/127.0.0.1:{free_port()}" if transport == "zenoh" else f"udp://127.0.0.1:{free_port(socket.SOCK_DGRAM)}"
    pong = [str(EXAMPLES / "pingpong"), "pong", ep, str(sizes[1])] if language == "rust" else \
        [sys.executable, __file__, "--pong", ep, str(sizes[1])]
    ping = [str(EXAMPLES / "pingpong"), "ping", ep, str(seconds), str(sizes[0])]
    # Zenoh: the ping listens, the pong connects; UDP: the pong binds, the ping sends.
    first, second = (ping, pong) if transport == "zenoh" else (pong, ping)
    a = subprocess.Popen(first, stdout=subprocess.PIPE if first is ping else subprocess.DEVNULL, text=True)
    time.sleep(0.3)
    b = subprocess.Popen(second, stdout=subprocess.PIPE if second is ping else subprocess.DEVNULL, text=True)
    pinger, ponger = (a, b) if first is ping else (b, a)
    out, _ = pinger.communicate(timeout=seconds + 60)
    ponger.kill()
    ponger.wait()
    return json.loads(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--pong", nargs=2, metavar=("ENDPOINT", "BYTES"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.pong:
        return pong_python(a.pong[0], int(a.pong[1]))
    sizes = {}
    for transport in ("zenoh", "udp"):
        for language in ("python", "rust"):
            for encoding in ("json", "binary"):
                run = lockstep(a.seconds, transport, language, encoding)
                if transport == "zenoh" and language == "python":
                    sizes[encoding] = run["sizes"]
                size = sizes[encoding]
                f = floor(a.seconds, transport, language, size)
                print(f"lockstep over {transport.capitalize() if transport == 'zenoh' else 'UDP'}, "
                      f"{language.capitalize()} PD controller, {encoding.upper() if encoding == 'json' else encoding}: "
                      f"{run['exchanges_per_s']:.0f} exchanges/s (control every 1 ms step); floor, a bare ping-pong over "
                      f"the same transport with a {language.capitalize()} answerer and the same sizes ({size[0]} B out, "
                      f"{size[1]} B back): {f['round_trips_per_s']:.0f} round trips/s, p50 {f['p50_us']:.0f} us, "
                      f"p99 {f['p99_us']:.0f} us; ratio floor/lockstep {f['round_trips_per_s'] / run['exchanges_per_s']:.2f}",
                      flush=True)
    for transport in ("zenoh", "udp"):
        run = lockstep(a.seconds, transport, "rust", "binary", control_period=0.01)
        print(f"control at 100 Hz over 1 kHz physics, Rust PD controller over "
              f"{'Zenoh' if transport == 'zenoh' else 'UDP'}, binary: {run['steps_per_s']:.0f} physics steps/s, "
              f"{run['exchanges_per_s']:.0f} exchanges/s, {run['rtf']:.0f}x real time", flush=True)


if __name__ == "__main__":
    main()
