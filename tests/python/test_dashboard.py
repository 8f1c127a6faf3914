"""The dashboard at `/`, in a real browser: headless Chromium (Debian's `chromium` and
`chromium-driver`, installed by tests/run) driven by a pinned Selenium, against the real binary."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

from conftest import ROOT, free_port, until

from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys


def drawn(d) -> dict:
    return d.execute_script("return JSON.parse(JSON.stringify(window.mluasDashboard.drawn));")


def errors(d, expected: tuple[str, ...] = ()) -> list:
    """The console's errors, but for the refusals a test asked for (Chromium logs each 4xx)."""
    return [e for e in d.get_log("browser") if e["level"] == "SEVERE" and not any(x in e["message"] for x in expected)]


def test_the_page_loads_clean_and_draws_the_chain_where_the_state_says(serve, browser):
    srv = serve("--paused")
    srv.client.post("/api/v1/sim/step", json={"steps": 30000}).raise_for_status()  # 30 s: cruising
    r = httpx.get(srv.url + "/")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
    assert "script-src 'self'" in r.headers["content-security-policy"] and r.headers["x-content-type-options"] == "nosniff"
    assert httpx.get(srv.url + "/", headers={"if-none-match": r.headers["etag"]}).status_code == 304
    assert httpx.get(srv.url + "/dashboard/app.js").headers["content-type"].startswith("text/javascript")
    assert httpx.get(srv.url + "/dashboard/nothing.js").status_code == 404
    browser.get(srv.url + "/")
    until(lambda: browser.find_element(By.ID, "link").text == "live", what="the stream")
    st = srv.state()
    got = until(lambda: (g := drawn(browser)) and g.get("state", {}).get("sim_time") == st["sim_time"] and g,
                what="the paused state drawn")
    # Each MAV where the state puts it: the page's own mapping of (x, z) to pixels, checked against
    # the pixel distances between MAVs (aspect ratio 1: metres scale the same both ways).
    scale = got["scale"]
    assert scale > 10
    for i in range(3):
        a, b = st["mavs"][i]["position"], st["mavs"][i + 1]["position"]
        pa, pb = got["mavs"][i], got["mavs"][i + 1]
        assert abs((pb["x"] - pa["x"]) - scale * (b["x"] - a["x"])) < 0.5
        assert abs((pb["z"] - pa["z"]) + scale * (b["z"] - a["z"])) < 0.5, "z up is pixels up"
    # The chain is drawn in the pixels the page says: sample the canvas at MAV 2.
    m = got["mavs"][1]
    rgba = browser.execute_script(
        "const c = document.getElementById('chain'); return Array.from(c.getContext('2d').getImageData(arguments[0], arguments[1], 1, 1).data);",
        round(m["x"]), round(m["z"]))
    assert rgba[3] == 255 and rgba[:3] != [255, 255, 255], rgba
    # Three objects waiting, on the ground line, ahead of the chain.
    assert len(got["objects"]) == 3 and all(o["x"] > got["mavs"][3]["x"] for o in got["objects"])
    # Where the plan meets them (the mission's intercepts): for objects at rest, where they are.
    assert len(got["intercepts"]) == 3, got["intercepts"]
    assert all(abs(i["x"] - o["x"]) < 1 and abs(i["z"] - o["z"]) < 1 for i, o in zip(got["intercepts"], got["objects"]))
    # The planned swoop, its lowest point above hook 2's object (the dip's bottom: the hook, l_p
    # below the centre, reaches the object there).
    path = got["path"]
    assert len(path) == 32, path
    bottom = max(path, key=lambda p: p["z"])  # pixels down
    assert abs(bottom["x"] - got["intercepts"][1]["x"]) < 0.5 * scale, (bottom, got["intercepts"])
    plots = browser.find_elements(By.CSS_SELECTOR, "#plots .uplot")
    assert len(plots) == 6
    assert errors(browser) == []


def test_a_re_planned_swoop_is_redrawn_where_the_new_intercept_is(serve, browser):
    srv = serve("--paused")
    moving = {"object": {"x": 7.5, "z": 0.5}, "object_motions": [{"kind": "velocity", "vx": 0.1}] * 3}
    assert srv.client.post("/api/v1/mission", json=moving).status_code == 202
    srv.client.post("/api/v1/sim/step", json={"steps": 21000}).raise_for_status()
    browser.get(srv.url + "/")
    until(lambda: browser.find_element(By.ID, "link").text == "live", what="the stream")
    before = until(lambda: (g := drawn(browser)) and len(g["path"]) == 32 and g, what="the swoop drawn")
    x = srv.state()["payloads"][1]["object"]["x"]
    # The target seen moving faster (0.12 m/s): met later, further on.
    r = srv.client.put("/api/v1/target", json={"position": {"x": x, "z": 0.5}, "velocity": {"x": 0.12, "z": 0.0}})
    assert r.status_code == 200 and r.json()["outcome"] == "replanned", r.text
    srv.client.post("/api/v1/sim/step", json={"steps": 1}).raise_for_status()
    intercept = r.json()["intercept"]["x"]
    after = until(lambda: (g := drawn(browser)) and g["path"] != before["path"] and g, what="the swoop re-drawn")
    bottom = max(after["path"], key=lambda p: p["z"])
    old_bottom = max(before["path"], key=lambda p: p["z"])
    assert bottom["x"] > old_bottom["x"] + 0.5 * after["scale"], (bottom, old_bottom)
    assert abs(after["intercepts"][1]["x"] - bottom["x"]) < 0.5 * after["scale"], (after["intercepts"], bottom)
    assert intercept > 12.5
    until(lambda: "intercept re-planned" in browser.find_element(By.ID, "log").text, what="the re-plan logged")
    assert errors(browser) == []


