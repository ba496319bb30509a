"""What differs between autopilots: modes, thrust semantics, the rate-loop model.

- ``px4``: OFFBOARD through custom main mode 6 (bits 16-23 of custom_mode),
  Hold = AUTO.LOITER (4/3), Land = AUTO.LAND (4/6); thrust is normalised
  collective thrust 0..1.
- ``ardupilot``: GUIDED_NOGPS (20), Loiter (5), Land (9);
  SET_ATTITUDE_TARGET thrust is real normalised thrust only when GUID_OPTIONS
  bit 3 (value 8) is set, otherwise it is a climb-rate request: the
  companion refuses to fly then, unless allowed to set the bit.

The rate-loop model (``rate_bandwidth``, Kp of ``tau = J Kp (w_sp - w) + w x J w``)
is what :mod:`companion.control.setpoints` assumes of the autopilot's rate loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.control.setpoints import RateLoopModel
from companion.link.mavlink_codec import mavlink

# attitude ignored; body rates and thrust used (never THROTTLE_IGNORE)
TYPE_MASK_BODY_RATES = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


@dataclass(frozen=True)
class AutopilotProfile:
    name: str
    offboard: tuple  # DO_SET_MODE params 2, 3
    hold: tuple
    land: tuple
    modes: dict  # custom mode key -> name, for the log
    thrust_param: str | None = None  # ArduPilot: GUID_OPTIONS
    thrust_bit: int = 0
    rate_bandwidth: tuple = (40.0, 40.0, 15.0)  # 1/s, roll/pitch/yaw

    def mode_params(self, which: str) -> tuple[float, float, float]:
        main, sub = getattr(self, which)
        return float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)

    def _mode_key(self, custom_mode: int):
        if self.name == "px4":
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
            return main, 0 if main == self.offboard[0] else sub
        return custom_mode, 0

    def in_offboard(self, custom_mode: int) -> bool:
        return self._mode_key(custom_mode)[0] == self.offboard[0]

    def mode_name(self, custom_mode: int) -> str:
        key = self._mode_key(custom_mode)
        if key in self.modes:
            return self.modes[key]
        return f"main {key[0]} sub {key[1]}" if self.name == "px4" else f"mode {custom_mode}"

    def rate_loop_model(self, airframe) -> RateLoopModel:
        """The rate loop the setpoints are computed for, with the airframe's thrust and inertia."""
        return RateLoopModel(np.array(self.rate_bandwidth, float), airframe.max_total_thrust,
                             airframe.inertia)


PROFILES = {
    "px4": AutopilotProfile("px4", (6, 0), (4, 3), (4, 6), {
        (6, 0): "OFFBOARD", (4, 3): "HOLD", (4, 6): "LAND", (4, 2): "TAKEOFF", (3, 0): "POSCTL"}),
    "ardupilot": AutopilotProfile("ardupilot", (20, 0), (5, 0), (9, 0), {
        (4, 0): "GUIDED", (20, 0): "GUIDED_NOGPS", (5, 0): "LOITER", (9, 0): "LAND", (0, 0): "STABILIZE"},
        thrust_param="GUID_OPTIONS", thrust_bit=8),
}
