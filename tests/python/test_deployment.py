"""docker/ for real: the images built (from public base images where the engine has them, else from
docker/local-images.sh's, made from Debian's packages and the host's toolchain), the deployment of
docker/compose.yaml brought up protected, and real clients in containers of their own on the
compose network (tests/docker/client.py, curl): HTTP with and without the token, pymavlink over UDP
and TCP, Zenoh through the router as viewer and as operator. Then broken on purpose: the router cut
off the network and back, and restarted; the server's process killed with SIGKILL and restarted by
its policy (its telemetry log kept, a ground station and the dashboard back on their own); a ground
station cut off past the link-loss timeout; an external controller in lockstep cut off.

Needs a Docker engine with Compose (`docker compose` or `docker-compose`). Without one these tests
are skipped, except where MLUAS_REQUIRE_DOCKER=1 (.ci/run sets it): there they fail. The host side
of every published port is a free one, and the project has a name of its own, so a deployment or a
`serve` of the user's is never touched."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from conftest import ROOT, free_port, until
from docker_helpers import CLIENTS, DOCKER, compose_command, images, sh, skip_without_engine

skip_without_engine()


@dataclass
class Deployment:
    project: str
    dir: Path
    env: dict
    http: str

    @property
    def network(self) -> str:
        return f"{self.project}_default"

    def container(self, service: str) -> str:
        return sh("docker", "ps", "-aq", "--filter", f"label=com.docker.compose.project={self.project}",
                  "--filter", f"label=com.docker.compose.service={service}").stdout.split()[0]

    def compose(self, *args: str, timeout: float = 300) -> subprocess.CompletedProcess:
        return sh(*compose_command(), "-p", self.project, "-f", str(self.dir / "docker" / "compose.yaml"), *args,
                  timeout=timeout, env=self.env)

    @contextmanager
    def cut_off(self, container: str, alias: str | None = None):
        """`container` off the compose network for the block's time (a partition), then back,
        under its compose name `alias` for those that others reach by name."""
        sh("docker", "network", "disconnect", self.network, container)
        try:
            yield
        finally:
            sh("docker", "network", "connect", *(["--alias", alias] if alias else []), self.network, container)

    def run(self, *args: str, timeout: float = 120) -> list[dict]:
        """A client container on the compose network, to its end: the JSON lines it printed."""
        out = sh("docker", "run", "--rm", "--network", self.network, "-v", f"{self.dir / 'secrets'}:/secrets:ro",
                 CLIENTS, "client.py", *args, timeout=timeout)
        return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]

    def start(self, *args: str) -> str:
        """A client container left running: its name (`lines(name)` once it has ended)."""
        name = f"{self.project}-client-{uuid.uuid4().hex[:8]}"
        sh("docker", "run", "-d", "--name", name, "--network", self.network, "-v",
           f"{self.dir / 'secrets'}:/secrets:ro", CLIENTS, "client.py", *args)
        return name

    def lines(self, name: str, timeout: float = 180) -> list[dict]:
        sh("docker", "wait", name, timeout=timeout)
        out = sh("docker", "logs", name)
        sh("docker", "rm", name)
        assert "Traceback" not in out.stderr, out.stderr
        return [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]

    def curl(self, *args: str) -> str:
        out = sh("docker", "run", "--rm", "--network", self.network, "-v", f"{self.dir / 'secrets'}:/secrets:ro",
                 "--entrypoint", "sh", CLIENTS, "-c", "curl -s " + " ".join(args))
        return out.stdout

    def command(self, path: str) -> httpx.Response:
        """A mutating request from the host, with the deployment's token."""
        token = (self.dir / "secrets" / "api_token").read_text().strip()
        r = httpx.post(f"{self.http}{path}", headers={"Authorization": f"Bearer {token}"}, timeout=5)
        r.raise_for_status()
        return r

    def state(self) -> dict:
        return httpx.get(f"{self.http}/api/v1/state", timeout=5).json()

    def health(self) -> tuple[int, dict]:
        r = httpx.get(f"{self.http}/api/v1/health", timeout=5)
        return r.status_code, r.json()

    def wait_healthy(self, timeout: float) -> float:
        """Seconds until the health route answers 200 from the host."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            try:
                if self.health()[0] == 200:
                    return time.monotonic() - t0
            except (httpx.HTTPError, ValueError):
                pass
            time.sleep(0.25)
        raise AssertionError(f"not healthy within {timeout} s: {self.compose('logs', '--tail', '40').stdout}")


@pytest.fixture(scope="module")
def deployment(images, tmp_path_factory) -> Deployment:
    """docker/compose.yaml up, as its header says, in a folder of the test's own: the compose file,
    the router's ACL and the secrets of make-secrets.sh; host ports free ones."""
    d = tmp_path_factory.mktemp("deployment")
    (d / "docker").mkdir()
    shutil.copy(DOCKER / "compose.yaml", d / "docker" / "compose.yaml")
    (d / "docs" / "zenoh").mkdir(parents=True)
    shutil.copy(ROOT / "docs" / "zenoh" / "protected.json5", d / "docs" / "zenoh")
    sh("sh", str(DOCKER / "make-secrets.sh"), str(d / "secrets"))
    os.chmod(d / "secrets", 0o755)  # the client containers' root reads them through a bind mount
    ports = {"MLUAS_HTTP_PORT": free_port(), "MLUAS_MAVLINK_PORT": free_port(), "MLUAS_MAVLINK_TCP_PORT": free_port(),
             "MLUAS_ZENOH_PORT": free_port()}
    env = {**os.environ, **images, **{k: str(v) for k, v in ports.items()}}
    dep = Deployment(f"mluastest{uuid.uuid4().hex[:6]}", d, env, f"http://127.0.0.1:{ports['MLUAS_HTTP_PORT']}")
    dep.compose("up", "-d", "--no-build")
    try:
        dep.wait_healthy(60)
        yield dep
    finally:
        dep.compose("down", "-v", "--remove-orphans")


