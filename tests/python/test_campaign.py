"""`mluas-server campaign` as a user runs it: the binary's progress lines, Ctrl-C and resume on
the same directory, and the Python package's Ray driver (`mluas campaign --ray`) on a local Ray
instance, whose merged shards are row for row the campaign run in one piece."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from conftest import BINARY

MLUAS = Path(sys.executable).parent / "mluas"

CAMPAIGN = """
samples = {samples}
seed = 9
duration = {duration}
[[parameters]]
path = "wind.mean_speed"
uniform = [0.0, 6.0]
[[parameters]]
path = "controller"
grid = ["aismc", "pd"]
"""


def campaign_file(tmp_path: Path, samples: int, duration: float) -> Path:
    f = tmp_path / "campaign.toml"
    f.write_text(CAMPAIGN.format(samples=samples, duration=duration))
    return f


def rows_without_wall_time(results: Path) -> list[dict]:
    with results.open() as f:
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(f)]


def test_ctrl_c_keeps_what_finished_and_the_same_command_resumes(tmp_path):
    f, out = campaign_file(tmp_path, 150, 100.0), tmp_path / "out"
    cmd = [str(BINARY), "campaign", "--config", str(f), "--out", str(out), "--jobs", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()  # not a terminal: plain progress lines
    assert "runs/s" in first and "/300 runs" in first, first
    proc.send_signal(signal.SIGINT)
    stdout, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "interrupted" in stdout, stdout
    done = len((out / "rows.jsonl").read_text().splitlines())
    assert 0 < done < 300, done
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert f"resuming: {done} samples already recorded, {300 - done} to run" in again.stderr, again.stderr
    rows = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert sorted(r["index"] for r in rows) == list(range(300)), "every sample once"
    assert (out / "results.parquet").stat().st_size > 1000
    report = (out / "report.md").read_text()
    assert "| aismc | 150 |" in report and "| pd | 150 |" in report, report


def test_the_ray_driver_runs_the_shards_and_merges_them_into_the_campaign(tmp_path):
    f = campaign_file(tmp_path, 4, 40.0)
    whole = tmp_path / "whole"
    subprocess.run([str(BINARY), "campaign", "--config", str(f), "--out", str(whole)], check=True,
                   capture_output=True)
    ray_out = tmp_path / "ray"
    r = subprocess.run([str(MLUAS), "campaign", "--config", str(f), "--out", str(ray_out), "--ray", "--shards", "3",
                        "--binary", str(BINARY)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "8 runs merged" in r.stdout, r.stdout
    assert sorted(p.name for p in ray_out.glob("shard-*")) == ["shard-1-of-3", "shard-2-of-3", "shard-3-of-3"]
    assert rows_without_wall_time(ray_out / "results.csv") == rows_without_wall_time(whole / "results.csv")


def test_a_sample_is_recorded_on_request_and_is_the_run_its_row_says(tmp_path):
    from mcap.reader import make_reader

    f, out, mcap = campaign_file(tmp_path, 4, 30.0), tmp_path / "out", tmp_path / "sample5.mcap"
    cmd = [str(BINARY), "campaign", "--config", str(f), "--out", str(out), "--only", "5", "--record", str(mcap)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    (row,) = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert row["index"] == 5
    with mcap.open("rb") as fh:
        reader = make_reader(fh)
        run = next(m.metadata for m in reader.iter_metadata() if m.name == "mluas.run")
        chain = [json.loads(m.data) for _, c, m in reader.iter_messages(topics=["/chain/state"])]
    scenario = __import__("tomllib").loads(run["scenario_toml"])
    assert scenario["controller"] == row["controller"] and scenario["wind"]["mean_speed"] == row["values"]["wind.mean_speed"]
    assert chain[-1]["sim_time"] == row["exit_time"], "it ends where its row says"
    assert f"recorded sample 5: {len(chain)} samples → {mcap}" in done.stdout, done.stdout
    assert len(chain) == round(row["exit_time"] / 0.01) + 1, "every 0.01 s"
    # Without --only there is no one sample to record.
    bad = subprocess.run(cmd[:6] + ["--record", str(mcap)], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--only" in bad.stderr, bad.stderr
