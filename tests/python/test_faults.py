"""Wind and injected faults through every interface against the real server: HTTP, MAVLink
(pymavlink COMMAND_LONG 420 and PARAM_SET of ArduPilot's SIM_WIND_* names, MAVSDK's failure
plugin), Zenoh; each changes the run exactly as the same fault from a config file does (the headless
`mluas-server run`, compared number for number), and each is an event on every stream."""

from __future__ import annotations

import csv
import json
import struct
import subprocess
import time

from conftest import BINARY, EventStream, metric
from mavlink_helpers import collect, command, mserve, mavutil, statustexts
from test_zenoh import zserve
from zenoh_helpers import Collector, query, session

INJECT_FAILURE = 420
MOTOR, GPS, MAVLINK_SIGNAL = 101, 4, 105
OK, OFF, SLOW = 0, 1, 5
MOTOR_OUTPUTS = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
GPS_SENSOR = mavutil.mavlink.MAV_SYS_STATUS_SENSOR_GPS


def headless(tmp_path, name: str, config: str, duration: float) -> dict:
    """The last row of a headless run of `config` for `duration` s, as numbers by column."""
    path = tmp_path / f"{name}.toml"
    path.write_text(config)
    out = tmp_path / name
    subprocess.run([str(BINARY), "run", "--config", str(path), "--duration", str(duration), "--log-period", "0.5",
                    "--no-plots", "--out", str(out)], check=True, stdout=subprocess.DEVNULL)
    rows = list(csv.DictReader((out / "timeseries.csv").open()))
    return {k: v for k, v in rows[-1].items()}


def assert_same_chain(state: dict, row: dict) -> None:
    """The served state is the headless run's last row, bit for bit (both print shortest round-trip)."""
    p = state["chain"]["position"]
    served = [p["x"], p["z"], *p["theta"]]
    ran = [float(row[k]) for k in ["x", "z", "theta1", "theta2", "theta3"]]
    assert served == ran, f"served {served} vs headless {ran}"


def step(srv, n: int) -> dict:
    r = srv.client.post("/api/v1/sim/step", json={"steps": n})
    assert r.status_code == 200, r.text
    return srv.state()