def test_the_server_image_is_small_unprivileged_and_healthy(deployment):
    image = json.loads(sh("docker", "image", "inspect", "mluas-server:0.3.0").stdout)[0]
    assert image["Config"]["User"] == "mluas"
    assert image["Config"]["Healthcheck"]["Test"][-1].endswith("http://127.0.0.1:8080/api/v1/health || exit 1")
    size_mb = image["Size"] / 1e6
    print(f"mluas-server:0.3.0 is {size_mb:.0f} MB")
    assert size_mb < 200, size_mb
    # Docker's own health check turns healthy (every 10 s, after a 5 s start period).
    server = deployment.container("server")
    until = time.monotonic() + 40
    while time.monotonic() < until:
        status = json.loads(sh("docker", "inspect", server).stdout)[0]["State"]["Health"]["Status"]
        if status == "healthy":
            break
        time.sleep(1)
    assert status == "healthy"


def test_http_across_the_network_with_and_without_the_token(deployment):
    d = deployment
    refused = d.curl("-o /dev/null -w '%{http_code}' -X POST http://server:8080/api/v1/sim/pause")
    assert refused == "401", refused
    assert d.state()["mode"] == "running"
    ok = d.curl("-o /dev/null -w '%{http_code}' -X POST -H \"Authorization: Bearer $(cat /secrets/api_token)\" "
                "http://server:8080/api/v1/sim/pause")
    assert ok == "200", ok
    assert d.state()["mode"] == "paused"
    d.curl("-X POST -H \"Authorization: Bearer $(cat /secrets/api_token)\" http://server:8080/api/v1/sim/resume")
    assert d.state()["mode"] == "running"
    page = d.curl("http://server:8080/")
    assert "<html" in page.lower() and "dashboard" in page.lower()
    assert json.loads(d.curl("http://server:8080/api/v1/state"))["mission"]["object"] == {"x": 12.5, "z": 0.5}


