"""The Python client (clients/python, installed in the test venv) and its console script, against
the real server."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from mluas import Client, ProblemError, WaitTimeout

MLUAS = Path(sys.executable).parent / "mluas"


def test_a_mission_scripted_with_the_client_flies_to_its_picks_and_completes(serve):
    srv = serve("--time-scale", "20", "--paused")
    with Client(srv.url) as sim:
        assert sim.health()["status"] == "ok"
        active = sim.send_mission(object=(12.0, 0.4), cruise_speed=0.3, altitude=6.5)
        assert active["mission"]["object"] == {"x": 12.0, "z": 0.4}
        assert sim.mission()["mission"]["altitude"] == 6.5
        assert sim.state()["mode"] == "paused"
        assert sim.step(10)["steps"] >= 10
        sim.resume()
        swoop = sim.wait_for_phase("swoop", timeout=30)
        assert swoop["phase"] in ("swoop", "stabilise")
        picked = sim.wait_for_picks(3, timeout=30)
        assert all(p["attached"] for p in picked["payloads"])
        assert sim.wait_for_end(timeout=60) == "completed"
        assert sim.state()["mission"]["cruise_speed"] == 0.3


def test_refusals_raise_the_problem_and_waits_time_out(serve):
    srv = serve("--paused")
    with Client(srv.url, poll=0.01) as sim:
        with pytest.raises(ProblemError) as e:
            sim.send_mission(cruise_speed=-1.0)
        assert (e.value.status, e.value.field) == (422, "cruise_speed")
        assert "cruise_speed" in str(e.value) and e.value.rule
        with pytest.raises(ProblemError) as e:
            sim.pause()  # already paused
        assert e.value.status == 409
        with pytest.raises(WaitTimeout) as w:
            sim.wait_for_picks(1, timeout=0.2)
        assert w.value.state["mode"] == "paused"
        with pytest.raises(ValueError):
            sim.wait_for_phase("cruise")


def test_the_token_and_the_event_stream(serve):
    srv = serve("--time-scale", "20", env={"MLUAS_API_TOKEN": "s3cret"})
    with Client(srv.url) as anonymous:
        with pytest.raises(ProblemError) as e:
            anonymous.pause()
        assert e.value.status == 401
    with Client(srv.url, token="s3cret") as sim:
        names = []
        for ev in sim.events(rate=0.0, timeout=30):
            names.append(ev.name)
            if ev.name == "pick":
                assert ev.data["hook"] in (1, 2, 3)
                break
        assert names[0] == "state" and "phase_change" in names and names[-1] == "pick"
        sim.pause()
        sim.reset()
        assert sim.state()["run"] == 2


def run_cli(srv, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([str(MLUAS), "--url", srv.url, *args], capture_output=True, text=True, timeout=timeout)


def test_the_console_script_sends_a_mission_and_waits_for_its_end(serve):
    # Paused until the mission is in (as tests/python/test_examples.py: at time scale 25 the chain
    # could be past the point where the mission can begin by the time Python has started).
    srv = serve("--time-scale", "25", "--paused")
    proc = subprocess.Popen([str(MLUAS), "--url", srv.url, "mission", "--object", "12.0,0.5", "--speed", "0.25",
                             "--altitude", "7", "--wait"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    srv.wait_for(lambda s: s["mission"]["object"] == {"x": 12.0, "z": 0.5}, timeout=20)
    srv.client.post("/api/v1/sim/resume").raise_for_status()
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    sent, end = (json.loads(line) for line in out.splitlines())
    assert sent["mission"]["object"] == {"x": 12.0, "z": 0.5}
    assert end == {"exit_status": "completed", "picks": 3, "sim_time": end["sim_time"]} and end["sim_time"] > 50
    bad = run_cli(srv, "mission", "--speed", "-1")
    assert bad.returncode == 2 and json.loads(bad.stderr)["field"] == "cruise_speed"
    assert run_cli(srv, "mission", "--object", "twelve").returncode == 2  # argparse: X,Z expected
    state = json.loads(run_cli(srv, "state").stdout)
    assert state["mode"] == "ended"
    events = run_cli(srv, "events", "--rate", "5", "--count", "2")
    assert [json.loads(line)["event"] for line in events.stdout.splitlines()] == ["state", "state"]
