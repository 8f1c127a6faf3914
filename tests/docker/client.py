"""The clients of the deployment test, run in a container of their own on the compose network
(tests/python/test_deployment.py). Each subcommand prints JSON lines the test reads from the
container's log:

    client.py mavlink URL [--passphrase-file F] [--set-speed V] [--seconds S]
        a ground station (pymavlink): a HEARTBEAT every second; each second, a line with the systems
        heard in it; with --set-speed, a PARAM_SET of MIS_SPEED (signed with the passphrase, if one
        is given) and the value the vehicles answer with.
    client.py zenoh USER PASSWORD_FILE [--seconds S] [--query-speed V]
        a Zenoh client through the router as USER: each telemetry sample of MAV 1 (wall time, sim
        time, seq, run) and each change of the server's liveliness token; with --query-speed, the
        mission query and its answer.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time

os.environ.setdefault("MAVLINK20", "1")


def say(**fields) -> None:
    print(json.dumps(fields), flush=True)


def mavlink(args) -> None:
    from pymavlink import mavutil

    gcs = mavutil.mavlink_connection(args.url, source_system=255, source_component=190)
    if args.passphrase_file:
        key = hashlib.sha256(open(args.passphrase_file).readline().strip().encode()).digest()
        gcs.setup_signing(key, sign_outgoing=True)
    until = time.monotonic() + args.seconds
    second, heard, asked = time.monotonic(), set(), False
    while time.monotonic() < until:
        now = time.monotonic()
        if now - second >= 1.0:
            say(kind="second", wall=time.time(), systems=sorted(heard))
            gcs.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            second, heard = now, set()
        if args.set_speed is not None and not asked and heard:
            gcs.mav.param_set_send(1, 1, b"MIS_SPEED", args.set_speed, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
            asked = True
        try:
            msg = gcs.recv_match(blocking=True, timeout=0.2)
        except ConnectionError:  # TCP: the server went away; pymavlink reconnects on the next read
            time.sleep(0.2)
            continue
        if msg is None:
            continue
        if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() in (1, 2, 3, 4):
            heard.add(msg.get_srcSystem())
        elif msg.get_type() == "PARAM_VALUE" and msg.param_id == "MIS_SPEED" and msg.get_srcSystem() == 1:
            say(kind="param", value=round(msg.param_value, 6))
        elif msg.get_type() == "STATUSTEXT":
            say(kind="text", system=msg.get_srcSystem(), text=msg.text)


def zenoh_client(args) -> None:
    import zenoh

    password = open(args.password_file).readline().strip()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([args.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/auth/usrpwd/user", json.dumps(args.user))
    conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    with zenoh.open(conf) as session:
        if args.query_speed is not None:
            replies = list(session.get("mluas/v1/default/mission", payload=json.dumps({"cruise_speed": args.query_speed}),
                                       timeout=5.0))
            answers = [json.loads(r.ok.payload.to_bytes())["mission"]["cruise_speed"] for r in replies if r.ok]
            errors = [json.loads(r.err.payload.to_bytes()) for r in replies if not r.ok]
            say(kind="query", replies=len(replies), cruise_speeds=answers, errors=errors)

        def sample(s) -> None:
            t = json.loads(s.payload.to_bytes())
            say(kind="telemetry", wall=time.time(), sim_time=t["sim_time"], seq=t["seq"], run=t["run"])

        def alive(s) -> None:
            say(kind="liveliness", wall=time.time(), alive=s.kind == zenoh.SampleKind.PUT)

        session.declare_subscriber("mluas/v1/default/mav/1/telemetry", sample)
        session.liveliness().declare_subscriber("mluas/v1/default/alive", alive, history=True)
        say(kind="subscribed", wall=time.time())
        time.sleep(args.seconds)


def main() -> None:
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command", required=True)
    m = sub.add_parser("mavlink")
    m.add_argument("url")
    m.add_argument("--passphrase-file")
    m.add_argument("--set-speed", type=float)
    m.add_argument("--seconds", type=float, default=5.0)
    z = sub.add_parser("zenoh")
    z.add_argument("user")
    z.add_argument("password_file")
    z.add_argument("--connect", default="tcp/zenohd:7447")
    z.add_argument("--seconds", type=float, default=5.0)
    z.add_argument("--query-speed", type=float)
    args = p.parse_args()
    {"mavlink": mavlink, "zenoh": zenoh_client}[args.command](args)


if __name__ == "__main__":
    sys.exit(main())
