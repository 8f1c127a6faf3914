"""The MAVLink interface against the real server, with pymavlink as the ground station."""

from __future__ import annotations

import os
import random
import re
import socket
import struct
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")  # pymavlink speaks MAVLink 2 from its first frame
from pymavlink import mavutil  # noqa: E402

from conftest import metric  # noqa: E402
from mavlink_helpers import (  # noqa: E402
    collect, command, download, drain, free_udp_port, mserve, signed_gcs, statustexts, wait_type,
)

HOME_LAT, HOME_LON = 47.397742, 8.545594
_S = mavutil.mavlink
#: The control loops and the pre-arm check SYS_STATUS reports (unhealthy once the run has failed).
CONTROL_LOOPS = (_S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                 | _S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL | _S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                 | _S.MAV_SYS_STATUS_PREARM_CHECK)
SENSORS = (_S.MAV_SYS_STATUS_SENSOR_3D_GYRO | _S.MAV_SYS_STATUS_SENSOR_3D_ACCEL | _S.MAV_SYS_STATUS_SENSOR_3D_MAG
           | _S.MAV_SYS_STATUS_SENSOR_GPS | _S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | _S.MAV_SYS_STATUS_SENSOR_BATTERY
           | CONTROL_LOOPS)
#: What MAVProxy and QGroundControl read as healthy (a geofence not breached among them).
HEALTHY = SENSORS | _S.MAV_SYS_STATUS_GEOFENCE


def test_four_vehicles_heartbeat_with_no_sequence_gaps(serve):
    srv, gcs, _ = mserve(serve, "--time-scale", "2")
    msgs = collect(gcs, 3.0)
    by_sys = {}
    for m in msgs:
        by_sys.setdefault(m.get_srcSystem(), []).append(m)
    assert sorted(by_sys) == [1, 2, 3, 4]
    for sysid, ms in by_sys.items():
        assert all(m.get_srcComponent() == 1 for m in ms)
        hbs = [m for m in ms if m.get_type() == "HEARTBEAT"]
        assert 2 <= len(hbs) <= 4, f"{sysid}: {len(hbs)} heartbeats in 3 s"
        assert hbs[-1].type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        assert hbs[-1].base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        seqs = [m.get_seq() for m in ms]
        gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if (a + 1) % 256 != b)
        assert gaps == 0, f"vehicle {sysid}: {gaps} sequence gaps"
        rate = sum(1 for m in ms if m.get_type() == "GLOBAL_POSITION_INT") / 3.0
        assert 7 <= rate <= 12, rate
    assert gcs.flightmode == "MISSION"  # PX4 AUTO.MISSION, as pymavlink names it


def test_positions_are_the_sims(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    srv.client.post("/api/v1/sim/step", json={"steps": 30000})
    st = srv.state()
    pos, clock, t0 = {}, {}, time.time()
    for m in collect(gcs, 1.5, ["GLOBAL_POSITION_INT", "SYSTEM_TIME"]):
        (pos if m.get_type() == "GLOBAL_POSITION_INT" else clock)[m.get_srcSystem()] = m
    for i in range(4):
        mav, gp = st["mavs"][i], pos[i + 1]
        # SYSTEM_TIME: the same (paused) state, captured while we listened.
        assert clock[i + 1].time_boot_ms == gp.time_boot_ms == round(st["loop_stats"]["sim_time"] * 1000)
        assert t0 - 0.1 < clock[i + 1].time_unix_usec / 1e6 < time.time()
        assert abs(gp.relative_alt / 1000 - mav["position"]["z"]) < 0.002
        north = (gp.lat / 1e7 - HOME_LAT) * 3.14159265 / 180 * 6371000
        assert abs(north - mav["position"]["x"]) < 0.05, (north, mav["position"]["x"])
    assert pos[1].lat < pos[4].lat, "MAV 1 is behind MAV 4 along the heading (north)"


def test_connect_handshake_and_every_command_is_acked(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.5)
    replies: list = []
    acks = command(gcs, 3, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148, replies=replies)
    assert acks and acks[0].result == 0 and acks[0].get_srcSystem() == 3
    versions = [m for m in replies if m.get_type() == "AUTOPILOT_VERSION"]
    assert versions and versions[0].get_srcSystem() == 3
    # What QGroundControl reads to choose its protocols: MAVLink 2, COMMAND_INT, MISSION_ITEM_INT.
    caps = (mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | mavutil.mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT)
    assert versions[0].capabilities & caps == caps
    replies.clear()
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, replies=replies)[0].result == 0
    assert any(m.get_type() == "AUTOPILOT_VERSION" and m.get_srcSystem() == 1 for m in replies)
    replies.clear()
    assert command(gcs, 2, mavutil.mavlink.MAV_CMD_GET_HOME_POSITION, replies=replies)[0].result == 0
    homes = [m for m in replies if m.get_type() == "HOME_POSITION" and m.get_srcSystem() == 2]
    assert homes and abs(homes[0].latitude / 1e7 - HOME_LAT) < 1e-6
    for unknown in (65000, 31337, 2600):
        acks = command(gcs, 2, unknown)
        assert [a.result for a in acks] == [mavutil.mavlink.MAV_RESULT_UNSUPPORTED], unknown
    # Target system 0: every vehicle answers.
    acks = command(gcs, 0, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 397)  # COMPONENT_METADATA: not supported, answered at once
    assert sorted(a.get_srcSystem() for a in acks) == [1, 2, 3, 4]
    assert all(a.result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED for a in acks)


