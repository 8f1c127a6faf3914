"""The PX4 user's first scripts through MAVSDK-Python 3.x, the gRPC-based package (and its bundled
mavsdk_server) whose examples they are: each script of `mavsdk3/` does what its namesake in
MAVSDK-Python's examples does, runs in its own interpreter (the venv tests/run builds, as the
package shares the name `mavsdk` with the 4.x one) against the real server, and must exit 0; then
the chain is checked to have done what the script asked."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import free_port
from test_mavsdk import udp_server

SCRIPTS = Path(__file__).parent / "mavsdk3"


def python3x() -> str:
    py = os.environ.get("MLUAS_MAVSDK3_PYTHON", "")
    assert py and Path(py).exists(), "MLUAS_MAVSDK3_PYTHON: the MAVSDK 3.x venv's python (tests/run builds it)"
    return py


def run_script(name: str, url: str, timeout: float = 120.0) -> str:
    """Runs `mavsdk3/NAME.py` to its end; its output."""
    p = subprocess.run([python3x(), str(SCRIPTS / f"{name}.py"), url, str(free_port()), str(timeout)],
                       capture_output=True, text=True, timeout=timeout + 30, cwd=SCRIPTS)
    out = p.stdout + p.stderr
    assert p.returncode == 0, f"{name}.py exited {p.returncode}:\n{out[-3000:]}"
    return out


def test_the_package_is_the_grpc_one():
    version = subprocess.run([python3x(), "-c", "import importlib.metadata as m; print(m.version('mavsdk'))"],
                             capture_output=True, text=True, check=True).stdout.strip()
    assert version.startswith("3."), version
    assert sys.modules.get("mavsdk") is None or not version.startswith("4"), "this interpreter is not that one"


@pytest.mark.parametrize("name", ["takeoff_and_land", "telemetry_takeoff_and_land"])
def test_takeoff_and_land(serve, name):
    # The scripts wait 3 s after take-off: 15 s of the climb at 5×, before the swoop (where Land is refused).
    srv, url = udp_server(serve, "--paused", "--time-scale", "5")
    out = run_script(name, url)
    assert "-- Landing" in out
    st = srv.wait_for(lambda s: s["mode"] == "ended", timeout=60)
    assert st["exit_status"]["status"] == "landed", st["exit_status"]
    if name == "telemetry_takeoff_and_land":
        assert "-- Landed" in out and "Flight mode: LAND" in out, out[-2000:]
        assert abs(srv.client.get("/api/v1/mission").json()["mission"]["altitude"] - 8.0) < 1e-3, "its takeoff altitude"


def test_goto(serve):
    # At 5×: the script's goto comes about 1.5 s of wall time after its arm, well before the swoop
    # (about 29 s of sim time), where a goto is refused; at 10× a loaded machine crossed it.
    srv, url = udp_server(serve, "--paused", "--time-scale", "5")
    run_script("goto", url)
    st = srv.wait_for(lambda s: abs(s["chain"]["position"]["x"] + 15.1) < 0.1
                      and abs(s["chain"]["position"]["z"] - 20.0) < 0.1, timeout=60)
    assert st["phase"] == "reposition" and st["mode"] == "running", st["phase"]


def test_mission_flies_its_survey_at_the_clamped_speed_and_lands(serve):
    srv, url = udp_server(serve, "--paused", "--time-scale", "20")
    run_script("mission", url, timeout=90)
    st = srv.state()
    assert st["mode"] == "ended" and st["exit_status"]["status"] == "landed", st["exit_status"]
    assert abs(st["chain"]["position"]["x"]) < 0.1, "returned home"


def test_mission_import(serve):
    srv, url = udp_server(serve, "--paused", "--time-scale", "20")
    out = run_script("mission_import", url, timeout=90)
    assert "6 mission items and 2 rally points imported" in out, out[-2000:]
    st = srv.state()
    assert st["exit_status"]["status"] == "landed" and abs(st["chain"]["position"]["x"]) < 0.1, st["exit_status"]


def test_geofence(serve):
    srv, url = udp_server(serve, "--paused", "--time-scale", "10")
    run_script("geofence", url)
    # The polygon's north edge is 11.1 m out: MAV 4 crosses it before the object at 12.5 m; PX4's
    # default GF_ACTION (Hold) holds the chain once the swoop it is in has ended.
    st = srv.wait_for(lambda s: s["phase"] == "reposition", timeout=60)
    events = srv.client.get("/api/v1/history").json()["events"]
    [breach] = [e["data"] for e in events if e["event"] == "fence_breach"]
    assert breach["mav"] == 4 and breach["action"] == "hold" and 11.0 < breach["x"] < 11.3, breach
    assert st["mode"] == "running"


def test_offboard_position_ned(serve):
    srv, url = udp_server(serve, "--paused", "--time-scale", "5")
    run_script("offboard_position_ned", url)
    st = srv.state()
    assert st["mode"] == "paused", "offboard.stop() is Hold"
    assert abs(st["reference"]["position"]["x"]) < 1e-6 and st["reference"]["position"]["z"] == pytest.approx(1.0)


def test_failure_injection(serve):
    srv, url = udp_server(serve, "--paused", "--time-scale", "5")
    run_script("failure_injection", url)
    [record] = srv.client.get("/api/v1/faults").json()
    assert record["fault"]["kind"] == "position_dropout", record
