#!/usr/bin/env python3
"""Replay benchmark: how long `mluas-server replay` takes to read a recording, and what one Foxglove
client subscribed to every topic receives at each speed.

Records a 100 s run at full rate (`run --record`, every 0.01 s) unless given a file, then for each
speed: starts `replay FILE --paused`, times the ready line, subscribes to every channel (the tests'
own client of the protocol, tests/python/foxglove_helpers.py), plays at that speed to the end and
prints the wall time, the messages received of those in the file, and the rate. A client slower
than the replay loses its oldest messages (the SDK's lossy queue) and keeps its connection.

    cargo build --release --bin mluas-server
    target/test-venv/bin/python benchmarks/replay.py [--file FILE.mcap] [--speeds 1 10 100 1000]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "python"))
from foxglove_helpers import Foxglove  # noqa: E402

BINARY = ROOT / "target" / "release" / "mluas-server"


def record(out: Path) -> Path:
    mcap = out / "run.mcap"
    cmd = [str(BINARY), "run", "--out", str(out / "run"), "--no-plots", "--record", str(mcap)]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    return mcap


def measure(path: Path, speed: float) -> str:
    t0 = time.monotonic()
    cmd = [str(BINARY), "replay", str(path), "--foxglove", "127.0.0.1:0", "--paused"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        ready = json.loads(p.stdout.readline())
        load = time.monotonic() - t0
        fg = Foxglove(ready["foxglove"])
        fg.subscribe(*fg.channels)
        fg.read_for(0.3)
        t1 = time.monotonic()
        fg.control("play", speed=speed)
        fg.read_until(lambda: any(s["status"] == "ended" for s in fg.playback), timeout=3600, what="the end")
        wall = time.monotonic() - t1
        fg.read_for(1.0)  # what was on its way beside the end's state
        n = sum(len(v) for v in fg.messages.values())
        span = (ready["end_ns"] - ready["start_ns"]) / 1e9
        fg.close()
        return (f"{speed:>6g}x: ready in {load:.3f} s ({ready['messages']} messages, {ready['channels']} channels); "
                f"{span:.0f} s of log time in {wall:.2f} s; received {n} of {ready['messages']} ({n / wall:,.0f}/s)")
    finally:
        p.terminate()
        p.wait(timeout=10)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--file", type=Path, help="a recording (default: a 100 s run recorded at full rate)")
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 10.0, 100.0, 1000.0])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = args.file or record(Path(tmp))
        print(f"{path.name}: {path.stat().st_size / 1e6:.1f} MB")
        for s in args.speeds:
            print(measure(path, s), flush=True)


if __name__ == "__main__":
    main()
