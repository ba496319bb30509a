"""MAVLink 2 message set (pymavlink's generated common dialect), one import site."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
# mavutil would load the ardupilotmega dialect (~18 MB more per process); the
# common set has every message the companion uses. Set MAVLINK_DIALECT to override.
os.environ.setdefault("MAVLINK_DIALECT", "common")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = ["mavlink", "new_codec"]


def new_codec(system_id: int, component_id: int):
    """An encoder/decoder with robust parsing (bad bytes become counted bad_data)."""
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav
