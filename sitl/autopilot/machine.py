"""The SITL autopilot's flight logic, one vehicle: modes, arming, commands,
the offboard watchdog and its failsafe, as an explicit state machine.

Pure: time (autopilot seconds) comes in, decisions and messages go out; no
I/O. MAVLink enums are pymavlink's (PX4's custom modes are not in common.xml).
It behaves like PX4 (main/sub custom modes, OFFBOARD rules, offboard loss ->
hold -> land), with the differences listed in the README.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from companion.link.mavlink_codec import mavlink

FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in flight
ON_GROUND_TARGET_M = 0.05  # a hold target this close to the ground keeps the rotors idle
TAKEOFF_REACHED_M = 0.1  # Takeoff ends (-> Hold) this close below its target altitude

# PX4 custom_mode: main mode in bits 16-23, sub mode in bits 24-31.
PX4_MAIN_POSCTL, PX4_MAIN_AUTO, PX4_MAIN_OFFBOARD = 3, 4, 6
PX4_AUTO_TAKEOFF, PX4_AUTO_LOITER, PX4_AUTO_LAND = 2, 3, 6


class Mode(Enum):
    HOLD = (PX4_MAIN_AUTO, PX4_AUTO_LOITER)
    TAKEOFF = (PX4_MAIN_AUTO, PX4_AUTO_TAKEOFF)
    LAND = (PX4_MAIN_AUTO, PX4_AUTO_LAND)
    OFFBOARD = (PX4_MAIN_OFFBOARD, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def label(self) -> str:
        return {"HOLD": "Hold", "TAKEOFF": "Takeoff", "LAND": "Land", "OFFBOARD": "Offboard"}[self.name]

    @classmethod
    def from_px4(cls, main: int, sub: int):
        for m in cls:
            if m.value[0] == main and (m.value[1] == sub or main == PX4_MAIN_OFFBOARD):
                return m
        return None


@dataclass(frozen=True)
class Setpoint:
    """An accepted SET_ATTITUDE_TARGET: body rates (rad/s) or an attitude, and thrust 0..1."""

    time: float
    rates: np.ndarray | None
    attitude: np.ndarray | None  # quaternion [w, x, y, z] body -> NED
    thrust: float


@dataclass(frozen=True)
class Output:
    """What the vehicle should do now: ``idle`` (rotors stopped), ``rates``,
    ``attitude`` (from the offboard setpoint) or ``position`` (hold/land/takeoff
    around ``target`` NED with vertical speed ``climb_rate``, m/s, up positive)."""

    kind: str
    setpoint: Setpoint | None = None
    target: np.ndarray | None = None
    climb_rate: float = 0.0


@dataclass
class Params:
    offboard_loss_timeout_s: float = 0.5  # COM_OF_LOSS_T
    failsafe_hold_s: float = 5.0  # hold this long after offboard loss, then land
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    takeoff_speed_m_s: float = 1.0
    disarm_after_land_s: float = 2.0  # COM_DISARM_LAND


@dataclass
class Autopilot:
    params: Params = field(default_factory=Params)
    armed: bool = False
    mode: Mode = Mode.HOLD
    landed: bool = True
    setpoint: Setpoint | None = None
    failsafe: str | None = None
    _setpoint_times: deque = field(default_factory=lambda: deque(maxlen=64))
    _target: np.ndarray | None = None
    _mode_since: float = 0.0
    _landed_since: float | None = 0.0
    _messages: list = field(default_factory=list)

    # -- inputs -----------------------------------------------------------
    def take_messages(self) -> list[tuple[int, str]]:
        """STATUSTEXTs (severity, text) produced since the last call."""
        out, self._messages = self._messages, []
        return out

    def on_setpoint(self, sp: Setpoint) -> None:
        self.setpoint = sp
        self._setpoint_times.append(sp.time)

    def stream_rate_hz(self, t: float) -> float:
        """Setpoints per second over the last second of autopilot time."""
        recent = [s for s in self._setpoint_times if t - s <= 1.0]
        if len(recent) < 2 or t - recent[-1] > self.params.offboard_loss_timeout_s:
            return 0.0
        return (len(recent) - 1) / max(recent[-1] - recent[0], 1e-9)

    def command(self, t: float, cmd: int, p: list[float], position: np.ndarray) -> int:
        """COMMAND_LONG/COMMAND_INT flight commands; returns a MAV_RESULT."""
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._arm(t, p[0] >= 0.5, int(round(p[1])) == FORCE_DISARM_MAGIC, position)
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            if not int(p[0]) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_UNSUPPORTED
            mode = Mode.from_px4(int(p[1]), int(p[2]))
            if mode is None:
                return mavlink.MAV_RESULT_UNSUPPORTED
            return self.set_mode(t, mode, position)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                self._say(mavlink.MAV_SEVERITY_WARNING, "Takeoff denied: disarmed")
                return mavlink.MAV_RESULT_DENIED
            return self.set_mode(t, Mode.TAKEOFF, position)
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return self.set_mode(t, Mode.LAND, position)
        return mavlink.MAV_RESULT_UNSUPPORTED

    def set_mode(self, t: float, mode: Mode, position: np.ndarray, reason: str = "") -> int:
        if mode is Mode.OFFBOARD and self.stream_rate_hz(t) <= 2.0:
            self._say(mavlink.MAV_SEVERITY_WARNING, "Switching to Offboard denied: no setpoint stream above 2 Hz")
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is self.mode:
            return mavlink.MAV_RESULT_ACCEPTED
        self.mode = mode
        self._mode_since = t
        if mode is Mode.OFFBOARD:
            self.failsafe = None
        self._target = np.array(position, float)
        if mode is Mode.TAKEOFF:
            self._target[2] = min(position[2], 0.0) - self.params.takeoff_alt_m
        self._say(mavlink.MAV_SEVERITY_INFO, f"Mode changed to {mode.label}{reason}")
        return mavlink.MAV_RESULT_ACCEPTED

    def _arm(self, t: float, arm: bool, force: bool, position) -> int:
        if arm:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if self.mode is Mode.OFFBOARD and self.stream_rate_hz(t) <= 2.0:
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard setpoint stream")
                return mavlink.MAV_RESULT_DENIED
            self.armed = True
            self._target = np.array(position, float)
            self._say(mavlink.MAV_SEVERITY_INFO, "Armed")
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self._say(mavlink.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return mavlink.MAV_RESULT_DENIED
        self._disarm("Disarmed")
        return mavlink.MAV_RESULT_ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._say(mavlink.MAV_SEVERITY_INFO, why)

    def _say(self, severity: int, text: str) -> None:
        self._messages.append((severity, text[:50]))

    # -- the loop ---------------------------------------------------------
    def update(self, t: float, position: np.ndarray, landed: bool) -> Output:
        """Advance the logic to time t; ``landed`` comes from the vehicle."""
        self.landed = landed
        if landed:
            self._landed_since = t if self._landed_since is None else self._landed_since
        else:
            self._landed_since = None
        if not self.armed:
            return Output("idle")
        p = self.params
        if self.mode is Mode.OFFBOARD:
            sp = self.setpoint
            if sp is None or t - sp.time > p.offboard_loss_timeout_s:
                self.failsafe = "offboard"
                self.set_mode(t, Mode.HOLD, position, " (failsafe: offboard lost)")
                self._say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: offboard signal lost, holding")
            elif sp.rates is not None:
                return Output("rates", sp)
            else:
                return Output("attitude", sp)
        if self.mode is Mode.HOLD and self.failsafe == "offboard" and t - self._mode_since >= p.failsafe_hold_s:
            self.set_mode(t, Mode.LAND, position, " (failsafe)")
            self._say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: landing")
        if self.mode is Mode.TAKEOFF and position[2] <= self._target[2] + TAKEOFF_REACHED_M:
            self.set_mode(t, Mode.HOLD, position)
        if self.mode is Mode.LAND:
            if landed and self._landed_since is not None and t - self._landed_since >= p.disarm_after_land_s:
                self._disarm("Landing detected, disarmed")
                return Output("idle")
            target = np.array([self._target[0], self._target[1], position[2]])
            return Output("position", target=target, climb_rate=-p.land_speed_m_s)
        if self.mode is Mode.TAKEOFF:
            return Output("position", target=self._target, climb_rate=p.takeoff_speed_m_s)
        if landed and self._target[2] >= -ON_GROUND_TARGET_M:  # holding on the ground: stay idle-armed
            return Output("idle")
        return Output("position", target=self._target)

    @property
    def base_mode(self) -> int:
        return mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)

    def landed_state(self) -> int:
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.armed and self.mode is Mode.LAND:
            return mavlink.MAV_LANDED_STATE_LANDING
        if self.armed and self.mode is Mode.TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        return mavlink.MAV_LANDED_STATE_IN_AIR

