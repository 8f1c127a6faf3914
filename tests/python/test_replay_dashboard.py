"""`mluas-server replay FILE.mcap` as a dashboard user meets it: the dashboard's API answered from
the playhead as the live server answers it (state, history, mission and the event stream, from
the recording to the digit), pause, resume, speed, seek and reset shared with Foxglove, what a
recording cannot do refused with a problem, and the page itself in a real browser with its seek
bar."""

from __future__ import annotations

import json
import time
from pathlib import Path

import httpx
import pytest
from conftest import ROOT, EventStream, until
from foxglove_helpers import Foxglove
from replay_helpers import S, file_messages, record, replay
from selenium.webdriver.common.by import By

PROBLEM = "application/problem+json"


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    """A 60 s headless run (its three picks at about 49.5 s), recorded every 0.05 s."""
    return record(tmp_path_factory.mktemp("replay-dashboard"), 60.0)


def at(want: dict, topic: str, t_ns: int) -> dict:
    return json.loads(dict(want[topic])[t_ns])


def test_the_api_answers_from_the_playhead_as_the_live_server_does(recording):
    want = file_messages(recording)
    with replay(recording, "--paused") as (ready, _):
        api = httpx.Client(base_url=ready["dashboard"], timeout=5)
        r = api.get("/api/v1/replay").json()
        assert (r["start_s"], r["end_s"], r["time_s"], r["status"], r["seeks"]) == (0.0, 60.0, 0.0, "paused", 0)
        s = api.get("/api/v1/state").json()
        assert (s["sim_time"], s["mode"], s["run"], s["steps"]) == (0.0, "paused", 1, 0)

        r = api.post("/api/v1/replay/seek", json={"time_s": 12.0}).json()
        assert (r["time_s"], r["status"], r["seeks"]) == (12.0, "paused", 1), "paused stays paused"
        s = api.get("/api/v1/state").json()
        chain, control = at(want, "/chain/state", 12 * S), at(want, "/control", 12 * S)
        assert s["sim_time"] == chain["sim_time"] == 12.0
        for k in ("chain", "reference", "phase", "tracking_error", "control"):
            assert s[k] == chain[k], f"{k} as recorded, to the digit"
        mav2 = at(want, "/mav2/telemetry", 12 * S)
        assert s["mavs"][1] == {k: v for k, v in mav2.items() if k not in ("sim_time", "wall_clock", "seq", "run")}
        assert s["adaptive_gains"] == control["adaptive_gains"]
        assert s["thrust_limit"] == control["thrust_limit"] == 15.0, "f_max: the thrust arrows' scale"
        assert s["wind"]["velocity"] == chain["wind"] and s["exit_status"] is None
        assert api.get("/api/v1/mission").json() == json.loads(want["/mission"][0][1])

        h = api.get("/api/v1/history").json()
        ts = [x["sim_time"] for x in h["states"]]
        assert ts[-1] == 12.0 and len(ts) >= 55 and all(b - a >= 0.2 - 1e-9 for a, b in zip(ts, ts[1:])), ts
        assert [e["event"] for e in h["events"]] == ["mission"], "what the run told by 12 s"

        assert api.put("/api/v1/sim/time-scale", json={"time_scale": 5}).json()["speed"] == 5.0
        t0 = time.monotonic()
        assert api.post("/api/v1/sim/resume").json()["status"] == "playing"
        time.sleep(1.0)
        r = api.get("/api/v1/replay").json()
        wall = time.monotonic() - t0
        assert 12 + 0.7 * 5 * wall <= r["time_s"] <= 12 + 1.1 * 5 * wall, (r["time_s"], wall)
        s = api.get("/api/v1/state").json()
        assert (s["mode"], s["clock"]["time_scale"], s["real_time_factor"]) == ("running", 5.0, 5.0)
        assert api.post("/api/v1/sim/pause").json()["status"] == "paused"
        r = api.post("/api/v1/sim/reset").json()
        assert (r["time_s"], r["status"]) == (0.0, "paused"), "reset: back to the start"
        r = api.post("/api/v1/replay/seek", json={"time_s": 1e6}).json()
        assert r["time_s"] == 60.0, "clamped to the recording"
        s = api.get("/api/v1/state").json()
        assert s["mode"] == "ended" and s["exit_status"]["status"] == "completed"
        events = [e["event"] for e in api.get("/api/v1/history").json()["events"]]
        assert events.count("pick") == 3 and events[-1] == "exit", events


