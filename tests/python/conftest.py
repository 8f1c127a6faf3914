"""Fixtures that start the real `mluas-server serve` binary on loopback and stop it with SIGINT."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import httpx
import pytest

ROOT = Path(__file__).resolve().parents[2]
BINARY = Path(os.environ.get("MLUAS_SERVER", ROOT / "target" / "release" / "mluas-server"))


@dataclass
class Server:
    """A running server: its process, base URL and a client."""

    proc: subprocess.Popen
    url: str
    client: httpx.Client
    stderr: list[str] = field(default_factory=list)
    zenoh: list[str] = field(default_factory=list)
    mavlink_tcp: list[str] = field(default_factory=list)
    #: The UDP lockstep address, `udp://host:port` (None: off).
    lockstep_udp: str | None = None
    #: The live Foxglove view, `ws://host:port` (None: off).
    foxglove: str | None = None

    def state(self) -> dict:
        r = self.client.get("/api/v1/state")
        r.raise_for_status()
        return r.json()

    def wait_for(self, predicate, timeout: float = 10.0) -> dict:
        """Polls /api/v1/state until `predicate(state)` holds; fails after `timeout` seconds."""
        until = time.monotonic() + timeout
        while True:
            s = self.state()
            if predicate(s):
                return s
            if time.monotonic() > until:
                raise AssertionError(f"timed out; last state: t={s['sim_time']} mode={s['mode']} phase={s['phase']}")
            time.sleep(0.02)

    def stop(self) -> float:
        """SIGINT, then waits; returns how long the process took to exit, s."""
        if self.proc.poll() is not None:
            return 0.0
        t0 = time.monotonic()
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=10)
        return time.monotonic() - t0


def metric(srv: "Server", name: str, labels: str = "") -> float:
    """The value of OpenMetrics sample `name{labels}` in the server's /metrics."""
    text = srv.client.get("/metrics").text
    for line in text.splitlines():
        if line.startswith(f"{name}{{{labels}}} " if labels else f"{name} "):
            return float(line.split()[-1])
    raise AssertionError(f"{name}{{{labels}}} not in /metrics")


#: The ports `serve` takes with no flags: HTTP, MAVLink TCP, Zenoh; MAVLink UDP, UDP lockstep.
DEFAULT_PORTS = {"tcp": (8080, 5760, 7447), "udp": (14560, 9002)}


