"""The SITL autopilot's flight logic, one vehicle: modes, arming, commands,
the offboard watchdog and its failsafe, as an explicit state machine.

Pure: time (autopilot seconds) comes in, decisions and messages go out; no
I/O. MAVLink enums are pymavlink's (PX4's custom modes are not in common.xml).
It behaves like PX4 v1.15 (main/sub custom modes; OFFBOARD accepted while
disarmed, arming refused without a setpoint within COM_OF_LOSS_T; not ready to arm until the
estimator is; offboard loss after COM_OF_LOSS_T -> the COM_OBL_RC_ACT action,
which without RC falls back to Land; the battery failsafe of BAT_LOW_THR, BAT_CRIT_THR,
BAT_EMERGEN_THR and COM_LOW_BAT_ACT, after COM_FAIL_ACT_T in Hold: :mod:`sitl.autopilot.battery`;
AUTO.RTL, AUTO.MISSION, goto and take-off altitudes in :mod:`sitl.autopilot.navigator`; a forced disarm in
flight, ARM_DISARM param2 21196, stops the rotors).
STATUSTEXTs carry PX4's own texts;
events PX4 does not announce (mode changes, failsafes) are events for the
runner only, never sent (``wire`` False). :mod:`sitl.autopilot.ardupilot`
derives ArduCopter's personality from this machine.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from companion.lib.mavlink.codec import mavlink
from sitl.autopilot.battery import BAT_CRITICAL, BAT_NONE, LOW_BAT_WARNING, Px4Battery
from sitl.autopilot.nav_commands import px4_command
from sitl.autopilot.navigator import Navigator
from sitl.autopilot.setpoints import WANT_TAKEOFF_FRESH_S, TakeoffRamp, offboard_target, position_target
from sitl.autopilot.types import (PX4_AUTO_LAND, PX4_AUTO_LOITER, PX4_AUTO_TAKEOFF, PX4_MAIN_AUTO,  # noqa: F401
                                  PX4_MAIN_OFFBOARD, PX4_MAIN_POSCTL, Mode, Output, Setpoint, param_int)

HEALTH_DENIED = "Arming denied: Resolve system health failures first"  # PX4 Commander.cpp

FORCE_DISARM_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: disarm even in flight
ON_GROUND_TARGET_M = 0.05  # a hold target this close to the ground keeps the rotors idle
TAKEOFF_REACHED_M = 0.1  # Takeoff ends (-> Hold) this close below its target altitude

# COM_OBL_RC_ACT: 0 Position, 1 Altitude, 2 Manual (no RC here: each falls back to Land),
# 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm.
OBL_HOLD, OBL_TERMINATE, OBL_DISARM = 5, 6, 7


@dataclass
class Params:
    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T (PX4 default)
    offboard_loss_action: int = 0  # COM_OBL_RC_ACT (PX4 default: Position, without RC -> Land)
    ready_after_s: float = 0.0  # the estimator converges this long after boot (PX4 SIH: ~40 s)
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    takeoff_speed_m_s: float = 1.0
    disarm_after_land_s: float = 2.0  # COM_DISARM_LAND
    bat_low_thr: float = 0.15  # BAT_LOW_THR: state of charge of the low warning
    bat_crit_thr: float = 0.07  # BAT_CRIT_THR
    bat_emergen_thr: float = 0.05  # BAT_EMERGEN_THR
    low_bat_action: int = LOW_BAT_WARNING  # COM_LOW_BAT_ACT (PX4's default 0)
    fail_act_delay_s: float = 5.0  # COM_FAIL_ACT_T: Hold this long before a failsafe's Land
    spoolup_time_s: float = 1.0  # COM_SPOOLUP_TIME: armed this long before a take-off may start
    takeoff_ramp_s: float = 3.0  # MPC_TKO_RAMP_T: the offboard take-off's velocity ramp
    land_alt3_m: float = 1.0  # MPC_LAND_ALT3: below it (by the distance sensor SIH has) Land crawls
    land_crawl_m_s: float = 0.3  # MPC_LAND_CRWL
    land_detect_s: float = 1.0  # LNDMC_TRIG_TIME: the land detector's three stages, each a third of it


@dataclass
class Autopilot(Px4Battery):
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
    battery: object | None = None  # the last BatteryReading (sitl.vehicle.battery)
    battery_warning: int = BAT_NONE  # only rises while armed, as PX4's
    _battery_warning_at_arming: int = BAT_NONE
    _battery_action: tuple | None = None  # (due time, mode) of the failsafe action after Hold
    _user_mode: Mode | None = None  # the mode a battery failsafe took the vehicle out of
    _takeoff: TakeoffRamp = field(default_factory=TakeoffRamp)  # PX4's offboard smooth take-off
    nav: Navigator = field(default_factory=Navigator)  # goto, Return, the mission (sitl.autopilot.navigator)

    # -- inputs -----------------------------------------------------------
    def take_messages(self) -> list[tuple[int, str, bool]]:
        """(severity, text, wire) produced since the last call: ``wire`` ones go out
        as STATUSTEXT; the others are events for the runner only."""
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

    def offboard_signal(self, t: float) -> bool:
        """PX4 v1.15's offboard signal (offboardCheck): a setpoint within COM_OF_LOSS_T."""
        return self.setpoint is not None and t - self.setpoint.time <= self.params.offboard_loss_timeout_s

    def ready(self, t: float) -> bool:
        """The estimator has converged: preflight checks pass (PX4: pre_flight_checks_pass)."""
        return t >= self.params.ready_after_s

    def can_arm(self, t: float) -> bool:
        """PX4's pre_flight_checks_pass: the estimator, and in OFFBOARD the offboard signal."""
        return (self.ready(t) and not (self.mode is Mode.OFFBOARD and not self.offboard_signal(t))
                and self.battery_warning < BAT_CRITICAL)  # critical battery: arming denied in every mode

    def system_status(self, t: float) -> int:
        """HEARTBEAT system_status as PX4 sends it (streams/HEARTBEAT.hpp)."""
        if self.armed:
            return mavlink.MAV_STATE_CRITICAL if self.failsafe else mavlink.MAV_STATE_ACTIVE
        return mavlink.MAV_STATE_STANDBY if self.can_arm(t) else mavlink.MAV_STATE_UNINIT

    def command(self, t: float, cmd: int, p: list[float], position: np.ndarray) -> int:
        """COMMAND_LONG/COMMAND_INT flight commands; returns a MAV_RESULT. NaN means
        unused; a required parameter that is NaN or out of range is DENIED."""
        if cmd == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            action = param_int(p[0])
            if action not in (0, 1):
                self._say(mavlink.MAV_SEVERITY_CRITICAL, f"Unsupported ARM_DISARM param: {p[0]:.3f}")
                return mavlink.MAV_RESULT_DENIED
            return self._arm(t, action == 1, param_int(p[1]) == FORCE_DISARM_MAGIC, position)
        if cmd == mavlink.MAV_CMD_DO_SET_MODE:
            base, main, sub = param_int(p[0]), param_int(p[1]), param_int(p[2], 0)
            if base is None or main is None:
                return mavlink.MAV_RESULT_DENIED
            if not base & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                return mavlink.MAV_RESULT_UNSUPPORTED
            mode = Mode.from_px4(main, sub)
            if mode is None:
                return mavlink.MAV_RESULT_UNSUPPORTED
            if mode is Mode.POSCTL and self.armed:  # needs manual control: none here
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            return self.set_mode(t, mode, position)
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            return self.set_mode(t, Mode.LAND, position)
        result = self.NAV_COMMANDS(self, t, cmd, p, position)  # take-off, goto, Return, mission, home, speed
        return mavlink.MAV_RESULT_UNSUPPORTED if result is None else result

    def set_mode(self, t: float, mode: Mode, position: np.ndarray, reason: str = "") -> int:
        # PX4 allows any mode change while disarmed (UserModeIntention::change); armed,
        # OFFBOARD needs the offboard signal
        if mode is Mode.OFFBOARD and self.armed and not self.offboard_signal(t):
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is Mode.MISSION and not self.nav.items:  # PX4: no valid mission, the mode cannot run
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is self.mode:
            return mavlink.MAV_RESULT_ACCEPTED
        self.mode = mode
        self._mode_since = t
        self.nav.enter(self, mode, position)
        if mode is Mode.OFFBOARD:
            self.failsafe = None
        self._target = np.array(position, float)
        if mode is Mode.TAKEOFF:
            self._target[2] = min(position[2], 0.0) - self.params.takeoff_alt_m
            self.nav.take_off(position, self._target, self.landed, self.params.land_speed_m_s)  # PX4's trajectory
        self._say(mavlink.MAV_SEVERITY_INFO, f"Mode changed to {mode.label}{reason}", wire=False)
        return mavlink.MAV_RESULT_ACCEPTED

    def _arm(self, t: float, arm: bool, force: bool, position) -> int:
        if arm:
            if self.armed:
                return mavlink.MAV_RESULT_ACCEPTED
            if not self.can_arm(t):
                self._say(mavlink.MAV_SEVERITY_CRITICAL, HEALTH_DENIED)
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
            self.armed, self._landed_since = True, t  # the auto-disarm's landed timer restarts (PX4)
            self.nav.on_arm(position)
            self._takeoff = TakeoffRamp(armed_at=t)  # the rotors spool up from now
            self._battery_warning_at_arming = self.battery_warning
            self._target = np.array(position, float)
            self._say(mavlink.MAV_SEVERITY_INFO, "Armed by external command")
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.armed:
            return mavlink.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        self._disarm("Disarmed by external command")
        return mavlink.MAV_RESULT_ACCEPTED

    def _disarm(self, why: str) -> None:
        self.armed = False
        self._say(mavlink.MAV_SEVERITY_INFO, why)

    def _say(self, severity: int, text: str, wire: bool = True) -> None:
        self._messages.append((severity, text, wire))

    # -- the loop ---------------------------------------------------------
    def _offboard_lost(self, t: float, position) -> None:
        """COM_OF_LOSS_T passed without a setpoint: the COM_OBL_RC_ACT action (PX4 sends
        no STATUSTEXT for it; the runner hears it as an event)."""
        self.failsafe = "offboard"
        self._say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: offboard signal lost", wire=False)
        action = self.params.offboard_loss_action
        if action == OBL_HOLD:
            self.set_mode(t, Mode.HOLD, position, " (failsafe: offboard lost)")
        elif action == OBL_TERMINATE:
            self.armed = False
            self._say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: flight termination", wire=False)
        elif action == OBL_DISARM:
            self._disarm("Disarmed by failsafe")
        elif action <= 2:  # Position/Altitude/Manual: the mode shows (POSCTL), without RC it descends
            self.set_mode(t, Mode.POSCTL, position, " (failsafe: offboard lost)")
            self._say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: landing", wire=False)
        else:  # Return, Land
            self.set_mode(t, Mode.RTL if action == 3 else Mode.LAND, position, " (failsafe: offboard lost)")
            self._say(mavlink.MAV_SEVERITY_CRITICAL, "Failsafe: landing", wire=False)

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
                self._offboard_lost(t, position)
                if not self.armed:
                    return Output("idle")
            elif sp.target is not None:  # SET_POSITION_TARGET_*: PX4's position controller
                return offboard_target(self._takeoff, t, sp.target, position, self.armed, landed,
                                       t - sp.time < WANT_TAKEOFF_FRESH_S, p.spoolup_time_s, p.takeoff_ramp_s)
            elif sp.rates is not None:
                return Output("rates", sp)
            else:
                return Output("attitude", sp)
        out = self.nav.update(self, t, np.asarray(position, float), landed)
        if out is not None:
            return out
        if self.mode is Mode.TAKEOFF and (self.nav.task == "takeoff"
                                          or position[2] <= self._target[2] + TAKEOFF_REACHED_M):
            goal = self._target.copy()
            self.set_mode(t, Mode.HOLD, position)
            self._target = goal  # PX4: Loiter at the take-off's altitude
        if self.mode in (Mode.LAND, Mode.POSCTL, Mode.RTL) or self.nav.landing:  # Return's last stage: Land
            if landed and self._landed_since is not None \
                    and t - self._landed_since >= p.disarm_after_land_s + p.land_detect_s:
                self._say(mavlink.MAV_SEVERITY_INFO, "Landing detected")
                self._disarm("Disarmed by landing")
                if self.failsafe in ("offboard", "battery"):  # the failsafe clears: PX4 is back in the user's mode
                    user = Mode.OFFBOARD if self.failsafe == "offboard" else (self._user_mode or self.mode)
                    self.mode, self.failsafe = user, None
                return Output("idle")
            target = np.array([self._target[0], self._target[1], position[2]])
            low = self.nav.home_or(position)[2] - position[2] <= p.land_alt3_m
            return Output("position", target=target, climb_rate=-(p.land_crawl_m_s if low else p.land_speed_m_s))
        if self.mode is Mode.TAKEOFF:
            return Output("position", target=self._target, climb_rate=p.takeoff_speed_m_s)
        if landed and self._target[2] >= -ON_GROUND_TARGET_M:  # holding on the ground: stay idle-armed
            return Output("idle")
        return Output("position", target=self._target)

    AUTOPILOT_TYPE = mavlink.MAV_AUTOPILOT_PX4
    position_target = staticmethod(position_target)  # the modes' one entry to the position controller
    NAV_COMMANDS = staticmethod(px4_command)
    RTL_MODE, MISSION_MODE = Mode.RTL, Mode.MISSION

    @property
    def offboard(self) -> bool:
        """Armed and flown by the offboard setpoints (PX4: OFFBOARD)."""
        return self.armed and self.mode is Mode.OFFBOARD

    def observe(self, attitude) -> None:
        """The vehicle's attitude, for personalities that track it (ArduCopter)."""
    TEXT_NEEDS_GCS = True  # PX4 sends STATUSTEXT only on links where a GCS heartbeat is heard
    TEXT_END = "\t"  # PX4's texts end with the tab that separates them from their event arguments

    @property
    def custom_mode(self) -> int:
        return self.mode.custom_mode

    @property
    def base_mode(self) -> int:
        return (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | self.mode.base_flags
                | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0))

    def landed_state(self) -> int:
        if self.landed:
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.armed and self.mode in (Mode.LAND, Mode.POSCTL, Mode.RTL):
            return mavlink.MAV_LANDED_STATE_LANDING
        if self.armed and self.mode is Mode.TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        return mavlink.MAV_LANDED_STATE_IN_AIR
