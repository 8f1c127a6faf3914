"""The live Foxglove view (`serve --foxglove ADDR`), over a real socket with the tests' own client
of the Foxglove WebSocket protocol: what it advertises, a subscription at the configured rate, the
parameters (a set re-plans the mission; refused without the token in protected mode), a slow
client that cannot stall the loop or the others, the bounds of the door, and the layout file."""

from __future__ import annotations

import json
import socket
import subprocess
import time

import jsonschema
import pytest
from conftest import BINARY, ROOT, metric
from foxglove_helpers import Foxglove
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

LAYOUT = ROOT / "docs" / "foxglove" / "mluas-layout.json"
TOPICS = {"/chain/state", "/control", "/mission", "/events", "/tf", "/mavs/poses", "/scene",
          *(f"/mav{i}/telemetry" for i in range(1, 5)), *(f"/payload{j}/state" for j in range(1, 4))}


def live(serve, tmp_path, *args: str, time_scale: float = 4.0, **foxglove):
    """A server at `time_scale` with the view on a free port, `[foxglove]` as `foxglove` says (rate
    20 Hz unless it says), and where the view listens."""
    table = {"listen": "127.0.0.1:0", "rate": 20.0, **foxglove}
    cfg = tmp_path / "serve.toml"
    cfg.write_text("[foxglove]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in table.items()))
    srv = serve("--config", str(cfg), "--time-scale", str(time_scale), *args)
    return srv, srv.foxglove


def decode(channel: dict, payload: bytes):
    """A protobuf message of `channel`, by its advertised schema (as Foxglove decodes it)."""
    schema = Schema(id=1, name=channel["schemaName"], encoding="protobuf",
                    data=__import__("base64").b64decode(channel["schema"]))
    return DecoderFactory().decoder_for("protobuf", schema)(payload)


def test_every_topic_is_advertised_and_a_subscription_gets_the_scene_at_the_rate(serve, tmp_path):
    srv, url = live(serve, tmp_path)
    fg = Foxglove(url)
    assert fg.info["name"] == "mluas" and {"time", "parameters"} <= set(fg.info["capabilities"])
    assert set(fg.channels) == TOPICS
    for topic, c in fg.channels.items():
        if c["encoding"] == "json":
            assert c["schemaEncoding"] == "jsonschema", topic
            jsonschema.Draft202012Validator.check_schema(json.loads(c["schema"]))
        else:
            assert (c["encoding"], c["schemaEncoding"]) == ("protobuf", "protobuf"), topic
            assert c["schemaName"].startswith("foxglove."), topic
    assert fg.channels["/scene"]["schemaName"] == "foxglove.SceneUpdate"
    fg.subscribe("/scene", "/chain/state", "/mission")
    fg.read_for(0.5)  # the first messages: the mission, sent again to a new subscriber
    for topic in ("/scene", "/chain/state"):
        fg.messages[topic].clear()
    fg.times.clear()
    fg.read_for(3.0)
    states = fg.json_messages("/chain/state")
    validator = jsonschema.Draft202012Validator(json.loads(fg.channels["/chain/state"]["schema"]))
    for st in states:
        validator.validate(st)
    assert 45 <= len(states) <= 66, f"{len(states)} samples in 3 s at 20 Hz"
    stamps = [ts for ts, _ in fg.messages["/chain/state"]]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps), "log times strictly increase"
    # Sim time at 4× real time: 3 s of wall time is about 12 s of sim time, on the messages and the clock.
    span = (stamps[-1] - stamps[0]) / 1e9
    assert 10.0 < span < 13.0, span
    assert [round(s["sim_time"] * 1e9) for s in states] == stamps
    assert fg.times and abs(fg.times[-1] - stamps[-1]) < 0.5e9, "the server's time is the latest sample's"
    scenes = [decode(fg.channels["/scene"], p) for _, p in fg.messages["/scene"]]
    chain = [e for s in scenes for e in s.entities if e.id == "chain"]
    last = chain[-1]
    assert len(chain) >= 45 and len(last.cubes) == 4 and len(last.arrows) == 4, "four MAVs, each with its thrust arrow"
    assert len(last.spheres) == 3 and len(last.lines) == 2, "three payloads; the links and the pendulums"
    missions = fg.json_messages("/mission")
    assert missions and missions[0]["mission"]["object"] == {"x": 12.5, "z": 0.5}
    fg.close()


