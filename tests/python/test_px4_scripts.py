"""What a PX4 user's first scripts do, as MAVSDK-Python's examples do them (`takeoff_and_land`,
`goto`, `failure_injection`), through MAVSDK against the real server: each runs to its end, and
the chain does what the script asked (checked against the HTTP state). With pymavlink: every
command is acknowledged after the run has ended, and an unknown parameter is answered as PX4
answers it. Over HTTP: whole floats are integers, and a fault at a past time acts now."""

from __future__ import annotations

import math
import struct
import time

import pytest
from mavsdk.plugins.action.action import Action
from mavsdk.plugins.failure.failure import Failure, FailureType, FailureUnit
from mavsdk.plugins.param.param import Param
from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState, Telemetry

from mavlink_helpers import collect, command, drain, mserve, mavutil, statustexts
from test_mavsdk import EARTH, HOME_ALT, HOME_LAT, HOME_LON, ground_station, udp_server, until


def test_takeoff_and_land_flies_and_lands_the_chain(serve):
    srv, url = udp_server(serve, "--paused", "--time-scale", "5")
    with ground_station(url) as systems:
        s = systems[1]
        act, tel, params = Action(s), Telemetry(s), Param(s)
        # PX4's takeoff altitude, MIS_TAKEOFF_ALT: the cruise altitude. MAVSDK's takeoff() sends
        # its own 2 m in NAV_TAKEOFF's AMSL param 7: below the chain, so PX4 keeps MIS_TAKEOFF_ALT.
        params.set_param_float("MIS_TAKEOFF_ALT", 6.0)
        assert abs(srv.client.get("/api/v1/mission").json()["mission"]["altitude"] - 6.0) < 1e-3
        act.arm()
        act.takeoff()
        assert abs(params.get_param_float("MIS_TAKEOFF_ALT") - 6.0) < 1e-3
        until(lambda: srv.state()["chain"]["position"]["z"] > 2.0, timeout=10, what="the climb")
        act.land()
        until(lambda: tel.flight_mode() == FlightMode.LAND, what="LAND")
        assert srv.state()["phase"] == "land"
        st = srv.wait_for(lambda s: s["mode"] == "ended", timeout=30)
        assert st["exit_status"]["status"] == "landed", st["exit_status"]
        assert all(m["position"]["z"] < 0.1 for m in st["mavs"]), "every MAV on the ground"
        until(lambda: tel.landed_state() == LandedState.ON_GROUND and not tel.armed(), what="on the ground")
        assert params.get_param_float("MPC_XY_CRUISE") == st["mission"]["cruise_speed"]


def test_goto_moves_the_chain_there_and_return_brings_it_home_to_land(serve):
    srv, url = udp_server(serve, "--paused", "--time-scale", "5")
    with ground_station(url) as systems:
        s = systems[2]
        act, tel = Action(s), Telemetry(s)
        act.arm()
        act.takeoff()
        # As goto.py: a point 3 m north of home, 9 m above it (the altitude is AMSL).
        lat = HOME_LAT + 3.0 / EARTH * 180 / math.pi
        act.goto_location(lat, HOME_LON, HOME_ALT + 9.0, 0.0)
        assert srv.state()["phase"] == "reposition"
        until(lambda: tel.flight_mode() == FlightMode.HOLD, what="HOLD while flying there")
        st = srv.wait_for(lambda s: abs(s["chain"]["position"]["x"] - 3.0) < 0.05
                          and abs(s["chain"]["position"]["z"] - 9.0) < 0.05, timeout=30)
        assert st["mode"] == "running" and st["phase"] == "reposition", "holding there"
        # The vehicle is MAV 2, at the left joint of the middle link: the goto point is the chain's centre.
        pos, mav = tel.position(), srv.state()["mavs"][1]["position"]
        # (MAVSDK's position is a telemetry frame older than the state: the payloads still swing a little.)
        assert abs(pos.relative_altitude_m - mav["z"]) < 0.25 and abs(mav["z"] - 9.0) < 0.25
        assert abs((pos.latitude_deg - HOME_LAT) * math.pi / 180 * EARTH - mav["x"]) < 0.25 and mav["x"] < 3.0
        # RTL_RETURN_ALT (m above home) is Return's altitude.
        Param(s).set_param_float("RTL_RETURN_ALT", 5.0)
        act.return_to_launch()
        until(lambda: tel.flight_mode() == FlightMode.RETURN_TO_LAUNCH, what="RETURN_TO_LAUNCH")
        srv.wait_for(lambda s: s["phase"] == "return" and abs(s["reference"]["position"]["z"] - 5.0) < 0.01
                     or s["phase"] == "land", timeout=30)
        st = srv.wait_for(lambda s: s["mode"] == "ended", timeout=60)
        assert st["exit_status"]["status"] == "landed", st["exit_status"]
        assert abs(st["chain"]["position"]["x"]) < 0.1, "landed over the start"