def test_mission_commands_change_the_sims_mission(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.3)
    # NAV_TAKEOFF in a COMMAND_LONG: A_z as PX4 reads it, above mean sea level (home at 488 m).
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 488.0 + 6.5)[0].result == 0
    assert abs(srv.client.get("/api/v1/mission").json()["mission"]["altitude"] - 6.5) < 1e-4
    # NaN is MAVLink's "unchanged" (MAVSDK's takeoff() sends it): accepted, nothing changes.
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7)[0].result == 0
    assert abs(srv.client.get("/api/v1/mission").json()["mission"]["altitude"] - 6.5) < 1e-4
    # DO_REPOSITION: goto, the chain's centre to the point in the command's frame: GLOBAL (AMSL),
    # GLOBAL_RELATIVE_ALT_INT, LOCAL_NED (m·1e4, down), and COMMAND_LONG in degrees.
    lat = HOME_LAT + 14.0 / 6371000 * 180 / 3.14159265358979
    for frame, x, y, z in [(0, int(lat * 1e7), int(HOME_LON * 1e7), 492.0),
                           (6, int(lat * 1e7), int(HOME_LON * 1e7), 4.0),
                           (1, 140000, 0, -4.0)]:
        gcs.mav.command_int_send(2, 1, frame, mavutil.mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0, x, y, z)
        acks = [m for m in collect(gcs, 0.8, ["COMMAND_ACK"]) if m.command == 192]
        assert acks and acks[0].result == 0, frame
        assert srv.state()["phase"] == "reposition", frame
    assert srv.client.get("/api/v1/mission").json()["mission"]["object"]["x"] == 12.5, "the object stays"
    # Below the payloads' clearance: DENIED with the rule.
    rep = []
    assert command(gcs, 2, mavutil.mavlink.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, lat, HOME_LON, 488.4,
                   replies=rep)[0].result == mavutil.mavlink.MAV_RESULT_DENIED
    assert any("payloads hang clear" in t for t in statustexts(rep)), statustexts(rep)
    gcs.mav.command_int_send(2, 1, 8, mavutil.mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0, 0, 0, 0)  # BODY_NED: no place in the sim
    got = collect(gcs, 0.8)
    assert [m.result for m in got if m.get_type() == "COMMAND_ACK" and m.command == 192] == [2]
    assert any("frame 8 is not supported" in t for t in statustexts(got))
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, -2.0)[0].result == mavutil.mavlink.MAV_RESULT_DENIED  # cruise speed < 0
    # Arm resumes the paused run, disarm pauses it; DO_SET_MODE Hold / Mission (PX4: main 4, sub 3 / 4) the same.
    assert command(gcs, 4, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)[0].result == 0
    assert srv.state()["mode"] == "running"
    assert command(gcs, 4, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 3)[0].result == 0
    assert srv.state()["mode"] == "paused"
    assert command(gcs, 4, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 4)[0].result == 0
    assert srv.state()["mode"] == "running"


def test_set_message_interval_changes_the_rate(serve):
    srv, gcs, _ = mserve(serve)
    collect(gcs, 0.3)
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 20000)[0].result == 0  # ATTITUDE at 50 Hz
    n = sum(1 for m in collect(gcs, 2.0, ["ATTITUDE"]) if m.get_srcSystem() == 1)
    assert 70 <= n <= 110, n
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1)[0].result == 0
    collect(gcs, 0.2)
    assert not [m for m in collect(gcs, 1.0, ["ATTITUDE"])]
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000)[0].result == mavutil.mavlink.MAV_RESULT_UNSUPPORTED


