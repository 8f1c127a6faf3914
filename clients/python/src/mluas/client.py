"""The HTTP client: one method per route of `/api/v1`, and waits built on the state."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import httpx

State = dict[str, Any]
"""The server's state snapshot (`GET /api/v1/state`), as JSON."""

PHASES = ("reach", "swoop", "stabilise")
"""The mission's phases, in order."""

MANOEUVRE_PHASES = ("reposition", "return", "land", "path", "offboard")
"""The phases of a commanded manoeuvre flown instead of the mission (goto, Return, Land, a ground
station's path): in none of them is the mission "past" a phase."""


class ProblemError(Exception):
    """The server refused a request: an `application/problem+json` body (RFC 9457).

    `status` is the HTTP status; `field` and `rule` name what was wrong, when the server says.
    """

    def __init__(self, problem: dict[str, Any]):
        self.problem = problem
        self.status: int = int(problem.get("status", 0))
        self.field: str | None = problem.get("field")
        self.rule: str | None = problem.get("rule")
        where = f" ({self.field}: {self.rule})" if self.field else ""
        super().__init__(f"{self.status} {problem.get('title', '')}: {problem.get('detail', '')}{where}")


class WaitTimeout(TimeoutError):
    """A wait ran out of time; `state` is the last state seen."""

    def __init__(self, what: str, state: State):
        self.state = state
        super().__init__(
            f"timed out waiting for {what}; last state: t={state.get('sim_time')} "
            f"mode={state.get('mode')} phase={state.get('phase')}"
        )


@dataclass(frozen=True)
class Event:
    """One server-sent event: `name` (`state`, `phase_change`, `pick`, `miss`, `exit`, `mission`,
    `failsafe`, `lagged`) and its JSON `data`."""

    name: str
    data: Any


class Client:
    """A connection to `mluas-server serve`'s HTTP API.

    `token` is the bearer token when the server has one (`MLUAS_API_TOKEN`); `poll` is how often the
    waits read the state, s.
    """

    def __init__(self, url: str = "http://127.0.0.1:8080", token: str | None = None,
                 timeout: float = 5.0, poll: float = 0.05):
        headers = {"authorization": f"Bearer {token}"} if token else {}
        self.url = url.rstrip("/")
        self.poll = poll
        self._http = httpx.Client(base_url=self.url, headers=headers, timeout=timeout)

    def __enter__(self) -> Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Closes the connection pool."""
        self._http.close()

    def _call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        r = self._http.request(method, f"/api/v1{path}", json=body)
        if r.headers.get("content-type", "").startswith("application/problem+json"):
            raise ProblemError(r.json())
        r.raise_for_status()
        return r.json() if r.content else None

    # Reads.
    def health(self) -> dict[str, Any]:
        """`GET /health`: status (`ok`, `degraded`, `failed`), version, uptime, sim time, mode, the
        loop's liveness, the service tasks and the problems. A server that is not `ok` answers 503
        with the same body, which this returns too."""
        r = self._http.get("/api/v1/health")
        if r.status_code != 503:
            r.raise_for_status()
        return r.json()

    def state(self) -> State:
        """`GET /state`: the full snapshot."""
        return self._call("GET", "/state")

    def mission(self) -> dict[str, Any]:
        """`GET /mission`: the active mission as planned."""
        return self._call("GET", "/mission")

    # Commands. The simulation commands return the server's status: sim time, run, mode, clock.
    def send_mission(self, object: tuple[float, float] | None = None, cruise_speed: float | None = None,
                     altitude: float | None = None, **more: Any) -> dict[str, Any]:
        """`POST /mission`: object location (x_o, z_o) m, cruise speed v_h m/s, altitude A_z m, and any
        other field of the API (`dip_duration`, `object_masses`, `controller`, ...). Missing fields keep
        the active values. Returns the active mission; raises `ProblemError` if refused."""
        body: dict[str, Any] = dict(more)
        if object is not None:
            body["object"] = {"x": object[0], "z": object[1]}
        if cruise_speed is not None:
            body["cruise_speed"] = cruise_speed
        if altitude is not None:
            body["altitude"] = altitude
        return self._call("POST", "/mission", body)

    def pause(self) -> dict[str, Any]:
        """Pauses the run."""
        return self._call("POST", "/sim/pause")

    def resume(self) -> dict[str, Any]:
        """Resumes a paused run."""
        return self._call("POST", "/sim/resume")

    def reset(self) -> dict[str, Any]:
        """Restarts the active mission from the ground, as a new run."""
        return self._call("POST", "/sim/reset")

    def step(self, steps: int = 1) -> dict[str, Any]:
        """Takes `steps` physics steps while paused."""
        return self._call("POST", "/sim/step", {"steps": steps})

    def set_time_scale(self, time_scale: float | None = None, free_running: bool = False) -> dict[str, Any]:
        """Runs at `time_scale` × real time, or as fast as it can (`free_running`)."""
        body: dict[str, Any] = {"free_running": True} if free_running else {"time_scale": time_scale}
        return self._call("PUT", "/sim/time-scale", body)

    # Waits.
    def wait_until(self, predicate: Callable[[State], bool], timeout: float, what: str = "a condition") -> State:
        """Reads the state until `predicate(state)` holds; raises `WaitTimeout` after `timeout` s."""
        until = time.monotonic() + timeout
        while True:
            s = self.state()
            if predicate(s):
                return s
            if time.monotonic() > until:
                raise WaitTimeout(what, s)
            time.sleep(self.poll)

    def wait_for_phase(self, phase: str, timeout: float = 60.0) -> State:
        """Waits until the mission is in `phase` (`reach`, `swoop`, `stabilise`) or past it."""
        if phase not in PHASES:
            raise ValueError(f"phase must be one of {PHASES}")
        def reached(s: State) -> bool:
            return s["phase"] in PHASES and PHASES.index(s["phase"]) >= PHASES.index(phase)

        return self.wait_until(reached, timeout, f"phase {phase}")

    def wait_for_picks(self, count: int = 1, timeout: float = 60.0) -> State:
        """Waits until `count` hooks carry their objects."""
        return self.wait_until(lambda s: sum(p["attached"] for p in s["payloads"]) >= count, timeout,
                               f"{count} pick(s)")

    def wait_for_end(self, timeout: float = 120.0) -> str:
        """Waits until the run ends; returns its exit status (`completed`, `landed`, `diverged`,
        `hit_ground`, `thrust_saturated`)."""
        end = self.wait_until(lambda s: s["mode"] == "ended", timeout, "the end of the run")
        return end["exit_status"]["status"]

    # Streams.
    def events(self, rate: float = 0.0, timeout: float | None = None) -> Iterator[Event]:
        """The server-sent events, as they come: every phase change, pick, miss, exit, mission and
        failsafe, plus the state `rate` times a second (and once at the start). Stops when the
        server closes the stream or after `timeout` s without any event."""
        with self._http.stream("GET", "/api/v1/events", params={"rate": rate},
                               timeout=httpx.Timeout(self._http.timeout.connect, read=timeout)) as r:
            if r.headers.get("content-type", "").startswith("application/problem+json"):
                r.read()
                raise ProblemError(r.json())
            name = None
            for line in r.iter_lines():
                if line.startswith("event:"):
                    name = line.split(":", 1)[1].strip()
                elif line.startswith("data:") and name:
                    yield Event(name, json.loads(line.split(":", 1)[1]))
                    name = None