def test_failure_injection_needs_sys_failure_en_as_on_px4(serve):
    srv, url = udp_server(serve, "--paused")
    with ground_station(url) as systems:
        s = systems[4]
        params = Param(s)
        assert params.get_param_int("SYS_FAILURE_EN") == 0, "PX4's default: disabled"
        try:
            Failure(s).inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 4)
            raise AssertionError("injection must be refused while SYS_FAILURE_EN is 0")
        except Exception as e:  # noqa: BLE001 (MAVSDK's FailureError)
            assert "DENIED" in str(e).upper(), e
        assert srv.client.get("/api/v1/faults").json() == []
        params.set_param_int("SYS_FAILURE_EN", 1)
        assert params.get_param_int("SYS_FAILURE_EN") == 1
        Failure(s).inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 4)
        [record] = until(lambda: srv.client.get("/api/v1/faults").json(), what="the fault listed")
        assert record["fault"]["kind"] == "motor" and record["fault"]["mav"] == 4, record


def test_every_command_is_acked_after_the_run_ends_and_unknown_params_are_answered(serve):
    srv, gcs, _ = mserve(serve, "--time-scale", "20")
    collect(gcs, 0.3)
    one = struct.unpack("<f", struct.pack("<i", 1))[0]  # PX4 encodes an INT32 bytewise
    gcs.mav.param_set_send(1, 1, b"SYS_FAILURE_EN", one, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
    assert command(gcs, 1, mavutil.mavlink.MAV_CMD_INJECT_FAILURE, 101, 1, 2)[0].result == 0
    while srv.state()["mode"] != "ended":
        gcs.recv_match(blocking=True, timeout=0.05)
    for _ in range(4):
        acks = command(gcs, 1, mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE, 148)
        assert [a.result for a in acks] == [mavutil.mavlink.MAV_RESULT_ACCEPTED], acks
    gcs.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    texts = statustexts(collect(gcs, 0.5, ["STATUSTEXT"]))
    assert "[pm] unknown param: NO_SUCH_PARAM" in texts, texts


def test_whole_floats_are_integers_and_a_past_fault_acts_now(serve):
    srv = serve("--paused")
    r = srv.client.post("/api/v1/sim/step", json={"steps": 4000.0})
    assert r.status_code == 200 and r.json()["steps"] == 4000, r.text
    bad = srv.client.post("/api/v1/sim/step", json={"steps": 2.5})
    assert bad.status_code == 422 and "steps" in bad.text, bad.text
    r = srv.client.post("/api/v1/faults", json={"at": 0.0, "kind": "motor", "mav": 2, "thrust_scale": 0.5})
    assert r.status_code in (200, 201), r.text
    assert r.json()["fault"]["at"] == 4.0, "acts now, at the current sim time"
    srv.client.post("/api/v1/sim/step", json={"steps": 1}).raise_for_status()
    assert srv.client.get("/api/v1/faults").json()[0]["phase"] == "active"


def test_mission_import_flies_qgroundcontrols_plan_to_its_end(serve):
    """As mission_import.py: a QGroundControl `.plan` (take-off, waypoints, a 10 m/s speed, RTL, two
    rally points) imported by MAVSDK, uploaded, started: the chain flies its waypoints at the
    clamped speed, returns and lands; the rally points are kept; the plan downloads back as uploaded."""
    from pathlib import Path

    from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

    srv, url = udp_server(serve, "--paused", "--time-scale", "20")
    plan = Path(__file__).parent / "data" / "example-mission.plan"
    with ground_station(url) as systems:
        s = systems[1]
        raw, act = MissionRaw(s), Action(s)
        imported = raw.import_qgroundcontrol_mission(str(plan))
        assert len(imported.mission_items) == 6 and len(imported.rally_items) == 2
        raw.upload_mission(imported.mission_items)
        raw.upload_rally_points(imported.rally_items)
        st = srv.state()
        assert st["phase"] == "path" and st["mission"]["object"]["x"] == 12.5, "a path: the mission stays"
        back = raw.download_mission()
        assert [(m.command, m.x, m.y) for m in back] == [(m.command, m.x, m.y) for m in imported.mission_items]
        act.arm()
        raw.start_mission()
        # The waypoints, 10, 20 and 15 m north of home at 10, 12 and 10 m, then home and down.
        seen, fastest, deadline = [], 0.0, time.monotonic() + 90
        while (st := srv.state())["mode"] != "ended":
            ref = st["reference"]
            seen.append((st["phase"], ref["position"]["x"], ref["position"]["z"]))
            fastest = max(fastest, abs(ref["rate"]["x"]))
            assert time.monotonic() < deadline, st["phase"]
            time.sleep(0.02)
        furthest = max(x for _, x, _ in seen)
        assert abs(furthest - 20.0) < 0.05, furthest
        assert max(z for p, _, z in seen if p == "path") == pytest.approx(12.0, abs=0.01)
        assert [p for p in dict.fromkeys(p for p, _, _ in seen)] == ["path", "return", "land"], set(seen)
        assert fastest <= 5.0 + 1e-9, fastest
        assert st["exit_status"]["status"] == "landed", st["exit_status"]
        assert abs(st["chain"]["position"]["x"]) < 0.1, "home"


def test_rally_points_upload_and_download_back(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.3)
    rally = mavutil.mavlink.MAV_MISSION_TYPE_RALLY
    points = [(473977919, 85456438, 8.0), (473976919, 85454938, 8.0)]
    gcs.mav.mission_count_send(1, 1, len(points), rally)
    for k, (x, y, z) in enumerate(points):
        req = gcs.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=2)
        assert req is not None and req.seq == k and req.mission_type == rally, req
        gcs.mav.mission_item_int_send(1, 1, k, mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                      mavutil.mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 1, 0, 0, 0, 0, x, y, z, rally)
    ack = gcs.recv_match(type="MISSION_ACK", blocking=True, timeout=2)
    assert ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED and ack.mission_type == rally, ack
    gcs.mav.mission_request_list_send(1, 1, rally)
    count = gcs.recv_match(type="MISSION_COUNT", blocking=True, timeout=2)
    assert count.count == 2 and count.mission_type == rally
    back = []
    for k in range(2):
        gcs.mav.mission_request_int_send(1, 1, k, rally)
        it = gcs.recv_match(type="MISSION_ITEM_INT", blocking=True, timeout=2)
        back.append((it.x, it.y, it.z))
    assert back == points
    assert srv.client.get("/api/v1/mission").json()["mission"]["object"]["x"] == 12.5, "the mission unchanged"