@pytest.mark.parametrize("url", ["udpout:server:14560", "tcp:server:5760"])
def test_a_ground_station_container_sees_the_four_and_only_signed_changes_count(deployment, url):
    d = deployment
    before = d.state()["mission"]["cruise_speed"]
    unsigned = d.run("mavlink", url, "--set-speed", "0.21", "--seconds", "5")
    heard = set().union(*(set(x["systems"]) for x in unsigned if x["kind"] == "second"))
    assert heard == {1, 2, 3, 4}, unsigned
    assert d.state()["mission"]["cruise_speed"] == before, "an unsigned PARAM_SET changed the protected server"
    signed = d.run("mavlink", url, "--passphrase-file", "/secrets/signing_passphrase", "--set-speed", "0.22",
                   "--seconds", "5")
    assert {"kind": "param", "value": 0.22} in signed, signed
    assert abs(d.state()["mission"]["cruise_speed"] - 0.22) < 1e-6


def test_zenoh_through_the_router_reads_for_the_viewer_and_changes_only_for_the_operator(deployment):
    d = deployment
    d.command("/api/v1/sim/reset")  # from t = 0: a mission change is refused in the swoop
    viewer = d.run("zenoh", "viewer", "/secrets/zenoh_viewer", "--query-speed", "0.23", "--seconds", "2")
    assert {"kind": "query", "replies": 0, "cruise_speeds": [], "errors": []} in viewer, viewer
    assert sum(x["kind"] == "telemetry" for x in viewer) > 50, "a viewer reads the telemetry"
    operator = d.run("zenoh", "operator", "/secrets/zenoh_operator", "--query-speed", "0.24", "--seconds", "1")
    assert {"kind": "query", "replies": 1, "cruise_speeds": [0.24], "errors": []} in operator, operator
    assert abs(d.state()["mission"]["cruise_speed"] - 0.24) < 1e-6


def telemetry_gap(lines: list[dict]) -> tuple[float, list[dict]]:
    """The longest wall-time gap between two telemetry samples, s, and the samples."""
    samples = [x for x in lines if x["kind"] == "telemetry"]
    gaps = [b["wall"] - a["wall"] for a, b in zip(samples, samples[1:])]
    return max(gaps, default=0.0), samples


def test_the_router_cut_off_for_10_s_and_back(deployment):
    """The server keeps real time while its router is gone; a subscriber through the router gets
    telemetry again soon after it is back, in order (sim time increasing, within a run), and sees
    the server's liveliness token go and come back."""
    d = deployment
    d.command("/api/v1/sim/reset")  # a run of 100 s: telemetry is published only while it steps
    sub = d.start("zenoh", "viewer", "/secrets/zenoh_viewer", "--seconds", "35")
    time.sleep(8)
    router = d.container("zenohd")
    t0 = d.state()["loop_stats"]["sim_time"]
    w0 = time.monotonic()
    with d.cut_off(router, alias="zenohd"):
        time.sleep(10)
        rtf_cut = d.state()["real_time_factor"]
    w1 = time.monotonic()
    t1 = d.state()["loop_stats"]["sim_time"]
    lines = d.lines(sub)
    gap, samples = telemetry_gap(lines)
    print(f"partition 10 s: sim advanced {t1 - t0:.2f} s in {w1 - w0:.2f} s of wall time; "
          f"RTF while cut {rtf_cut:.4f}; longest telemetry gap {gap:.2f} s")
    assert abs((t1 - t0) - (w1 - w0)) < 0.5, "the server kept real time"
    assert rtf_cut > 0.9, "the loop was not held up (one second's factor: this VM's stalls move it a few %)"
    assert 9.0 < gap < 10.0 + 15.0, "the gap is the cut, and telemetry came back within 15 s"
    after = [s for s in samples if s["wall"] > samples[0]["wall"] + 8 + gap]
    assert after, "telemetry after the rejoin"
    for a, b in zip(samples, samples[1:]):
        assert (b["run"], b["sim_time"]) > (a["run"], a["sim_time"]), "out of order after the rejoin"
    # Liveliness shows the gap: the server's token dropped during the cut, back after it.
    alive = [x["alive"] for x in lines if x["kind"] == "liveliness"]
    assert alive[:1] == [True] and False in alive and alive[-1] is True, alive
    assert d.health()[0] == 200


