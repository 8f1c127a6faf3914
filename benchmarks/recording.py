#!/usr/bin/env python3
"""What an MCAP recording costs (issue 29). Standard library only.

Headless: `mluas-server run` of the paper's 100 s mission with and without `--record`, sampled
every 10 ms and at every 1 ms step, each the median of --repeats; the recording with its 3-D topics
at the default 50 Hz and at every sample (`--record-scene-rate`); the wall time of the whole
command, the recording's own time (its printed line), and the file's size per simulated minute.
Each recording goes to a new file (replacing one would time the freeing of the last).

Served: `serve` in real time for --seconds with no recording, then recording at 100 Hz and at
1 kHz, side by side: each second's real-time factor (worst deviation from 1), overruns, tick
lateness p99, and what the recording wrote and dropped.

    cargo build --release && python3 benchmarks/recording.py [--seconds 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BINARY = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))


def headless(log_period: float, record: list[str] | None, repeats: int, tmp: Path) -> dict:
    """`record`: None, or the arguments after `--record FILE`."""
    walls, recs, size = [], [], 0
    for _ in range(repeats):
        mcap = tmp / "run.mcap"
        mcap.unlink(missing_ok=True)
        cmd = [str(BINARY), "run", "--out", str(tmp / "run"), "--no-plots", "--log-period", str(log_period)]
        if record is not None:
            cmd += ["--record", str(mcap), *record]
        t0 = time.monotonic()
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        walls.append(time.monotonic() - t0)
        if record is not None:
            recs.append(float(re.search(r"recorded \d+ samples in ([\d.]+) s", out).group(1)))
            size = mcap.stat().st_size
    return {"wall": statistics.median(walls), "record": statistics.median(recs) if recs else 0.0, "bytes": size}


def get(url: str, path: str) -> str:
    with urllib.request.urlopen(f"{url}{path}", timeout=5) as r:
        return r.read().decode()


def metric(text: str, name: str) -> float:
    hit = re.search(rf"^{name} ([\d.e+-]+)$", text, re.M)
    return float(hit.group(1)) if hit else 0.0


def served(seconds: float, rate: float | None, tmp: Path) -> dict:
    cmd = [str(BINARY), "serve", "--no-zenoh", "--no-mavlink", "--no-lockstep-udp", "--http-listen", "127.0.0.1:0",
           "--duration", str(seconds + 30)]
    cfg = tmp / "record.toml"
    if rate is not None:
        cfg.write_text(f'[record]\npath = "{tmp / "served.mcap"}"\nrate = {rate}\n')
        cmd += ["--config", str(cfg)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("MLUAS_")}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    try:
        url = json.loads(proc.stdout.readline())["http"]
        time.sleep(1.0)  # past the start
        rtf, s0 = [], json.loads(get(url, "/api/v1/state"))["loop_stats"]
        first = s0
        for _ in range(int(seconds)):
            time.sleep(1.0)
            s1 = json.loads(get(url, "/api/v1/state"))["loop_stats"]
            rtf.append((s1["sim_time"] - s0["sim_time"]) / (s1["wall_time"] - s0["wall_time"]))
            s0 = s1
        m = get(url, "/metrics")
        return {
            "worst": max(abs(r - 1.0) for r in rtf),
            "overruns": s0["overruns"] - first["overruns"],
            "ticks": s0["steps"] - first["steps"],
            "p99": s0["lateness"]["p99_us"],
            "samples": metric(m, "mluas_record_samples_total"),
            "dropped": metric(m, "mluas_record_dropped_total"),
            "bytes": metric(m, "mluas_record_bytes"),
        }
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0, help="served: seconds of each configuration")
    p.add_argument("--repeats", type=int, default=3, help="headless: runs of each, the median taken")
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        print("headless, the paper's 100 s mission:")
        for period, label in ((0.01, "every 10 ms"), (0.001, "every 1 ms step")):
            plain = headless(period, None, a.repeats, tmp)
            print(f"  {label}: run {plain['wall']:.3f} s")
            every = ["--record-scene-rate", f"{1 / period:g}"]
            for args, what in (([], "3-D at 50 Hz"), (every, "3-D at every sample")):
                rec = headless(period, args, a.repeats, tmp)
                cost = (rec["wall"] - plain["wall"]) / plain["wall"]
                per_minute = rec["bytes"] / 1e6 * 60 / 100
                print(f"    --record, {what}: {rec['wall']:.3f} s (+{100 * cost:.1f} %); the recording {rec['record']:.3f} s; "
                      f"{rec['bytes'] / 1e6:.1f} MB, {per_minute:.1f} MB per simulated minute")
        print(f"served in real time, {a.seconds:.0f} s each:")
        for rate, label in ((None, "no recording"), (100.0, "recording at 100 Hz"), (1000.0, "recording at 1 kHz")):
            s = served(a.seconds, rate, tmp)
            line = (f"  {label}: RTF worst {100 * s['worst']:.3f} % off 1 each second, overruns {s['overruns']:.0f} "
                    f"of {s['ticks']:.0f} ticks, lateness p99 {s['p99']:.0f} us")
            if rate is not None:
                line += f"; {s['samples']:.0f} samples written, {s['dropped']:.0f} dropped, {s['bytes'] / 1e6:.1f} MB"
            print(line)


if __name__ == "__main__":
    main()
