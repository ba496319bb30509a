"""The navigator of one vehicle, as PX4's Navigator (v1.15) and ArduCopter's auto modes fly:
reposition (goto), Return (climb to the return altitude, fly home, land), the mission's
progress and home. The px4 personality flies PX4's auto trajectory (jerk-limited, braking as
PositionSmoothing does: :mod:`sitl.autopilot.trajectory`; a take-off with PX4's spool-up and
ramp); ArduCopter's a point moving at most at the cruise speed, accelerating and braking within
WPNAV_ACCEL. Both through the autopilot's one entry to the position controller
(``position_target``, :mod:`sitl.autopilot.setpoints`).

- Return (PX4 ``RTL::calculate_return_alt_from_cone_half_angle``): at a distance d from home,
  d <= NAV_ACC_RAD: 2 d; d <= RTL_MIN_DIST: d / tan(RTL_CONE_ANG), at least 2 NAV_ACC_RAD,
  at most RTL_RETURN_ALT; farther: RTL_RETURN_ALT; never below the current altitude. Then
  home at that altitude, down to RTL_DESCEND_ALT if higher, and the autopilot's Land at home.
- Mission items (in the SITL's NED frame, :class:`NavItem`): NAV_WAYPOINT reached within its
  acceptance radius (param2, else NAV_ACC_RAD) and NAV_MC_ALT_RAD, then held param1 s;
  NAV_LOITER_TIME held param1 s; NAV_TAKEOFF climbs; NAV_LAND lands (the autopilot's Land,
  then disarms); NAV_RETURN_TO_LAUNCH hands over to Return; DO_CHANGE_SPEED sets the speed.
  Started on the ground, a mission takes off first to MIS_TAKEOFF_ALT or its first altitude.
  After its last item the vehicle holds there (PX4: mission finished, loiter).

Pure: autopilot time and the vehicle's position in; Outputs and the mission's state out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from companion.lib.mavlink.codec import mavlink as M
from companion.lib.swarm_frame import Geodetic, geodetic_of, ned_of
from sitl.autopilot.mission_progress import progress
from sitl.autopilot.setpoints import RAMPUP
from sitl.autopilot.trajectory import Leg, Trajectory
from sitl.autopilot.types import Output

MAX_STEP_S = 0.1  # a reference moves at most this long per update (after a pause: no jump)


@dataclass
class NavParams:
    """PX4's names and defaults; :data:`ARDUCOPTER_NAV` has ArduCopter's (WPNAV_*, RTL_*)."""

    acc_rad_m: float = 2.0  # NAV_ACC_RAD
    cruise_m_s: float = 5.0  # MPC_XY_CRUISE
    up_m_s: float = 3.0  # MPC_Z_V_AUTO_UP
    down_m_s: float = 1.5  # MPC_Z_V_AUTO_DN
    acc_hor_m_s2: float = 3.0  # MPC_ACC_HOR
    acc_z_m_s2: float = 3.0  # MPC_ACC_DOWN_MAX (MPC_ACC_UP_MAX is 4)
    rtl_return_alt_m: float = 60.0  # RTL_RETURN_ALT
    rtl_descend_alt_m: float = 30.0  # RTL_DESCEND_ALT
    rtl_min_dist_m: float = 10.0  # RTL_MIN_DIST
    rtl_cone_ang_deg: float = 45.0  # RTL_CONE_ANG (0: no cone)
    first_item: int = 0  # the first item a mission flies (ArduPilot: 1, item 0 is home)
    px4_trajectory: bool = True  # PX4's auto trajectory and take-off (ArduCopter: the reference below)


# WPNAV_RADIUS 200 cm, WPNAV_SPEED 1000, WPNAV_SPEED_UP 250, WPNAV_SPEED_DN 150 cm/s, WPNAV_ACCEL
# 250 cm/s^2, RTL_ALT 1500 cm; RTL_CONE_SLOPE 3 as a cone of atan(1/3) everywhere
ARDUCOPTER_NAV = NavParams(2.0, 10.0, 2.5, 1.5, 2.5, 2.5, 15.0, 15.0, math.inf, math.degrees(math.atan(1 / 3)), 1,
                        False)


@dataclass(frozen=True)
class NavItem:
    """A mission item the navigator flies: ``position`` NED (m) in the SITL's frame, NaN on an
    axis that keeps the vehicle's (lat/lon 0 is "here"); ``height`` (m above home) replaces
    its altitude where given (a relative frame); ``params`` its param1..param4."""

    seq: int
    command: int
    position: np.ndarray
    params: tuple = (0.0, 0.0, 0.0, 0.0)
    height: float | None = None


@dataclass
class Navigator:
    params: NavParams = field(default_factory=NavParams)
    origin: Geodetic | None = None  # the geodetic point of the SITL's NED origin
    home: np.ndarray | None = None  # NED; None: not set yet (set at arming, or DO_SET_HOME)
    manual_home: bool = False  # set by DO_SET_HOME: arming keeps it
    items: list = field(default_factory=list)  # the mission (NavItem), as uploaded
    current: int = 0  # MISSION_CURRENT
    reached: int = -1  # the last MISSION_ITEM_REACHED, -1: none
    finished: bool = False
    speed: float | None = None  # DO_CHANGE_SPEED: ground speed (None: the cruise speed)
    climb: float | None = None  # DO_CHANGE_SPEED climb / descent speeds
    descent: float | None = None
    task: str | None = None  # "goto", "rtl", "mission" or None (the autopilot's own mode)
    stage: str = ""
    leg: Leg | None = None
    yaw: float | None = None  # the heading of the present leg (rad), None: kept
    landing: bool = False  # the autopilot's Land flies now (Return's or a mission's last stage)
    _since: float | None = None  # when the present hold started
    _last_t: float | None = None

    # -- frames ---------------------------------------------------------------
    def to_ned(self, lat, lon, alt_amsl, here) -> np.ndarray:
        """NED of a geodetic point (degrees, AMSL m); NaN keeps ``here``'s axes."""
        out = np.array(here, float)
        if self.origin is None:
            return out
        g = ned_of(self.origin, Geodetic(0.0 if math.isnan(lat) else lat, 0.0 if math.isnan(lon) else lon,
                                         0.0 if math.isnan(alt_amsl) else alt_amsl))
        if not (math.isnan(lat) or math.isnan(lon)):
            out[:2] = g[:2]
        if not math.isnan(alt_amsl):
            out[2] = g[2]
        return out

    def home_or(self, position) -> np.ndarray:
        return np.array(position if self.home is None else self.home, float)

    def home_amsl(self, position) -> float:
        """Home's altitude AMSL (m): relative altitudes are above it."""
        origin = self.origin or Geodetic(0.0, 0.0, 0.0)
        return geodetic_of(origin, self.home_or(position)).alt_m

    def on_arm(self, position) -> None:
        if not self.manual_home:  # PX4 sets home where it arms
            self.home = np.array(position, float)

    # -- tasks ------------------------------------------------------------------
    def stop(self) -> None:
        """The autopilot's own mode flies (Hold, Land, Takeoff, Offboard)."""
        self.task, self.leg, self.landing, self.yaw = None, None, False, None

    def enter(self, ap, mode, position) -> None:
        """The task of the autopilot's new mode: Return, the mission, or none."""
        if mode is ap.RTL_MODE:
            self.start_rtl(np.asarray(position, float), ap.landed)
        elif mode is ap.MISSION_MODE:
            self.start_mission(np.asarray(position, float))
        else:
            self.stop()

    def _leg(self, position, goal, start=None, v0=None) -> None:
        prm = self.params
        p, v = (np.array(position, float), np.zeros(3) if v0 is None else np.array(v0, float)) \
            if start is None else (start.p.copy(), start.v.copy())
        self.leg = Leg(p, v, np.array(goal, float), self.speed or prm.cruise_m_s, self.climb or prm.up_m_s,
                       self.descent or prm.down_m_s, prm.acc_hor_m_s2, prm.acc_z_m_s2, prev=p.copy(),
                       accept=prm.acc_rad_m)
        if prm.px4_trajectory:  # PX4's trajectory carries on from the last one's state
            self.leg.traj = Trajectory(p, v, None if start is None else start.a)
            if self.stage == "takeoff" or self.task == "takeoff":
                self.leg.takeoff_from = float(self.home_or(position)[2])

    def take_off(self, position, goal, landed: bool, land_speed: float) -> None:
        """PX4's Takeoff mode: the trajectory from the ground's state (Hold on the ground
        flies a descent at MPC_LAND_SPEED, as PX4 v1.15's trajectory_setpoint shows) up to ``goal``."""
        self.stop()
        self.task = "takeoff"
        self._leg(position, goal, v0=[0.0, 0.0, land_speed] if landed else None)

    def goto(self, position, goal, yaw: float | None = None) -> None:
        """DO_REPOSITION: fly to ``goal`` (NED) and hold there."""
        self.stop()
        self.task, self.yaw = "goto", yaw
        self._leg(position, goal)

    def start_rtl(self, position, landed: bool) -> None:
        self.stop()
        self.task = "rtl"
        if landed:  # PX4: for safety, no Return from the ground (RTL_STATE_LANDED)
            self.stage, self.landing = "land", True
            return
        home = self.home_or(position)
        d = float(np.linalg.norm(home[:2] - position[:2]))
        alt = home[2] - self.return_altitude(d)
        self.stage = "climb"
        self._leg(position, [position[0], position[1], min(alt, position[2])])

    def return_altitude(self, d: float) -> float:
        """Return's altitude above home (m) at horizontal distance ``d`` from it (not yet
        floored at the current altitude)."""
        prm = self.params
        if d <= prm.acc_rad_m:
            return 2.0 * d
        if prm.rtl_cone_ang_deg > 0 and d <= prm.rtl_min_dist_m:
            cone = d / math.tan(math.radians(min(max(prm.rtl_cone_ang_deg, 1.0), 89.0)))
            return max(min(cone, prm.rtl_return_alt_m), 2.0 * prm.acc_rad_m)
        return prm.rtl_return_alt_m

    # -- the mission ----------------------------------------------------------
    def load(self, items: list) -> None:
        """A new mission (NavItem, by seq) or none; it starts at its first item."""
        self.items = list(items)
        self.current, self.reached, self.finished = min(self.params.first_item, max(len(items) - 1, 0)), -1, False
        self.stage, self._since = "", None

    def set_current(self, seq: int) -> bool:
        """MISSION_SET_CURRENT / MISSION_START's first item: False where there is no such item."""
        if not 0 <= seq < len(self.items):
            return False
        self.current, self.finished, self.stage, self._since = seq, False, "", None
        return True

    def auto_can_start(self, armed_on_ground: bool) -> bool:
        """ArduCopter's AUTO: a mission, and armed on the ground one that begins with NAV_TAKEOFF."""
        first = next((it for it in self.items if it.seq >= self.params.first_item), None)
        return first is not None and (not armed_on_ground or first.command == M.MAV_CMD_NAV_TAKEOFF)

    def start_mission(self, position) -> None:
        """AUTO.MISSION (ArduCopter AUTO) entered: fly from the current item (a finished
        mission starts again)."""
        self.stop()
        if self.finished or self.current < self.params.first_item:
            self.set_current(min(self.params.first_item, len(self.items) - 1))
            self.reached = -1
        self.task, self.stage = "mission", ""

    def update(self, ap, t: float, position, landed: bool):
        """This tick's Output for the task, or None where the autopilot's own mode flies."""
        dt = 0.0 if self._last_t is None else min(max(t - self._last_t, 0.0), MAX_STEP_S)
        self._last_t = t
        if self.task is None or self.landing:
            if self.task == "mission" and self.landing and landed and self.reached < self.current:
                self.reached, self.finished = self.current, True  # NAV_LAND: reached on touchdown
            return None
        if self.task == "takeoff" and self.leg.arrived:
            return None  # the autopilot's Takeoff is over: it holds at the goal
        if self.task == "rtl":
            self._rtl_stage(ap, position)
        elif self.task == "mission":
            progress(self, ap, t, position, landed)
        if self.landing or self.leg is None:
            return None
        if self.leg.takeoff_from is not None:
            return self._take_off_step(ap, t, dt, position, landed)
        self.leg.step(dt, position)
        return ap.position_target(self.leg.p, self.leg.v, yaw=self.yaw, a_ned=self.leg.a)

    def _take_off_step(self, ap, t: float, dt: float, position, landed: bool):
        """PX4's TakeoffHandling on an auto take-off: no thrust until spooled up (COM_SPOOLUP_TIME),
        then the upward limit ramps over MPC_TKO_RAMP_T; the trajectory waits for the ramp."""
        prm = ap.params
        want = self.leg.goal[2] < position[2] - 0.3  # PX4: the unsmoothed climb is above 0.3 m/s
        state = ap._takeoff.update(t, ap.armed, landed, want, prm.spoolup_time_s, prm.takeoff_ramp_s)
        if state < RAMPUP:
            return Output("idle")
        self.leg.step(dt, position)
        a = self.leg.a.copy()
        if state == RAMPUP:
            a[2] = math.nan  # the ramp is not amended by a feed-forward
        return ap.position_target(self.leg.p, self.leg.v, yaw=self.yaw, a_ned=a,
                                  takeoff_ramp=ap._takeoff.progress if state == RAMPUP else None)

    def _stage_done(self, position) -> bool:
        """PX4: the vehicle within NAV_ACC_RAD and NAV_MC_ALT_RAD of the stage's goal; ArduCopter's
        reference at it."""
        leg = self.leg
        if leg.traj is None:
            return leg.arrived
        return bool(np.linalg.norm(position[:2] - leg.goal[:2]) <= leg.accept and abs(position[2] - leg.goal[2]) <= 0.8)

    def _rtl_stage(self, ap, position) -> None:
        while self.leg is not None and self._stage_done(position) and not self.landing:  # stages already done pass
            self._rtl_next(ap, position)

    def _rtl_next(self, ap, position) -> None:
        home = self.home_or(position)
        if self.stage == "climb":
            self.stage = "return"
            self._leg(position, [home[0], home[1], self.leg.goal[2]], self.leg)
        elif self.stage == "return":
            self.stage = "descend"
            self._leg(position, [home[0], home[1], max(self.leg.goal[2], home[2] - self.params.rtl_descend_alt_m)],
                      self.leg)
        elif self.stage == "descend":
            self.stage, self.landing = "land", True
            ap._target = np.array(home, float)  # where the autopilot's Land comes down
