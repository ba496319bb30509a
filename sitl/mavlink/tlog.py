"""Telemetry logs as pymavlink writes them (``mavlogdump.py`` reads them): each frame the
SITL sent or received, after an 8-byte big-endian timestamp in microseconds."""

from __future__ import annotations

import struct


class TlogWriter:
    def __init__(self, directory, vehicle_ids, clock_s):
        """``clock_s()``: the timestamp of a frame written now, s since the epoch."""
        self._files = [open(f"{directory}/{vid}.tlog", "wb") for vid in vehicle_ids]
        self._clock_s = clock_s

    def write(self, ep, frame: bytes) -> None:
        self._files[ep.index].write(struct.pack(">Q", int(self._clock_s() * 1e6)) + frame)

    def close(self) -> None:
        for f in self._files:
            f.close()
        self._files = []