def test_offboard_position_ned_steers_the_chain_as_the_example_does(serve):
    """As offboard_position_ned.py: an initial setpoint, offboard.start(), then four setpoints in
    the local NED frame; the chain's centre follows them in its plane (east is across the heading
    and not flown), down to the lowest the payloads allow, and offboard.stop() holds."""
    from mavsdk.plugins.offboard.offboard import Offboard, PositionNedYaw

    srv, url = udp_server(serve, "--paused", "--time-scale", "5")
    with ground_station(url) as systems:
        s = systems[1]
        act, tel, off = Action(s), Telemetry(s), Offboard(s)
        act.arm()
        off.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        off.start()
        until(lambda: tel.flight_mode() == FlightMode.OFFBOARD, what="OFFBOARD")
        assert srv.state()["phase"] == "offboard"
        for north, east, down in [(0.0, 0.0, -5.0), (5.0, 0.0, -5.0), (5.0, 10.0, -10.0)]:
            off.set_position_ned(PositionNedYaw(north, east, down, 90.0))
            st = srv.wait_for(lambda st: abs(st["chain"]["position"]["x"] - north) < 0.1
                              and abs(st["chain"]["position"]["z"] + down) < 0.1, timeout=60)
            assert st["phase"] == "offboard" and st["mode"] == "running", st["phase"]
        # Down to the ground: as low as the payloads hang clear of it, and said so.
        off.set_position_ned(PositionNedYaw(0.0, 10.0, 0.0, 180.0))
        floor = 0.5 + 0.5  # the paper's pendulums, l_p = 0.5 m, and the 0.5 m margin
        st = srv.wait_for(lambda st: abs(st["reference"]["position"]["z"] - floor) < 1e-9
                          and abs(st["chain"]["position"]["z"] - floor) < 0.1, timeout=90)
        assert abs(st["chain"]["position"]["x"]) < 0.1 and st["phase"] == "offboard"
        time.sleep(1.0)
        assert srv.state()["reference"]["position"]["z"] == pytest.approx(floor), "it stays at the floor"
        off.stop()
        until(lambda: tel.flight_mode() == FlightMode.HOLD, what="HOLD after offboard")
        assert srv.state()["exit_status"] is None


