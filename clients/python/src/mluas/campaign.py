"""Campaigns beyond one machine: the shards of `mluas-server campaign --shard K/N` as Ray tasks.

Each shard is one task that runs the server binary on the machine Ray puts it on (so the binary
must be there, at the same path or on `PATH`) into its own directory; the driver then merges the
shards with `mluas-server campaign merge` into the output directory. A shard is a pure function of
the campaign file and K/N, so a task Ray retries gives the same rows, and the merged campaign is row
for row the unsharded one. Ray is an optional dependency (`pip install mluas[ray]`).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path


def binary(path: str | None = None) -> str:
    """The `mluas-server` to run: `path`, `MLUAS_SERVER`, or the one on `PATH`."""
    found = path or os.environ.get("MLUAS_SERVER") or shutil.which("mluas-server")
    if not found:
        raise FileNotFoundError("mluas-server not found: pass --binary, set MLUAS_SERVER or put it on PATH")
    return found


def _shard(server: str, config: str, out: str, k: int, n: int, jobs: int) -> str:
    """One shard, run to its end; its directory."""
    subprocess.run([server, "campaign", "--config", config, "--out", out, "--shard", f"{k}/{n}", "--jobs", str(jobs)],
                   check=True, stdout=subprocess.DEVNULL)
    return out


def run_on_ray(config: str | Path, out: str | Path, address: str | None = None, shards: int | None = None,
               jobs_per_shard: int = 1, server: str | None = None) -> str:
    """Runs the campaign `config` as Ray tasks, one per shard, and merges them into `out`; returns
    `mluas-server campaign merge`'s summary line. `address`: a running cluster (`auto`, `ray://...`),
    or none for a local Ray instance. `shards`: default, one per CPU the cluster has."""
    import ray  # optional: only this function needs it

    server = binary(server)
    if os.sep in server:  # a path: absolute, so that a worker started elsewhere finds it
        server = str(Path(server).resolve())
    config, out = str(Path(config).resolve()), Path(out).resolve()
    started_here = not ray.is_initialized()
    if started_here:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    try:
        n = shards or max(1, int(ray.cluster_resources().get("CPU", 1)) // jobs_per_shard)
        task = ray.remote(num_cpus=jobs_per_shard, max_retries=2)(_shard)
        dirs = ray.get([task.remote(server, config, str(out / f"shard-{k}-of-{n}"), k, n, jobs_per_shard)
                        for k in range(1, n + 1)])
    finally:
        if started_here:
            ray.shutdown()
    merged = subprocess.run([server, "campaign", "merge", *dirs, "--out", str(out)], check=True,
                            capture_output=True, text=True)
    return merged.stdout.strip()
