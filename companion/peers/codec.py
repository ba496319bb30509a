"""The peer-state payload on ``quadswarm/<swarm>/vehicles/<id>/state``.

Version 2, 81 bytes, little-endian (struct ``<2sBB16sIQ6dB``); version 1 (80
bytes, ``<2sBB16sIQ6d``, the same without the last byte) is still decoded, its
stamp taken as the sender's autopilot time:

======  ======  ==========================================================
offset  type    field
======  ======  ==========================================================
0       2s      magic ``b"QS"``
2       u8      version (2; 1 is still read)
3       u8      frame of the vectors: 0 = NED (local, shared origin)
4       16s     vehicle id, UTF-8, NUL padded
20      u32     sequence number (wraps)
24      u64     time stamp of the sample, microseconds, in the time base below
32      3 f64   p_o, the controlled point, m
56      3 f64   velocity of p_o, m/s
80      u8      time base of the stamp: 0 = the sender's autopilot time (since
                its boot), 1 = UNIX time (from its autopilot's SYSTEM_TIME,
                :mod:`companion.peers.clock`); version 2 only
======  ======  ==========================================================

Anything else (wrong size for its version, magic, version, frame, time base, a
non-finite number, or an id that is not the one in the key) is rejected by
:func:`decode`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from companion.peers.clock import AUTOPILOT, BASE_NAMES

FORMAT = struct.Struct("<2sBB16sIQ6dB")
FORMAT_V1 = struct.Struct("<2sBB16sIQ6d")
MAGIC, VERSION, FRAME_NED = b"QS", 2, 0
SIZE, SIZE_V1 = FORMAT.size, FORMAT_V1.size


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
    time_base: int = AUTOPILOT  # companion.peers.clock: AUTOPILOT or UNIX


def encode(vehicle_id: str, seq: int, time_us: int, position, velocity, time_base: int = AUTOPILOT) -> bytes:
    vid = vehicle_id.encode("utf-8")
    if len(vid) > 16:
        raise ValueError("vehicle id longer than 16 bytes")
    return FORMAT.pack(MAGIC, VERSION, FRAME_NED, vid, seq & 0xFFFFFFFF, int(time_us),
                       *map(float, position), *map(float, velocity), int(time_base))


def decode(payload: bytes, expected_id: str | None = None) -> PeerState:
    if len(payload) < 3 or payload[0:2] != MAGIC:
        raise PayloadError("bad_size" if len(payload) not in (SIZE, SIZE_V1) else "bad_magic")
    version = payload[2]
    if version not in (1, VERSION):
        raise PayloadError("bad_version")
    if len(payload) != (SIZE if version == VERSION else SIZE_V1):
        raise PayloadError("bad_size")
    if version == VERSION:
        magic, version, frame, vid, seq, time_us, *vals, time_base = FORMAT.unpack(payload)
        if time_base not in BASE_NAMES:
            raise PayloadError("bad_time_base")
    else:
        magic, version, frame, vid, seq, time_us, *vals = FORMAT_V1.unpack(payload)
        time_base = AUTOPILOT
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
    return PeerState(vehicle_id, seq, time_us, np.array(vals[0:3]), np.array(vals[3:6]), time_base)
