"""Lockstep over UDP against the real server, with the example controllers of clients/examples:
the same run as over Zenoh bit for bit, in JSON and in the binary layout, the same owner binding
and failsafe, garbage dropped and counted, and the transport's place in the access model."""

from __future__ import annotations

import json
import socket
import subprocess
import time

from conftest import BINARY, free_port, metric
from test_access import check_config, protected
from zenoh_helpers import session
from external_pd_controller import Controller as ZenohController  # noqa: E402  (zenoh_helpers put clients/examples on the path)
from udp_pd_controller import Controller as UdpController  # noqa: E402
import lockstep_binary  # noqa: E402

EXAMPLES = BINARY.parent / "examples"
#: 20 s of the paper's mission with control every 5 ms: 4,000 exchanges.
CONFIG = "control_period = 0.005\n[serve]\nduration = 20.0\n[lockstep]\ntimeout = 0.3\n"


def udp_address(srv) -> tuple[str, int]:
    host, port = srv.lockstep_udp.removeprefix("udp://").rsplit(":", 1)
    return host, int(port)


def fly(srv, make_controller) -> tuple[list, dict]:
    """Flies the run to its end with a recording controller: (its observed states, the final state)."""
    ctl = make_controller()
    done = srv.wait_for(lambda st: st["mode"] == "ended", timeout=60)
    ctl.close()
    assert done["exit_status"]["status"] == "completed", done["exit_status"]
    assert ctl.answered == ctl.last_seq, "every request answered once, in order"
    return ctl.states, done


def test_a_udp_run_equals_the_zenoh_run_bit_for_bit_in_either_encoding(serve, tmp_path):
    cfg = tmp_path / "lockstep.toml"
    cfg.write_text(CONFIG)
    common = ("--config", str(cfg), "--controller", "external", "--free-running")
    runs = {}
    for binary in (False, True):
        port = free_port()
        over_zenoh = serve(*common, "--zenoh-listen", f"tcp/127.0.0.1:{port}", "--no-lockstep-udp", zenoh=True)
        with session(f"tcp/127.0.0.1:{port}") as s:
            runs[("zenoh", binary)] = fly(over_zenoh, lambda: ZenohController(s, record=True, binary=binary))
        over_udp = serve(*common)  # no Zenoh at all
        runs[("udp", binary)] = fly(over_udp, lambda: UdpController(udp_address(over_udp), record=True, binary=binary))
    zenoh_states, zenoh_done = runs[("zenoh", False)]
    assert len(zenoh_states) >= 4000
    for run, (states, done) in runs.items():
        assert states == zenoh_states, f"{run}: every observed state equal, bit for bit"
        for key in ("chain", "payloads", "mavs", "sim_time", "steps"):
            assert done[key] == zenoh_done[key], (run, key)


def test_a_udp_run_is_bound_to_its_first_controller_and_another_is_refused_and_counted(serve, tmp_path):
    cfg = tmp_path / "lockstep.toml"
    cfg.write_text(CONFIG.replace("20.0", "100.0"))
    srv = serve("--config", str(cfg), "--controller", "external", "--free-running")
    owner = UdpController(udp_address(srv), name="owner")
    srv.wait_for(lambda st: st["steps"] > 2000, timeout=20)
    intruder = UdpController(udp_address(srv), name="intruder", record=True)
    time.sleep(1.0)
    st = srv.state()
    intruder.close()
    assert intruder.answered > 50, "the intruder is told the requests, and answers them"
    assert metric(srv, "mluas_lockstep_foreign_controls_total") >= intruder.answered - 1
    assert st["mode"] == "running" and st["exit_status"] is None
    before = st["steps"]
    srv.wait_for(lambda st: st["steps"] > before + 1000, timeout=10)  # the owner flies on
    owner.close()
    assert metric(srv, "mluas_lockstep_udp_controllers") == 2


