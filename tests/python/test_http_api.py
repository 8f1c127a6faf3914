"""Mission scripting over HTTP as a user does it, against the real server binary."""

from __future__ import annotations

import subprocess
import time

import httpx
import pytest

from conftest import BINARY, EventStream, own_network

PAPER_MISSION = {"object": {"x": 12.5, "z": 0.5}, "cruise_speed": 0.25, "altitude": 7.0}


def test_a_mission_is_flown_and_its_phases_and_picks_show_in_state_and_events(serve):
    srv = serve("--time-scale", "40", "--paused")
    stream = EventStream(srv.url, rate=10)
    r = srv.client.post("/api/v1/mission", json=PAPER_MISSION)
    assert r.status_code == 202, r.text
    accepted = r.json()
    assert accepted["mission"]["object"] == {"x": 12.5, "z": 0.5}
    assert accepted["start"] == "new_run" and accepted["run"] == 2
    assert srv.client.get("/api/v1/mission").json() == accepted
    assert srv.client.post("/api/v1/sim/resume").status_code == 200

    swoop = srv.wait_for(lambda s: s["phase"] == "swoop", timeout=30)
    assert swoop["sim_time"] >= accepted["swoop_start"]
    picked = srv.wait_for(lambda s: all(p["attached"] for p in s["payloads"]), timeout=30)
    assert picked["sim_time"] >= accepted["swoop_start"]
    assert all(p["object"] is None for p in picked["payloads"])
    assert abs(picked["tracking_error"]["z"]) < 0.1

    picks = stream.wait_for("pick", 3)
    assert sorted(p["hook"] for p in picks) == [1, 2, 3]
    assert all(p["miss_distance"] <= 0.15 for p in picks)
    changes = stream.wait_for("phase_change", 1)
    assert changes[0]["from"] == "reach" and changes[0]["to"] == "swoop"
    states = stream.named("state")
    assert len(states) >= 5
    times = [s["sim_time"] for s in states if s["run"] == 2]
    assert times == sorted(times), "state events move forward in sim time"
    assert stream.named("mission")[0]["run"] == 2


def test_pause_resume_step_and_reset(serve):
    srv = serve("--time-scale", "5")
    srv.wait_for(lambda s: s["sim_time"] > 0.5)
    r = srv.client.post("/api/v1/sim/pause")
    assert r.status_code == 200 and r.json()["mode"] == "paused"
    held = srv.state()
    time.sleep(0.2)
    assert srv.state()["steps"] == held["steps"]

    r = srv.client.post("/api/v1/sim/step", json={"steps": 250})
    assert r.status_code == 200
    assert r.json()["steps"] == held["steps"] + 250
    assert srv.state()["steps"] == held["steps"] + 250

    assert srv.client.post("/api/v1/sim/resume").json()["mode"] == "running"
    srv.wait_for(lambda s: s["steps"] > held["steps"] + 500)

    r = srv.client.put("/api/v1/sim/time-scale", json={"time_scale": 20})
    assert r.json()["clock"] == {"kind": "scaled", "time_scale": 20.0}
    r = srv.client.post("/api/v1/sim/reset")
    assert r.status_code == 200
    body = r.json()
    assert body["run"] == 2 and body["mode"] == "running"
    s = srv.state()
    assert s["run"] == 2 and s["sim_time"] < 1.0
    lt = s["loop_stats"]
    assert lt["steps"] > 0 and lt["commands"] >= 5


# (method, path, content type, body, status, field): every kind of bad input.
BAD = [
    ("POST", "/api/v1/mission", "application/json", b'{"object": {"x": 12', 400, "body"),
    ("POST", "/api/v1/mission", "application/json", b"{\"cruise_speed\": NaN}", 400, "body"),
    ("POST", "/api/v1/mission", "application/json", b'{"altitude": 1e999}', 400, "body"),
    ("POST", "/api/v1/mission", "application/json", b'{"speed": 0.3}', 422, "speed"),
    ("POST", "/api/v1/mission", "application/json", b'{"cruise_speed": "fast"}', 422, "cruise_speed"),
    ("POST", "/api/v1/mission", "application/json", b'{"object": {"x": "a", "z": 0}}', 422, "object.x"),
    ("POST", "/api/v1/mission", "application/json", b'{"cruise_speed": 0}', 422, "cruise_speed"),
    ("POST", "/api/v1/mission", "application/json", b'{"cruise_speed": 50}', 422, "cruise_speed"),
    ("POST", "/api/v1/mission", "application/json", b'{"altitude": 0.2}', 422, "altitude"),
    ("POST", "/api/v1/mission", "application/json", b'{"object": {"x": 12.5, "z": -3}}', 422, "object.z"),
    ("POST", "/api/v1/mission", "application/json", b'{"object": {"x": 1.0, "z": 0.5}}', 422, "object.x"),
    ("POST", "/api/v1/mission", "application/json", b'{"object_masses": [0.3, 0.3]}', 422, "object_masses"),
    ("POST", "/api/v1/mission", "application/json", b'{"controller": "lqr"}', 422, "controller"),
    ("POST", "/api/v1/mission", "application/json", b"[1, 2]", 422, "body"),
    ("POST", "/api/v1/mission", "text/plain", b"{}", 415, None),
    ("POST", "/api/v1/mission", "application/json", b'{"a": "' + b"x" * 20000 + b'"}', 413, "body"),
    ("PUT", "/api/v1/sim/time-scale", "application/json", b'{"time_scale": -1}', 422, "time_scale"),
    ("PUT", "/api/v1/sim/time-scale", "application/json", b'{"time_scale": 5000}', 422, "time_scale"),
    ("POST", "/api/v1/sim/step", "application/json", b'{"steps": 1000000}', 422, "steps"),
    ("POST", "/api/v1/sim/step", "application/json", b'{"steps": -1}', 422, "steps"),
    ("GET", "/api/v1/events?rate=abc", None, None, 422, "rate"),
    ("GET", "/api/v1/no-such-thing", None, None, 404, None),
    ("DELETE", "/api/v1/mission", None, None, 405, None),
]


