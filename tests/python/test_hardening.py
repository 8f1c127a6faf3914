"""Hostile and careless input, as a hostile or careless client sends it, over the real sockets: each
probe that once killed a task, grew something without bound or locked a client out is here, with
what must happen instead. (Load and soak figures are benchmarks: benchmarks/load.py, soak.py.)"""

from __future__ import annotations

import os
import signal
import socket
import struct
import subprocess
import threading
import time

import httpx
import pytest

from conftest import BINARY, EventStream, free_port, metric
from mavlink_helpers import collect, command, drain, mserve

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

_M = mavutil.mavlink


def tasks_healthy(srv) -> dict:
    h = srv.client.get("/api/v1/health")
    body = h.json()
    assert h.status_code == 200 and body["status"] == "ok", body
    assert all(t["up"] and t["panics"] == 0 for t in body["tasks"]), body["tasks"]
    return body


def problem(r: httpx.Response, status: int, field: str) -> dict:
    assert r.status_code == status, (r.status_code, r.text)
    assert r.headers["content-type"].startswith("application/problem+json")
    p = r.json()
    assert p["field"] == field and p["rule"], p
    return p


def test_a_huge_or_odd_message_interval_is_answered_and_the_link_keeps_serving(serve):
    srv, gcs, _ = mserve(serve)
    gcs.wait_heartbeat(timeout=5)
    interval = _M.MAV_CMD_SET_MESSAGE_INTERVAL
    # 1e30 µs once panicked the one UDP receive task: every later command went unanswered.
    assert command(gcs, 1, interval, 33, 1e30)[0].result == _M.MAV_RESULT_ACCEPTED  # clamped to 1 h
    assert command(gcs, 1, interval, 33, float("nan"))[0].result == _M.MAV_RESULT_DENIED
    assert command(gcs, 1, interval, 33.5, 100000)[0].result == _M.MAV_RESULT_DENIED  # no such message id
    assert command(gcs, 1, interval, 1e30, 100000)[0].result == _M.MAV_RESULT_DENIED
    assert command(gcs, 1, _M.MAV_CMD_DO_SET_MODE, 1, float("inf"))[0].result == _M.MAV_RESULT_DENIED
    received = metric(srv, "mluas_mavlink_frames_received_total")
    assert command(gcs, 1, _M.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0].result == _M.MAV_RESULT_ACCEPTED
    assert srv.state()["mode"] == "paused"
    assert metric(srv, "mluas_mavlink_frames_received_total") > received
    tasks_healthy(srv)


def test_rate_requests_are_capped(serve):
    srv, gcs, _ = mserve(serve)
    gcs.wait_heartbeat(timeout=5)
    # 65535 Hz for every stream once meant about 5,400 frames a second to every peer.
    gcs.mav.request_data_stream_send(1, 1, 0, 65535, 1)
    assert command(gcs, 1, _M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 1)[0].result == 0  # 1 µs: as fast as allowed
    collect(gcs, 0.5)  # what was sent before the new rates, read and dropped
    got = collect(gcs, 2.0)
    rates: dict = {}
    for m in got:
        key = (m.get_srcSystem(), m.get_type())
        rates[key] = rates.get(key, 0) + 0.5
    # At most 10 Hz for each stream of each vehicle (six values each for NAMED_VALUE_FLOAT, from
    # MAV 1) and 50 Hz for ATTITUDE; one pass more at each of the window's edges (a pass of
    # NAMED_VALUE_FLOAT is six frames: 21 passes fall in a 2 s window when both edges catch one).
    for (sysid, kind), hz in rates.items():
        cap = {"ATTITUDE": 50, "NAMED_VALUE_FLOAT": 60}.get(kind, 10)
        per_pass = 6 if kind == "NAMED_VALUE_FLOAT" else 1
        assert hz <= cap + per_pass, (sysid, kind, hz)
    assert all(40 <= rates.get((v, "ATTITUDE"), 0) <= 51 for v in (1, 2, 3, 4)), rates
    assert len(got) / 2.0 < 1000, len(got)  # not the 5,400 of old


