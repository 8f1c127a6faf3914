"""The Zenoh interface against the real server, with eclipse-zenoh as the client."""

from __future__ import annotations

import csv
import json
import subprocess
import time
from pathlib import Path

import pytest
import zenoh

from conftest import BINARY, free_port
from zenoh_helpers import Collector, query, session
from external_pd_controller import Controller  # noqa: E402  (zenoh_helpers put clients/examples on the path)

EXAMPLES = BINARY.parent / "examples"


def zserve(serve, *args, chain="default", connect=None):
    port = free_port()
    extra = ["--zenoh-listen", f"tcp/127.0.0.1:{port}", "--chain", chain]
    if connect:
        extra += ["--zenoh-connect", connect]
    srv = serve(*args, *extra, zenoh=True)
    assert srv.zenoh == [f"tcp/127.0.0.1:{port}"]
    return srv, f"tcp/127.0.0.1:{port}"


def test_the_four_mav_streams_arrive_at_the_rate_with_no_gaps(serve):
    srv, ep = zserve(serve)
    with session(ep) as s:
        c = Collector(s, "mluas/v1/default/**")
        time.sleep(3.0)
        c.close()
    streams = c.by_key()
    for i in range(1, 5):
        msgs = streams[f"mluas/v1/default/mav/{i}/telemetry"]
        assert 250 <= len(msgs) <= 320, f"MAV {i}: {len(msgs)} in 3 s at 100 Hz"
        seqs = [m["seq"] for m in msgs]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs))), "a gap in the sequence"
        times = [m["sim_time"] for m in msgs]
        assert all(b > a for a, b in zip(times, times[1:])), "sim time must increase"
        assert all(m["index"] == i for m in msgs)
    for key in ["chain/state", "payload/1/state", "payload/2/state", "payload/3/state", "sim/clock"]:
        assert len(streams[f"mluas/v1/default/{key}"]) >= 250, key
    # The telemetry is the sim's: positions agree with the HTTP state within what 0.1 s moves them.
    st = srv.state()
    last = streams["mluas/v1/default/mav/2/telemetry"][-1]
    assert abs(last["position"]["z"] - st["mavs"][1]["position"]["z"]) < 0.5


def test_queryables_answer_and_a_mission_over_zenoh_is_applied(serve):
    srv, ep = zserve(serve, "--paused")
    with session(ep) as s:
        [(ok, state)] = query(s, "mluas/v1/default/state")
        assert ok and state["mode"] == "paused" and state["steps"] == 0
        [(ok, m)] = query(s, "mluas/v1/default/mission")
        assert ok and m["mission"]["object"] == {"x": 12.5, "z": 0.5}
        [(ok, m)] = query(s, "mluas/v1/default/mission", {"object": {"x": 14.0, "z": 0.4}, "cruise_speed": 0.3})
        assert ok and m["mission"]["object"]["x"] == 14.0
        http = srv.client.get("/api/v1/mission").json()
        assert http["mission"]["object"] == {"x": 14.0, "z": 0.4} and http["mission"]["cruise_speed"] == 0.3
        # Validated exactly like the HTTP API: the same problem, naming the same field.
        [(ok, p)] = query(s, "mluas/v1/default/mission", {"cruise_speed": -1})
        assert not ok and p["status"] == 422 and p["field"] == "cruise_speed"
        [(ok, p)] = query(s, "mluas/v1/default/mission", {"speed": 1})
        assert not ok and p["field"] == "speed"
        assert srv.client.get("/api/v1/mission").json() == http


def test_late_joiners_get_the_latest_sample_and_liveliness_goes_with_the_server(serve):
    srv, ep = zserve(serve, "--time-scale", "5")
    srv.wait_for(lambda st: st["sim_time"] > 1.0)
    srv.client.post("/api/v1/sim/pause")
    held = srv.state()
    time.sleep(0.2)  # the last samples are out; nothing new is published while paused
    with session(ep) as s:
        got = []
        sub = zenoh.ext.declare_advanced_subscriber(
            s, "mluas/v1/default/mav/1/telemetry",
            lambda smp: got.append(json.loads(smp.payload.to_bytes())),
            history=zenoh.ext.HistoryConfig(detect_late_publishers=True),
        )
        deadline = time.monotonic() + 3
        while not got and time.monotonic() < deadline:
            time.sleep(0.05)
        assert got, "a late joiner got no sample"
        assert abs(got[-1]["sim_time"] - held["sim_time"]) < 0.05
        sub.undeclare()

        alive = []
        lsub = s.liveliness().declare_subscriber("mluas/v1/**", lambda smp: alive.append((str(smp.key_expr), str(smp.kind))), history=True)
        time.sleep(0.3)
        assert ("mluas/v1/default/alive", "SampleKind.PUT") in alive, alive
        srv.stop()
        deadline = time.monotonic() + 3
        while ("mluas/v1/default/alive", "SampleKind.DELETE") not in alive and time.monotonic() < deadline:
            time.sleep(0.05)
        assert ("mluas/v1/default/alive", "SampleKind.DELETE") in alive, alive
        lsub.undeclare()


