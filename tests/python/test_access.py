"""One access model (README, Access), tried over the real sockets as an attacker on the same network
would try it: a protected server refuses every change over HTTP without its token, over MAVLink
unless signed with its key (unsigned, wrongly signed, replayed, from the future, MAVLink 1), and over
Zenoh unless Zenoh's authentication admits the session and its access control allows the key, for
the server as a peer and behind a router (the Docker topology); lockstep control is bound to one
controller; an open server exposed beyond loopback refuses to start unless asked; and no secret
reaches a log, the printed configuration, /metrics, an error or the tlog."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest
import zenoh

from conftest import BINARY, ROOT, Server, free_port, metric
from mavlink_helpers import collect, command, free_udp_port, signed_gcs, statustexts
from zenoh_helpers import Collector, query, session
from external_pd_controller import Controller  # noqa: E402  (zenoh_helpers put clients/examples on the path)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

_M = mavutil.mavlink
ACL = ROOT / "docs" / "zenoh" / "protected.json5"
DISARM, SET_MESSAGE_INTERVAL = 400, 511


def make_secrets(where: Path) -> dict[str, str]:
    """docker/make-secrets.sh, as the README runs it, in `where`/secrets; the secrets by name."""
    subprocess.run(["sh", str(ROOT / "docker" / "make-secrets.sh"), str(where / "secrets")], check=True,
                   capture_output=True)
    return {p.name: p.read_text().splitlines()[0] for p in (where / "secrets").iterdir()}


@dataclass
class Protected:
    """A protected server as the README starts it, with its secrets and where to reach it."""

    srv: Server
    secrets: dict[str, str]
    gcs_port: int
    mavlink_port: int
    zenoh: str

    def auth(self) -> dict:
        return {"Authorization": f"Bearer {self.secrets['api_token']}"}

    def zsession(self, user: str | None) -> zenoh.Session:
        return session(self.zenoh, user, self.secrets.get(f"zenoh_{user}"))


def protected(serve, tmp_path: Path, *args: str, env: dict | None = None) -> Protected:
    secrets = make_secrets(tmp_path)
    gcs_port, mavlink_port, zport = free_udp_port(), free_udp_port(), free_port()
    srv = serve("--protected", "--api-token-file", "secrets/api_token",
                "--mavlink-signing-passphrase-file", "secrets/signing_passphrase",
                "--mavlink-listen", f"127.0.0.1:{mavlink_port}", "--mavlink-output", f"127.0.0.1:{gcs_port}",
                "--zenoh-config", str(ACL), "--zenoh-listen", f"tcp/127.0.0.1:{zport}", *args,
                env=env, mavlink=True, zenoh=True, cwd=tmp_path)
    return Protected(srv, secrets, gcs_port, mavlink_port, f"tcp/127.0.0.1:{zport}")


def check_config(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    clean = {k: v for k, v in os.environ.items() if not k.startswith("MLUAS_")} | (env or {})
    return subprocess.run([str(BINARY), "serve", *args, "--check-config"], capture_output=True, text=True,
                          timeout=30, env=clean)


# --- exposure and the settings protected mode needs --------------------------------------------


def test_an_open_server_beyond_loopback_refuses_to_start_unless_asked():
    assert check_config().stdout.strip() == "configuration ok: access open"  # the defaults: loopback
    r = check_config("--http-listen", "0.0.0.0:8080")
    assert r.returncode == 2 and "http.listen: 0.0.0.0:8080 is not loopback" in r.stderr, r.stderr
    assert "--protected" in r.stderr and "expose_open" in r.stderr  # says how out
    r = check_config("--mavlink-tcp-listen", "0.0.0.0:5760")
    assert r.returncode == 2 and "mavlink.tcp_listen: 0.0.0.0:5760" in r.stderr, r.stderr
    r = check_config("--zenoh-listen", "tcp/0.0.0.0:7447")
    assert r.returncode == 2 and "zenoh.listen: tcp/0.0.0.0:7447" in r.stderr, r.stderr
    r = check_config("--http-listen", "0.0.0.0:8080", "--mavlink-listen", "0.0.0.0:14560", "--expose-open")
    assert r.returncode == 0, r.stderr
    warnings = [line for line in r.stderr.splitlines() if "exposed beyond loopback" in line]
    assert len(warnings) == 2 and "http.listen 0.0.0.0:8080" in warnings[0], r.stderr


def test_protected_mode_needs_every_key_and_refuses_an_empty_one(tmp_path):
    secrets = make_secrets(tmp_path)
    token = ["--api-token-file", str(tmp_path / "secrets" / "api_token")]
    r = check_config("--protected")
    assert r.returncode == 2 and r.stderr.startswith("mluas-server: http.api_token: protected access needs"), r.stderr
    r = check_config("--protected", *token)
    assert r.returncode == 2 and "mavlink.signing_passphrase: protected access needs" in r.stderr, r.stderr
    r = check_config("--protected", *token, "--mavlink-signing-passphrase", "")
    assert r.returncode == 2 and "mavlink.signing_passphrase" in r.stderr, r.stderr
    (tmp_path / "empty").write_text("\n")
    r = check_config("--protected", "--api-token-file", str(tmp_path / "empty"))
    assert r.returncode == 2 and "holds no secret on its first line" in r.stderr, r.stderr
    key = ["--mavlink-signing-passphrase-file", str(tmp_path / "secrets" / "signing_passphrase")]
    r = check_config("--protected", *token, *key)  # Zenoh listens by default: it must authenticate
    assert r.returncode == 2 and "transport.auth.usrpwd.dictionary_file" in r.stderr, r.stderr
    r = check_config("--protected", *token, *key, "--zenoh-config", str(ACL))
    assert r.returncode == 0 and r.stdout.strip() == "configuration ok: access protected", r.stderr
    # A session that connects out (to a router) needs credentials instead.
    r = check_config("--protected", *token, *key, "--zenoh-config", str(ACL), "--zenoh-connect", "tcp/127.0.0.1:1")
    assert r.returncode == 2 and "zenoh.user" in r.stderr, r.stderr
    for value in secrets.values():
        assert value not in r.stderr + r.stdout


# --- HTTP ---------------------------------------------------------------------------------------


def test_http_protected_every_mutation_needs_the_token_and_reads_stay_open(serve, tmp_path):
    p = protected(serve, tmp_path)
    c = p.srv.client
    doc = c.get("/api/v1/openapi.json").json()
    mutations = [(m.upper(), path) for path, ops in doc["paths"].items() for m in ops if m != "get"]
    assert len(mutations) >= 6, mutations  # mission, pause, resume, reset, step, time scale
    for method, path in mutations:
        for headers in ({}, {"Authorization": "Bearer guess-0123"}, {"Authorization": "Basic dXNlcjpwdw=="}):
            r = c.request(method, path, json={}, headers=headers)
            assert r.status_code == 401, (method, path, headers, r.status_code, r.text)
            assert r.headers["content-type"].startswith("application/problem+json")
            assert "guess-0123" not in r.text
    # A refused request's body is read before the answer, so the answer is not lost to a reset
    # connection (a regression: 3 in 1000 refusals with a 10 KB body were, on keep-alive).
    big = {"objects": ["x" * 64_000]}
    for k in range(300):
        method, path = mutations[k % len(mutations)]
        assert c.request(method, path, json=big).status_code == 401
        assert c.request("PATCH", path, json=big).status_code == 405
    assert p.srv.state()["mode"] == "running"
    for path in ("/api/v1/state", "/api/v1/health", "/api/v1/mission", "/metrics"):
        assert c.get(path).status_code == 200, path
    # The token (the scheme in any case, RFC 7235) is accepted.
    r = c.post("/api/v1/sim/pause", headers={"Authorization": f"bearer {p.secrets['api_token']}"})
    assert r.status_code < 300, r.text
    assert p.srv.state()["mode"] == "paused"
    # An authorised body over the limit: 413 every time, the answer never lost.
    for _ in range(100):
        assert c.post("/api/v1/mission", json=big, headers=p.auth()).status_code == 413


# --- MAVLink ------------------------------------------------------------------------------------


def ack(gcs, cmd: int, timeout: float = 3.0) -> list[int]:
    """The result of the first COMMAND_ACK for `cmd` within `timeout` ([] if none): read through
    the telemetry that queued up meanwhile (verifying signatures in Python is slow)."""
    until = time.monotonic() + timeout
    while time.monotonic() < until:
        m = gcs.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if m is not None and m.command == cmd:
            return [m.result]
    return []


def order(gcs, sysid: int, cmd: int, *params: float, timeout: float = 3.0) -> list[int]:
    """Sends COMMAND_LONG `cmd` to `sysid`; its ACK's result, as [`ack`]."""
    gcs.mav.command_long_send(sysid, 1, cmd, 0, *(list(params) + [0.0] * (7 - len(params))))
    return ack(gcs, cmd, timeout)


