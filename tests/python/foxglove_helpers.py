"""A Foxglove WebSocket client of the tests' own (the protocol, `foxglove.sdk.v1`, as the Foxglove
app speaks it: JSON text frames for control, binary frames for messages and time), over
websocket-client."""

from __future__ import annotations

import json
import struct
import time
from collections import defaultdict

import websocket

SUBPROTOCOL = "foxglove.sdk.v1"
#: Binary opcodes, server to client.
MESSAGE_DATA, TIME, PLAYBACK_STATE = 0x01, 0x02, 0x05
#: Binary opcode, client to server.
PLAYBACK_CONTROL = 0x03
PLAYBACK_STATUS = ("playing", "paused", "buffering", "ended")


class Foxglove:
    """One connection: what the server advertised and sent, read as it comes."""

    def __init__(self, url: str, timeout: float = 5.0):
        self.ws = websocket.create_connection(url, subprotocols=[SUBPROTOCOL], timeout=timeout)
        self.info: dict | None = None
        self.channels: dict[str, dict] = {}
        self.statuses: list[dict] = []
        self.parameters: list[dict] = []  # every parameterValues message
        self.times: list[int] = []
        self.playback: list[dict] = []  # every playbackState
        self.messages: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
        self._subs: dict[int, str] = {}
        self._next = 1
        self.read_until(lambda: self.info is not None and self.channels, what="serverInfo and advertise")

    def close(self) -> None:
        self.ws.close()

    def _handle(self, opcode: int, data) -> None:
        if opcode == websocket.ABNF.OPCODE_TEXT:
            m = json.loads(data)
            op = m["op"]
            if op == "serverInfo":
                self.info = m
            elif op == "advertise":
                self.channels.update({c["topic"]: c for c in m["channels"]})
            elif op == "status":
                self.statuses.append(m)
            elif op == "parameterValues":
                self.parameters.append(m)
        elif opcode == websocket.ABNF.OPCODE_BINARY:
            if data[0] == MESSAGE_DATA:
                sub, ts = struct.unpack_from("<IQ", data, 1)
                self.messages[self._subs[sub]].append((ts, bytes(data[13:])))
            elif data[0] == TIME:
                self.times.append(struct.unpack_from("<Q", data, 1)[0])
            elif data[0] == PLAYBACK_STATE:
                status, t, speed, seek, n = struct.unpack_from("<BQfBI", data, 1)
                self.playback.append({"status": PLAYBACK_STATUS[status], "time": t, "speed": speed,
                                      "did_seek": bool(seek), "request_id": bytes(data[19:19 + n]).decode() or None})

    def read_until(self, done, timeout: float = 10.0, what: str = "a condition") -> None:
        """Reads frames until `done()` holds; fails after `timeout` seconds."""
        end = time.monotonic() + timeout
        while not done():
            left = end - time.monotonic()
            assert left > 0, f"timed out waiting for {what}"
            self.ws.settimeout(left)
            opcode, data = self.ws.recv_data()
            self._handle(opcode, data)

    def read_for(self, seconds: float) -> None:
        """Reads every frame that comes for `seconds`."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.ws.settimeout(left)
            try:
                opcode, data = self.ws.recv_data()
            except websocket.WebSocketTimeoutException:
                return
            self._handle(opcode, data)

    def send(self, **msg) -> None:
        self.ws.send(json.dumps(msg))

    def subscribe(self, *topics: str) -> None:
        subs = []
        for t in topics:
            self._subs[self._next] = t
            subs.append({"id": self._next, "channelId": self.channels[t]["id"]})
            self._next += 1
        self.send(op="subscribe", subscriptions=subs)

    def control(self, command: str, speed: float = 1.0, seek: int | None = None) -> dict:
        """A playbackControlRequest (`play` or `pause`, at `speed`, seeking to `seek` ns): the
        playback state the server answers with."""
        rid = f"p{len(self.playback)}"
        body = struct.pack("<BfBQI", ("play", "pause").index(command), speed, seek is not None, seek or 0, len(rid))
        self.ws.send_binary(bytes([PLAYBACK_CONTROL]) + body + rid.encode())
        self.read_until(lambda: any(p["request_id"] == rid for p in self.playback), what="the playback state")
        return next(p for p in self.playback if p["request_id"] == rid)

    def json_messages(self, topic: str) -> list[dict]:
        return [json.loads(p) for _, p in self.messages[topic]]

    def get_parameters(self, *names: str) -> dict:
        """The values of `names` (all, with none), by name."""
        n = len(self.parameters)
        self.send(op="getParameters", parameterNames=list(names), id=f"get{n}")
        self.read_until(lambda: any(p.get("id") == f"get{n}" for p in self.parameters[n:]), what="parameterValues")
        reply = next(p for p in self.parameters[n:] if p.get("id") == f"get{n}")
        return {p["name"]: p.get("value") for p in reply["parameters"]}

    def set_parameters(self, **values) -> tuple[dict, list[dict]]:
        """Sets `values` (name with `/` as `__`): the values the server answers with, and the
        statuses it sent meanwhile."""
        n, k = len(self.parameters), len(self.statuses)
        params = [{"name": name.replace("__", "/"), "value": v} for name, v in values.items()]
        self.send(op="setParameters", parameters=params, id=f"set{n}")
        self.read_until(lambda: any(p.get("id") == f"set{n}" for p in self.parameters[n:]), what="the set's answer")
        reply = next(p for p in self.parameters[n:] if p.get("id") == f"set{n}")
        return {p["name"]: p.get("value") for p in reply["parameters"]}, self.statuses[k:]
