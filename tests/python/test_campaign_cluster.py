"""Campaigns on a Ray cluster in containers, as docker/campaign.yaml brings it up: a head (no CPUs,
the driver runs there) and two workers of one CPU, on the volume every node mounts at /campaigns.
A 200-run campaign driven by `mluas campaign --ray auto` across them is, row for row, the same
campaign run by one `mluas-server campaign` process; and with a worker container killed (SIGKILL)
while its shard runs, Ray runs that shard again on the other worker, which resumes from the rows
the dead one recorded on the volume: no row lost, none twice.

Needs a Docker engine with Compose (see test_deployment.py: skipped without one, except where
MLUAS_REQUIRE_DOCKER=1)."""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import subprocess
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import pytest

from conftest import until
from docker_helpers import DOCKER, compose_command, images, sh, skip_without_engine
from test_campaign import CAMPAIGN as CAMPAIGN_TEMPLATE

skip_without_engine()

IMAGE = "mluas-campaign:0.3.0"

# 100 samples × the grid's two controllers = 200 runs; the paper's 100 s mission each, with wind.
CAMPAIGN = CAMPAIGN_TEMPLATE.format(samples=100, duration=100.0)


@dataclass
class Cluster:
    project: str
    file: Path

    def compose(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        return sh(*compose_command(), "-p", self.project, "-f", str(self.file), *args, timeout=timeout)

    def containers(self, service: str) -> list[str]:
        return sh("docker", "ps", "-q", "--filter", f"label=com.docker.compose.project={self.project}",
                  "--filter", f"label=com.docker.compose.service={service}").stdout.split()

    @property
    def head(self) -> str:
        return self.containers("head")[0]

    def exec(self, *cmd: str, timeout: float = 120, stdin: str | None = None, env: dict | None = None) -> str:
        """`cmd` run in the head container, with the variables `env` set: its output."""
        options = [f"--env={k}={v}" for k, v in (env or {}).items()]
        out = subprocess.run(["docker", "exec", "-i", *options, self.head, *cmd], input=stdin, capture_output=True,
                             text=True, timeout=timeout)
        assert out.returncode == 0, f"{' '.join(cmd)}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
        return out.stdout

    def cpus(self, env: dict | None = None) -> float:
        """The cluster's CPUs, as a driver on the head sees them, with the variables `env` set."""
        script = "import ray; ray.init(address='auto', log_to_driver=False); print(ray.cluster_resources().get('CPU', 0))"
        return float(self.exec("python3", "-c", script, env=env).strip().splitlines()[-1])

    def rows(self, out: str) -> list[dict]:
        """results.csv of a campaign on the volume, each row without its wall time."""
        text = self.exec("cat", f"{out}/results.csv")
        return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in csv.DictReader(io.StringIO(text))]

    def recorded(self, out: str) -> dict[str, list[int]]:
        """Each shard's recorded sample indices under `out`, line by line (a repeat shows twice)."""
        script = ("import json, pathlib, sys\n"
                  "print(json.dumps({p.parent.name: [json.loads(l)['index'] for l in p.read_text().splitlines()"
                  " if l.strip()] for p in pathlib.Path(sys.argv[1]).glob('shard-*/rows.jsonl')}))")
        return json.loads(self.exec("python3", "-c", script, out))

    def driver(self, out: str, *args: str) -> subprocess.Popen:
        return subprocess.Popen(["docker", "exec", self.head, "mluas", "campaign", "--config", "/campaigns/c.toml",
                                 "--out", out, "--ray", "auto", *args], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="module")
