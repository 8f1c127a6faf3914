"""MAVSDK (the official MAVLink SDK, its C++ core inside the `mavsdk` wheel) as a ground station
against the real server, over UDP and TCP: what a MAVSDK user who never read our tests does, and
every answer checked against the HTTP state."""

from __future__ import annotations

import math
import re
import time
from contextlib import contextmanager

import pytest

import mavsdk  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action.action import Action, ActionError, ActionResult  # noqa: E402
from mavsdk.plugins.info.info import Info  # noqa: E402
from mavsdk.plugins.mission.mission import Mission  # noqa: E402
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw  # noqa: E402
from mavsdk.plugins.param.param import Param  # noqa: E402
from mavsdk.plugins.telemetry.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from conftest import ROOT  # noqa: E402
from mavlink_helpers import free_udp_port  # noqa: E402

HOME_LAT, HOME_LON, HOME_ALT = 47.397742, 8.545594, 488.0
EARTH = 6371000.0


@contextmanager
def ground_station(url: str):
    """A MAVSDK instance connected to `url` that has discovered the four vehicles; yields them by sysid."""
    m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        assert int(m.add_any_connection(url)) == 0, url  # ConnectionResult.SUCCESS
        deadline = time.monotonic() + 10
        while m.system_count() < 4 and time.monotonic() < deadline:
            time.sleep(0.02)
        systems = {s.get_system_id(): s for s in m.get_systems()}
        assert sorted(systems) == [1, 2, 3, 4], sorted(systems)
        yield systems
    finally:
        m.destroy()


def udp_server(serve, *args):
    port = free_udp_port()
    srv = serve(*args, "--mavlink-listen", f"127.0.0.1:{free_udp_port()}", "--mavlink-output", f"127.0.0.1:{port}",
                mavlink=True)
    return srv, f"udpin://127.0.0.1:{port}"