def test_the_server_killed_with_sigkill_comes_back_and_its_tlog_survives(deployment):
    """SIGKILL to the server's process (a crash, not a stop: the restart policy applies); health is
    green again, a ground station that kept running hears the four again on its own, and the
    telemetry log on the volume reads whole up to its last flush."""
    d = deployment
    gcs = d.start("mavlink", "udpout:server:14560", "--seconds", "40")
    time.sleep(6)
    server = d.container("server")
    pid = json.loads(sh("docker", "inspect", server).stdout)[0]["State"]["Pid"]
    killed, killed_wall = time.monotonic(), time.time()
    os.kill(pid, 9)
    back = d.wait_healthy(60) + 0  # from the kill
    recovery = time.monotonic() - killed
    lines = [x for x in d.lines(gcs) if x["kind"] == "second"]
    silent = [x for x in lines if not x["systems"]]
    resumed = [x for x in lines if set(x["systems"]) == {1, 2, 3, 4} and silent and x["wall"] > silent[-1]["wall"]]
    print(f"SIGKILL: healthy again after {recovery:.1f} s; the ground station heard nothing for {len(silent)} s")
    assert back < 60 and silent, "the kill was seen"
    assert resumed, "the ground station heard the four again without reconnecting by hand"
    # The crashed server's tlog, kept beside the new one (mluas.tlog.1), read with pymavlink from
    # the volume: whole frames, in order, up to within its flush period (1 s) of the kill.
    volume = f"{d.project}_state"
    out = sh("docker", "run", "--rm", "-v", f"{volume}:/state:ro", "--entrypoint", "python3", CLIENTS, "-c",
             "from pymavlink import mavutil\n"
             "for f in ('/state/mluas.tlog.1', '/state/mluas.tlog'):\n"
             "    m = mavutil.mavlink_connection(f)\n"
             "    n, last, back = 0, 0.0, 0\n"
             "    while (msg := m.recv_match()) is not None:\n"
             "        n += 1; back += msg._timestamp < last; last = msg._timestamp\n"
             "    print(n, back, last)\n").stdout.splitlines()
    (old_frames, old_back, old_last), (new_frames, new_back, _) = [line.split() for line in out]
    print(f"tlog: {old_frames} frames before the kill, the last {killed_wall - float(old_last):.2f} s before it")
    assert int(old_frames) > 1000 and int(old_back) == 0 and int(new_frames) > 100 and int(new_back) == 0, out
    assert killed_wall - float(old_last) < 2.0, "the crashed log holds all but its last flush period"


def test_a_ground_station_cut_off_past_the_link_loss_timeout_is_forgotten_then_heard_again(deployment):
    """The docs: a peer silent for 30 s is forgotten (`mluas_mavlink_peers_expired`); its streams
    stop, and its next frame makes it a peer again."""
    d = deployment

    def expired() -> float:
        text = httpx.get(f"{d.http}/metrics", timeout=5).text
        return float(re.search(r"^mluas_mavlink_peers_expired_total (\S+)$", text, re.M).group(1))

    before = expired()
    gcs = d.start("mavlink", "udpout:server:14560", "--seconds", "55")
    time.sleep(6)
    with d.cut_off(gcs):
        time.sleep(36)
        gone = expired()
    lines = [x for x in d.lines(gcs) if x["kind"] == "second"]
    assert gone >= before + 1, (before, gone)
    assert set(lines[-1]["systems"]) == {1, 2, 3, 4}, lines[-5:]


