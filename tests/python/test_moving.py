"""Moving objects and live target estimates against the real server: a mission of moving objects
over HTTP, then estimates of the target from a ground station (pymavlink FOLLOW_TARGET), from HTTP
(`PUT /api/v1/target`) and from Zenoh (the `target` queryable), each re-planning the swoop (an
`intercept_replanned` event on SSE and STATUSTEXT), refused with its rule where it is bad; and a
tracker that publishes its estimates on Zenoh (`target/estimates`), hearing refusals on
`target/refused`."""

from __future__ import annotations

import json
import math
import time

import pytest

from conftest import EventStream
from mavlink_helpers import collect, download, mavutil, mserve, statustexts, wait_type
from test_zenoh import zserve
from zenoh_helpers import Collector, query, session

HOME_LAT, HOME_LON, HOME_ALT = 47.397742, 8.545594, 488.0
EARTH_RADIUS = 6371000.0
# Objects 7.5 m out moving away at 0.1 m/s: the cruise at 0.25 m/s meets them at 50 s, 12.5 m.
MOVING = {"object": {"x": 7.5, "z": 0.5}, "object_motions": [{"kind": "velocity", "vx": 0.1}] * 3}


def step(srv, n: int) -> dict:
    r = srv.client.post("/api/v1/sim/step", json={"steps": n})
    assert r.status_code == 200, r.text
    return srv.state()


def moving_mission(srv) -> dict:
    r = srv.client.post("/api/v1/mission", json=MOVING)
    assert r.status_code == 202, r.text
    m = r.json()
    assert abs(m["grasp_time"] - 50.0) < 1e-6 and abs(m["objects"][1]["x"] - 12.5) < 1e-6, m
    return m


def grasp_for(x: float, vx: float, t: float) -> float:
    """When the cruise x = 0.25 t meets a target at x at time t moving at vx."""
    return (x - vx * t) / (0.25 - vx)


