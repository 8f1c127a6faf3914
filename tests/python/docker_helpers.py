"""What the tests that run containers share (test_deployment.py, test_campaign_cluster.py): the
engine and its Compose found or the module skipped, commands run with their output kept for the
failure message, and the images made once per machine: the public base images where the engine has
them, else docker/local-images.sh's (Debian's packages and the host's toolchain), the server's, the
router's and the test clients'."""

from __future__ import annotations

import os
import re
import shutil
import subprocess

import pytest

from conftest import ROOT

DOCKER = ROOT / "docker"
CLIENTS = "mluas-test/clients:latest"


def sh(*cmd: str, timeout: float = 120, check: bool = True, env: dict | None = None) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    assert not check or out.returncode == 0, f"{' '.join(cmd)}\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
    return out


def compose_command() -> list[str] | None:
    for cmd in (["docker", "compose"], ["docker-compose"]):
        if shutil.which(cmd[0]) and subprocess.run([*cmd, "version"], capture_output=True).returncode == 0:
            return cmd
    return None


def engine_ready() -> bool:
    return bool(shutil.which("docker")) and subprocess.run(["docker", "info"], capture_output=True).returncode == 0


def skip_without_engine() -> None:
    """Called at a test module's top: skips it where no engine with Compose answers, except where
    MLUAS_REQUIRE_DOCKER=1 (.ci/run sets it): there it fails."""
    if not (engine_ready() and compose_command()):
        if os.environ.get("MLUAS_REQUIRE_DOCKER") == "1":
            raise RuntimeError("MLUAS_REQUIRE_DOCKER=1 but no Docker engine with Compose answers")
        pytest.skip("no Docker engine with Compose here", allow_module_level=True)


def have_image(name: str) -> bool:
    return subprocess.run(["docker", "image", "inspect", name], capture_output=True).returncode == 0


@pytest.fixture(scope="module")
def images() -> dict:
    """The base images compose builds with (public, else local), the server's and the router's
    images built, and the clients' image; each made once per machine (Docker's cache)."""
    zenoh = re.search(r'^zenoh = \{ version = "=([0-9.]+)"', (ROOT / "Cargo.toml").read_text(), re.M).group(1)
    public = {"RUST_IMAGE": "rust:1.95-slim-bookworm", "RUN_IMAGE": "debian:bookworm-slim",
              "ZENOH_IMAGE": f"eclipse/zenoh:{zenoh}"}
    if all(have_image(i) for i in public.values()):
        bases = public
    else:
        args = sh("bash", str(DOCKER / "local-images.sh"), timeout=1800).stdout
        bases = dict(re.findall(r"--build-arg (\w+)=(\S+?)'?(?:\s|$)", args))
        bases["ZENOH_IMAGE"] = f"mluas-local/zenohd:{zenoh}"
        if not have_image(bases["ZENOH_IMAGE"]):
            sh("docker", "build", "--build-arg", f"RUST_IMAGE={bases['RUST_IMAGE']}", "--build-arg",
               f"RUN_IMAGE={bases['RUN_IMAGE']}", "-f", str(DOCKER / "zenohd.Dockerfile"), "-t", bases["ZENOH_IMAGE"],
               str(DOCKER), timeout=3600)
    env = {**os.environ, **bases}
    sh(*compose_command(), "-f", str(DOCKER / "compose.yaml"), "build", "server", timeout=3600, env=env)
    sh("docker", "build", "--build-arg", f"RUN_IMAGE={bases['RUN_IMAGE']}", "-f",
       str(ROOT / "tests" / "docker" / "clients.Dockerfile"), "-t", CLIENTS, str(ROOT / "tests" / "docker"), timeout=1800)
    return bases