@pytest.fixture(scope="module")
def paused_server():
    from conftest import start_server

    srv = start_server("--paused")
    yield srv
    srv.stop()


@pytest.mark.parametrize("method,path,ctype,body,status,field", BAD)
def test_bad_input_gets_a_problem_with_the_field_and_the_rule(paused_server, method, path, ctype, body, status, field):
    headers = {"content-type": ctype} if ctype else {}
    r = paused_server.client.request(method, path, content=body, headers=headers)
    assert r.status_code == status, r.text
    assert r.headers["content-type"] == "application/problem+json"
    p = r.json()
    assert p["status"] == status and p["type"].startswith("urn:mluas:problem:")
    assert p["title"] and p["detail"]
    if field is not None:
        assert p["field"] == field, p
        assert p["rule"], p


def test_commands_not_valid_in_the_mode_get_409_and_nothing_is_lost(paused_server):
    c = paused_server.client
    before = paused_server.state()
    for path in ("/api/v1/sim/pause",):
        r = c.post(path)
        assert r.status_code == 409 and "paused" in r.json()["rule"]
    assert paused_server.state()["steps"] == before["steps"]
    assert paused_server.state()["mission"] == before["mission"]
    assert c.post("/api/v1/sim/step").json()["steps"] == before["steps"] + 1


def test_a_replan_in_flight_is_continuous_and_a_controller_change_is_refused(serve):
    srv = serve("--time-scale", "10")
    srv.wait_for(lambda s: s["sim_time"] > 3)
    r = srv.client.post("/api/v1/mission", json={"controller": "pd"})
    assert r.status_code == 409 and r.json()["field"] == "controller"
    before = srv.state()
    r = srv.client.post("/api/v1/mission", json={"object": {"x": 16.0, "z": 0.5}, "cruise_speed": 0.3})
    assert r.status_code == 202, r.text
    m = r.json()
    assert m["start"] == "replanned" and m["mission"]["cruise_speed"] == 0.3
    after = srv.state()
    # The reference continues from where it was: x^d moved by about ẋ^d·Δt, no jump.
    dt = after["sim_time"] - before["sim_time"]
    jump = after["reference"]["position"]["x"] - before["reference"]["position"]["x"]
    assert abs(jump - before["reference"]["rate"]["x"] * dt) < 0.05
    assert after["mission"]["object"]["x"] == 16.0


def test_a_token_guards_mutations_and_reads_stay_open(serve):
    srv = serve("--paused", env={"MLUAS_API_TOKEN": "letmein"})
    assert srv.client.get("/api/v1/state").status_code == 200
    r = srv.client.post("/api/v1/sim/step")
    assert r.status_code == 401 and r.headers["content-type"] == "application/problem+json"
    assert r.headers["www-authenticate"] == "Bearer"
    r = srv.client.post("/api/v1/sim/step", headers={"authorization": "Bearer wrong"})
    assert r.status_code == 401
    r = srv.client.post("/api/v1/sim/step", headers={"authorization": "Bearer letmein"})
    assert r.status_code == 200 and r.json()["steps"] == 1


def test_sigint_stops_within_a_second_and_logs_the_final_state(serve):
    srv = serve("--time-scale", "2")
    stream = EventStream(srv.url, rate=50)  # an open stream must not hold the shutdown
    srv.wait_for(lambda s: s["sim_time"] > 0.5)
    took = srv.stop()
    assert took < 1.0, took
    assert srv.proc.returncode == 0
    log = "".join(srv.stderr)
    assert "stopped" in log and "sim_time=" in log
    assert stream.named("state")


def test_print_config_shows_flags_over_environment_over_file(tmp_path):
    cfg = tmp_path / "mluas.toml"
    cfg.write_text('[serve]\ntime_scale = 2.0\n[mission]\ncruise_speed = 0.2\n[http]\nlisten = "127.0.0.1:9999"\n')
    env = {"MLUAS_TIME_SCALE": "3", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([str(BINARY), "serve", "--config", str(cfg), "--print-config"], env=env,
                         capture_output=True, text=True, check=True).stdout
    assert "time_scale = 3.0" in out and "cruise_speed = 0.2" in out and 'listen = "127.0.0.1:9999"' in out
    out = subprocess.run([str(BINARY), "serve", "--config", str(cfg), "--time-scale", "4", "--print-config"],
                         env=env, capture_output=True, text=True, check=True).stdout
    assert "time_scale = 4.0" in out
    bad = subprocess.run([str(BINARY), "serve", "--time-scale", "0", "--print-config"], capture_output=True, text=True)
    assert bad.returncode == 2 and "serve.time_scale" in bad.stderr


def test_serve_with_no_flags_serves_the_paper_scenario_on_8080():
    """On the default ports, in a network namespace of the test's own (a user's `serve` may hold them)."""
    with own_network():
        proc = subprocess.Popen([str(BINARY), "serve"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True, env={"PATH": "/usr/bin:/bin"})
        try:
            line = proc.stdout.readline()
            assert '"http":"http://127.0.0.1:8080"' in line, line
            s = httpx.get("http://127.0.0.1:8080/api/v1/state").json()
            assert s["mission"]["object"] == {"x": 12.5, "z": 0.5} and s["controller"] == "aismc"
            assert s["mode"] == "running" and s["clock"]["kind"] == "real_time"
        finally:
            proc.send_signal(2)
            proc.wait(timeout=5)