def test_follow_target_from_a_ground_station_replans_the_swoop(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    events = EventStream(srv.url)
    moving_mission(srv)
    s = step(srv, 21_000)  # past the climb: a re-plan may swoop as soon as it needs
    obj = s["payloads"][1]["object"]
    assert abs(obj["x"] - (7.5 + 0.1 * 21.0)) < 1e-9, obj
    collect(gcs, 0.3)
    # The target seen moving faster than the mission said: 0.12 m/s north (the heading), at 21 s.
    lat = HOME_LAT + math.degrees(obj["x"] / EARTH_RADIUS)
    gcs.mav.follow_target_send(21_000, 0b11, int(round(lat * 1e7)), int(round(HOME_LON * 1e7)), HOME_ALT + 0.5,
                               [0.12, 0.0, 0.0], [0.0] * 3, [0.0] * 4, [0.0] * 3, [0.0] * 3, 0)
    # (1e-7° of latitude is 1.1 cm, which moves the intercept by 0.09 s at a 0.13 m/s closing.)
    want = grasp_for(obj["x"], 0.12, 21.0)
    deadline = time.monotonic() + 5
    while abs(srv.client.get("/api/v1/mission").json()["grasp_time"] - want) > 0.1:
        assert time.monotonic() < deadline, srv.client.get("/api/v1/mission").json()
        time.sleep(0.05)
    target = srv.client.get("/api/v1/target").json()
    assert abs(target["velocity"]["x"] - 0.12) < 1e-6 and target["t"] == 21.0, target
    assert abs(target["position"]["x"] - obj["x"]) < 0.02, target
    step(srv, 1)
    replanned = events.wait_for("intercept_replanned")[0]
    assert abs(replanned["grasp_time"] - want) < 0.1, replanned
    got = collect(gcs, 1.5, ["STATUSTEXT"])
    assert any(t.startswith("intercept x ") for t in statustexts(got)), statustexts(got)

    # A fix from the future is refused with its rule, as a STATUSTEXT (FOLLOW_TARGET has no ACK).
    gcs.mav.follow_target_send(99_000, 0b11, int(round(lat * 1e7)), int(round(HOME_LON * 1e7)), HOME_ALT + 0.5,
                               [0.12, 0.0, 0.0], [0.0] * 3, [0.0] * 4, [0.0] * 3, [0.0] * 3, 0)
    got = collect(gcs, 1.5, ["STATUSTEXT"])
    assert any(t.startswith("FOLLOW_TARGET refused: t: must be within") for t in statustexts(got)), statustexts(got)


def test_target_estimates_over_http_and_zenoh_are_planned_at_most_once_a_second(serve):
    srv, ep = zserve(serve, "--paused")
    moving_mission(srv)
    s = step(srv, 21_000)
    x = s["payloads"][1]["object"]["x"]
    r = srv.client.put("/api/v1/target", json={"position": {"x": x, "z": 0.5}, "velocity": {"x": 0.1, "z": 0.0}})
    assert r.status_code == 200, r.text
    first = r.json()
    assert first["outcome"] == "replanned" and abs(first["grasp_time"] - 50.0) < 1e-6, first
    with session(ep) as z:
        # A second estimate within the second waits for it, and the latest is planned from.
        ((ok, second),) = query(z, "mluas/v1/default/target",
                                {"position": {"x": x, "z": 0.5}, "velocity": {"x": 0.12, "z": 0.0}})
        assert ok and second["outcome"] == "pending" and abs(second["replan_at"] - 22.0) < 1e-9, second
        ((ok, bad),) = query(z, "mluas/v1/default/target", {"position": {"x": x, "z": -1.0}})
        assert not ok and bad["status"] == 422 and bad["field"] == "position.z", bad
        ((ok, latest),) = query(z, "mluas/v1/default/target")
        assert ok and latest["velocity"]["x"] == 0.12, latest
    step(srv, 1001)  # the step that begins at 22 s plans from the pending one
    assert abs(srv.client.get("/api/v1/mission").json()["grasp_time"] - grasp_for(x, 0.12, 21.0)) < 0.01
    # Bad input: a problem naming the field, and nothing changed.
    r = srv.client.put("/api/v1/target", json={"position": {"x": x, "z": 0.5}, "velocity": {"x": 7.0, "z": 0.0}})
    assert r.status_code == 422 and r.headers["content-type"] == "application/problem+json", r.text
    assert r.json()["field"] == "velocity"
    r = srv.client.put("/api/v1/target", json={"position": {"x": x}})
    assert r.status_code == 422 and "position" in r.json()["detail"], r.text
    # An object racing away (a second after the last re-plan): the swoop is aborted with its reason.
    step(srv, 1000)
    events = EventStream(srv.url)
    r = srv.client.put("/api/v1/target", json={"position": {"x": x, "z": 0.5}, "velocity": {"x": 1.0, "z": 0.0}})
    assert r.status_code == 200 and r.json()["outcome"] == "aborted", r.text
    step(srv, 1)
    aborted = events.wait_for("intercept_aborted")[0]
    assert "no intercept" in aborted["reason"], aborted


def test_a_tracker_that_publishes_on_zenoh_replans_and_hears_its_refusals(serve):
    srv, ep = zserve(serve, "--paused")
    moving_mission(srv)
    s = step(srv, 21_000)
    x = s["payloads"][1]["object"]["x"]
    with session(ep) as z:
        refused = Collector(z, "mluas/v1/default/target/refused")
        time.sleep(0.5)  # the subscriptions meet
        z.put("mluas/v1/default/target/estimates",
              json.dumps({"position": {"x": x, "z": 0.5}, "velocity": {"x": 0.12, "z": 0.0}, "t": 21.0}))
        deadline = time.monotonic() + 5
        while srv.client.get("/api/v1/target").json() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        target = srv.client.get("/api/v1/target").json()
        assert target is not None and target["velocity"]["x"] == 0.12, target
        assert abs(srv.client.get("/api/v1/mission").json()["grasp_time"] - grasp_for(x, 0.12, 21.0)) < 0.01
        # A bad estimate and a payload that is not JSON: each refused with its problem, nothing changed.
        z.put("mluas/v1/default/target/estimates", json.dumps({"position": {"x": x, "z": -1.0}}))
        z.put("mluas/v1/default/target/estimates", b"\xff not json")
        deadline = time.monotonic() + 5
        while len(refused.samples) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        problems = [p for _, p in refused.samples]
        assert len(problems) == 2 and problems[0]["status"] == 422 and problems[0]["field"] == "position.z", problems
        assert problems[1]["status"] in (400, 422), problems
        assert srv.client.get("/api/v1/target").json() == target
        refused.close()


def upload(gcs, plan: list[tuple]) -> list:
    """Uploads `plan` ((command, frame, params 1-4, x, y, z) each) to vehicle 1; the MISSION_ACK and
    STATUSTEXTs that answer it."""
    gcs.mav.mission_count_send(1, 1, len(plan), 0)
    for k, (cmd, frame, params, x, y, z) in enumerate(plan):
        wait_type(gcs, "MISSION_REQUEST_INT", seq=k)
        gcs.mav.mission_item_int_send(1, 1, k, frame, cmd, int(k == 0), 1, *params, x, y, z)
    return collect(gcs, 0.8, ["MISSION_ACK", "STATUSTEXT"])


def test_a_plan_uploaded_over_mavlink_carries_the_objects_motions(serve):
    srv, gcs, _ = mserve(serve, "--paused")
    collect(gcs, 0.3)
    rel, plain = mavutil.mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavutil.mavlink.MAV_FRAME_MISSION

    def at(x: float) -> list[tuple]:
        """Take-off, the paper's speed and the object x m along the heading."""
        lat = HOME_LAT + math.degrees(x / EARTH_RADIUS)
        return [(22, rel, (0, 0, 0, 0), int(HOME_LAT * 1e7), int(HOME_LON * 1e7), 7.0),
                (178, plain, (1, 0.25, -1, 0), 0, 0, 0.0),
                (16, rel, (0, 0, 0, 0), int(round(lat * 1e7)), int(round(HOME_LON * 1e7)), 0.5),
                (211, plain, (1, 1, 0, 0), 0, 0, 0.0)]  # DO_GRIPPER grab: the pick is at that waypoint
    place = at(7.5)
    # USER_1 (31010): every object (hook 0) moving away at 0.1 m/s: met at 50 s, 12.5 m, as over HTTP.
    got = upload(gcs, place + [(31010, plain, (0, 0.1, 0, 0), 0, 0, 0.0)])
    acks = [m for m in got if m.get_type() == "MISSION_ACK"]
    assert acks and acks[0].type == mavutil.mavlink.MAV_MISSION_ACCEPTED, statustexts(got)
    active = srv.client.get("/api/v1/mission").json()
    assert active["mission"]["object_motions"] == [{"kind": "velocity", "vx": pytest.approx(0.1), "vz": 0.0}] * 3
    assert abs(active["grasp_time"] - 50.0) < 0.1 and abs(active["objects"][1]["x"] - 12.5) < 0.02, active
    assert [i.command for i in download(gcs, 1)] == [mavutil.mavlink.MAV_CMD_NAV_TAKEOFF, mavutil.mavlink.MAV_CMD_DO_CHANGE_SPEED, mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, mavutil.mavlink.MAV_CMD_DO_GRIPPER, mavutil.mavlink.MAV_CMD_USER_1]
    # A path for hook 3 (USER_2, 31011) and the others at rest (the paper's place): the mission says so.
    place = at(12.5)
    got = upload(gcs, place + [(31011, plain, (3, 10, 1.0, 0), 0, 0, 0.0), (31011, plain, (3, 20, 1.5, 0), 0, 0, 0.0)])
    assert [m.type for m in got if m.get_type() == "MISSION_ACK"] == [mavutil.mavlink.MAV_MISSION_ACCEPTED], statustexts(got)
    motions = srv.client.get("/api/v1/mission").json()["mission"]["object_motions"]
    assert motions[:2] == [{"kind": "rest"}] * 2 and len(motions[2]["waypoints"]) == 2, motions
    # Refused, each with its rule, and nothing changed: a hook that is not one; a speed past the rule.
    before = srv.client.get("/api/v1/mission").json()
    got = upload(gcs, place + [(31010, plain, (5, 0.1, 0, 0), 0, 0, 0.0)])
    assert [m.type for m in got if m.get_type() == "MISSION_ACK"] == [mavutil.mavlink.MAV_MISSION_INVALID_PARAM1]
    assert any("mission item 4: param 1 is the hook" in t for t in statustexts(got)), statustexts(got)
    got = upload(gcs, place + [(31010, plain, (2, 9.0, 0, 0), 0, 0, 0.0)])
    assert [m.type for m in got if m.get_type() == "MISSION_ACK"] == [mavutil.mavlink.MAV_MISSION_INVALID]
    assert any("object_motions[1]" in t and "5 m/s" in t for t in statustexts(got)), statustexts(got)
    assert srv.client.get("/api/v1/mission").json() == before