def test_an_absurd_event_rate_is_refused_with_the_field(serve):
    srv = serve()
    for rate in ["1e-300", "2.2e-177", "0.05", "-1", "nan", "inf", "1e300", "abc", "", "101"]:
        problem(srv.client.get("/api/v1/events", params={"rate": rate}), 422, "rate")
    problem(srv.client.get("/api/v1/events?rate=1&rate=x"), 422, "rate")
    problem(srv.client.get("/api/v1/events?ra%74e=%ZZ"), 422, "rate")  # decoded: `rate`
    problem(srv.client.get("/api/v1/events?evil=1"), 422, "evil")
    with httpx.stream("GET", f"{srv.url}/api/v1/events", params={"rate": "1e-1"}, timeout=5) as r:
        assert r.status_code == 200  # 0.1 Hz is the slowest state rate; percent-encoding is decoded
    tasks_healthy(srv)


def test_a_mission_whose_plan_would_not_be_finite_is_refused_in_flight(serve):
    srv = serve("--time-scale", "10")
    srv.wait_for(lambda s: s["sim_time"] > 3)
    before = srv.client.get("/api/v1/mission").json()
    for body, field in [({"object": {"x": 1e308, "z": 0.5}}, "object.x"),
                        ({"cruise_speed": 1e-300}, "object.x"),
                        ({"dip_duration": 5e-324}, "dip_duration"),
                        ({"dip_duration": 1e300}, "dip_duration"),
                        ({"altitude": 120, "dip_duration": 3}, "dip_duration")]:
        problem(srv.client.post("/api/v1/mission", json=body), 422, field)
    after = srv.client.get("/api/v1/mission").json()
    assert after == before, "a refused mission changes nothing"
    for k in ("swoop_start", "swoop_end", "grasp_time", "end_time"):
        assert isinstance(after[k], float), after


@pytest.mark.parametrize("toml, field", [
    ("[timing]\nclimb_time = nan\n", "timing.climb_time"),
    ("[timing]\nramp_time = -1\n", "timing.ramp_time"),
    ("[limits]\nmax_position_error = inf\n", "limits.max_position_error"),
    ("[attitude]\nkp = 0\n", "attitude.kp"),
    ("[mavlink.home]\nlat = 100\n", "mavlink.home.lat"),
    ("[mavlink.home]\nheading = nan\n", "mavlink.home.heading"),
    ("[mission]\ndip_duration = 0.5\n", "dip_duration"),
    ("[serve]\nduration = 1e400\n", "duration = 1e400"),  # not a TOML number: its line is shown
    ("[http]\nheader_read_timeout = 0\n", "http.header_read_timeout"),
    ("[mavlink]\nsigning_passphrase = \"\"\n", "mavlink.signing_passphrase"),
])
def test_a_config_with_a_non_finite_or_absurd_number_is_refused_at_start(tmp_path, toml, field):
    cfg = tmp_path / "bad.toml"
    cfg.write_text(toml)
    out = subprocess.run([str(BINARY), "serve", "--config", str(cfg), "--http-listen", "127.0.0.1:0", "--no-zenoh",
                          "--no-mavlink"], capture_output=True, text=True, timeout=20)
    assert out.returncode == 2, out
    assert field in out.stderr, out.stderr


def test_a_new_ground_station_always_gets_its_streams(serve):
    srv, _, port = mserve(serve)
    # Twenty short-lived ground stations, each one HEARTBEAT: once the sixteen peer slots stayed
    # full forever and the next ground station got nothing.
    for k in range(20):
        s = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=200 + k)
        s.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        s.close()
    late = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250)
    late.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert late.wait_heartbeat(timeout=3) is not None, "the 21st ground station gets its streams"
    assert command(late, 2, _M.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0].result == _M.MAV_RESULT_ACCEPTED


def test_idle_tcp_clients_give_way_and_talking_ones_stay(serve):
    tcp = free_port()
    srv, _, _ = mserve(serve, "--mavlink-tcp-listen", f"127.0.0.1:{tcp}")
    talker = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp}", source_system=254)
    idle = [socket.create_connection(("127.0.0.1", tcp)) for _ in range(15)]  # sixteen with the talker
    refused = socket.create_connection(("127.0.0.1", tcp))
    refused.settimeout(3)
    assert refused.recv(100) == b"", "a full house of fresh clients refuses a newcomer"
    until = time.monotonic() + 6  # the idle ones pass the 5 s of silence that lets them give way
    while time.monotonic() < until:
        talker.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        talker.recv_match(blocking=True, timeout=0.5)
    new = socket.create_connection(("127.0.0.1", tcp))
    new.settimeout(3)
    assert len(new.recv(4096)) > 0, "a newcomer takes an idle client's place"
    talker.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert talker.wait_heartbeat(timeout=3) is not None, "the client that talks keeps its place"
    assert metric(srv, "mluas_mavlink_tcp_refused_total") >= 1
    for s in idle + [refused, new]:
        s.close()


