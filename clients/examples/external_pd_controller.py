#!/usr/bin/env python3
"""An external controller for `mluas-server serve --controller external`, over Zenoh, in lockstep.

For every control request on `mluas/v1/{chain}/control/request` it answers on
`mluas/v1/{chain}/control/command` with the paper's PD law with model feed-forward (§V):

    u = -K_P (q - q^d) - K_V (q̇ - q̇^d) + M(q^d) q̈^d + C(q^d, q̇^d) q̇^d + G(q^d)

using the reduced model the server sends at the reference (`model_ref`). With the default gains it
flies exactly as the built-in `pd` controller. Each answer names the controller (`controller`): the
server binds a run to the first controller that answers it and refuses any other. With `--binary`
it reads `.../control/request/binary` and answers in the compact binary layout
(`lockstep_binary.py`). Against a protected server, give a Zenoh user and a file with its password.

    python3 clients/examples/external_pd_controller.py --connect tcp/127.0.0.1:7447 [--chain default]
        [--binary] [--user pilot --password-file pilot.pass]
"""

from __future__ import annotations

import argparse
import json
import os
import threading
import time

import zenoh

import lockstep_binary
from pd_law import pd_law


def open_session(connect: str, user: str | None = None, password: str | None = None) -> zenoh.Session:
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if user is not None:  # Zenoh user/password authentication (a protected server)
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password or ""))
    return zenoh.open(conf)


class Controller:
    """Answers every request, in JSON or, if `binary`, in the binary layout; counts them and keeps
    each observed state if `record`."""

    def __init__(self, session: zenoh.Session, chain: str = "default", record: bool = False,
                 name: str | None = None, binary: bool = False):
        self.name = name or f"external_pd_controller-{os.getpid()}"
        self.answered = 0
        self.states: list[tuple[float, list[float], list[float]]] = []
        self.last_seq = 0
        self._record = record
        self._closed = False
        # Zenoh may call back from several threads; the publisher is used by one at a time.
        self._lock = threading.Lock()
        self._binary = binary
        prefix = f"mluas/v1/{chain}/control"
        self._pub = session.declare_publisher(
            f"{prefix}/command",
            encoding=zenoh.Encoding.APPLICATION_OCTET_STREAM if binary else zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        self._sub = session.declare_subscriber(f"{prefix}/request{'/binary' if binary else ''}", self._on_request)

    def _on_request(self, sample: zenoh.Sample) -> None:
        data = sample.payload.to_bytes()
        req = lockstep_binary.read_request(data) if self._binary else json.loads(data)
        u = pd_law(req)
        answer = lockstep_binary.write_command(req["seq"], u, self.name) if self._binary else \
            json.dumps({"seq": req["seq"], "u": u, "controller": self.name})
        with self._lock:
            if self._closed:
                return
            self._pub.put(answer)
            self.answered += 1
            self.last_seq = req["seq"]
            if self._record:
                self.states.append((req["sim_time"], req["q"], req["qd"]))

    def close(self) -> None:
        """Stops answering: the server sees a silent controller."""
        with self._lock:
            self._closed = True
        self._sub.undeclare()
        with self._lock:
            self._pub.undeclare()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the server's Zenoh endpoint")
    ap.add_argument("--chain", default="default")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: run until Ctrl-C)")
    ap.add_argument("--binary", action="store_true", help="speak the binary layout instead of JSON")
    ap.add_argument("--user", help="the Zenoh user to authenticate as (a protected server)")
    ap.add_argument("--password-file", help="a file whose first line is that user's password")
    args = ap.parse_args()
    password = open(args.password_file).readline().rstrip("\n") if args.password_file else None
    with open_session(args.connect, args.user, password) as session:
        ctl = Controller(session, args.chain, binary=args.binary)
        t0 = time.monotonic()
        try:
            while args.seconds == 0 or time.monotonic() - t0 < args.seconds:
                time.sleep(1.0)
                print(f"answered {ctl.answered} requests, {ctl.answered / (time.monotonic() - t0):.0f}/s", flush=True)
        except KeyboardInterrupt:
            pass
        ctl.close()


if __name__ == "__main__":
    main()
