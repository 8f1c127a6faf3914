"""Zenoh client helpers for the tests: a client session to given endpoints, scouting off."""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "clients" / "examples"))
from external_pd_controller import open_session as session  # noqa: E402,F401  (a client session, scouting off)


class Collector:
    """Subscribes to a key expression and keeps (key, payload as JSON) of every sample."""

    def __init__(self, s: zenoh.Session, key: str):
        self.samples: list[tuple[str, dict]] = []
        self._lock = threading.Lock()
        self._sub = s.declare_subscriber(key, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.samples.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())))

    def by_key(self) -> dict[str, list[dict]]:
        out: dict[str, list[dict]] = {}
        with self._lock:
            for k, v in self.samples:
                out.setdefault(k, []).append(v)
        return out

    def close(self) -> None:
        self._sub.undeclare()


def query(s: zenoh.Session, key: str, payload: dict | None = None, timeout: float = 3.0) -> list:
    """(ok, JSON) of every reply."""
    kwargs = {"timeout": timeout}
    if payload is not None:
        kwargs["payload"] = json.dumps(payload)
    out = []
    for r in s.get(key, **kwargs):
        if r.ok is not None:
            out.append((True, json.loads(r.ok.payload.to_bytes())))
        else:
            out.append((False, json.loads(r.err.payload.to_bytes())))
    return out
