"""MAVLink helpers shared by the tests: a server with a fresh ground-station port, collecting frames,
status texts put back together, and commands with their ACKs."""

from __future__ import annotations

import hashlib
import os
import socket
import time

os.environ.setdefault("MAVLINK20", "1")  # pymavlink speaks MAVLink 2 from its first frame
from pymavlink import mavutil  # noqa: E402


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def mserve(serve, *args):
    """A server sending MAVLink to a fresh ground-station port; returns (server, gcs connection, server port)."""
    gcs_port, srv_port = free_udp_port(), free_udp_port()
    srv = serve(*args, "--mavlink-listen", f"127.0.0.1:{srv_port}", "--mavlink-output", f"127.0.0.1:{gcs_port}",
                mavlink=True)
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    return srv, gcs, srv_port


def collect(gcs, seconds: float, types=None) -> list:
    out, until = [], time.monotonic() + seconds
    while time.monotonic() < until:
        m = gcs.recv_match(type=types, blocking=True, timeout=0.2)
        if m is not None and m.get_type() != "BAD_DATA":
            out.append(m)
    return out


def drain(gcs) -> None:
    """Reads and drops what is waiting (telemetry queued while the test looked elsewhere), so that
    the next answer is not behind it, nor lost to a full socket buffer."""
    while gcs.recv_match(blocking=False) is not None:
        pass


def statustexts(got: list) -> list[str]:
    """The text of every STATUSTEXT in `got`, chunked ones (MAVLink 2 `id`, `chunk_seq`) put back
    together as MAVProxy does: a chunk shorter than 50 characters is the last."""
    out, pending = [], {}
    for m in got:
        if m.get_type() != "STATUSTEXT":
            continue
        if m.id == 0:
            out.append(m.text)
            continue
        parts = pending.setdefault((m.get_srcSystem(), m.id), {})
        parts[m.chunk_seq] = m.text
        if len(m.text) < 50:
            assert sorted(parts) == list(range(len(parts))), f"chunks lost: {sorted(parts)}"
            out.append("".join(parts[k] for k in sorted(parts)))
    return out


def command(gcs, sysid: int, cmd: int, *params: float, replies: list | None = None) -> list:
    """Sends a COMMAND_LONG; returns its ACKs, and appends everything else received to `replies`."""
    p = list(params) + [0.0] * (7 - len(params))
    gcs.mav.command_long_send(sysid, 1, cmd, 0, *p)
    got = collect(gcs, 0.8)
    if replies is not None:
        replies.extend(m for m in got if m.get_type() != "COMMAND_ACK")
    return [m for m in got if m.get_type() == "COMMAND_ACK" and m.command == cmd]


def signed_gcs(gcs_port: int, passphrase: str | None):
    """A ground station on `gcs_port` signing with the key of `passphrase` (SHA-256, as MAVProxy), if any."""
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=255, source_component=190)
    if passphrase is not None:
        gcs.setup_signing(hashlib.sha256(passphrase.encode()).digest(), sign_outgoing=True)
    return gcs


def wait_type(gcs, t: str, timeout: float = 2.0, **fields):
    until = time.monotonic() + timeout
    while time.monotonic() < until:
        m = gcs.recv_match(type=t, blocking=True, timeout=0.2)
        if m is not None and all(getattr(m, k) == v for k, v in fields.items()):
            return m
    raise AssertionError(f"no {t} {fields}")


def download(gcs, sysid: int) -> list:
    gcs.mav.mission_request_list_send(sysid, 1)
    n = wait_type(gcs, "MISSION_COUNT").count
    items = []
    for seq in range(n):
        gcs.mav.mission_request_int_send(sysid, 1, seq)
        items.append(wait_type(gcs, "MISSION_ITEM_INT", seq=seq))
    return items