def test_garbage_datagrams_leave_the_server_serving(serve):
    srv, gcs, srv_port = mserve(serve)
    rng = random.Random(5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for _ in range(500):
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            if rng.random() < 0.3:
                junk = b"\xfd" + junk  # looks like a MAVLink 2 frame, is not one
            s.sendto(junk, ("127.0.0.1", srv_port))
    assert srv.client.get("/api/v1/health").json()["status"] == "ok"
    metrics = srv.client.get("/metrics").text
    malformed = int(next(line.split()[1] for line in metrics.splitlines() if line.startswith("mluas_mavlink_malformed_total")))
    assert malformed >= 490, malformed  # every datagram without a valid frame is counted
    hbs = {m.get_srcSystem() for m in collect(gcs, 1.5, ["HEARTBEAT"])}
    assert hbs == {1, 2, 3, 4}
    assert command(gcs, 2, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148)[0].result == 0


def test_parameters_are_the_sims_and_setting_one_changes_its_behaviour(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.3)
    gcs.mav.param_request_list_send(2, 1)
    values = {m.param_id: m for m in collect(gcs, 1.0, ["PARAM_VALUE"]) if m.get_srcSystem() == 2}
    assert {"MIS_OBJ_X", "MIS_OBJ_Z", "MIS_SPEED", "MIS_ALT", "MIS_DIP_T", "SIM_TIME_SCALE", "SIM_WIND_SPD",
            "SIM_WIND_DIR", "SIM_WIND_TURB", "MIS_TAKEOFF_ALT", "MPC_XY_CRUISE", "RTL_RETURN_ALT",
            "SYS_FAILURE_EN"} <= set(values), set(values)
    assert len(values) == 23 and all(m.param_count == 23 for m in values.values())  # 9 + PX4's 14
    assert sorted(m.param_index for m in values.values()) == list(range(23))
    assert abs(values["MIS_SPEED"].param_value - 0.25) < 1e-6 and values["MIS_ALT"].param_value == 7.0

    gcs.mav.param_set_send(3, 1, b"MIS_ALT", 6.5, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    echo = [m for m in collect(gcs, 0.8, ["PARAM_VALUE"]) if m.param_id == "MIS_ALT" and m.get_srcSystem() == 3]
    assert echo and echo[0].param_value == 6.5
    assert srv.client.get("/api/v1/mission").json()["mission"]["altitude"] == 6.5
    # The chain now climbs to the new altitude.
    srv.client.post("/api/v1/sim/step", json={"steps": 25000})
    assert abs(srv.state()["reference"]["position"]["z"] - 6.5) < 1e-6

    gcs.mav.param_set_send(3, 1, b"MIS_SPEED", -1.0, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    got = collect(gcs, 0.8, ["PARAM_VALUE", "STATUSTEXT"])
    echo = [m for m in got if m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_SPEED"]
    assert echo and abs(echo[0].param_value - 0.25) < 1e-6, "a refused set echoes the value in force"
    # The rule, whole (longer than one STATUSTEXT), as HTTP words it.
    assert "MIS_SPEED: cruise_speed: the cruise speed v_h must be in (0, 5] m/s (got -1)" in statustexts(got), statustexts(got)

    gcs.mav.param_request_read_send(1, 1, b"SIM_TIME_SCALE", -1)
    m = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=2)
    assert m.param_id == "SIM_TIME_SCALE" and m.param_value == 1.0


def test_a_mission_uploaded_over_mavlink_is_the_sims_and_the_chain_flies_it(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.3)
    items = download(gcs, 1)
    assert [i.command for i in items] == [mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                          mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, mavutil.mavlink.MAV_CMD_DO_GRIPPER]
    assert items[3].param2 == 1, "the pick: grab at the waypoint before"
    assert items[0].z == 7.0 and abs(items[1].param2 - 0.25) < 1e-6
    assert abs((items[2].x / 1e7 - HOME_LAT) * 3.14159265358979 / 180 * 6371000 - 12.5) < 0.02

    lat = HOME_LAT + 14.0 / 6371000 * 180 / 3.14159265358979
    plan = [(22, 0, 0, 0, 6.5), (178, 0, 0.25, 0, 0), (16, int(lat * 1e7), 0, 0, 0.4), (211, 0, 1, 0, 0)]
    gcs.mav.mission_count_send(2, 1, len(plan), 0)
    for k, (cmd, x, p2, _, z) in enumerate(plan):
        req = wait_type(gcs, "MISSION_REQUEST_INT", seq=k)
        assert req.get_srcSystem() == 2
        gcs.mav.mission_item_int_send(2, 1, k, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, int(k == 0), 1,
                                      1 if cmd == 211 else 0, p2, 0, 0, x, int(HOME_LON * 1e7) if cmd == 16 else 0, z)
    ack = wait_type(gcs, "MISSION_ACK")
    assert ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED
    m = srv.client.get("/api/v1/mission").json()["mission"]
    assert m["altitude"] == 6.5 and abs(m["object"]["x"] - 14.0) < 0.05 and abs(m["object"]["z"] - 0.4) < 1e-6
    assert [i.z for i in download(gcs, 3)] == [6.5, 0.0, pytest.approx(0.4), 0.0]

    srv.client.put("/api/v1/sim/time-scale", json={"time_scale": 100})
    srv.client.post("/api/v1/sim/resume")
    done = srv.wait_for(lambda s: s["mode"] == "ended", timeout=30)
    assert done["exit_status"]["status"] == "completed"
    assert all(p["attached"] for p in done["payloads"]), "the uploaded mission picked all three objects"

    collect(gcs, 0.3)  # drain what queued up while waiting on HTTP
    gcs.mav.mission_clear_all_send(1, 1)
    assert wait_type(gcs, "MISSION_ACK").type == mavutil.mavlink.MAV_MISSION_ACCEPTED
    assert download(gcs, 1) == []


def test_an_invalid_plan_is_refused_and_changes_nothing(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.3)
    before = srv.client.get("/api/v1/mission").json()
    gcs.mav.mission_count_send(1, 1, 1, 0)
    wait_type(gcs, "MISSION_REQUEST_INT", seq=0)
    gcs.mav.mission_item_int_send(1, 1, 0, 3, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 1, 0, -3.0, 0, 0, 0, 0, 0)  # negative speed
    got = collect(gcs, 0.8, ["MISSION_ACK", "STATUSTEXT"])
    acks = [m for m in got if m.get_type() == "MISSION_ACK"]
    assert acks and acks[0].type == mavutil.mavlink.MAV_MISSION_INVALID
    assert any("cruise_speed" in t and "(got -3)" in t for t in statustexts(got)), statustexts(got)
    assert srv.client.get("/api/v1/mission").json() == before


def test_mavproxy_detects_the_four_vehicles(serve, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    gcs_port, srv_port = free_udp_port(), free_udp_port()
    serve("--mavlink-listen", f"127.0.0.1:{srv_port}", "--mavlink-output", f"127.0.0.1:{gcs_port}", mavlink=True)
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    proc = subprocess.Popen([sys.executable, str(mavproxy), f"--master=udpin:127.0.0.1:{gcs_port}", "--non-interactive",
                             "--daemon"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=tmp_path)  # MAVProxy writes its mav.tlog where it runs
    seen, lines, params = set(), [], None
    try:
        # The four vehicles, then the parameters (MAVProxy tries MAVFTP first; a NAK sends it to the
        # parameter protocol at once rather than after its FTP timeouts).
        until = time.monotonic() + 15
        while (len(seen) < 4 or params is None) and time.monotonic() < until:
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            # (Anywhere in the line: MAVProxy may print its prompt first.)
            if hit := re.search(r"Detected vehicle (\d+:\d+)", line):
                seen.add(hit.group(1))
            elif hit := re.search(r"Received (\d+) parameters", line):
                params = int(hit.group(1))
    finally:
        proc.kill()
        proc.wait(timeout=5)
    out = "".join(lines)
    assert seen == {"1:1", "2:1", "3:1", "4:1"}, out[-2000:]
    assert params == 23, out[-2000:]  # 9 of every flavour, 14 of PX4's
    # What an operator would be alarmed by: SYS_STATUS reads healthy, MAVFTP fails cleanly.
    assert "fence breach" not in out and "FTP: request timed out" not in out, out[-2000:]


def test_battery_chain_values_and_mission_progress(serve):
    srv, gcs, _ = mserve(serve, "--time-scale", "5")
    got = collect(gcs, 2.5, ["BATTERY_STATUS", "SYS_STATUS", "NAMED_VALUE_FLOAT", "MISSION_CURRENT", "STATUSTEXT"])
    batt = [m for m in got if m.get_type() == "BATTERY_STATUS" and m.get_srcSystem() == 1]
    assert len(batt) >= 2 and batt[-1].battery_remaining < 100 and batt[-1].current_battery > 0
    assert batt[-1].current_consumed > batt[0].current_consumed
    # SYS_STATUS carries the same battery (4 cells) and reports the sim's sensors, all healthy.
    sys = [m for m in got if m.get_type() == "SYS_STATUS" and m.get_srcSystem() == 1]
    assert sys and abs(sys[-1].voltage_battery - 4 * batt[-1].voltages[0]) <= 4 * 40
    assert abs(sys[-1].battery_remaining - batt[-1].battery_remaining) <= 1
    assert sys[-1].onboard_control_sensors_present & SENSORS == SENSORS
    assert sys[-1].onboard_control_sensors_health & HEALTHY == HEALTHY
    names = {m.name for m in got if m.get_type() == "NAMED_VALUE_FLOAT"}
    assert names == {"THETA1", "THETA2", "THETA3", "BETA1", "BETA2", "BETA3"}
    assert {m.get_srcSystem() for m in got if m.get_type() == "NAMED_VALUE_FLOAT"} == {1}
    cur = [m for m in got if m.get_type() == "MISSION_CURRENT"]
    assert cur and cur[-1].total == 3 and cur[-1].seq == 1
    st = srv.wait_for(lambda s: s["phase"] == "swoop", timeout=10)
    got = collect(gcs, 1.5, ["MISSION_CURRENT", "STATUSTEXT"])
    assert any(m.get_type() == "MISSION_CURRENT" and m.seq == 2 for m in got), st["phase"]


def test_the_tlog_holds_every_frame_and_pymavlink_reads_it(serve, tmp_path):
    tlog = tmp_path / "flight.tlog"
    gcs_port, srv_port = free_udp_port(), free_udp_port()
    srv = serve("--mavlink-listen", f"127.0.0.1:{srv_port}", "--mavlink-output", f"127.0.0.1:{gcs_port}",
                "--mavlink-tlog", str(tlog), mavlink=True)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    live = collect(gcs, 1.5)
    command(gcs, 2, 65000)  # no such command
    assert srv.stop() < 1.0
    log = mavutil.mavlink_connection(str(tlog))
    frames = []
    while (m := log.recv_match()) is not None:
        frames.append(m)
    assert {m.get_srcSystem() for m in frames if m.get_type() == "HEARTBEAT"} == {1, 2, 3, 4}
    # What the GCS sent is in it too, and every frame it saw live.
    assert any(m.get_type() == "COMMAND_LONG" and m.command == 65000 and m.get_srcSystem() == 255 for m in frames)
    assert any(m.get_type() == "COMMAND_ACK" and m.command == 65000 for m in frames)
    assert len([m for m in frames if m.get_srcSystem() != 255]) >= len(live)
    assert all(m._timestamp > 1.6e9 for m in frames[:10])


def test_tcp_clients_each_get_every_stream_and_are_served(serve):
    """Two TCP ground stations (ArduPilot SITL's 5760 convention) beside UDP: each sees the four
    vehicles with no sequence gap (TCP loses nothing), garbage in the stream is skipped and counted,
    and a command sent over TCP is ACKed over TCP."""
    srv, udp, _ = mserve(serve, "--time-scale", "2")
    (addr,) = srv.mavlink_tcp
    host, port = addr.removeprefix("tcp://").rsplit(":", 1)
    tcps = [mavutil.mavlink_connection(f"tcp:{host}:{port}", source_system=250 + k, source_component=190)
            for k in range(2)]
    for t in tcps:
        by_sys = {}
        for m in collect(t, 2.0):
            by_sys.setdefault(m.get_srcSystem(), []).append(m.get_seq())
        assert sorted(by_sys) == [1, 2, 3, 4]
        for sysid, seqs in by_sys.items():
            gaps = [b for a, b in zip(seqs, seqs[1:]) if b != (a + 1) % 256]
            assert not gaps, (sysid, gaps[:5])
    raw = socket.create_connection((host, int(port)))
    raw.sendall(b"\xfd\x09garbage" * 40)  # 360 bytes in no frame
    t = tcps[0]
    t.mav.command_long_send(3, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0)  # disarm: pause
    acks = [m for m in collect(t, 1.0) if m.get_type() == "COMMAND_ACK" and m.command == 400]
    assert [(a.get_srcSystem(), a.result) for a in acks] == [(3, 0)]
    assert srv.state()["mode"] == "paused"
    raw.close()
    time.sleep(0.3)
    assert metric(srv, "mluas_mavlink_tcp_discarded_bytes_total") >= 360
    assert {m.get_srcSystem() for m in collect(udp, 1.5, ["HEARTBEAT"])} == {1, 2, 3, 4}


def test_signing_accepts_the_right_key_and_rejects_a_wrong_one_or_none(serve):
    gcs_port, srv_port = free_udp_port(), free_udp_port()
    srv = serve("--mavlink-listen", f"127.0.0.1:{srv_port}", "--mavlink-output", f"127.0.0.1:{gcs_port}",
                "--mavlink-signing-passphrase", "swoop and pick", mavlink=True)
    gcs = signed_gcs(gcs_port, "swoop and pick")
    got = collect(gcs, 1.5)
    assert {m.get_srcSystem() for m in got if m.get_type() == "HEARTBEAT"} == {1, 2, 3, 4}
    assert gcs.mav.signing.goodsig_count >= len(got) > 0  # everything we got was signed with the key
    # A disarm (pause) signed with the right key is ACKed and done.
    acks = command(gcs, 2, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert [a.result for a in acks] == [0]
    assert srv.state()["mode"] == "paused"
    gcs.close()

    # The wrong key: the arm (resume) is dropped and counted; the sim stays paused.
    wrong = signed_gcs(gcs_port, "another passphrase")
    collect(wrong, 0.5)  # learns the server's address from its (unverifiable) frames
    wrong.mav.command_long_send(2, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(0.5)
    assert srv.state()["mode"] == "paused"
    assert metric(srv, "mluas_mavlink_bad_signature_total") >= 1
    assert wrong.mav.signing.goodsig_count == 0
    wrong.close()

    # Unsigned (MAVLink 2 and 1): dropped and counted.
    for version in ("2", "1"):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            m = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            if version == "1":
                m.WIRE_PROTOCOL_VERSION = "1.0"
            msg = m.command_long_encode(2, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            s.sendto(msg.pack(m, force_mavlink1=version == "1"), ("127.0.0.1", srv_port))
    time.sleep(0.5)
    assert srv.state()["mode"] == "paused"
    assert metric(srv, "mluas_mavlink_unsigned_rejected_total") >= 2


def test_setup_signing_from_a_ground_station_turns_signing_on(serve):
    import hashlib

    srv, gcs, srv_port = mserve(serve)
    collect(gcs, 0.3)
    key = hashlib.sha256(b"set by the ground station").digest()
    gcs.mav.setup_signing_send(0, 0, key, 0)  # to all our vehicles, before signing our own side
    gcs.setup_signing(key, sign_outgoing=True)
    time.sleep(0.3)
    acks = command(gcs, 4, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)  # signed: accepted
    assert [a.result for a in acks] == [0]
    assert gcs.mav.signing.goodsig_count > 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        m = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        s.sendto(m.command_long_encode(4, 1, mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(m), ("127.0.0.1", srv_port))
    time.sleep(0.5)
    assert srv.state()["mode"] == "paused"  # the unsigned arm was refused
    assert metric(srv, "mluas_mavlink_unsigned_rejected_total") >= 1


def test_a_failed_run_is_an_emergency_with_its_control_loops_unhealthy(serve):
    # The printed allocation makes the AISMC diverge within a second (ERRATA §8).
    srv, gcs, _ = mserve(serve, "--allocation", "paper")
    srv.wait_for(lambda s: s["exit_status"] is not None, timeout=10)
    got = collect(gcs, 1.5, ["HEARTBEAT", "SYS_STATUS"])
    for sysid in (1, 2, 3, 4):
        hb = [m for m in got if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid]
        sys = [m for m in got if m.get_type() == "SYS_STATUS" and m.get_srcSystem() == sysid]
        assert hb and hb[-1].system_status == mavutil.mavlink.MAV_STATE_EMERGENCY
        assert sys and sys[-1].onboard_control_sensors_health & CONTROL_LOOPS == 0
        assert sys[-1].onboard_control_sensors_health & (HEALTHY & ~CONTROL_LOOPS) == HEALTHY & ~CONTROL_LOOPS


def test_mavftp_is_refused_at_once(serve):
    import struct

    srv, gcs, _ = mserve(serve)
    wait_type(gcs, "HEARTBEAT")
    # OpenFileRO (opcode 4) of ArduPilot's parameter file, as MAVProxy asks for it.
    name = b"@PARAM/param.pck"
    req = struct.pack("<HBBBBBBI", 41, 7, 4, len(name), 0, 0, 0, 0) + name
    gcs.mav.file_transfer_protocol_send(0, 2, 1, list(req.ljust(251, b"\0")))
    m = wait_type(gcs, "FILE_TRANSFER_PROTOCOL", target_system=255)
    assert m.get_srcSystem() == 2
    seq, session, opcode, size, req_opcode = struct.unpack("<HBBBB", bytes(m.payload[:6]))
    assert (seq, session, opcode, size, req_opcode, m.payload[12]) == (42, 7, 129, 1, 4, 7)  # NAK, UnknownCommand
    assert srv.state()["mode"] == "running"


def test_the_default_rates_are_the_documented_ones(serve):
    """Each message of the MAVLink reference's telemetry table arrives at its documented rate."""
    from conftest import ROOT

    readme = (ROOT / "docs" / "reference" / "mavlink.md").read_text()
    table = readme[readme.index("**Telemetry per MAV**"):readme.index("Events (phase change")]
    rates = {name: float(hz) for name, hz in re.findall(r"^\| ([A-Z_]+) \| ([\d.]+) Hz \|", table, re.M)}
    assert len(rates) == 15, rates
    srv, gcs, _ = mserve(serve)
    seconds = 5.0
    got = [m for m in collect(gcs, seconds) if m.get_srcSystem() == 1]
    for name, hz in rates.items():
        n = sum(1 for m in got if m.get_type() == name)
        if name == "NAMED_VALUE_FLOAT":
            n /= 6  # THETA1..3, BETA1..3 in each
        assert abs(n - hz * seconds) <= max(1.5, 0.2 * hz * seconds), f"{name}: {n} in {seconds} s, the reference says {hz} Hz"


def protocol_version(srv_port: int, sysid: int) -> tuple[int, int, int] | None:
    """REQUEST_MESSAGE(PROTOCOL_VERSION) to `sysid` from a plain UDP socket: (version, min, max) of
    the answer, after an ACCEPTED ack; None if either is missing."""
    m = mavutil.mavlink.MAVLink(None, srcSystem=255, srcComponent=191)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        s.settimeout(0.2)
        s.sendto(m.command_long_encode(sysid, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 300, 0, 0, 0, 0, 0, 0).pack(m), ("127.0.0.1", srv_port))
        acked, version, until = False, None, time.monotonic() + 1.0
        while time.monotonic() < until:
            try:
                d = s.recv(4096)
            except TimeoutError:
                continue
            i = 0
            while i + 12 <= len(d) and d[i] == 0xFD:  # MAVLink 2 frames, one after the other
                n, msg_id, payload = d[i + 1], int.from_bytes(d[i + 7:i + 10], "little"), d[i + 10:i + 10 + d[i + 1]]
                if d[i + 5] == sysid and msg_id == 77:  # COMMAND_ACK
                    acked |= int.from_bytes(payload[:2], "little") == 512 and (payload[2:3] or b"\0")[0] == 0
                elif d[i + 5] == sysid and msg_id == 300:
                    version = struct.unpack_from("<HHH", payload + bytes(6))
                i += 12 + n + (13 if d[i + 2] & 1 else 0)
        return version if acked else None


def test_qgroundcontrols_connect_sequence_gets_every_answer(serve):
    """QGroundControl's initial-connect state machine (read from its source; docs/reference/mavlink.md, "QGroundControl's connect sequence"),
    played with pymavlink for each of the four vehicles: every request gets its answer."""
    srv, gcs, srv_port = mserve(serve, "--paused")
    gcs.mav.heartbeat_send(_S.MAV_TYPE_GCS, _S.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    collect(gcs, 0.3)

    def request(sysid, msg_id, index=0):
        gcs.mav.command_long_send(sysid, 1, _S.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, index, 0, 0, 0, 0, 0)
        got = [m for m in collect(gcs, 0.6) if m.get_srcSystem() == sysid]
        acks = [m.result for m in got if m.get_type() == "COMMAND_ACK" and m.command == _S.MAV_CMD_REQUEST_MESSAGE]
        return acks, got

    for sysid in (1, 2, 3, 4):
        acks, got = request(sysid, _S.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert acks == [_S.MAV_RESULT_ACCEPTED] and any(m.get_type() == "AUTOPILOT_VERSION" for m in got)
        # PROTOCOL_VERSION (QGC 4.x and 5.0 ask for it). pymavlink 2.4.50's dialect dropped the
        # deprecated message and its parser drops the frame, so ask from a plain socket and read it.
        assert protocol_version(srv_port, sysid) == (200, 100, 200)
        collect(gcs, 0.5)  # what came in meanwhile
        # Standard modes, one index at a time, until mode_index reaches number_modes.
        modes, k = {}, 1
        while True:
            acks, got = request(sysid, _S.MAVLINK_MSG_ID_AVAILABLE_MODES, k)
            [m] = [m for m in got if m.get_type() == "AVAILABLE_MODES"]
            assert acks == [_S.MAV_RESULT_ACCEPTED] and m.mode_index == k
            modes[m.custom_mode] = (m.standard_mode, m.mode_name, m.properties)
            if m.mode_index >= m.number_modes:
                break
            k += 1
        assert {name for _, name, _ in modes.values()} == {"Mission", "Hold", "Land", "Return", "Offboard"}
        hb = [m for m in collect(gcs, 1.2, ["HEARTBEAT"]) if m.get_srcSystem() == sysid][-1]
        assert modes[hb.custom_mode][1] == "Hold", "the HEARTBEAT's mode is one of the list (paused: Hold)"
        acks, got = request(sysid, _S.MAVLINK_MSG_ID_CURRENT_MODE)
        cur = [m for m in got if m.get_type() == "CURRENT_MODE"][-1]  # (also streamed at 0.5 Hz)
        assert cur.custom_mode == hb.custom_mode and cur.standard_mode == _S.MAV_STANDARD_MODE_POSITION_HOLD
        # Component metadata and gimbal information: none, said at once (silence costs QGC 3 × 3 s).
        for msg_id in (397, 395, 280):
            assert request(sysid, msg_id)[0] == [_S.MAV_RESULT_UNSUPPORTED], msg_id
        # Parameters: every index, from component 1.
        gcs.mav.param_request_list_send(sysid, 0)
        values = [m for m in collect(gcs, 1.0, ["PARAM_VALUE"]) if m.get_srcSystem() == sysid]
        assert values and all(m.get_srcComponent() == 1 for m in values)
        assert sorted({m.param_index for m in values}) == list(range(values[0].param_count))
        assert all(m.param_type in (_S.MAV_PARAM_TYPE_REAL32, _S.MAV_PARAM_TYPE_INT32) for m in values), \
            "QGC drops 64-bit types"
        # The mission, then the (empty) fence and rally plans: an empty plan is an answer.
        for mission_type, expect_items in ((0, True), (1, False), (2, False)):
            gcs.mav.mission_request_list_send(sysid, 1, mission_type)
            counts = [m for m in collect(gcs, 0.6, ["MISSION_COUNT"]) if m.get_srcSystem() == sysid]
            assert counts and counts[0].mission_type == mission_type, mission_type
            assert (counts[0].count > 0) == expect_items
            for seq in range(counts[0].count):
                gcs.mav.mission_request_int_send(sysid, 1, seq, mission_type)
                items = [m for m in collect(gcs, 0.4, ["MISSION_ITEM_INT"]) if m.get_srcSystem() == sysid]
                assert items and items[0].seq == seq
                if items[0].frame != _S.MAV_FRAME_MISSION:  # DO_CHANGE_SPEED has no place
                    assert abs(items[0].x / 1e7 - HOME_LAT) < 0.01, "every item on the map near home"
            if counts[0].count:
                gcs.mav.mission_ack_send(sysid, 1, 0, mission_type)
        gcs.mav.system_time_send(int(time.time() * 1e6), 0)  # QGC sends its clock; nothing to answer
    assert srv.state()["mode"] == "paused", "connecting changes nothing"
    ext = collect(gcs, 1.2, ["EXTENDED_SYS_STATE"])
    assert ext and all(m.landed_state == _S.MAV_LANDED_STATE_ON_GROUND for m in ext), "t = 0: on the ground"


def test_modes_read_alike_in_pymavlink_and_set_by_name(serve):
    srv, gcs, _ = mserve(serve)
    collect(gcs, 1.2)
    assert gcs.flightmode == "MISSION"
    gcs.target_system, gcs.target_component = 1, 1
    gcs.set_mode("LOITER")  # pymavlink's PX4 table: DO_SET_MODE(main 4, sub 3)
    srv.wait_for(lambda s: s["mode"] == "paused", timeout=3)
    collect(gcs, 1.2)
    assert gcs.flightmode == "LOITER"
    gcs.set_mode("RTL")  # Return flies (and resumes the paused run)
    srv.wait_for(lambda s: s["mode"] == "running" and s["phase"] == "return", timeout=3)
    collect(gcs, 1.2)
    assert gcs.flightmode == "RTL"
    # The SET_MODE message (QGroundControl's PX4 plugin) works the same: Mission after Return flies
    # the mission again, from where the chain is.
    gcs.mav.set_mode_send(1, _S.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, (4 << 16) | (4 << 24))
    srv.wait_for(lambda s: s["mode"] == "running" and s["phase"] == "reach", timeout=3)


def test_time_since_boot_is_monotonic_across_runs(serve):
    srv, gcs, _ = mserve(serve, "--time-scale", "5")
    first = [m.time_boot_ms for m in collect(gcs, 1.5, ["SYSTEM_TIME"]) if m.get_srcSystem() == 1]
    srv.client.post("/api/v1/sim/reset").raise_for_status()
    after = [m.time_boot_ms for m in collect(gcs, 1.5, ["SYSTEM_TIME"]) if m.get_srcSystem() == 1]
    assert first and after and first == sorted(first) and after == sorted(after)
    assert after[0] >= first[-1], "a reset does not take the vehicles' clock back"
    assert srv.state()["sim_time"] * 1000 < after[-1], "time since boot is more than this run's time"


def test_land_where_the_chain_stands_is_accepted_though_it_ends_the_run_at_once(serve):
    """Land on the ground lands at once: the run can end before the server resumes it after the
    manoeuvre, and the ACK must still say accepted (MAVSDK's land() saw COMMAND_DENIED)."""
    srv, gcs, _ = mserve(serve, "--paused", "--time-scale", "5")
    results = []
    for _ in range(8):
        srv.client.post("/api/v1/sim/reset").raise_for_status()
        srv.client.post("/api/v1/sim/resume")  # 409 when the reset left it running: the same
        assert srv.state()["mode"] == "running"  # on the ground, climbing from t = 0
        drain(gcs)
        acks = command(gcs, 1, _S.MAV_CMD_NAV_LAND)
        results.append([a.result for a in acks])
        st = srv.state()
        assert st["mode"] == "ended" and st["exit_status"]["status"] == "landed", st["exit_status"]
    assert results == [[_S.MAV_RESULT_ACCEPTED]] * 8, results