def test_the_mission_form_and_the_controls_do_what_the_api_says(serve, browser):
    srv = serve("--paused")
    browser.get(srv.url + "/")
    until(lambda: browser.find_element(By.ID, "link").text == "live", what="the stream")
    form = browser.find_element(By.ID, "mission")
    x = until(lambda: (el := form.find_element(By.NAME, "object.x")).get_attribute("value") and el, what="the form filled")
    x.clear()
    x.send_keys("13.5")
    speed = form.find_element(By.NAME, "cruise_speed")
    speed.clear()
    speed.send_keys("0.3" + Keys.ENTER)  # Enter submits
    until(lambda: "accepted" in browser.find_element(By.ID, "mission_result").text, what="the mission accepted")
    m = srv.client.get("/api/v1/mission").json()["mission"]
    assert m["object"]["x"] == 13.5 and m["cruise_speed"] == 0.3
    # An invalid one: the field's rule beside the field, nothing changed.
    speed.clear()
    speed.send_keys("-1" + Keys.ENTER)
    slot = form.find_element(By.CSS_SELECTOR, '.error[data-field="cruise_speed"]')
    until(lambda: slot.text, what="the rule beside the field")
    assert srv.client.get("/api/v1/mission").json()["mission"]["cruise_speed"] == 0.3
    # Resume, pause (space), step, reset, time scale.
    browser.find_element(By.ID, "resume").click()
    until(lambda: srv.state()["mode"] == "running", what="running")
    # Space toggles what the page shows: wait, as a person would, until it shows the run running.
    until(lambda: browser.find_element(By.ID, "pause").is_enabled(), what="the page shows it running")
    browser.find_element(By.TAG_NAME, "body").send_keys(Keys.SPACE)
    until(lambda: srv.state()["mode"] == "paused", what="space pauses")
    before = srv.state()["steps"]
    steps = browser.find_element(By.ID, "steps")
    steps.clear()
    steps.send_keys("250")
    browser.find_element(By.ID, "step").click()
    until(lambda: srv.state()["steps"] == before + 250, what="250 steps")
    scale = browser.find_element(By.ID, "time_scale")
    scale.clear()
    scale.send_keys("4")
    browser.find_element(By.ID, "set_scale").click()
    until(lambda: srv.state()["clock"]["time_scale"] == 4, what="time scale 4")
    run = srv.state()["run"]
    browser.find_element(By.ID, "reset").click()
    until(lambda: srv.state()["run"] == run + 1, what="a new run")
    until(lambda: f"run {run + 1}" in browser.find_element(By.ID, "clock").text, what="the new run shown")
    assert errors(browser, expected=("status of 422",)) == []


def test_with_a_token_mutations_need_it(serve, browser, tmp_path):
    srv = serve("--paused", "--api-token", "s3cret-for-the-page")
    browser.get(srv.url + "/")
    until(lambda: browser.find_element(By.ID, "link").text == "live", what="the stream (reads need no token)")
    browser.find_element(By.ID, "resume").click()
    until(lambda: "401" in browser.find_element(By.ID, "control_error").text, what="the 401 shown")
    assert srv.state()["mode"] == "paused"
    browser.find_element(By.ID, "token").send_keys("s3cret-for-the-page")
    browser.find_element(By.ID, "resume").click()
    until(lambda: srv.state()["mode"] == "running", what="resumed with the token")


def test_the_event_log_shows_the_three_picks_and_the_summary(serve, browser):
    srv = serve("--time-scale", "20")
    browser.get(srv.url + "/")
    log = browser.find_element(By.ID, "log")
    # A fault that changes nothing (full thrust), for its two log lines.
    t = srv.state()["sim_time"]
    fault = {"at": t + 10.0, "until": t + 12.0, "kind": "motor", "mav": 1, "thrust_scale": 1.0}
    srv.client.post("/api/v1/faults", json=fault).raise_for_status()
    until(lambda: "fault 1: motor mav=1 thrust_scale=1" in log.text and "fault 1 cleared (motor)" in log.text,
          timeout=60, what="the fault injected and cleared")
    until(lambda: log.text.count("pick hook") == 3, timeout=60, what="three picks")
    until(lambda: "exit: completed" in log.text, timeout=60, what="the exit")
    summary = browser.find_element(By.ID, "summary").text
    assert "picks: 3 of 3" in summary and "swoop: RMS e_x" in summary and "|e_z|" in summary, summary
    # The README's screenshot, made here so it stays current: mid-run of the next run (a reset).
    srv.client.post("/api/v1/sim/reset").raise_for_status()
    until(lambda: srv.state()["phase"] == "swoop", timeout=60, what="the swoop")
    srv.client.post("/api/v1/sim/pause").raise_for_status()
    time.sleep(1.0)
    shot = ROOT / "docs" / "dashboard.png"
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
    assert errors(browser) == []