def test_a_fault_over_http_is_an_event_on_every_stream_and_in_the_health(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    events = EventStream(srv.url)
    collect(gcs, 0.3)
    r = srv.client.post("/api/v1/faults", json={"kind": "motor", "mav": 4, "thrust_scale": 0.0})
    assert r.status_code == 201, r.text
    step(srv, 10)
    injected = events.wait_for("fault_injected")[0]
    assert injected["id"] == 1 and injected["fault"]["kind"] == "motor" and injected["fault"]["at"] == 0.0
    s = srv.state()
    assert s["faults"][0]["phase"] == "active" and s["mavs"][3]["thrust_applied"] == 0.0
    assert s["mavs"][0]["thrust_applied"] == s["mavs"][0]["thrust"] > 0
    got = collect(gcs, 1.5, ["STATUSTEXT", "SYS_STATUS"])
    assert any(t.startswith("fault 1 motor 4 thrust x0.00") for t in statustexts(got)), statustexts(got)
    health = {m.get_srcSystem(): m.onboard_control_sensors_health for m in got if m.get_type() == "SYS_STATUS"}
    assert not health[4] & MOTOR_OUTPUTS, "a dead motor is an unhealthy motor output"
    assert health[1] & MOTOR_OUTPUTS, "the other MAVs' motors are healthy"

    assert srv.client.delete("/api/v1/faults").json() == {"cleared": 1}
    step(srv, 1)
    assert events.wait_for("fault_cleared")[0]["id"] == 1
    collect(gcs, 0.5)  # what was sent before the clearing
    got = collect(gcs, 1.5, ["SYS_STATUS"])
    assert got
    assert all(m.onboard_control_sensors_health & MOTOR_OUTPUTS for m in got), "healthy again once cleared"
    assert srv.state()["mavs"][3]["thrust_applied"] > 0


def test_inject_failure_and_sim_wind_over_mavlink_change_the_run_as_the_config_does(serve, tmp_path):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.3)
    # ArduPilot's names: a 3 m/s wind coming from the south, the chain's heading north: a headwind.
    for name, value in [("SIM_WIND_SPD", 3.0), ("SIM_WIND_DIR", 0.0), ("SIM_WIND_TURB", 1.0)]:
        gcs.mav.param_set_send(1, 1, name.encode(), value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        echo = [m for m in collect(gcs, 0.6, ["PARAM_VALUE"]) if m.param_id == name and m.get_srcSystem() == 1]
        assert echo and echo[0].param_value == value, (name, echo)
    wind = srv.client.get("/api/v1/wind").json()["config"]
    assert (wind["mean_speed"], wind["direction"], wind["turbulence"]) == (3.0, 180.0, "light")
    step(srv, 2000)
    # PX4's rule: injection only once SYS_FAILURE_EN is 1 (an INT32, encoded bytewise).
    assert command(gcs, 2, INJECT_FAILURE, MOTOR, SLOW, 4)[0].result == mavutil.mavlink.MAV_RESULT_DENIED
    one = struct.unpack("<f", struct.pack("<i", 1))[0]
    gcs.mav.param_set_send(2, 1, b"SYS_FAILURE_EN", one, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
    collect(gcs, 0.3)
    acks = command(gcs, 2, INJECT_FAILURE, MOTOR, SLOW, 4)
    assert acks and acks[0].result == mavutil.mavlink.MAV_RESULT_ACCEPTED, acks
    assert command(gcs, 2, INJECT_FAILURE, 0, OFF, 0)[0].result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED, "no gyro"
    denied = command(gcs, 2, INJECT_FAILURE, MOTOR, OFF, 7)
    assert denied[0].result == mavutil.mavlink.MAV_RESULT_DENIED, "MAV 7 does not exist"
    listed = srv.client.get("/api/v1/faults").json()
    assert [(f["fault"]["kind"], f["fault"]["mav"], f["fault"]["time_constant"]) for f in listed] == [
        ("motor_lag", 4, 0.5)]
    state = step(srv, 3000)
    row = headless(tmp_path, "lag", """
[wind]
mean_speed = 3.0
direction = 180.0
turbulence = "light"

[[faults]]
at = 2.0
kind = "motor_lag"
mav = 4
time_constant = 0.5
""", 5.0)
    assert_same_chain(state, row)
    calm = headless(tmp_path, "calm", "", 5.0)
    assert abs(float(calm["theta3"]) - float(row["theta3"])) > 1e-6, "the wind and the lag changed the run"
    # FAILURE_TYPE_OK clears the unit's faults.
    assert command(gcs, 2, INJECT_FAILURE, MOTOR, OK, 4)[0].result == mavutil.mavlink.MAV_RESULT_ACCEPTED
    step(srv, 1)
    assert srv.client.get("/api/v1/faults").json()[0]["phase"] == "cleared"


def test_faults_and_wind_over_zenoh_change_the_run_as_the_config_does(serve, tmp_path):
    srv, ep = zserve(serve, "--paused")
    with session(ep) as s:
        events = Collector(s, "mluas/v1/default/events")
        [(ok, wind)] = query(s, "mluas/v1/default/wind", {"mean_speed": 2.0, "direction": 180.0})
        assert ok and wind["mean_speed"] == 2.0, wind
        [(ok, record)] = query(s, "mluas/v1/default/faults",
                               {"at": 1.5, "until": 3.0, "kind": "position_bias", "x": 0.5})
        assert ok and record["id"] == 1 and record["phase"] == "pending", record
        [(ok, problem)] = query(s, "mluas/v1/default/faults", {"kind": "position_bias", "x": 50})
        assert not ok and problem["field"] == "x", problem
        state = step(srv, 4000)
        [(ok, faults)] = query(s, "mluas/v1/default/faults")
        assert ok and faults[0]["phase"] == "cleared", faults
        time.sleep(0.5)
        kinds = [e["event"]["kind"] for _, e in events.samples
                 if e["type"] == "run" and e["event"]["kind"].startswith(("fault", "wind"))]
        assert kinds == ["wind_changed", "fault_injected", "fault_cleared"], kinds
        [(ok, cleared)] = query(s, "mluas/v1/default/faults/clear")
        assert ok and cleared == {"cleared": 0}
    row = headless(tmp_path, "bias", """
[wind]
mean_speed = 2.0
direction = 180.0

[[faults]]
at = 1.5
until = 3.0
kind = "position_bias"
x = 0.5
""", 4.0)
    assert_same_chain(state, row)
    assert float(row["faults_active"]) == 0.0
    summary = json.loads((tmp_path / "bias" / "summary.json").read_text())
    assert [e["kind"] for e in summary["disturbances"]] == ["fault_injected", "fault_cleared"]


def test_a_link_down_silences_the_vehicles_until_it_ends(serve):
    srv, gcs, _ = mserve(serve, "--time-scale", "1")
    assert collect(gcs, 1.5, ["HEARTBEAT"]), "heartbeats before"
    t = srv.state()["sim_time"]
    r = srv.client.post("/api/v1/faults", json={"kind": "link_down", "at": t + 0.3, "until": t + 2.3})
    assert r.status_code == 201, r.text
    srv.wait_for(lambda s: s["sim_time"] > t + 0.5)
    collect(gcs, 0.1)
    silent = collect(gcs, 1.2)
    assert silent == [], f"{len(silent)} frames left during the link-down window"
    srv.wait_for(lambda s: s["sim_time"] > t + 2.5)
    assert collect(gcs, 1.2, ["HEARTBEAT"]), "heartbeats after"
    assert metric(srv, "mluas_mavlink_link_fault_dropped_total") > 10


def test_mavsdk_failure_inject_kills_a_motor(serve):
    from mavsdk.plugins.failure.failure import Failure, FailureType, FailureUnit
    from mavsdk.plugins.param.param import Param
    from test_mavsdk import ground_station, udp_server, until

    srv, url = udp_server(serve, "--paused")
    with ground_station(url) as systems:
        Param(systems[4]).set_param_int("SYS_FAILURE_EN", 1)  # PX4's gate, as failure_injection.py sets it
        Failure(systems[4]).inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 4)
        until(lambda: srv.client.get("/api/v1/faults").json(), what="the fault listed")
        [record] = srv.client.get("/api/v1/faults").json()
        assert record["fault"] == {"at": 0.0, "kind": "motor", "mav": 4, "thrust_scale": 0.0}, record
        Failure(systems[4]).inject(FailureUnit.SYSTEM_MOTOR, FailureType.OK, 4)
        step(srv, 1)
        assert srv.client.get("/api/v1/faults").json()[0]["phase"] == "cleared"


def test_mavproxys_param_set_sets_the_wind(serve, tmp_path):
    import re
    import sys
    from pathlib import Path

    from mavlink_helpers import free_udp_port

    gcs_port, srv_port = free_udp_port(), free_udp_port()
    srv = serve("--paused", "--mavlink-listen", f"127.0.0.1:{srv_port}", "--mavlink-output",
                f"127.0.0.1:{gcs_port}", mavlink=True)
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    proc = subprocess.Popen([sys.executable, str(mavproxy), f"--master=udpin:127.0.0.1:{gcs_port}"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=tmp_path)
    lines = []
    try:
        until = time.monotonic() + 20
        while time.monotonic() < until:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            if re.search(r"Received (\d+) parameters", line):
                break
        proc.stdin.write("param set SIM_WIND_SPD 4\n")
        proc.stdin.flush()
        deadline = time.monotonic() + 5
        while srv.client.get("/api/v1/wind").json()["config"]["mean_speed"] != 4.0:
            assert time.monotonic() < deadline, "".join(lines)[-2000:]
            time.sleep(0.05)
    finally:
        proc.kill()
        proc.wait(timeout=5)


def test_a_link_latency_delays_what_the_vehicles_send(serve):
    srv, gcs, _ = mserve(serve, "--time-scale", "1")

    def ages(seconds: float) -> list[float]:
        """How old each SYSTEM_TIME is on arrival: it carries the Unix time at which the loop
        captured what it reports."""
        out, until = [], time.monotonic() + seconds
        while time.monotonic() < until:
            m = gcs.recv_match(type="SYSTEM_TIME", blocking=True, timeout=0.2)
            if m is not None:
                out.append(time.time() - m.time_unix_usec / 1e6)
        return out

    collect(gcs, 0.5)
    assert max(ages(2.5)) < 0.3
    r = srv.client.post("/api/v1/faults", json={"kind": "link_latency", "direction": "downlink", "latency": 0.6})
    assert r.status_code == 201, r.text
    collect(gcs, 1.0)
    delayed = ages(2.5)
    assert delayed and min(delayed) > 0.55, delayed
    assert metric(srv, "mluas_mavlink_link_fault_delayed_total") > 10