def test_the_router_restarted(deployment):
    """`docker restart` of the router: a subscriber that stays gets telemetry again, in order."""
    d = deployment
    d.command("/api/v1/sim/reset")  # a run of 100 s: telemetry is published only while it steps
    sub = d.start("zenoh", "viewer", "/secrets/zenoh_viewer", "--seconds", "30")
    time.sleep(6)
    t0 = time.monotonic()
    sh("docker", "restart", d.container("zenohd"))
    restarted = time.monotonic() - t0
    gap, samples = telemetry_gap(d.lines(sub))
    print(f"router restart: {restarted:.1f} s; longest telemetry gap {gap:.2f} s")
    assert samples and samples[-1]["wall"] - samples[0]["wall"] > 20, "telemetry after the restart"
    assert gap < restarted + 15
    for a, b in zip(samples, samples[1:]):
        assert (b["run"], b["sim_time"]) > (a["run"], a["sim_time"])


@pytest.mark.parametrize("cut", ["controller", "router"])
def test_an_external_controller_in_its_own_container_flies_in_lockstep_through_the_router(deployment, cut):
    """The Python controller of clients/examples, as operator, through the router: the run it flies
    steps only as it answers. With the controller cut off the network, or the router between it
    and the server, the run waits in its failsafe at a step boundary and goes on when the path is
    back (the pending request is sent again every lockstep timeout)."""
    d = deployment
    for step in ("reset", "pause", "reset"):  # a new run, paused before its first step
        d.command(f"/api/v1/sim/{step}")
    token = (d.dir / "secrets" / "api_token").read_text().strip()
    r = httpx.post(f"{d.http}/api/v1/mission", json={"controller": "external"},
                   headers={"Authorization": f"Bearer {token}"}, timeout=5)
    assert r.status_code == 202, r.text
    d.command("/api/v1/sim/resume")
    name = f"{d.project}-controller"
    sh("docker", "run", "-d", "--name", name, "--network", d.network, "-v", f"{d.dir / 'secrets'}:/secrets:ro",
       "-v", f"{ROOT / 'clients' / 'examples'}:/examples:ro", CLIENTS, "/examples/external_pd_controller.py",
       "--connect", "tcp/zenohd:7447", "--user", "operator", "--password-file", "/secrets/zenoh_operator",
       "--seconds", "50")
    try:
        until(lambda: d.state()["controller"] == "external" and d.state()["steps"] >= 2000, timeout=30,
              what="the external controller flying")
        with d.cut_off(name) if cut == "controller" else d.cut_off(d.container("zenohd"), alias="zenohd"):
            time.sleep(4)
            held = d.state()
            time.sleep(2)
            assert d.state()["steps"] == held["steps"] and held["mode"] == "failsafe", held["mode"]
        back = time.monotonic()
        until(lambda: d.state()["steps"] > held["steps"], timeout=20, what="the run going on after the cut")
        print(f"lockstep, {cut} cut off: held at step {held['steps']} in failsafe; "
              f"stepping again {time.monotonic() - back:.1f} s after the cut ended")
        assert d.state()["mode"] == "running"
    finally:
        sh("docker", "rm", "-f", name, check=False)


def test_the_dashboard_reconnects_after_the_server_container_restarts(deployment, browser):
    """The page at the published port (Chromium on the host): live, "reconnecting…" while the
    server's process is down (SIGKILL), live again on the restarted one's stream."""
    from selenium.webdriver.common.by import By

    d = deployment
    browser.get(f"{d.http}/")
    until(lambda: browser.find_element(By.ID, "link").text == "live", timeout=15, what="the stream")
    pid = json.loads(sh("docker", "inspect", d.container("server")).stdout)[0]["State"]["Pid"]
    os.kill(pid, 9)
    until(lambda: browser.find_element(By.ID, "link").text == "reconnecting…", what="reconnecting shown")
    t0 = time.monotonic()
    until(lambda: browser.find_element(By.ID, "link").text == "live", timeout=30, what="reconnected")
    print(f"dashboard: live again {time.monotonic() - t0:.1f} s after it showed reconnecting")
    assert d.health()[0] == 200