def test_replies_go_to_the_asker_and_one_datagram_draws_a_bounded_amount(serve):
    srv, watcher, port = mserve(serve)  # the configured output watches: it asks nothing
    watcher.wait_heartbeat(timeout=5)
    asker = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=251)
    asker.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    asker.wait_heartbeat(timeout=3)
    # One datagram of 60 PARAM_REQUEST_LISTs to all four vehicles: 1,440 answers asked for.
    frame = asker.mav.param_request_list_encode(0, 0).pack(asker.mav)
    asker.write(frame * 60)
    values = [m for m in collect(asker, 1.5) if m.get_type() == "PARAM_VALUE"]
    drawn = sum(len(m.get_msgbuf()) for m in values)
    budget = max(2048, 4 * len(frame) * 60)
    assert 24 <= len(values) and drawn <= budget, (len(values), drawn, budget)
    seen = collect(watcher, 1.0)
    assert not [m for m in seen if m.get_type() == "PARAM_VALUE"], "the replies went to the asker alone"
    assert metric(srv, "mluas_mavlink_replies_dropped_total") > 0


def test_a_slow_command_holds_up_only_its_own_ground_station(serve):
    srv, slow, port = mserve(serve, "--paused")
    slow.wait_heartbeat(timeout=5)
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=252)
    other.mav.heartbeat_send(_M.MAV_TYPE_GCS, _M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    other.wait_heartbeat(timeout=3)
    # One 90,000-step command (90 s of the 100 s run) keeps the loop busy for about a quarter of a
    # second. Sent on a warm connection, it is in the loop well within the 50 ms before the ARM
    # (four commands from cold clients were not, on a loaded machine: the ARM overtook them,
    # resumed the run, and they were refused).
    client = httpx.Client(timeout=10)
    client.get(f"{srv.url}/api/v1/state")
    stepper = threading.Thread(target=client.post, args=(f"{srv.url}/api/v1/sim/step",),
                               kwargs={"json": {"steps": 90000}})
    stepper.start()
    time.sleep(0.05)
    drain(slow)  # so that its ACK is not behind (or dropped after) telemetry it has not read
    slow.mav.command_long_send(1, 1, _M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    t0 = time.monotonic()
    other.mav.timesync_send(0, 12345)
    reply = other.recv_match(type="TIMESYNC", condition="TIMESYNC.ts1 == 12345", blocking=True, timeout=3)
    answered_other = time.monotonic() - t0
    # (After the steps: a quarter of a second alone, several seconds on a loaded machine.)
    ack = slow.recv_match(type="COMMAND_ACK", blocking=True, timeout=20)
    answered_slow = time.monotonic() - t0
    stepper.join()
    client.close()
    assert reply is not None and ack is not None
    assert srv.state()["steps"] >= 90000, "the steps ran before the ARM (queued after them) resumed the run"
    assert answered_other < answered_slow, (answered_other, answered_slow)


def test_event_streams_and_connections_are_capped_and_slow_headers_time_out(serve, tmp_path):
    cfg = tmp_path / "caps.toml"
    cfg.write_text("[http]\nmax_event_streams = 3\nmax_connections = 8\nheader_read_timeout = 1.0\n")
    srv = serve("--config", str(cfg))
    streams = [EventStream(srv.url, rate=1) for _ in range(3)]
    r = httpx.get(f"{srv.url}/api/v1/events", timeout=5)
    assert r.status_code == 503 and r.json()["type"].endswith("too-many-streams"), r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert len(streams) == 3
    # Connections: the three streams and five idle ones fill the house of eight. A slowloris client's
    # idle connections (no request sent) cannot lock others out: a ninth closes the oldest of them.
    port = int(srv.url.rsplit(":", 1)[1])
    # First the refused stream's connection must be gone: three streams open, and this probe.
    deadline = time.monotonic() + 3
    while metric(srv, "mluas_http_connections") != 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    idle = [socket.create_connection(("127.0.0.1", port)) for _ in range(5)]
    time.sleep(0.2)
    r = httpx.get(f"{srv.url}/api/v1/health", timeout=5)
    assert r.status_code == 200, r.text
    idle[0].settimeout(2)
    assert idle[0].recv(100) == b"", "the oldest idle connection gave way"
    # Reopened as fast as they are closed, as many as the client likes: health is still answered.
    for _ in range(20):
        idle.append(socket.create_connection(("127.0.0.1", port)))
        assert httpx.get(f"{srv.url}/api/v1/health", timeout=5).status_code == 200
    assert metric(srv, "mluas_http_connections_evicted_total") >= 20
    for s in idle:
        s.close()
    deadline = time.monotonic() + 3  # the closes seen: three streams open, and this probe
    while metric(srv, "mluas_http_connections") != 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    # Connections that have each sent a request are not evicted: the house filled with them (the
    # streams, the test client's kept-alive one, these), the next is answered 503.
    kept, answers = [], []
    for _ in range(6):
        c = socket.create_connection(("127.0.0.1", port))
        c.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n\r\n")
        answers.append(c.recv(4096)[:12])
        kept.append(c)
        if answers[-1] != b"HTTP/1.1 200":
            break
    assert answers[-1] == b"HTTP/1.1 503" and answers[:-1] and set(answers[:-1]) == {b"HTTP/1.1 200"}, answers
    # Stalled ones (idle after a request, or headers never finished) time out after 1 s.
    time.sleep(1.5)
    slow = socket.create_connection(("127.0.0.1", port))
    slow.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: x\r\n")  # never finished
    slow.settimeout(4)
    t0 = time.monotonic()
    closing = slow.recv(100)
    assert closing == b"" or closing.startswith(b"HTTP/1.1 408"), closing
    assert time.monotonic() - t0 < 2.5, "closed by the header-read timeout"
    assert httpx.get(f"{srv.url}/api/v1/health", timeout=5).status_code == 200, "the stalled ones gave way"
    assert metric(srv, "mluas_http_header_timeouts_total") >= 1
    assert metric(srv, "mluas_http_connections_refused_total") >= 1
    for s in kept + [slow]:
        s.close()


def test_sigkill_loses_at_most_the_last_second_of_the_tlog(serve, tmp_path):
    tlog = tmp_path / "run.tlog"
    srv, gcs, _ = mserve(serve, "--mavlink-tlog", str(tlog))
    gcs.wait_heartbeat(timeout=5)
    time.sleep(3)
    killed = time.time()
    srv.proc.send_signal(signal.SIGKILL)
    srv.proc.wait(5)
    data = tlog.read_bytes()
    at, last, records = 0, 0.0, 0
    while at < len(data):  # whole records only: 8-byte time, then one MAVLink frame
        assert at + 11 <= len(data), "a partial record at the end"
        (us,) = struct.unpack(">Q", data[at:at + 8])
        magic, length, flags = data[at + 8], data[at + 9], data[at + 10]
        assert magic in (0xFD, 0xFE), f"record {records} does not start a frame"
        n = length + 12 + (13 if flags & 1 else 0) if magic == 0xFD else length + 8
        at += 8 + n
        assert at <= len(data), "a partial record at the end"
        last, records = us / 1e6, records + 1
    assert records > 500, records
    assert killed - last < 1.5, f"the last record is {killed - last:.2f} s older than the kill"


def test_random_and_mutated_frames_kill_nothing(serve):
    import random
    tcp = free_port()
    srv, gcs, port = mserve(serve, "--mavlink-tcp-listen", f"127.0.0.1:{tcp}")
    gcs.wait_heartbeat(timeout=5)
    rng = random.Random(13)
    mav = mavutil.mavlink.MAVLink(None, srcSystem=200, srcComponent=1)
    ids = [i for i in mavutil.mavlink.mavlink_map if i != _M.MAVLINK_MSG_ID_SETUP_SIGNING]  # see issue 14
    def valid() -> bytes:
        cls = mavutil.mavlink.mavlink_map[rng.choice(ids)]
        fields = []
        for name, t, n in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths):
            if t == "char":
                fields.append(bytes(rng.randrange(256) for _ in range(max(n, 1))))
            elif t in ("float", "double"):
                v = [rng.choice([0.0, -1.0, 1e30, float("nan"), float("inf"), rng.uniform(-1e6, 1e6)]) for _ in range(max(n, 1))]
                fields.append(v if n else v[0])
            else:
                bits = {"uint8_t": 8, "int8_t": 8, "uint16_t": 16, "int16_t": 16, "uint32_t": 32, "int32_t": 32,
                        "uint64_t": 64, "int64_t": 64}.get(t.replace("_mavlink_version", ""), 8)
                lo, hi = (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if t.startswith("int") else (0, (1 << bits) - 1)
                v = [rng.randint(lo, hi) for _ in range(max(n, 1))]
                fields.append(v if n else v[0])
        try:
            return cls(*fields).pack(mav)
        except Exception:
            return b"\xfd\x00"
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stream = socket.create_connection(("127.0.0.1", tcp))
    stream.setblocking(False)
    sent = 0
    for k in range(6000):
        kind = rng.random()
        if kind < 0.4:
            d = valid()
        elif kind < 0.8:
            d = bytearray(valid())
            for _ in range(rng.randint(1, 4)):
                d[rng.randrange(len(d))] = rng.randrange(256)
            d = bytes(d)
        else:
            d = bytes(rng.randrange(256) for _ in range(rng.randint(1, 300)))
        udp.sendto(d, ("127.0.0.1", port))
        try:
            stream.send(d)
        except BlockingIOError:
            pass
        sent += 1
        if k % 500 == 0:
            time.sleep(0.01)
    time.sleep(1)
    stream.close()
    body = tasks_healthy(srv)
    assert metric(srv, "mluas_mavlink_malformed_total") > 100
    assert body["simulation"]["alive"]
    srv.client.post("/api/v1/sim/reset")
    if srv.state()["mode"] == "paused":
        srv.client.post("/api/v1/sim/resume")
    # The clean ground station still hears every vehicle without gaps, and is still obeyed.
    got = [m for m in collect(gcs, 2.0) if m.get_type() == "HEARTBEAT"]
    assert {m.get_srcSystem() for m in got} == {1, 2, 3, 4}
    assert command(gcs, 3, _M.MAV_CMD_COMPONENT_ARM_DISARM, 0)[0].result == _M.MAV_RESULT_ACCEPTED
    assert sent == 6000


def test_a_flood_from_one_peer_leaves_no_gap_in_another_peers_sequence_numbers(serve):
    srv, watcher, port = mserve(serve)
    watcher.wait_heartbeat(timeout=5)
    # The watcher's own socket, read raw on a thread with a large buffer: its loss is not ours.
    sock = watcher.port
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    seqs: dict[int, list[int]] = {1: [], 2: [], 3: [], 4: []}
    stop = threading.Event()

    def read():
        sock.settimeout(0.2)
        while not stop.is_set():
            try:
                data = sock.recv(65536)
            except (socket.timeout, BlockingIOError):
                continue
            at = 0
            while at + 10 <= len(data) and data[at] == 0xFD:  # MAVLink 2 frames, one after another
                n, flags, seq, sysid = data[at + 1], data[at + 2], data[at + 4], data[at + 5]
                if sysid in seqs:
                    seqs[sysid].append(seq)
                at += 12 + n + (13 if flags & 1 else 0)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    # The hostile peer: requests that draw replies, as fast as it can, so that the server's socket
    # buffer fills.
    flood = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    asker = mavutil.mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    frame = asker.param_request_list_encode(0, 0).pack(asker) * 8
    t_end = time.monotonic() + 4.0
    sent = 0
    while time.monotonic() < t_end:
        flood.sendto(frame, ("127.0.0.1", port))
        sent += 1
    time.sleep(1.0)
    stop.set()
    reader.join()
    assert sent > 1000, sent
    for sysid, got in seqs.items():
        assert len(got) > 50, (sysid, len(got))
        gaps = sum((b - a - 1) % 256 for a, b in zip(got, got[1:]))
        assert gaps == 0, f"vehicle {sysid}: {gaps} sequence numbers missing in {len(got)} frames"
    tasks_healthy(srv)
