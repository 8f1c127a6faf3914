#!/usr/bin/env python3
"""Campaign throughput: runs per second of `mluas-server campaign` with --jobs 1 and --jobs 2 on the
same campaign (the paper scenario, 100 s per run, a wind speed varied), and their ratio.

    cargo build --release --bin mluas-server && python3 benchmarks/campaign.py [--samples 200]
"""

from __future__ import annotations

import argparse
import pathlib
import subprocess
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parent.parent
BINARY = ROOT / "target" / "release" / "mluas-server"

CAMPAIGN = """
samples = {samples}
seed = 5
duration = 100.0
[[parameters]]
path = "wind.mean_speed"
uniform = [0.0, 5.0]
"""


def rate(samples: int, jobs: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        file = pathlib.Path(tmp) / "campaign.toml"
        file.write_text(CAMPAIGN.format(samples=samples))
        t0 = time.monotonic()
        subprocess.run([str(BINARY), "campaign", "--config", str(file), "--out", f"{tmp}/out", "--jobs", str(jobs)],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        return samples / (time.monotonic() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=200)
    args = parser.parse_args()
    one, two = rate(args.samples, 1), rate(args.samples, 2)
    print(f"--jobs 1: {one:.2f} runs/s; --jobs 2: {two:.2f} runs/s; ratio {two / one:.2f}")


if __name__ == "__main__":
    main()