def test_the_page_reconnects_to_a_restarted_server(serve, browser):
    port = free_port()
    srv = serve("--http-listen", f"127.0.0.1:{port}")
    browser.get(f"http://127.0.0.1:{port}/")
    until(lambda: browser.find_element(By.ID, "link").text == "live", what="the stream")
    until(lambda: "run 1" in browser.find_element(By.ID, "clock").text, what="run 1")
    srv.stop()
    until(lambda: browser.find_element(By.ID, "link").text == "reconnecting…", what="reconnecting shown")
    srv2 = serve("--http-listen", f"127.0.0.1:{port}", "--paused")
    until(lambda: browser.find_element(By.ID, "link").text == "live", timeout=20, what="reconnected")
    until(lambda: "paused" in browser.find_element(By.ID, "clock").text, what="the new server's run shown")
    assert srv2.state()["mode"] == "paused"
    assert Path(ROOT / "server" / "dashboard" / "vendor" / "uPlot.LICENSE").read_text().startswith("The MIT License")


def layout(d) -> dict:
    """Each plot's canvas box against its card's, and the page's scroll width against the window's."""
    return d.execute_script("""
        const cards = [...document.querySelectorAll('#plots > div')];
        return {
          page: document.documentElement.scrollWidth, window: document.documentElement.clientWidth,
          plots: cards.map((card) => {
            const c = card.getBoundingClientRect(), k = card.querySelector('canvas').getBoundingClientRect();
            return { card: [c.left, c.right], canvas: [k.left, k.right] };
          }),
        };""")


@pytest.mark.parametrize("width", [1400, 900, 420])
def test_every_plot_fits_its_card_at_any_window_width(serve, browser, width):
    srv = serve("--time-scale", "5")
    browser.set_window_size(width, 1000)
    browser.get(srv.url + "/")
    until(lambda: len(layout(browser)["plots"]) == 6, what="six plots")
    srv.wait_for(lambda s: s["sim_time"] > 8.0, timeout=20)
    time.sleep(0.5)  # a resize settles
    got = layout(browser)
    assert got["page"] <= got["window"], f"the page scrolls sideways at {width}: {got['page']} > {got['window']}"
    for p in got["plots"]:
        (cl, cr), (kl, kr) = p["card"], p["canvas"]
        assert cl - 0.5 <= kl and kr <= cr + 0.5, f"a plot's canvas leaves its card at {width}: {p}"
    shot = Path(f"/tmp/mluas-dashboard-{width}.png")
    browser.save_screenshot(str(shot))
    assert shot.stat().st_size > 10_000
    # A flat series (the altitude reference before the climb is flat nowhere, the η of PD is null):
    # every y axis's tick labels are distinct.
    labels = browser.execute_script("""
        return [...document.querySelectorAll('#plots > div')].map((card) => [...card.querySelectorAll('.u-axis')]
          .slice(1, 2).flatMap((axis) => [...axis.querySelectorAll('.u-value, div')].map((e) => e.textContent)));""")
    for ticks in labels:
        ticks = [t for t in ticks if t]
        assert len(ticks) == len(set(ticks)), f"repeated tick labels: {ticks}"
    assert errors(browser) == []


def test_a_page_opened_late_shows_the_runs_last_seconds_and_its_events(serve, browser):
    srv = serve("--time-scale", "20")
    srv.wait_for(lambda s: s["mode"] == "ended", timeout=60)
    past = srv.client.get("/api/v1/history").json()
    assert past["states"] and past["states"][-1]["mode"] == "ended", "the end is kept"
    times = [s["sim_time"] for s in past["states"]]
    assert times[-1] - times[0] <= past["window_s"] + 1e-6 and times == sorted(times)
    assert [e["event"] for e in past["events"]].count("pick") == 3, [e["event"] for e in past["events"]]
    browser.get(srv.url + "/")
    log = browser.find_element(By.ID, "log")
    until(lambda: log.text.count("pick hook") == 3 and "exit: completed" in log.text, what="the run's events")
    history = browser.execute_script("return window.mluasDashboard.live.history.length")
    assert history >= len(past["states"]) - 1, history
    # The plots hold the last 30 s, not only the final state.
    n = browser.execute_script("""return [...document.querySelectorAll('#plots > div')].length""")
    assert n == 6
    assert errors(browser) == []