def test_a_new_subscriber_gets_the_planned_swoop(serve, tmp_path):
    srv, url = live(serve, tmp_path)
    fg = Foxglove(url)
    fg.subscribe("/scene")
    fg.read_for(1.0)
    ids = {e.id for _, p in fg.messages["/scene"] for e in decode(fg.channels["/scene"], p).entities}
    assert {"chain", "swoop"} <= ids, ids
    fg.close()


def test_a_parameter_set_replans_the_mission_and_a_bad_one_is_refused_with_its_rule(serve, tmp_path):
    srv, url = live(serve, tmp_path)
    fg = Foxglove(url)
    values = fg.get_parameters()
    assert values["/mission/cruise_speed"] == 0.25 and values["/mission/object_x"] == 12.5
    assert values["/access/mode"] == "open" and "/access/token" not in values  # no token: no token parameter
    now, statuses = fg.set_parameters(**{"__mission__cruise_speed": 0.2})
    assert now == {"/mission/cruise_speed": 0.2} and not statuses
    assert srv.client.get("/api/v1/mission").json()["mission"]["cruise_speed"] == 0.2
    now, statuses = fg.set_parameters(**{"__mission__cruise_speed": 50})
    assert now == {"/mission/cruise_speed": 0.2}, "refused: the value in force"
    assert statuses[-1]["level"] == 2 and "cruise_speed" in statuses[-1]["message"], statuses
    now, statuses = fg.set_parameters(**{"__sim__run": 7})
    assert "read-only" in statuses[-1]["message"]
    now, statuses = fg.set_parameters(**{"__mission__altitude": "high"})
    assert "must be a finite number" in statuses[-1]["message"] and now["/mission/altitude"] == 7.0
    now, statuses = fg.set_parameters(**{"__sim__time_scale": 2})
    assert now == {"/sim/time_scale": 2.0} and srv.state()["clock"]["time_scale"] == 2.0
    assert metric(srv, "mluas_foxglove_parameter_refusals_total") == 3
    fg.close()


def test_protected_mode_refuses_a_set_until_the_connection_gives_the_token(serve, tmp_path):
    token = "s3cret-token-for-the-test"
    (tmp_path / "token").write_text(token + "\n")
    srv, url = live(serve, tmp_path, "--protected", "--api-token-file", str(tmp_path / "token"))
    fg, other = Foxglove(url), Foxglove(url)
    values = fg.get_parameters()
    assert values["/access/mode"] == "protected" and values["/access/token"] == ""
    now, statuses = fg.set_parameters(**{"__mission__cruise_speed": 0.2})
    assert now == {"/mission/cruise_speed": 0.25} and "needs the server's token" in statuses[-1]["message"]
    now, statuses = fg.set_parameters(**{"__access__token": "wrong"})
    assert statuses[-1]["level"] == 2 and now == {"/access/token": ""}
    k = len(fg.statuses)
    now, _ = fg.set_parameters(**{"__access__token": token})
    assert now == {"/access/token": ""}, "the token is never sent back"
    # An info status goes on the data queue (the SDK's rule), so it may come after the answer.
    fg.read_until(lambda: any(st["level"] == 0 and "authorised" in st["message"] for st in fg.statuses[k:]),
                  what="the info status saying the connection is authorised")
    now, _ = fg.set_parameters(**{"__mission__cruise_speed": 0.2})
    assert now == {"/mission/cruise_speed": 0.2}
    assert srv.client.get("/api/v1/mission").json()["mission"]["cruise_speed"] == 0.2
    now, statuses = other.set_parameters(**{"__mission__cruise_speed": 0.22})
    assert now == {"/mission/cruise_speed": 0.2} and "token" in statuses[-1]["message"], "only that connection"
    fg.close()
    other.close()


def test_a_client_that_never_reads_does_not_stall_the_loop_or_the_others(serve, tmp_path):
    srv, url = live(serve, tmp_path, time_scale=1.0, rate=200.0)
    slow = Foxglove(url)
    slow.ws.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    slow.subscribe(*TOPICS)  # ... and never reads again
    before = srv.state()["loop_stats"]
    fg = Foxglove(url)
    fg.subscribe("/chain/state")
    fg.read_for(5.0)
    after = srv.state()["loop_stats"]
    got = len(fg.messages["/chain/state"])
    assert got >= 0.8 * 200 * 5, f"the reading client got {got} samples in 5 s at 200 Hz"
    rtf = (after["sim_time"] - before["sim_time"]) / (after["wall_time"] - before["wall_time"])
    assert abs(rtf - 1.0) < 0.01, f"RTF {rtf} in real time"
    # A loop the slow client held back would overrun nearly every tick; a busy VM overruns a few
    # (benchmarks/foxglove.py measures them against ten dashboards).
    ticks, overruns = after["steps"] - before["steps"], after["overruns"] - before["overruns"]
    assert overruns <= 0.02 * ticks, f"{overruns} of {ticks} ticks overran"
    slow.close()
    fg.close()


