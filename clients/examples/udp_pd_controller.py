#!/usr/bin/env python3
"""An external controller for `mluas-server serve --controller external`, over UDP, in lockstep.

No Zenoh: one datagram each way per control tick, as ArduPilot's JSON SITL interface does. Every
`ControlRequest` datagram from the server (127.0.0.1:9002 by default) is answered with a
`ControlCommand` datagram `{"seq", "u", "controller"}`, u from the paper's PD law (`pd_law.py`),
so it flies exactly as the built-in `pd` controller. It says hello (`seq` 0) at start and whenever
a second passes without a request: the server tells its requests to the controllers it has heard
from in the last 5 s. Only the standard library.

    python3 clients/examples/udp_pd_controller.py [--server 127.0.0.1:9002] [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import threading
import time

import lockstep_binary
from pd_law import pd_law

#: Say hello again after this long without a request, s.
HELLO_EVERY = 1.0


class Controller:
    """Answers every request on a thread of its own until `close()`, in JSON or, if `binary`, in the
    binary layout; counts them and keeps each observed state if `record`."""

    def __init__(self, server: tuple[str, int] = ("127.0.0.1", 9002), record: bool = False,
                 name: str | None = None, binary: bool = False):
        self.name = name or f"udp_pd_controller-{os.getpid()}"
        self.answered = 0
        self.states: list[tuple[float, list[float], list[float]]] = []
        self.last_seq = 0
        self._record = record
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.connect(server)
        self._sock.settimeout(HELLO_EVERY)
        self._stop = threading.Event()
        self._binary = binary
        self._hello = self._answer(0, [0.0] * 5)
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _answer(self, seq: int, u: list[float]) -> bytes:
        if self._binary:
            return lockstep_binary.write_command(seq, u, self.name)
        return json.dumps({"seq": seq, "u": u, "controller": self.name}).encode()

    def _send(self, data: bytes) -> None:
        try:
            self._sock.send(data)
        except ConnectionRefusedError:  # an earlier datagram found no server (yet): try on
            pass

    def _serve(self) -> None:
        self._send(self._hello)
        while not self._stop.is_set():
            try:
                data = self._sock.recv(65536)
            except (TimeoutError, ConnectionRefusedError):
                self._send(self._hello)
                continue
            except OSError:  # closed
                return
            req = lockstep_binary.read_request(data) if lockstep_binary.is_binary(data) else json.loads(data)
            u = pd_law(req)
            if self._stop.is_set():
                return
            self._send(self._answer(req["seq"], u))
            self.answered += 1
            self.last_seq = req["seq"]
            if self._record:
                self.states.append((req["sim_time"], req["q"], req["qd"]))

    def close(self) -> None:
        """Stops answering: the server sees a silent controller."""
        self._stop.set()
        self._thread.join(timeout=2 * HELLO_EVERY)
        self._sock.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--server", default="127.0.0.1:9002", help="the server's UDP lockstep address")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: run until Ctrl-C)")
    ap.add_argument("--binary", action="store_true", help="speak the binary layout instead of JSON")
    args = ap.parse_args()
    host, port = args.server.removeprefix("udp://").rsplit(":", 1)
    ctl = Controller((host, int(port)), binary=args.binary)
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
