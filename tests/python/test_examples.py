"""Each example of clients/examples, run as a user runs it, against the real server."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from conftest import free_port
from test_mavlink import free_udp_port

EXAMPLES = Path(__file__).resolve().parents[2] / "clients" / "examples"


def example(name: str, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True,
                          timeout=timeout)


def test_the_mission_script_reports_phases_picks_and_the_end(serve):
    # Paused until the mission is in: at time scale 25 the chain flies 25 s while Python starts, and
    # a mission that arrives after its swoop could begin is refused as unreachable (as it should be).
    srv = serve("--time-scale", "25", "--paused")
    proc = subprocess.Popen([sys.executable, str(EXAMPLES / "mission.py"), "--url", srv.url, "--object", "12.0,0.5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    srv.wait_for(lambda s: s["mission"]["object"] == {"x": 12.0, "z": 0.5}, timeout=20)
    srv.client.post("/api/v1/sim/resume").raise_for_status()
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    lines = out.splitlines()
    assert lines[0].startswith("mission: object at x=12.0 z=0.5")
    assert sum("pick hook" in line for line in lines) == 3
    assert any("phase swoop" in line for line in lines) and lines[-1] == "run completed"
    assert srv.state()["exit_status"]["status"] == "completed"


def test_the_pymavlink_script_lists_the_four_vehicles_and_their_positions(serve):
    gcs = free_udp_port()
    srv = serve("--mavlink-listen", f"127.0.0.1:{free_udp_port()}", "--mavlink-output", f"127.0.0.1:{gcs}",
                mavlink=True)
    out = example("pymavlink_positions.py", "--connect", f"udpin:127.0.0.1:{gcs}", "--count", "12", timeout=30)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "vehicles: 1 2 3 4"
    positions = [line for line in lines[1:] if line.startswith("MAV ")]
    assert len(positions) == 12 and {line.split(":")[0] for line in positions} == {"MAV 1", "MAV 2", "MAV 3", "MAV 4"}
    assert srv.state()["mode"] == "running"


def test_the_zenoh_subscriber_prints_the_four_mav_streams(serve):
    port = free_port()
    serve("--zenoh-listen", f"tcp/127.0.0.1:{port}", zenoh=True)
    out = example("zenoh_subscriber.py", "--connect", f"tcp/127.0.0.1:{port}", "--count", "40", timeout=30)
    assert out.returncode == 0, out.stderr
    keys = {line.split()[0] for line in out.stdout.splitlines()}
    assert keys == {f"mluas/v1/default/mav/{i}/telemetry" for i in range(1, 5)}


def test_the_external_pd_controller_flies_the_chain_in_lockstep(serve):
    port = free_port()
    srv = serve("--zenoh-listen", f"tcp/127.0.0.1:{port}", "--controller", "external", "--time-scale", "10",
                zenoh=True)
    out = example("external_pd_controller.py", "--connect", f"tcp/127.0.0.1:{port}", "--seconds", "3")
    assert out.returncode == 0, out.stderr
    answered = int(out.stdout.splitlines()[-1].split()[1])
    st = srv.state()
    # Lockstep: one sim step per answer (however fast this machine answers), so the sim has flown at
    # least the answered steps (more once the controller has gone and the failsafe holds the chain).
    assert answered > 500 and st["sim_time"] >= answered * 1e-3 - 2e-3 and st["mode"] in ("running", "failsafe")
    assert st["exit_status"] is None  # flown, not diverged


def test_the_udp_pd_controller_flies_the_chain_in_lockstep_with_no_zenoh(serve):
    srv = serve("--controller", "external", "--time-scale", "10")  # no Zenoh session at all
    out = example("udp_pd_controller.py", "--server", srv.lockstep_udp, "--seconds", "3")
    assert out.returncode == 0, out.stderr
    answered = int(out.stdout.splitlines()[-1].split()[1])
    st = srv.state()
    assert answered > 500 and st["sim_time"] >= answered * 1e-3 - 2e-3 and st["mode"] in ("running", "failsafe")
    assert st["exit_status"] is None


def test_the_rust_client_example_flies_a_mission(serve):
    from conftest import BINARY

    srv = serve("--time-scale", "25", "--paused")
    rust_example = BINARY.parent / "examples" / "mission"
    proc = subprocess.Popen([str(rust_example), "--url", srv.url, "--object", "12.5,0.5", "--timeout", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    srv.wait_for(lambda s: s["mission"]["object"] == {"x": 12.5, "z": 0.5}, timeout=10)
    srv.client.post("/api/v1/sim/resume").raise_for_status()
    out, err = proc.communicate(timeout=90)
    assert proc.returncode == 0, err
    first, last = out.splitlines()
    assert first.startswith("mission: run ") and "swoop 30.0–70.0 s" in first
    assert last.endswith('Some("completed"), 3 picks'), last