def until(predicate, timeout: float = 5.0, what: str = "a condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = predicate()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def denied(call, *args) -> ActionResult:
    """The result a refused action returns (it must be refused, promptly, never time out)."""
    t0 = time.monotonic()
    with pytest.raises(ActionError) as e:
        call(*args)
    assert time.monotonic() - t0 < 2.0, "a refusal must come at once, not after MAVSDK's timeout"
    return e.value.result


def test_discovery_info_telemetry_and_health_agree_with_the_http_state(serve):
    srv, url = udp_server(serve, "--paused")
    srv.client.post("/api/v1/sim/step", json={"steps": 20000}).raise_for_status()
    st = srv.state()
    with ground_station(url) as systems:
        for sysid, s in systems.items():
            # (Set from the first HEARTBEAT, which may follow the first frame that made the system.)
            until(lambda: s.autopilot_type() == mavsdk.Autopilot.PX4, what="autopilot PX4")  # noqa: B023
            info = Info(s)
            ident = until(lambda: info.get_identification(), what="AUTOPILOT_VERSION")  # noqa: B023
            assert ident.hardware_uid.strip("0"), "a hardware uid unique per vehicle"
            product = info.get_product()
            assert (product.vendor_id, product.product_id) == (0x1209, 0x0001)
            v = info.get_version()
            version = re.search(r'^version = "(\d+)\.(\d+)', (ROOT / "Cargo.toml").read_text(), re.M).groups()
            assert (v.flight_sw_major, v.flight_sw_minor) == tuple(map(int, version)), "the workspace's version"
            tel = Telemetry(s)
            pos = until(lambda: tel.position() if math.isfinite(tel.position().latitude_deg) else None,  # noqa: B023
                        what="a position")
            mav = st["mavs"][sysid - 1]
            north = (pos.latitude_deg - HOME_LAT) * math.pi / 180 * EARTH
            assert abs(north - mav["position"]["x"]) < 0.05
            assert abs(pos.relative_altitude_m - mav["position"]["z"]) < 0.01
            assert abs(pos.absolute_altitude_m - (HOME_ALT + mav["position"]["z"])) < 0.01
            home = tel.home()
            assert abs(home.latitude_deg - HOME_LAT) < 1e-6 and abs(home.absolute_altitude_m - HOME_ALT) < 0.01
            # Paused mid-run: Hold, still armed, in the air.
            until(lambda: tel.flight_mode() == FlightMode.HOLD, what="HOLD")  # noqa: B023
            until(lambda: tel.armed() and tel.landed_state() == LandedState.IN_AIR, what="armed, in the air")  # noqa: B023
            assert tel.in_air()
            health = until(lambda: tel.health() if tel.health().is_armable else None, what="armable")  # noqa: B023
            assert health.is_magnetometer_calibration_ok and health.is_global_position_ok
            assert health.is_home_position_ok and tel.health_all_ok()


def test_actions_do_what_they_say_or_are_refused_at_once(serve):
    srv, url = udp_server(serve, "--paused")
    with ground_station(url) as systems:
        s = systems[2]
        act, tel = Action(s), Telemetry(s)
        until(lambda: tel.flight_mode() == FlightMode.HOLD, what="HOLD at t = 0")
        assert not tel.armed(), "not yet started: on the ground, disarmed"
        act.arm()
        assert srv.state()["mode"] == "running"
        until(lambda: tel.flight_mode() == FlightMode.MISSION and tel.armed(), what="MISSION, armed")
        act.hold()
        assert srv.state()["mode"] == "paused"
        until(lambda: tel.flight_mode() == FlightMode.HOLD, what="HOLD")
        assert tel.armed(), "holding is armed"
        Mission(s).start_mission()
        assert srv.state()["mode"] == "running"
        # An accepted disarm pauses the chain and the vehicles say so; arm resumes.
        act.disarm()
        assert srv.state()["mode"] == "paused"
        until(lambda: not tel.armed(), what="disarmed after an accepted DISARM")
        act.arm()
        until(lambda: tel.armed() and srv.state()["mode"] == "running", what="armed again")
        # takeoff: the cruise altitude (MAVSDK's 2 m AMSL is below the chain: MIS_TAKEOFF_ALT kept).
        act.takeoff()
        assert srv.state()["mode"] == "running"
        # goto flies the chain's centre (COMMAND_INT, frame GLOBAL, AMSL) and holds: PX4's Hold.
        lat = HOME_LAT + 2.0 / EARTH * 180 / math.pi
        act.goto_location(lat, HOME_LON, HOME_ALT + 4.0, 0.0)
        st = srv.state()
        assert st["phase"] == "reposition" and st["mode"] == "running", st["phase"]
        assert srv.client.get("/api/v1/mission").json()["mission"]["object"]["x"] == 12.5, "the object stays"
        until(lambda: tel.flight_mode() == FlightMode.HOLD, what="HOLD while flying there")
        # Land flies: LAND, then the run ends landed.
        act.land()
        assert srv.state()["phase"] == "land"
        until(lambda: tel.flight_mode() == FlightMode.LAND, what="LAND")


def test_parameters_and_missions_over_tcp(serve):
    srv = serve("--paused", mavlink=True)
    host_port = srv.mavlink_tcp[0].removeprefix("tcp://")
    with ground_station(f"tcpout://{host_port}") as systems:
        s = systems[1]
        params = Param(s)
        names = {p.name for p in params.get_all_params().float_params}
        assert {"MIS_OBJ_X", "MIS_SPEED", "MIS_ALT", "SIM_TIME_SCALE"} <= names, names
        params.set_param_float("MIS_ALT", 6.5)
        assert abs(srv.client.get("/api/v1/mission").json()["mission"]["altitude"] - 6.5) < 1e-4
        assert abs(params.get_param_float("MIS_ALT") - 6.5) < 1e-4
        # The active mission, described: take-off, speed, the object's waypoint and its grab
        # (DO_GRIPPER, which MAVSDK's Mission plugin cannot represent: MissionRaw reads it).
        raw = MissionRaw(s).download_mission()
        for it in raw:
            if it.command == mavutil.mavlink.MAV_CMD_NAV_WAYPOINT:
                assert abs(it.x / 1e7 - HOME_LAT) < 0.01 and abs(it.y / 1e7 - HOME_LON) < 0.01, it
        assert [r.command for r in raw] == [mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED,
                                            mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, mavutil.mavlink.MAV_CMD_DO_GRIPPER]
        assert MissionRaw(s).download_geofence() == [] and MissionRaw(s).download_rallypoints() == []


def test_time_since_boot_survives_a_reset(serve):
    srv, url = udp_server(serve, "--time-scale", "2")
    with ground_station(url) as systems:
        info = Info(systems[1])
        time.sleep(3.0)
        srv.client.post("/api/v1/sim/reset").raise_for_status()
        time.sleep(3.0)
        factor = info.get_speed_factor()
        assert 1.5 < factor < 2.5, f"speed factor {factor} at time scale 2"


def test_the_ardupilot_flavour_reads_alike(serve):
    srv, url = udp_server(serve, "--paused", "--mavlink-flavour", "ardupilot")
    with ground_station(url) as systems:
        s = systems[3]
        until(lambda: s.autopilot_type() == mavsdk.Autopilot.ARDUPILOT, what="autopilot ArduPilot")
        act, tel = Action(s), Telemetry(s)
        act.arm()
        until(lambda: tel.flight_mode() == FlightMode.MISSION, what="AUTO as MISSION")
        act.hold()
        assert srv.state()["mode"] == "paused"
        until(lambda: tel.flight_mode() == FlightMode.HOLD, what="BRAKE as HOLD")
