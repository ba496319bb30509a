"""What differs between autopilots: modes, thrust semantics, loss timeouts.

- ``px4``: OFFBOARD through custom main mode 6 (bits 16-23 of custom_mode),
  Hold = AUTO.LOITER (4/3), Land = AUTO.LAND (4/6); thrust is normalised
  collective thrust 0..1; loss timeout COM_OF_LOSS_T.
- ``ardupilot``: GUIDED_NOGPS (20), Loiter (5), Land (9);
  SET_ATTITUDE_TARGET thrust is real normalised thrust only when GUID_OPTIONS
  bit 3 (value 8) is set, otherwise it is a climb-rate request: the
  companion refuses to fly then, unless allowed to set the bit. Loss timeout
  GUID_TIMEOUT (3 s default).
"""

from __future__ import annotations

from dataclasses import dataclass

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_AUTOPILOT_PX4 = 3, 12
TYPE_MASK_BODY_RATES = 128  # attitude ignored; rates and thrust used (never 64: throttle ignore)


@dataclass(frozen=True)
class AutopilotProfile:
    name: str
    autopilot_type: int  # HEARTBEAT.autopilot
    offboard: tuple  # DO_SET_MODE params 2, 3
    hold: tuple
    land: tuple
    loss_timeout_param: str
    default_loss_timeout_s: float
    thrust_param: str | None = None  # ArduPilot: GUID_OPTIONS
    thrust_bit: int = 0

    def mode_params(self, which: str) -> tuple[float, float, float]:
        main, sub = getattr(self, which)
        return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub)

    def in_offboard(self, custom_mode: int) -> bool:
        if self.name == "px4":
            return (custom_mode >> 16) & 0xFF == self.offboard[0]
        return custom_mode == self.offboard[0]

    def mode_name(self, custom_mode: int) -> str:
        if self.name == "px4":
            main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
            return {(6, 0): "OFFBOARD", (4, 3): "HOLD", (4, 6): "LAND", (4, 2): "TAKEOFF",
                    (3, 0): "POSCTL"}.get((main, 0 if main == 6 else sub), f"main {main} sub {sub}")
        return {4: "GUIDED", 20: "GUIDED_NOGPS", 5: "LOITER", 9: "LAND", 0: "STABILIZE"}.get(
            custom_mode, f"mode {custom_mode}")


PROFILES = {
    "px4": AutopilotProfile("px4", MAV_AUTOPILOT_PX4, (6, 0), (4, 3), (4, 6), "COM_OF_LOSS_T", 1.0),
    "ardupilot": AutopilotProfile("ardupilot", MAV_AUTOPILOT_ARDUPILOTMEGA, (20, 0), (5, 0), (9, 0),
                                  "GUID_TIMEOUT", 3.0, thrust_param="GUID_OPTIONS", thrust_bit=8),
}