def test_offboard_needs_setpoints_first_and_holds_when_they_stop(serve):
    """PX4's rules, with pymavlink: the switch to Offboard (DO_SET_MODE main mode 6) is DENIED
    without a recent setpoint; with a stream it is accepted and followed; when the stream stops
    for a second the chain brakes and holds, and every ground station is told."""
    srv, gcs, _ = mserve(serve, "--time-scale", "2")
    gcs.wait_heartbeat(timeout=5)
    replies: list = []
    acks = command(gcs, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, replies=replies)
    assert [a.result for a in acks] == [mavutil.mavlink.MAV_RESULT_DENIED], acks
    assert any("no setpoint" in t for t in statustexts(replies)), statustexts(replies)
    position_only = 0b0000_1111_1111_1000

    sent = [0.0]

    def stream(seconds: float, x: float, z: float) -> list:
        got, until_t = [], time.monotonic() + seconds
        while time.monotonic() < until_t:
            gcs.mav.set_position_target_local_ned_send(0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED, position_only,
                                                       x, 0.0, -z, 0, 0, 0, 0, 0, 0, 0, 0)
            sent[0] = time.time()  # pymavlink stamps what it receives with time.time()
            got.extend(collect(gcs, 0.05))
        return got

    stream(0.3, 1.0, 4.0)
    assert srv.state()["phase"] == "reach", "not followed before the switch"
    acks = command(gcs, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0)
    assert [a.result for a in acks] == [mavutil.mavlink.MAV_RESULT_ACCEPTED], acks
    stream(1.5, 1.0, 4.0)
    st = srv.state()
    assert st["phase"] == "offboard" and st["reference"]["position"]["x"] != 0.0, st["phase"]
    got = collect(gcs, 2.5)
    st = srv.state()
    assert st["phase"] == "reposition", st["phase"]
    texts = statustexts(got)
    assert any("offboard setpoints lost" in t for t in texts), texts
    hold_at = next(m._timestamp for m in got if m.get_type() == "STATUSTEXT" and "lost" in m.text)
    # PX4's COM_OF_LOSS_T: one second after the last setpoint (looked for every 0.1 s).
    assert 0.95 < hold_at - sent[0] < 1.5, hold_at - sent[0]
    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
    assert mavutil.mode_string_v10(hb) == "LOITER", "Hold (PX4's AUTO.LOITER)"
    assert st["mode"] == "running" and st["exit_status"] is None


def test_geofence_uploads_downloads_and_a_breach_returns_as_gf_action_says(serve):
    """As geofence.py: an inclusion polygon around home uploaded with MAVSDK, downloaded back; with
    GF_ACTION 3 (Return) the chain flying its mission breaches it, the breach is an event, and the
    chain returns and lands at home. A cleared fence downloads empty."""
    from mavsdk.plugins.geofence.geofence import FenceType, Geofence, GeofenceData, Point, Polygon

    srv, url = udp_server(serve, "--paused", "--time-scale", "10")

    def at(north: float, east: float) -> Point:
        return Point(HOME_LAT + north / EARTH * 180 / math.pi,
                     HOME_LON + east / (EARTH * math.cos(math.radians(HOME_LAT))) * 180 / math.pi)

    with ground_station(url) as systems:
        s = systems[1]
        fence, params, act = Geofence(s), Param(s), Action(s)
        corners = [at(-5, -10), at(5, -10), at(5, 10), at(-5, 10)]
        fence.upload_geofence(GeofenceData(polygons=[Polygon(corners, FenceType.INCLUSION)], circles=[]))
        back = fence.download_geofence()
        assert len(back.polygons) == 1 and back.polygons[0].fence_type == FenceType.INCLUSION
        assert [(round(p.latitude_deg, 6), round(p.longitude_deg, 6)) for p in back.polygons[0].points] == \
            [(round(p.latitude_deg, 6), round(p.longitude_deg, 6)) for p in corners]
        assert params.get_param_int("GF_ACTION") == 2, "PX4's default: Hold"
        params.set_param_int("GF_ACTION", 3)
        act.arm()
        st = srv.wait_for(lambda st: st["phase"] in ("return", "land"), timeout=60)
        history = srv.client.get("/api/v1/history").json()["events"]
        breaches = [e["data"] for e in history if e["event"] == "fence_breach"]
        assert len(breaches) == 1 and breaches[0]["mav"] == 4 and breaches[0]["action"] == "return", breaches
        assert 5.0 <= breaches[0]["x"] < 5.2, breaches
        st = srv.wait_for(lambda st: st["mode"] == "ended", timeout=120)
        assert st["exit_status"]["status"] == "landed" and abs(st["chain"]["position"]["x"]) < 0.1, st["exit_status"]
        fence.clear_geofence()
        assert fence.download_geofence().polygons == []
        with pytest.raises(Exception):  # MAVSDK's ParamError: flight termination is not simulated
            params.set_param_int("GF_ACTION", 4)
        assert params.get_param_int("GF_ACTION") == 3, "a refused value leaves it unchanged"


