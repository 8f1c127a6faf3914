"""`mluas-server replay` for the tests: a recording made by `run`, served on free ports, and a
file's messages as Python's `mcap` reader reads them."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
from contextlib import contextmanager
from pathlib import Path

from conftest import BINARY
from mcap.reader import make_reader

S = 1_000_000_000


@contextmanager
def replay(path: Path, *args: str, cwd: Path | None = None):
    """`replay` on free ports (Foxglove and the dashboard), in `cwd` if given (`path` may then be
    relative, as a user types it): (the ready line, its stderr lines); stopped with SIGINT after."""
    cmd = [str(BINARY), "replay", str(path), "--foxglove", "127.0.0.1:0", "--http", "127.0.0.1:0", *args]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=cwd)
    stderr: list[str] = []
    threading.Thread(target=lambda: stderr.extend(proc.stderr), daemon=True).start()
    try:
        line = proc.stdout.readline()
        if not line:
            proc.wait(timeout=5)
            raise AssertionError(f"replay exited with {proc.returncode}: {''.join(stderr)}")
        yield json.loads(line), stderr
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 0, "".join(stderr)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def file_messages(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """The file's (log time, bytes) by topic, as Python's `mcap` reader reads it."""
    out: dict[str, list[tuple[int, bytes]]] = {}
    with path.open("rb") as f:
        for _, channel, m in make_reader(f).iter_messages(log_time_order=True):
            out.setdefault(channel.topic, []).append((m.log_time, bytes(m.data)))
    return out


def record(d: Path, duration: float = 30.0, *args: str) -> Path:
    """A headless run of `duration` s recorded every 0.05 s into `d`/run.mcap."""
    mcap = d / "run.mcap"
    cmd = [str(BINARY), "run", "--duration", str(duration), "--log-period", "0.05", "--out", str(d / "run"),
           "--no-plots", "--record", str(mcap), *args]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return mcap