def test_what_a_recording_cannot_do_is_refused_and_changes_nothing(recording):
    with replay(recording, "--paused") as (ready, _):
        api = httpx.Client(base_url=ready["dashboard"], timeout=5)
        before = api.get("/api/v1/replay").json()

        def problem(r: httpx.Response, status: int) -> dict:
            assert r.status_code == status and r.headers["content-type"] == PROBLEM, (r.status_code, r.text)
            return r.json()

        p = problem(api.post("/api/v1/mission", json={"cruise_speed": 0.5}), 409)
        assert p["type"] == "urn:mluas:problem:replay-read-only" and "POST /api/v1/mission" in p["detail"]
        for method, path in (("POST", "/api/v1/sim/step"), ("PUT", "/api/v1/wind"), ("POST", "/api/v1/faults")):
            assert problem(api.request(method, path, json={}), 409)["type"].endswith("replay-read-only")
        assert problem(api.put("/api/v1/sim/time-scale", json={"time_scale": 0}), 422)["field"] == "time_scale"
        assert problem(api.put("/api/v1/sim/time-scale", json={"time_scale": 1001}), 422)["field"] == "time_scale"
        assert problem(api.put("/api/v1/sim/time-scale", json={"free_running": True}), 422)["field"] == "free_running"
        assert problem(api.post("/api/v1/replay/seek", json={"time_s": "soon"}), 422)["field"] == "time_s"
        assert problem(api.post("/api/v1/replay/seek", json={"time_s": 1, "x": 2}), 422)["field"] == "x"
        bad = api.post("/api/v1/replay/seek", content=b'{"time_s": 1e999}', headers={"content-type": "application/json"})
        assert problem(bad, 400)["field"] == "body", "not a finite number"
        assert problem(api.post("/api/v1/replay/seek", content=b"x" * 100_000,
                                headers={"content-type": "application/json"}), 413)["field"] == "body"
        assert problem(api.get("/api/v1/sim/pause"), 405)["type"].endswith("method-not-allowed")
        assert problem(api.get("/api/v1/nothing"), 404)["type"].endswith("not-found")
        assert problem(api.get("/api/v1/events", params={"rate": "fast"}), 422)["field"] == "rate"
        assert api.get("/api/v1/replay").json() == before, "nothing moved"


def test_the_event_stream_passes_the_runs_events_and_says_each_seek_from_either_side(recording):
    want = file_messages(recording)
    with replay(recording, "--paused") as (ready, _):
        url = ready["dashboard"].rstrip("/")
        api = httpx.Client(base_url=url, timeout=5)
        picks = [e for e in (api.post("/api/v1/replay/seek", json={"time_s": 60}) and
                             api.get("/api/v1/history").json()["events"]) if e["event"] == "pick"]
        first = picks[0]["data"]["t"]
        api.post("/api/v1/replay/seek", json={"time_s": first - 0.5})
        stream = EventStream(url, rate=10)
        s0 = stream.wait_for("state")[0]
        assert abs(s0["sim_time"] - (first - 0.5)) < 0.05 and s0["mode"] == "paused", "the moment first"
        api.put("/api/v1/sim/time-scale", json={"time_scale": 2})
        api.post("/api/v1/sim/resume")
        got = stream.wait_for("pick", 3, timeout=10)
        assert got == [p["data"] for p in picks], "each pick as the playhead passes it, as the run told it"
        assert stream.named("seek") == [], "playing on is not a seek"
        states = stream.named("state")
        assert all(b["sim_time"] >= a["sim_time"] for a, b in zip(states, states[1:]))

        # Foxglove's seek is the dashboard's too, and the dashboard's is told to Foxglove.
        fg = Foxglove(ready["foxglove"])
        fg.control("pause", speed=2.0, seek=10 * S)
        seek = stream.wait_for("seek")[0]
        assert (seek["time_s"], seek["status"]) == (10.0, "paused")
        until(lambda: stream.named("state")[-1]["sim_time"] == 10.0, what="the state at Foxglove's seek")
        assert stream.named("state")[-1]["chain"] == at(want, "/chain/state", 10 * S)["chain"]
        api.post("/api/v1/replay/seek", json={"time_s": 20})
        fg.read_until(lambda: any(p["did_seek"] and p["time"] == 20 * S for p in fg.playback), what="told to Foxglove")
        assert len(stream.wait_for("seek", 2)) == 2
        fg.close()