def port_taken(kind: str, port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM if kind == "tcp" else socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
            return False
        except OSError:
            return True


@contextmanager
def own_network() -> Iterator[int | None]:
    """The calling thread, and every process it starts, in a network namespace of its own with only
    loopback, so a test may use the default ports (8080, 14550, 14560, 5760, 7447) while a server
    the user runs holds them outside. Yields a descriptor of the outer namespace (for a child that
    must reach the network: `outside(fd)` as its preexec_fn), or None where no namespace can be made
    (not root): then the test runs on the machine's loopback, and fails at once, saying why, if a
    default port is taken there."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    clone_newnet = 0x40000000
    outer = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    if libc.unshare(clone_newnet) != 0:
        os.close(outer)
        taken = [p for kind, ports in DEFAULT_PORTS.items() for p in ports if port_taken(kind, p)]
        assert not taken, f"default ports {taken} are taken and no network namespace can be made (run as root)"
        yield None
        return
    try:
        subprocess.run(["ip", "link", "set", "lo", "up"], check=True)
        yield outer
    finally:
        if libc.setns(outer, clone_newnet) != 0:
            raise OSError(ctypes.get_errno(), "setns back to the outer network")
        os.close(outer)


def outside(fd: int | None):
    """A preexec_fn that puts a child back in the outer network namespace `fd` (None: no-op)."""
    import ctypes

    def enter() -> None:
        if fd is not None and ctypes.CDLL(None, use_errno=True).setns(fd, 0x40000000) != 0:
            raise OSError(ctypes.get_errno(), "setns")

    return enter


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(*args: str, env: dict | None = None, zenoh: bool = False, mavlink: bool = False,
                 cwd: Path | None = None) -> Server:
    """Starts `mluas-server serve` on a free loopback port and waits for its ready line. Without
    `zenoh`, the Zenoh session is off (so servers never compete for a Zenoh port); with it, the
    caller passes the Zenoh endpoints. The same for MAVLink. `cwd`: where it runs (relative paths)."""
    assert BINARY.exists(), f"build the server first: {BINARY}"
    full_env = {k: v for k, v in os.environ.items() if not k.startswith("MLUAS_")}
    full_env.update(env or {})
    cmd = [str(BINARY), "serve", *([] if "--http-listen" in args else ["--http-listen", "127.0.0.1:0"]), *args]
    if not zenoh:
        cmd.append("--no-zenoh")
    if not mavlink:
        cmd.append("--no-mavlink")
    elif "--mavlink-tcp-listen" not in args:
        cmd += ["--mavlink-tcp-listen", f"127.0.0.1:{free_port()}"]  # never the shared 5760
    if not {"--lockstep-udp-listen", "--no-lockstep-udp", "--protected"} & set(args):
        cmd += ["--lockstep-udp-listen", "127.0.0.1:0"]  # never the shared 9002
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=full_env, cwd=cwd)
    stderr: list[str] = []
    threading.Thread(target=lambda: stderr.extend(proc.stderr), daemon=True).start()
    line = proc.stdout.readline()
    if not line:
        proc.wait(timeout=5)
        raise AssertionError(f"server exited with {proc.returncode}: {''.join(stderr)}")
    ready = json.loads(line)
    assert ready["event"] == "ready"
    client = httpx.Client(base_url=ready["http"], timeout=5.0)
    return Server(proc, ready["http"], client, stderr, ready["zenoh"], ready.get("mavlink_tcp", []),
                  ready.get("lockstep_udp"), ready.get("foxglove"))


@pytest.fixture(autouse=True)
def pymavlink_dialect_kept() -> Iterator[None]:
    """pymavlink's dialect is one global for the whole run: a test that switches it (say
    `mavlink_connection(..., dialect="ardupilotmega")`) makes every later test decode the server's
    CURRENT_MODE as UNKNOWN_436 from system 0. Fail the test that does it, not the ones after."""
    import sys

    before = getattr(sys.modules.get("pymavlink.mavutil"), "current_dialect", None)
    yield
    after = getattr(sys.modules.get("pymavlink.mavutil"), "current_dialect", None)
    assert before is None or after == before, f"this test switched pymavlink's dialect {before} -> {after}"


@pytest.fixture
def serve() -> Iterator:
    """A factory: `serve("--time-scale", "20")` starts a server, stopped at teardown."""
    started: list[Server] = []

    def factory(*args: str, env: dict | None = None, zenoh: bool = False, mavlink: bool = False,
                cwd: Path | None = None) -> Server:
        s = start_server(*args, env=env, zenoh=zenoh, mavlink=mavlink, cwd=cwd)
        started.append(s)
        return s

    yield factory
    for s in started:
        s.stop()
        s.client.close()


class EventStream:
    """Reads `GET /api/v1/events` on a thread and keeps every (event, data) pair."""

    def __init__(self, url: str, rate: float = 5.0):
        self.events: list[tuple[str, dict]] = []
        self._thread = threading.Thread(target=self._read, args=(url, rate), daemon=True)
        self._connected = threading.Event()
        self._thread.start()
        assert self._connected.wait(5), "event stream did not connect"

    def _read(self, url: str, rate: float) -> None:
        with httpx.stream("GET", f"{url}/api/v1/events", params={"rate": rate}, timeout=None) as r:
            assert r.headers["content-type"].startswith("text/event-stream")
            self._connected.set()
            name = None
            for line in r.iter_lines():
                if line.startswith("event:"):
                    name = line.split(":", 1)[1].strip()
                elif line.startswith("data:") and name:
                    self.events.append((name, json.loads(line.split(":", 1)[1])))
                    name = None

    def named(self, name: str) -> list[dict]:
        return [d for n, d in self.events if n == name]

    def wait_for(self, name: str, count: int = 1, timeout: float = 10.0) -> list[dict]:
        until = time.monotonic() + timeout
        while len(self.named(name)) < count:
            if time.monotonic() > until:
                raise AssertionError(f"{count} `{name}` events not seen; got {[n for n, _ in self.events][-20:]}")
            time.sleep(0.02)
        return self.named(name)


CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
DRIVER = shutil.which("chromedriver")


@pytest.fixture
def browser():
    """Headless Chromium (Debian's `chromium` and `chromium-driver`, installed by tests/run), driven
    by the pinned Selenium."""
    from selenium import webdriver

    assert CHROMIUM and DRIVER, "no chromium or chromedriver: tests/run installs Debian's chromium and chromium-driver"
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for a in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--window-size=1280,1000",
              "--disable-gpu", "--no-first-run"):
        opts.add_argument(a)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    d = webdriver.Chrome(options=opts, service=webdriver.ChromeService(executable_path=DRIVER))
    d.set_script_timeout(10)
    yield d
    d.quit()


def until(predicate, timeout: float = 10.0, what: str = "a condition"):
    """The first true value of `predicate()` within `timeout` s (an exception counts as not yet)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            v = predicate()
        except Exception:  # noqa: BLE001 - the page may still be loading
            v = None
        if v:
            return v
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}")