def cluster(images, tmp_path_factory) -> Cluster:
    """docker/campaign.yaml built (on the server's image) and up as its header says, in a folder of
    the test's own with the secrets of make-secrets.sh, under a project of its own; both workers
    joined, the campaign file on the shared volume, its single-process results in /campaigns/whole."""
    d = tmp_path_factory.mktemp("cluster")
    (d / "docker").mkdir()
    shutil.copy(DOCKER / "campaign.yaml", d / "docker" / "campaign.yaml")
    sh("sh", str(DOCKER / "make-secrets.sh"), str(d / "secrets"))
    c = Cluster(f"mluasray{uuid.uuid4().hex[:6]}", d / "docker" / "campaign.yaml")
    sh(*compose_command(), "-f", str(DOCKER / "campaign.yaml"), "build", "head", timeout=1800,
       env={**os.environ, **images})
    c.compose("up", "-d", "--no-build")
    try:
        until(lambda: c.cpus() == 2.0, timeout=90, what="two workers of one CPU joined")
        c.exec("sh", "-c", "cat > /campaigns/c.toml", stdin=CAMPAIGN)
        t0 = time.monotonic()
        c.exec("mluas-server", "campaign", "--config", "/campaigns/c.toml", "--out", "/campaigns/whole", "--jobs", "1",
               timeout=900)
        print(f"one process: 200 runs in {time.monotonic() - t0:.1f} s")
        yield c
    finally:
        c.compose("down", "-v", "--remove-orphans")


def test_the_node_image_is_the_server_with_ray_and_the_driver(cluster):
    image = json.loads(sh("docker", "image", "inspect", IMAGE).stdout)[0]
    assert image["Config"]["User"] == "mluas"
    print(f"{IMAGE} is {image['Size'] / 1e6:.0f} MB")
    versions = cluster.exec("python3", "-c", "import ray, mluas, importlib.metadata as m; "
                            "print(ray.__version__, m.version('mluas'))").split()
    pins = (DOCKER / "campaign-requirements.txt").read_text()
    assert f"ray=={versions[0]}" in pins, versions
    server = sh("docker", "run", "--rm", "mluas-server:0.3.0", "--version").stdout.split()[-1]
    assert versions[1] == server, (versions, server)


def test_a_driver_without_the_clusters_token_is_refused(cluster):
    with pytest.raises(AssertionError, match="(?i)token|auth"):
        cluster.cpus({"RAY_AUTH_TOKEN": "0" * 64})
    assert cluster.cpus() == 2.0


def test_a_200_run_campaign_across_the_workers_equals_the_single_process_one(cluster):
    t0 = time.monotonic()
    driver = cluster.driver("/campaigns/ray")
    stdout, stderr = driver.communicate(timeout=900)
    print(f"Ray, 2 workers: 200 runs in {time.monotonic() - t0:.1f} s")
    assert driver.returncode == 0, stderr[-3000:]
    assert "200 runs merged" in stdout, stdout
    recorded = cluster.recorded("/campaigns/ray")
    assert sorted(recorded) == ["shard-1-of-2", "shard-2-of-2"], "a shard per CPU of the cluster"
    assert cluster.rows("/campaigns/ray") == cluster.rows("/campaigns/whole")


def test_a_worker_killed_mid_campaign_loses_no_row_and_duplicates_none(cluster):
    """Four shards on two workers; the worker whose shard has recorded some of its 50 runs but not
    all is killed. Its shard is run again on the other worker and resumes from the volume."""
    out = "/campaigns/killed"
    driver = cluster.driver(out, "--shards", "4")

    def running_shard() -> tuple[str, str, list[int]] | None:
        """A worker container whose shard is under way, the shard and the rows it has recorded."""
        recorded = cluster.recorded(out)
        for worker in cluster.containers("worker"):
            top = sh("docker", "top", worker, "-o", "pid,args").stdout
            for k in range(1, 5):
                rows = recorded.get(f"shard-{k}-of-4", [])
                if f"--shard {k}/4" in top and 5 <= len(rows) < 40:
                    return worker, f"shard-{k}-of-4", rows
        return None

    try:
        worker, shard, before = until(running_shard, timeout=300, what="a shard under way on a worker")
        sh("docker", "kill", worker)
        killed = time.monotonic()
        stdout, stderr = driver.communicate(timeout=900)
    finally:
        driver.kill()
    print(f"killed the worker running {shard} at {len(before)} of its 50 rows; the campaign ended "
          f"{time.monotonic() - killed:.1f} s later")
    assert driver.returncode == 0, stderr[-3000:]
    assert "200 runs merged" in stdout, stdout
    recorded = cluster.recorded(out)
    indices = [i for shard_rows in recorded.values() for i in shard_rows]
    assert sorted(indices) == list(range(200)), "every sample recorded once"
    assert recorded[shard][:len(before)] == before, "the shard resumed after the rows the dead worker recorded"
    assert cluster.rows(out) == cluster.rows("/campaigns/whole")