def test_the_page_replays_with_a_seek_bar_and_offers_no_mission(recording, browser):
    with replay(Path(recording.name), "--paused", cwd=recording.parent) as (ready, _):
        url = ready["dashboard"]
        api = httpx.Client(base_url=url, timeout=5)
        api.post("/api/v1/replay/seek", json={"time_s": 35.0})
        browser.get(url)
        until(lambda: browser.find_element(By.ID, "link").text == "replay", what="the stream")
        assert browser.find_element(By.ID, "replay").is_displayed()
        assert browser.find_element(By.ID, "replay_file").text == "run.mcap", "the file as it was given"
        drawn = lambda: browser.execute_script("return window.mluasDashboard.drawn.state")  # noqa: E731
        until(lambda: drawn()["sim_time"] == 35.0, what="the chain drawn at the playhead")
        assert not browser.find_element(By.ID, "send_mission").is_displayed(), "a recording's mission is fixed"
        assert not browser.find_element(By.ID, "step").is_displayed()
        assert not browser.find_element(By.NAME, "cruise_speed").is_enabled()
        until(lambda: browser.find_element(By.NAME, "cruise_speed").get_attribute("value") == "0.25",
              what="the recorded mission in the form")
        history = browser.execute_script("return window.mluasDashboard.live.history.length")
        assert history >= 100, "the plots hold the 30 s before the playhead"
        # Drag the bar to 45 s: the playhead moves there and the page starts again from it.
        browser.execute_script("""const b = document.getElementById('seek'); b.value = 45;
            b.dispatchEvent(new Event('input')); b.dispatchEvent(new Event('change'));""")
        until(lambda: api.get("/api/v1/replay").json()["time_s"] == 45.0, what="the seek")
        until(lambda: drawn()["sim_time"] == 45.0, what="the chain drawn at the new moment")
        live = browser.execute_script("return window.mluasDashboard.live.history.map(s => s.sim_time)")
        assert live[-1] == 45.0 and 45.0 - live[0] <= 30.0 + 1e-9 and live == sorted(live), live[:3]
        until(lambda: "45.00 s of 60.00 s" in browser.find_element(By.ID, "replay_time").text, what="the time shown")
        # Resume plays on through the picks, logged as the live page logs them.
        browser.find_element(By.ID, "time_scale").clear()
        browser.find_element(By.ID, "time_scale").send_keys("4")
        browser.find_element(By.ID, "set_scale").click()
        browser.find_element(By.ID, "resume").click()
        until(lambda: browser.find_element(By.ID, "log").text.count("pick hook") == 3, timeout=15, what="three picks")
        browser.find_element(By.ID, "pause").click()
        paused = until(lambda: (r := api.get("/api/v1/replay").json())["status"] == "paused" and r, what="paused")
        until(lambda: f"{paused['time_s']:.2f} s of" in browser.find_element(By.ID, "replay_time").text,
              what="the page's bar where the playhead stopped")
        browser.save_screenshot(str(ROOT / "docs" / "dashboard-replay.png"))  # the dashboard page's picture
        errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
        assert errors == [], errors


def test_a_recording_that_is_not_ours_replays_to_foxglove_only_and_says_why(tmp_path):
    from mcap.writer import Writer

    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        schema = w.register_schema("Point", "jsonschema", b'{"type": "object"}')
        channel = w.register_channel("/other/point", "json", schema)
        for k in range(3):
            w.add_message(channel, log_time=k * S, publish_time=k * S, data=json.dumps({"x": k}).encode())
        w.finish()
    with replay(path, "--paused") as (ready, stderr):
        assert ready["dashboard"] is None and ready["messages"] == 3
        fg = Foxglove(ready["foxglove"])
        assert set(fg.channels) == {"/other/point"}
        fg.close()
        until(lambda: any("not an mluas recording" in line for line in stderr), what="the warning")
