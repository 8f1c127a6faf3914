"""`convert FILE.tlog FILE.mcap`: a MAVLink telemetry log as MCAP, read back with Python's `mcap`
and compared message for message with pymavlink's reading of the same tlog: one the server wrote
while a ground station flew it, and one pymavlink itself wrote as an ArduPilot vehicle and its
ground station would (MAVLink 1 and 2, a signed frame, garbage between records)."""

from __future__ import annotations

import json
import struct
import subprocess
from collections import Counter

import jsonschema
from conftest import BINARY, metric
from mavlink_helpers import collect, command, free_udp_port
from mcap.reader import make_reader
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as apm


def convert(tlog, mcap) -> str:
    r = subprocess.run([str(BINARY), "convert", str(tlog), str(mcap)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout.strip()


def mcap_messages(path, prefix: str = "") -> list[tuple[str, int, dict]]:
    """(topic, log time ns, message) of every message on a topic starting with `prefix`, each
    checked against its channel's schema."""
    out, validators = [], {}
    with open(path, "rb") as f:
        for schema, channel, m in make_reader(f).iter_messages(log_time_order=False):
            if not channel.topic.startswith(prefix):
                continue
            assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
            if channel.topic not in validators:
                validators[channel.topic] = jsonschema.Draft202012Validator(json.loads(schema.data))
            body = json.loads(m.data)
            validators[channel.topic].validate(body)
            out.append((channel.topic, m.log_time, body))
    return out


def pymavlink_messages(path) -> list:
    # The suite's dialect (pymavlink's `all`, a superset of ArduPilot's). A `dialect=` here would
    # switch pymavlink's global dialect for every test after this one.
    log = mavutil.mavlink_connection(str(path))
    frames = []
    while (m := log.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            frames.append(m)
    return frames


def same(mcap_msgs, frames) -> None:
    """Message for message: the same order, headers, times (µs) and names (a message pymavlink's
    dialect does not know, `UNKNOWN_<id>`, by its id)."""
    assert len(mcap_msgs) == len(frames)
    for (topic, ns, body), m in zip(mcap_msgs, frames, strict=True):
        if m.get_type().startswith("UNKNOWN_"):  # pymavlink keeps only the bytes: a v2 header
            b = m.get_msgbuf()
            header = (b[5], b[6], b[4], int.from_bytes(b[7:10], "little"))
        else:
            header = (m.get_srcSystem(), m.get_srcComponent(), m.get_seq(), m.get_msgId())
        assert body["header"] == dict(zip(("system_id", "component_id", "sequence", "message_id"), header))
        assert ns == round(m._timestamp * 1e6) * 1000
        if not m.get_type().startswith("UNKNOWN_"):
            assert topic == f"/mavlink/{m.get_srcSystem()}/{m.get_type()}" and body["message"]["type"] == m.get_type()


def test_a_tlog_the_server_wrote_converts_message_for_message(serve, tmp_path):
    tlog, mcap = tmp_path / "flight.tlog", tmp_path / "flight.mcap"
    gcs_port, srv_port = free_udp_port(), free_udp_port()
    srv = serve("--mavlink-listen", f"127.0.0.1:{srv_port}", "--mavlink-output", f"127.0.0.1:{gcs_port}",
                "--mavlink-tlog", str(tlog), mavlink=True)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    collect(gcs, 1.5)
    command(gcs, 2, apm.MAV_CMD_REQUEST_MESSAGE, apm.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    srv.stop()
    line = convert(tlog, mcap)
    frames = pymavlink_messages(tlog)
    msgs = mcap_messages(mcap)
    assert line.startswith(f"converted {len(frames)} messages on ") and "0 frames undecoded, 0 bytes skipped" in line
    same(msgs, frames)
    assert {t for t, _, _ in msgs} >= {f"/mavlink/{i}/GLOBAL_POSITION_INT" for i in range(1, 5)}
    for (topic, _, body), m in zip(msgs, frames, strict=True):
        if m.get_type() == "GLOBAL_POSITION_INT":
            assert (body["message"]["lat"], body["message"]["lon"], body["message"]["relative_alt"]) == \
                (m.lat, m.lon, m.relative_alt)
        if m.get_type() == "COMMAND_LONG":
            assert body["message"]["command"]["type"] == "MAV_CMD_REQUEST_MESSAGE" and body["header"]["system_id"] == 255
    assert any(t == "/mavlink/2/AUTOPILOT_VERSION" for t, _, _ in msgs), "the answer to the ground station"


def test_a_served_recording_holds_every_frame_the_tlog_has_in_sim_time(serve, tmp_path):
    """`serve --record` with MAVLink on: the frames sent and received are in the recording, on the
    topics `convert` makes of the tlog, message for message and in the same order, at sim time."""
    tlog, rec, converted = tmp_path / "flight.tlog", tmp_path / "served.mcap", tmp_path / "flight.mcap"
    gcs_port, srv_port = free_udp_port(), free_udp_port()
    srv = serve("--mavlink-listen", f"127.0.0.1:{srv_port}", "--mavlink-output", f"127.0.0.1:{gcs_port}",
                "--mavlink-tlog", str(tlog), "--record", str(rec), mavlink=True)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    collect(gcs, 1.5)
    command(gcs, 2, apm.MAV_CMD_REQUEST_MESSAGE, apm.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    collect(gcs, 0.5)
    assert metric(srv, "mluas_record_frames_total") > 200
    srv.stop()
    convert(tlog, converted)
    want = [(t, body) for t, _, body in mcap_messages(converted)]
    recorded = mcap_messages(rec, "/mavlink/")
    got = [(t, body) for t, _, body in recorded]
    # The tlog and the recording each get a frame in the same call; at the stop one of them closes
    # first, so the longer one may hold a few more at its end.
    n = min(len(got), len(want))
    assert n > 200 and max(len(got), len(want)) - n <= 0.02 * n, (len(got), len(want))
    assert got[:n] == want[:n]
    topics = {t for t, _ in got}
    assert {"/mavlink/255/COMMAND_LONG", "/mavlink/2/AUTOPILOT_VERSION"} <= topics
    assert {f"/mavlink/{i}/HEARTBEAT" for i in range(1, 5)} <= topics
    with rec.open("rb") as f:
        chain = [m.log_time for _, _, m in make_reader(f).iter_messages(topics=["/chain/state"])]
    times = [ns for _, ns, _ in recorded]
    assert times == sorted(times) and 0 <= times[0] and times[-1] <= chain[-1], "sim time, as the samples"
    assert times[-1] - times[0] > 1.5e9, "spread over the run, not stamped at its end"


def test_a_tlog_pymavlink_wrote_as_an_ardupilot_vehicle_converts_with_garbage_skipped(tmp_path):
    tlog, mcap = tmp_path / "ardupilot.tlog", tmp_path / "ardupilot.mcap"
    v2 = apm.MAVLink(None, srcSystem=1, srcComponent=1)
    v1 = apm.MAVLink(None, srcSystem=7, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    signed = apm.MAVLink(None, srcSystem=3, srcComponent=1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.link_id, signed.signing.timestamp, signed.signing.sign_outgoing = 1, 1, True
    frames = [
        v2.heartbeat_encode(apm.MAV_TYPE_QUADROTOR, apm.MAV_AUTOPILOT_ARDUPILOTMEGA, 81, 4, apm.MAV_STATE_ACTIVE),
        v2.attitude_encode(1000, 0.1, -0.2, 1.5, 0.01, 0.02, 0.03),
        v2.gps_raw_int_encode(2000, 3, 473977420, 85455940, 488000, 100, 100, 500, 0, 12),
        v2.statustext_encode(apm.MAV_SEVERITY_INFO, b"EKF3 IMU0 is using GPS"),
        v1.heartbeat_encode(apm.MAV_TYPE_GCS, apm.MAV_AUTOPILOT_INVALID, 0, 0, 0),
        signed.sys_status_encode(0, 0, 0, 500, 12000, -1, 80, 0, 0, 0, 0, 0, 0),
    ]
    unknown_enum = v2.command_long_encode(1, 1, 65000, 0, 0, 0, 0, 0, 0, 0, 0)  # no such MAV_CMD
    t0 = 1_760_000_000_000_000
    clean, dirty = tmp_path / "clean.tlog", tlog
    with open(clean, "wb") as c, open(dirty, "wb") as d:
        for k, msg in enumerate(frames):
            record = struct.pack(">Q", t0 + 20_000 * k) + msg.pack(v1 if k == 4 else signed if k == 5 else v2)
            c.write(record)
            d.write(record)
            if k == 2:  # between records: what a torn write or a bad link leaves
                d.write(b"\x00garbage\x13" + struct.pack(">Q", t0) + unknown_enum.pack(v2))
    got = pymavlink_messages(clean)  # pymavlink's reader does not resync past garbage in a tlog
    assert [m.get_type() for m in got] == ["HEARTBEAT", "ATTITUDE", "GPS_RAW_INT", "STATUSTEXT", "HEARTBEAT",
                                            "SYS_STATUS"]
    assert convert(clean, tmp_path / "clean.mcap").startswith("converted 6 messages on 6 topics (0 frames")
    same(mcap_messages(tmp_path / "clean.mcap"), got)
    line = convert(dirty, mcap)
    assert "6 messages on 6 topics (1 frames undecoded, 9 bytes skipped)" in line, line
    msgs = mcap_messages(mcap)
    same(msgs, got)
    by_type = {b["message"]["type"] + str(b["header"]["system_id"]): b["message"] for _, _, b in msgs}
    assert by_type["ATTITUDE1"]["yaw"] == got[1].yaw and by_type["GPS_RAW_INT1"]["lat"] == 473977420
    assert by_type["HEARTBEAT1"]["autopilot"]["type"] == "MAV_AUTOPILOT_ARDUPILOTMEGA"
    assert Counter(t for t, _, _ in msgs)["/mavlink/7/HEARTBEAT"] == 1, "the MAVLink 1 frame"


def test_a_file_that_is_not_there_or_not_a_tlog_is_refused_clearly(tmp_path):
    r = subprocess.run([str(BINARY), "convert", str(tmp_path / "none.tlog"), str(tmp_path / "x.mcap")],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "none.tlog" in r.stderr, r.stderr
    junk = tmp_path / "junk.tlog"
    junk.write_bytes(bytes(range(256)) * 4)
    line = convert(junk, tmp_path / "junk.mcap")
    assert line.startswith("converted 0 messages on 0 topics"), line
    assert mcap_messages(tmp_path / "junk.mcap") == []