def test_the_ardupilot_flavour_steers_in_guided_and_fences_with_fence_action(serve):
    """ArduCopter's ways, with pymavlink: GUIDED is entered without a setpoint (the chain brakes and
    waits) and follows SET_POSITION_TARGET_LOCAL_NED; FENCE_ACTION (default 1, RTL) is its fence
    parameter, with its values; an exclusion circle on the chain's way breaches and lands it."""
    srv, gcs, _ = mserve(serve, "--time-scale", "4", "--mavlink-flavour", "ardupilot")
    gcs.wait_heartbeat(timeout=5)
    acks = command(gcs, 1, mavutil.mavlink.MAV_CMD_DO_SET_MODE, 1, 4)  # GUIDED
    assert [a.result for a in acks] == [mavutil.mavlink.MAV_RESULT_ACCEPTED], acks
    assert srv.state()["phase"] == "offboard"
    hb = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=3)
    assert mavutil.mode_string_v10(hb) == "GUIDED", mavutil.mode_string_v10(hb)
    for _ in range(5):
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                                   0b0000_1111_1111_1000, 2.0, 0.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0)
        collect(gcs, 0.1)
    st = srv.wait_for(lambda s: abs(s["chain"]["position"]["x"] - 2.0) < 0.1
                      and abs(s["chain"]["position"]["z"] - 4.0) < 0.1, timeout=30)
    assert st["phase"] == "offboard", "no timeout for a position in Guided"
    drain(gcs)
    gcs.mav.param_request_read_send(1, 1, b"FENCE_ACTION", -1)
    value = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
    assert value.param_id == "FENCE_ACTION" and value.param_value == 1.0, value
    gcs.mav.param_set_send(1, 1, b"FENCE_ACTION", 2.0, mavutil.mavlink.MAV_PARAM_TYPE_INT32)
    value = gcs.recv_match(type="PARAM_VALUE", blocking=True, timeout=10)
    assert value.param_value == 2.0, value
    # An exclusion circle of 1 m radius, 6 m along the heading (north of home).
    fence = mavutil.mavlink.MAV_MISSION_TYPE_FENCE
    lat = int(round((47.397742 + 6.0 / 6371000.0 * 180 / math.pi) * 1e7))
    drain(gcs)
    gcs.mav.mission_count_send(1, 1, 1, fence)
    req = gcs.recv_match(type="MISSION_REQUEST_INT", blocking=True, timeout=10)
    assert req is not None and req.mission_type == fence, req
    gcs.mav.mission_item_int_send(1, 1, 0, mavutil.mavlink.MAV_FRAME_GLOBAL,
                                  mavutil.mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 0, 1, 1.0, 0, 0, 0,
                                  lat, 85455940, 0, fence)
    ack = gcs.recv_match(type="MISSION_ACK", blocking=True, timeout=10)
    assert ack.type == mavutil.mavlink.MAV_MISSION_ACCEPTED, ack
    for _ in range(3):
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                                   0b0000_1111_1111_1000, 9.0, 0.0, -4.0, 0, 0, 0, 0, 0, 0, 0, 0)
        collect(gcs, 0.1)
    st = srv.wait_for(lambda s: s["mode"] == "ended", timeout=60)
    assert st["exit_status"]["status"] == "landed", st["exit_status"]
    history = srv.client.get("/api/v1/history").json()["events"]
    [breach] = [e["data"] for e in history if e["event"] == "fence_breach"]
    assert breach["action"] == "land" and 4.9 < breach["x"] < 5.1 and breach["mav"] == 4, breach
