"""The peer-state payload on ``quadswarm/<swarm>/vehicles/<id>/state``.

Version 1, 80 bytes, little-endian (struct ``<2sBB16sIQ6d``):

======  ======  ==========================================================
offset  type    field
======  ======  ==========================================================
0       2s      magic ``b"QS"``
2       u8      version (1)
3       u8      frame of the vectors: 0 = NED (local, shared origin)
4       16s     vehicle id, UTF-8, NUL padded
20      u32     sequence number (wraps)
24      u64     autopilot time stamp of the sample, microseconds
32      3 f64   p_o, the controlled point, m
56      3 f64   velocity of p_o, m/s
======  ======  ==========================================================

Anything else (wrong size, magic, version, frame, a non-finite number, or an
id that is not the one in the key) is rejected by :func:`decode`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

FORMAT = struct.Struct("<2sBB16sIQ6d")
MAGIC, VERSION, FRAME_NED = b"QS", 1, 0
SIZE = FORMAT.size


class PayloadError(ValueError):
    """Why a payload was dropped: its ``reason`` is the counter it goes to."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


@dataclass(frozen=True)
class PeerState:
    vehicle_id: str
    seq: int
    time_us: int
    position: np.ndarray  # p_o, NED, m
    velocity: np.ndarray  # m/s


def encode(vehicle_id: str, seq: int, time_us: int, position, velocity) -> bytes:
    vid = vehicle_id.encode("utf-8")
    if len(vid) > 16:
        raise ValueError("vehicle id longer than 16 bytes")
    return FORMAT.pack(MAGIC, VERSION, FRAME_NED, vid, seq & 0xFFFFFFFF, int(time_us),
                       *map(float, position), *map(float, velocity))


def decode(payload: bytes, expected_id: str | None = None) -> PeerState:
    if len(payload) != SIZE:
        raise PayloadError("bad_size")
    magic, version, frame, vid, seq, time_us, *vals = FORMAT.unpack(payload)
    if magic != MAGIC:
        raise PayloadError("bad_magic")
    if version != VERSION:
        raise PayloadError("bad_version")
    if frame != FRAME_NED:
        raise PayloadError("bad_frame")
    try:
        vehicle_id = vid.rstrip(b"\x00").decode("utf-8")
    except UnicodeDecodeError:
        raise PayloadError("bad_id") from None
    if expected_id is not None and vehicle_id != expected_id:
        raise PayloadError("id_mismatch")
    if not all(math.isfinite(v) for v in vals):
        raise PayloadError("not_finite")
    return PeerState(vehicle_id, seq, time_us, np.array(vals[0:3]), np.array(vals[3:6]))