def test_a_silent_udp_controller_triggers_the_failsafe_and_its_return_resumes_the_run(serve, tmp_path):
    cfg = tmp_path / "lockstep.toml"
    cfg.write_text(CONFIG.replace("20.0", "100.0"))
    srv = serve("--config", str(cfg), "--controller", "external", "--free-running")
    assert srv.wait_for(lambda st: st["mode"] == "failsafe", timeout=5)["steps"] == 0
    ctl = UdpController(udp_address(srv), name="pilot")
    srv.wait_for(lambda st: st["mode"] == "running" and st["steps"] > 500, timeout=10)
    ctl.close()
    held = srv.wait_for(lambda st: st["mode"] == "failsafe", timeout=5)["steps"]
    time.sleep(0.5)
    assert srv.state()["steps"] == held, "the sim holds while the controller is silent"
    back = UdpController(udp_address(srv), name="pilot")  # the same controller, from a new socket
    srv.wait_for(lambda st: st["mode"] == "running" and st["steps"] > held + 500, timeout=10)
    back.close()


def test_garbage_datagrams_are_dropped_counted_and_register_no_one(serve):
    srv = serve("--controller", "external", "--free-running")
    garbage = [
        b"\x00\x01\x02",
        b"{not json",
        b"[1, 2, 3]",
        b'{"seq": 1.5, "u": [0, 0, 0, 0, 0]}',
        b'{"seq": 1, "u": [0, 0, 0]}',
        b'{"seq": 1, "u": [0, 0, 0, 0, 0], "extra": true}',
        b'{"seq": 1, "u": [NaN, 0, 0, 0, 0]}',
        b'{"seq": -1, "u": [0, 0, 0, 0, 0]}',
        json.dumps({"seq": 1, "u": [0] * 5, "controller": "x" * 65}).encode(),
        b'{"seq": 1, "u": [0, 0, 0, 0, 0], "controller": "' + b"y" * 3000 + b'"}',  # longer than a datagram is read
        b"MLUA",  # the binary layout, cut after its magic
        b"MLUA\x02" + lockstep_binary.write_command(1, [0.0] * 5)[5:],  # version 2
        lockstep_binary.write_command(1, [0.0] * 5, "ab")[:-1],  # a byte short of its name
        lockstep_binary.write_command(1, [0.0] * 5, "x" * 65),  # a name too long
    ]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for g in garbage:
            s.sendto(g, udp_address(srv))
        time.sleep(0.5)
        assert metric(srv, "mluas_lockstep_udp_rejected_total") == len(garbage)
        assert metric(srv, "mluas_lockstep_udp_controllers") == 0, "garbage registers no one"
        s.settimeout(1.5)
        try:
            s.recv(65536)
            raise AssertionError("a request reached a socket that sent only garbage")
        except TimeoutError:
            pass
    assert srv.client.get("/api/v1/health").json()["status"] == "ok"
    ctl = UdpController(udp_address(srv))
    srv.wait_for(lambda st: st["mode"] == "running" and st["steps"] > 500, timeout=10)
    ctl.close()


def test_the_rust_udp_example_flies_the_chain_in_lockstep(serve):
    srv = serve("--controller", "external", "--free-running", "--duration", "1000")
    host, port = udp_address(srv)
    out = subprocess.run([str(EXAMPLES / "lockstep_udp_pd"), f"{host}:{port}", "3"], capture_output=True,
                         text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    answered = int(out.stdout.splitlines()[-1].split()[1])
    assert answered > 1000
    # Every answered step shows at once, though the run now waits for an answer that will not come:
    # within 0.5 s, not only when the failsafe (1 s) publishes (the state was once 4 steps old).
    st = srv.wait_for(lambda s: s["steps"] >= answered - 1, timeout=0.5)
    assert st["exit_status"] is None and st["mode"] == "running", st["mode"]


def test_udp_lockstep_keeps_to_the_access_model(serve, tmp_path):
    r = check_config("--lockstep-udp-listen", "0.0.0.0:9002")
    assert r.returncode == 2 and "lockstep.udp_listen: 0.0.0.0:9002 is not loopback" in r.stderr, r.stderr
    p = protected(serve, tmp_path)
    assert p.srv.lockstep_udp is None, "UDP lockstep has no authentication: off when protected"
    assert any("lockstep.udp is off" in line for line in p.srv.stderr), p.srv.stderr