def test_the_door_bounds_connections_and_closes_a_handshake_that_never_comes(serve, tmp_path):
    srv, url = live(serve, tmp_path, max_clients=2, handshake_timeout=0.5)
    host, port = url.removeprefix("ws://").rsplit(":", 1)
    silent = socket.create_connection((host, int(port)))  # connects, never sends its request
    a = Foxglove(url)
    with pytest.raises(Exception):
        Foxglove(url, timeout=2.0)  # the third: closed at once
    assert metric(srv, "mluas_foxglove_refused_total") >= 1
    silent.settimeout(3.0)
    assert silent.recv(1) == b"", "the silent connection is closed after the handshake timeout"
    assert metric(srv, "mluas_foxglove_handshake_timeouts_total") == 1
    b = Foxglove(url)  # its place is free again
    assert b.channels and metric(srv, "mluas_foxglove_clients") == 2
    a.close()
    b.close()


def test_bad_settings_are_refused_naming_the_field(tmp_path):
    def check(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([str(BINARY), "serve", "--no-zenoh", "--no-mavlink", *args], capture_output=True,
                              text=True, timeout=30)

    held = socket.socket()
    held.bind(("127.0.0.1", 0))
    held.listen()
    r = check("--http-listen", "127.0.0.1:0", "--foxglove", f"127.0.0.1:{held.getsockname()[1]}")
    assert r.returncode != 0 and "foxglove.listen: cannot listen on" in r.stderr, r.stderr
    held.close()
    (tmp_path / "c.toml").write_text("[foxglove]\nlisten = \"127.0.0.1:0\"\nrate = 0\n")
    r = check("--config", str(tmp_path / "c.toml"), "--check-config")
    assert r.returncode == 2 and "foxglove.rate" in r.stderr, r.stderr
    r = check("--foxglove", "0.0.0.0:8765", "--check-config")
    assert r.returncode == 2 and "foxglove.listen: 0.0.0.0:8765 is not loopback" in r.stderr, r.stderr


def schema_has(schema: dict, path: str) -> bool:
    """Whether JSON Schema `schema` (with its `$defs`) has the field path `a.b[0].c`."""
    defs = schema.get("$defs", {})

    def resolved(node: dict) -> list[dict]:
        """`node` with its references followed and its alternatives and parts spread out."""
        if "$ref" in node:
            return resolved(defs[node["$ref"].rsplit("/", 1)[-1]])
        parts = node.get("allOf", []) + node.get("oneOf", []) + node.get("anyOf", [])
        return [node] + [r for p in parts for r in resolved(p)]

    def has(node: dict, parts: list[str]) -> bool:
        if not parts:
            return True
        part, rest = parts[0], parts[1:]
        for n in resolved(node):
            if part.startswith("[") and isinstance(n.get("items"), dict) and has(n["items"], rest):
                return True
            if part in n.get("properties", {}) and has(n["properties"][part], rest):
                return True
        return False

    return has(schema, path.replace("[", ".[").split("."))


def test_the_layout_shows_topics_and_fields_the_view_has(serve, tmp_path):
    layout = json.loads(LAYOUT.read_text())
    srv, url = live(serve, tmp_path)
    fg = Foxglove(url)
    panels = layout["configById"]
    assert {k.split("!")[0] for k in panels} >= {"3D", "Plot", "Parameters", "RosOut"}
    assert set(panels["3D!mluas-scene"]["topics"]) <= set(fg.channels)
    paths = [p["value"] for k, c in panels.items() if k.startswith("Plot!") for p in c["paths"]]
    assert len(paths) >= 10
    for p in paths:
        topic, field = next((t, p[len(t) + 1:]) for t in sorted(fg.channels, key=len, reverse=True)
                            if p.startswith(t + "."))
        assert schema_has(json.loads(fg.channels[topic]["schema"]), field), p
    names = set(fg.get_parameters())
    assert names >= {"/mission/cruise_speed", "/mission/altitude", "/sim/time_scale"}

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert set(leaves(layout["layout"])) == set(panels), "every panel is placed, and only those"
    fg.close()