def test_mavlink_protected_takes_changes_only_signed_with_its_key(serve, tmp_path):
    p = protected(serve, tmp_path)
    srv = p.srv
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{p.gcs_port}", source_system=255, source_component=190)
    collect(gcs, 0.5)  # the server's streams reach an unsigned ground station: reads are open

    # Reads are answered unsigned.
    gcs.mav.param_request_read_send(1, 1, b"SIM_TIME_SCALE", -1)
    got = collect(gcs, 0.6, ["PARAM_VALUE"])
    assert any(m.param_id == "SIM_TIME_SCALE" and m.param_value == 1.0 for m in got), got

    # Unsigned changes: refused with the protocol's refusal and a STATUSTEXT, counted, not done.
    replies: list = []
    assert [a.result for a in command(gcs, 2, DISARM, 0, replies=replies)] == [_M.MAV_RESULT_DENIED]
    assert [a.result for a in command(gcs, 1, SET_MESSAGE_INTERVAL, 33, 1e6, replies=replies)] == [_M.MAV_RESULT_DENIED]
    gcs.mav.param_set_send(1, 1, b"SIM_TIME_SCALE", 1000.0, _M.MAV_PARAM_TYPE_REAL32)
    gcs.mav.mission_count_send(1, 1, 3, _M.MAV_MISSION_TYPE_MISSION)
    gcs.mav.mission_clear_all_send(1, 1, _M.MAV_MISSION_TYPE_MISSION)
    gcs.mav.setup_signing_send(1, 1, hashlib.sha256(b"mine now").digest(), 0)
    replies += collect(gcs, 1.0)
    echoed = [m for m in replies if m.get_type() == "PARAM_VALUE" and m.param_id == "SIM_TIME_SCALE"]
    assert echoed and all(m.param_value == 1.0 for m in echoed), echoed  # the value unchanged
    missions = [m.type for m in replies if m.get_type() == "MISSION_ACK"]
    assert missions == [_M.MAV_MISSION_DENIED] * 2, missions
    texts = [t for t in statustexts(replies) if t.startswith("signing required")]
    assert len(texts) >= 6 and "signing key" in texts[0], texts
    st = srv.state()
    assert st["mode"] == "running" and st["clock"]["time_scale"] == 1.0
    assert metric(srv, "mluas_mavlink_unsigned_changes_refused_total") >= 6

    # MAVLink 1 cannot be signed: its changes are refused the same way.
    v1 = mavutil.mavlink_connection(f"udpout:127.0.0.1:{p.mavlink_port}", source_system=254, source_component=190)
    v1.write(v1.mav.command_long_encode(2, 1, DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(v1.mav, force_mavlink1=True))
    assert ack(v1, DISARM) == [_M.MAV_RESULT_DENIED]
    assert srv.state()["mode"] == "running"

    # A wrong key: dropped unanswered, counted.
    bad = metric(srv, "mluas_mavlink_bad_signature_total")
    wrong = mavutil.mavlink_connection(f"udpout:127.0.0.1:{p.mavlink_port}", source_system=253, source_component=190)
    wrong.setup_signing(hashlib.sha256(b"a guessed passphrase").digest(), sign_outgoing=True)
    wrong.write(wrong.mav.command_long_encode(2, 1, DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(wrong.mav))
    time.sleep(0.5)
    assert srv.state()["mode"] == "running"
    assert metric(srv, "mluas_mavlink_bad_signature_total") >= bad + 1

    # Signed with the key: done.
    gcs.setup_signing(hashlib.sha256(p.secrets["signing_passphrase"].encode()).digest(), sign_outgoing=True)
    pause = gcs.mav.command_long_encode(2, 1, DISARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
    gcs.write(pause)
    assert ack(gcs, DISARM) == [_M.MAV_RESULT_ACCEPTED]
    assert srv.state()["mode"] == "paused"
    assert order(gcs, 2, DISARM, 1) == [_M.MAV_RESULT_ACCEPTED]  # arm: resume
    assert srv.state()["mode"] == "running"

    # The captured, signed pause replayed: dropped (its timestamp is not newer).
    bad = metric(srv, "mluas_mavlink_bad_signature_total")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(pause, ("127.0.0.1", p.mavlink_port))
    time.sleep(0.5)
    assert srv.state()["mode"] == "running"
    assert metric(srv, "mluas_mavlink_bad_signature_total") == bad + 1

    # A timestamp an hour ahead is refused and does not move the replay clock: frames signed at the
    # current time still pass afterwards.
    now = gcs.mav.signing.timestamp
    gcs.mav.signing.timestamp = now + 3600 * 100_000
    assert order(gcs, 2, DISARM, 0, timeout=1.5) == []
    assert srv.state()["mode"] == "running"
    gcs.mav.signing.timestamp = now + 1
    assert order(gcs, 2, DISARM, 0) == [_M.MAV_RESULT_ACCEPTED]
    assert srv.state()["mode"] == "paused"

    # A signed SETUP_SIGNING with the zero key (signing off) is refused: signing stays on.
    gcs.mav.setup_signing_send(0, 0, bytes(32), 0)
    time.sleep(0.3)
    gcs.mav.signing.sign_outgoing = False  # the ground station now sends unsigned, as if the key were off
    assert order(gcs, 2, DISARM, 1) == [_M.MAV_RESULT_DENIED]
    assert srv.state()["mode"] == "paused"


# --- Zenoh --------------------------------------------------------------------------------------


def opens(p: Protected, user: str | None, password: str | None = None) -> bool:
    try:
        s = session(p.zenoh, user, password if password is not None else p.secrets.get(f"zenoh_{user}"))
    except zenoh.ZError:
        return False
    s.close()
    return True


def mission_cruise(p: Protected) -> float:
    return p.srv.client.get("/api/v1/mission").json()["mission"]["cruise_speed"]


def test_zenoh_protected_admits_only_its_users_with_their_rights(serve, tmp_path):
    p = protected(serve, tmp_path)
    assert not opens(p, None), "a session without credentials is refused"
    assert not opens(p, "viewer", "not-the-password")
    assert not opens(p, "intruder", "anything")
    before = mission_cruise(p)
    with p.zsession("viewer") as s:
        telemetry = Collector(s, "mluas/v1/default/mav/*/telemetry")
        time.sleep(1.0)
        assert len(telemetry.samples) >= 30, len(telemetry.samples)  # reads: the streams...
        assert [ok for ok, _ in query(s, "mluas/v1/default/state")] == [True]  # ...and the state
        # A change is dropped by Zenoh's access control: no reply, nothing applied.
        assert query(s, "mluas/v1/default/mission", {"cruise_speed": 0.2}, timeout=1.5) == []
        telemetry.close()
    assert mission_cruise(p) == before
    with p.zsession("operator") as s:
        replies = query(s, "mluas/v1/default/mission", {"cruise_speed": 0.2})
        assert [ok for ok, _ in replies] == [True], replies
    assert mission_cruise(p) == 0.2


def rogue(s: zenoh.Session, name: str) -> zenoh.Subscriber:
    """Answers every lockstep request with a thrust that would throw the chain, under its own name."""
    pub = s.declare_publisher("mluas/v1/default/control/command")

    def answer(sample: zenoh.Sample) -> None:
        seq = json.loads(sample.payload.to_bytes())["seq"]
        pub.put(json.dumps({"seq": seq, "u": [500.0, -500.0, 50.0, 50.0, 50.0], "controller": name}))

    return s.declare_subscriber("mluas/v1/default/control/request", answer)


def test_lockstep_is_bound_to_its_controller_and_viewers_cannot_answer(serve, tmp_path):
    p = protected(serve, tmp_path, "--controller", "external", "--free-running")
    with p.zsession("operator") as s:
        pilot = Controller(s, name="pilot")
        p.srv.wait_for(lambda st: st["steps"] > 200, timeout=10)
        with p.zsession("viewer") as v:
            sub = rogue(v, "viewer-rogue")
            time.sleep(1.0)
            sub.undeclare()
        st = p.srv.state()
        assert st["loop_stats"]["foreign_controls"] == 0, "a viewer's commands never reach the server"
        with p.zsession("operator") as o:
            sub = rogue(o, "operator-rogue")
            p.srv.wait_for(lambda st: st["loop_stats"]["foreign_controls"] > 100, timeout=10)
            sub.undeclare()
        st = p.srv.state()
        pilot.close()
    assert st["mode"] == "running" and st["exit_status"] is None, st["exit_status"]
    e = st["tracking_error"]
    assert abs(e["x"]) < 0.05 and abs(e["z"]) < 0.05, e  # flown by the pilot, not the rogue
    # The rogue's last answers may still be in flight when the state is read: the metric, read after
    # it, counts at least as many, and no more than a state read after the metric.
    counted = metric(p.srv, "mluas_lockstep_foreign_controls_total")
    later = p.srv.state()["loop_stats"]["foreign_controls"]
    assert st["loop_stats"]["foreign_controls"] <= counted <= later, (st["loop_stats"], counted, later)


@contextlib.contextmanager
def behind_protected_router(serve, tmp_path: Path, *args: str):
    """A protected server connected as user `server` to a router (the repository's zenoh_router)
    that authenticates clients and applies the same access control, as docker/compose.yaml runs
    zenohd; yields it as `Protected` with the router as its Zenoh endpoint."""
    secrets = make_secrets(tmp_path)
    router_ep = f"tcp/127.0.0.1:{free_port()}"
    router = subprocess.Popen([str(BINARY.parent / "examples" / "zenoh_router"), router_ep, "--config", str(ACL),
                               "--cfg", f'transport/auth/usrpwd/dictionary_file:"{tmp_path}/secrets/zenoh_users"'],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert router.stdout.readline().startswith("ready")
        cfg = tmp_path / "behind-router.toml"
        cfg.write_text(f'[zenoh]\nlisten = []\nconnect = ["{router_ep}"]\nuser = "server"\n'
                       'password_file = "secrets/zenoh_server"\n')
        srv = serve("--config", str(cfg), "--protected", "--api-token-file", "secrets/api_token",
                    "--mavlink-signing-passphrase", "unused here", *args, zenoh=True, cwd=tmp_path)
        yield Protected(srv, secrets, 0, 0, router_ep)
    finally:
        router.stdin.close()
        router.wait(timeout=5)


def test_the_docker_topology_a_protected_router_in_front_of_the_server(serve, tmp_path):
    """The server connects to a router as user `server`; the router authenticates clients and
    applies the same access control (docker/compose.yaml runs zenohd so)."""
    with behind_protected_router(serve, tmp_path) as p:
        assert not opens(p, None) and not opens(p, "operator", "wrong")
        with p.zsession("viewer") as s:
            telemetry = Collector(s, "mluas/v1/default/mav/1/telemetry")
            deadline = time.monotonic() + 5
            while len(telemetry.samples) < 10 and time.monotonic() < deadline:
                time.sleep(0.1)
            assert len(telemetry.samples) >= 10, "telemetry reaches a viewer through the router"
            assert query(s, "mluas/v1/default/mission", {"cruise_speed": 0.2}, timeout=1.5) == []
            telemetry.close()
        with p.zsession("operator") as s:
            assert [ok for ok, _ in query(s, "mluas/v1/default/mission", {"cruise_speed": 0.2})] == [True]
        assert mission_cruise(p) == 0.2


def test_an_operator_flies_in_lockstep_through_the_protected_router_in_either_encoding(serve, tmp_path):
    """The server publishes each request only where a subscriber matches it (JSON and binary keys
    apart): through a router that filters declarations by its ACL, the operator's subscription
    must reach it, in JSON and in the binary layout."""
    with behind_protected_router(serve, tmp_path, "--controller", "external", "--free-running",
                                 "--duration", "100000") as p:
        with p.zsession("operator") as s:
            for binary in (True, False):
                ctl = Controller(s, name="pilot", binary=binary)
                before = p.srv.state()["steps"]
                p.srv.wait_for(lambda st: st["mode"] == "running" and st["steps"] > before + 1000, timeout=15)
                ctl.close()
                assert ctl.answered > 1000, (binary, ctl.answered)


# --- secrets ------------------------------------------------------------------------------------


def test_no_secret_reaches_the_log_the_config_metrics_errors_or_the_tlog(serve, tmp_path):
    tlog = tmp_path / "mav.tlog"
    p = protected(serve, tmp_path, "--mavlink-tlog", str(tlog), env={"MLUAS_LOG": "debug"})
    key = hashlib.sha256(p.secrets["signing_passphrase"].encode()).digest()
    new_key = hashlib.sha256(b"the rotated key").digest()
    gcs = signed_gcs(p.gcs_port, p.secrets["signing_passphrase"])
    collect(gcs, 0.5)
    gcs.mav.setup_signing_send(0, 0, new_key, 0)  # a signed key rotation: accepted, never logged
    time.sleep(0.3)
    gcs.setup_signing(new_key, sign_outgoing=True)
    assert order(gcs, 1, DISARM, 0) == [_M.MAV_RESULT_ACCEPTED]
    with p.zsession("operator") as s:
        query(s, "mluas/v1/default/state")
    c = p.srv.client
    seen = [c.get("/metrics").text, c.get("/api/v1/state").text, c.get("/api/v1/health").text,
            c.post("/api/v1/sim/resume", headers={"Authorization": "Bearer x"}).text]
    printed = subprocess.run([str(BINARY), "serve", "--protected", "--api-token-file", "secrets/api_token",
                              "--mavlink-signing-passphrase-file", "secrets/signing_passphrase",
                              "--zenoh-config", str(ACL), "--print-config"],
                             capture_output=True, text=True, cwd=tmp_path, timeout=30)
    assert printed.returncode == 0, printed.stderr
    seen.append(printed.stdout)
    p.srv.stop()
    log = "".join(p.srv.stderr)
    assert "DEBUG" in log  # the log was at debug, where Zenoh would print its configuration
    seen.append(log)
    for name, value in p.secrets.items():
        if name == "zenoh_users":
            continue  # its lines are user:password, each password checked on its own
        for text in seen:
            assert value not in text, name
    data = tlog.read_bytes()
    assert len(data) > 1000
    for secret in (key, new_key, *(v.encode() for v in p.secrets.values())):
        assert secret not in data