def test_two_chains_side_by_side_without_crosstalk(serve):
    a, ep_a = zserve(serve, "--paused", chain="alpha")
    b, _ = zserve(serve, "--time-scale", "3", chain="beta", connect=ep_a)
    with session(ep_a) as s:
        c = Collector(s, "mluas/v1/*/mav/1/telemetry")
        time.sleep(1.0)
        [(ok, m)] = query(s, "mluas/v1/alpha/mission", {"altitude": 6.5})
        assert ok
        c.close()
        [(ok, st_b)] = query(s, "mluas/v1/beta/state")
        assert ok and st_b["mode"] == "running"
    streams = c.by_key()
    assert "mluas/v1/beta/mav/1/telemetry" in streams, "beta's telemetry crosses the network"
    # Paused, alpha publishes only when its state changes: the mission's new run, once, at t = 0.
    alpha = streams.get("mluas/v1/alpha/mav/1/telemetry", [])
    assert len(alpha) <= 1 and all(m["sim_time"] == 0.0 and m["run"] == 2 for m in alpha), alpha
    assert a.client.get("/api/v1/mission").json()["mission"]["altitude"] == 6.5
    assert b.client.get("/api/v1/mission").json()["mission"]["altitude"] == 7.0


def test_through_a_router(serve):
    port = free_port()
    router_ep = f"tcp/127.0.0.1:{port}"
    router = subprocess.Popen([str(EXAMPLES / "zenoh_router"), router_ep], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert router.stdout.readline().startswith("ready")
        srv, _ = zserve(serve, "--time-scale", "2", connect=router_ep)
        with session(router_ep) as s:  # the client knows only the router
            c = Collector(s, "mluas/v1/default/mav/*/telemetry")
            time.sleep(1.5)
            c.close()
            [(ok, st)] = query(s, "mluas/v1/default/state")
            assert ok and st["sim_time"] > 0
        assert len(c.by_key()) == 4 and all(len(v) > 50 for v in c.by_key().values())
    finally:
        router.stdin.close()
        router.wait(timeout=5)


LOCKSTEP_CONFIG = "control_period = 0.005\n[serve]\nduration = 80.0\n"


def test_lockstep_python_pd_flies_the_scenario_exactly_as_the_builtin_pd(serve, tmp_path):
    cfg = tmp_path / "lockstep.toml"
    cfg.write_text(LOCKSTEP_CONFIG)
    # The built-in PD, headless, logged at every control tick.
    out = tmp_path / "builtin"
    subprocess.run([str(BINARY), "run", "--config", str(cfg), "--controller", "pd", "--duration", "80",
                    "--log-period", "0.005", "--no-plots", "--out", str(out)], check=True, capture_output=True)
    with open(out / "timeseries.csv") as f:
        rows = {round(float(r["t"]) * 200): r for r in csv.DictReader(f)}
    srv, ep = zserve(serve, "--config", str(cfg), "--controller", "external", "--free-running")
    with session(ep) as s:
        ctl = Controller(s, record=True)
        done = srv.wait_for(lambda st: st["mode"] == "ended", timeout=120)
        ctl.close()
    assert done["exit_status"]["status"] == "completed", done["exit_status"]
    names = ["x", "z", "theta1", "theta2", "theta3"]
    compared = 0
    worst = 0.0
    for t, q, qd in ctl.states:
        k = round(t * 200)
        if k == 0 or k not in rows:
            continue
        r = rows[k]
        for i, n in enumerate(names):
            for mine, theirs in ((q[i], float(r[n])), (qd[i], float(r[f"{n}_dot"]))):
                err = abs(mine - theirs) / max(abs(theirs), 1e-3)
                worst = max(worst, err)
        compared += 1
    assert compared >= 15000, compared
    assert worst <= 1e-6, worst
    # And the run was lockstep: every request answered once, sim time bounded by the controller.
    assert ctl.answered == ctl.last_seq
    assert done["loop_stats"]["real_time_factor_total"] > 1.0


def test_a_silent_controller_triggers_the_failsafe_and_a_controller_resumes_it(serve, tmp_path):
    cfg = tmp_path / "fs.toml"
    cfg.write_text("[lockstep]\ntimeout = 0.3\n")
    srv, ep = zserve(serve, "--config", str(cfg), "--controller", "external", "--free-running")
    with session(ep) as s:
        events = Collector(s, "mluas/v1/default/events")
        st = srv.wait_for(lambda st: st["mode"] == "failsafe", timeout=5)
        assert st["steps"] == 0
        assert srv.client.get("/api/v1/health").json()["status"] == "ok"  # the server does not hang
        ctl = Controller(s)
        srv.wait_for(lambda st: st["mode"] == "running" and st["steps"] > 500, timeout=10)
        ctl.close()
        st = srv.wait_for(lambda st: st["mode"] == "failsafe", timeout=5)
        held = st["steps"]
        time.sleep(0.5)
        assert srv.state()["steps"] == held, "the sim holds while the controller is silent"
        time.sleep(0.2)
        events.close()
    fs = [e for _, e in events.samples if e["type"] == "failsafe"]
    assert [e["active"] for e in fs][:3] == [True, False, True], fs
    assert srv.state()["loop_stats"]["failsafes"] >= 2
