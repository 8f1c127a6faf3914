"""The lockstep messages in their compact binary layout (version 1, docs/reference/lockstep.md), with
the standard library's `struct`: a request read into the same dict as its JSON (so `pd_law` takes
either), an answer written. Little-endian throughout:

    header   magic "MLUA", version 1, kind (1 request, 2 answer), flags (bit 0: a name follows),
             the name's length in bytes                                      8 bytes
    request  seq, run (u64); sim_time, dt; q, qd, q_ref, qd_ref, qdd_ref (5 each); model then
             model_ref: mass (5x5, row-major), bias (5): 87 f64          704 bytes, then the name
    answer   seq (u64); u (5 f64)                                          48 bytes, then the name
"""

from __future__ import annotations

import struct

MAGIC = b"MLUA"
VERSION = 1
REQUEST, COMMAND = 1, 2
_HEADER = struct.Struct("<4sBBBB")
_REQUEST = struct.Struct("<QQ87d")
_COMMAND = struct.Struct("<Q5d")


def is_binary(data: bytes) -> bool:
    return data[:4] == MAGIC


def _open(data: bytes, kind: int, body: struct.Struct) -> str | None:
    """The controller name of a message of `kind`, its header and length checked."""
    magic, version, got, flags, name_len = _HEADER.unpack_from(data)
    if magic != MAGIC or version != VERSION or got != kind:
        raise ValueError(f"not a version {VERSION} message of kind {kind}: {data[:8]!r}")
    end = _HEADER.size + body.size
    if len(data) != end + name_len:
        raise ValueError(f"length: must be {end + name_len} bytes (got {len(data)})")
    return data[end:].decode() if flags & 1 else None


def read_request(data: bytes) -> dict:
    """A binary request, as the dict its JSON reads into."""
    controller = _open(data, REQUEST, _REQUEST)
    v = _REQUEST.unpack_from(data, _HEADER.size)
    five = [list(v[k:k + 5]) for k in range(4, 89, 5)]  # 17 rows of five: q .. qdd_ref, then the models
    req = {"seq": v[0], "run": v[1], "sim_time": v[2], "dt": v[3],
           "q": five[0], "qd": five[1], "q_ref": five[2], "qd_ref": five[3], "qdd_ref": five[4],
           "model": {"mass": five[5:10], "bias": five[10]}, "model_ref": {"mass": five[11:16], "bias": five[16]}}
    if controller is not None:
        req["controller"] = controller
    return req


def write_command(seq: int, u: list[float], controller: str | None = None) -> bytes:
    """An answer (`seq` 0: a hello) in the binary layout."""
    name = controller.encode() if controller is not None else b""
    return _HEADER.pack(MAGIC, VERSION, COMMAND, 1 if controller is not None else 0, len(name)) + \
        _COMMAND.pack(seq, *u) + name
