"""The navigator (sitl.autopilot.navigator) and the navigation commands, closed over the
simulated vehicle (px4_sih_quadx) without sockets: PX4's Return altitude and stages, take-off
altitudes, speed, home, MISSION_START, and ArduCopter's AUTO needing a take-off first."""

import math

import numpy as np
import pytest

from companion.lib.mavlink.codec import mavlink as M
from companion.lib.swarm_frame import geodetic_of
from sitl.autopilot.mission_progress import NAV_MC_ALT_RAD, change_speed
from sitl.autopilot.navigator import ARDUCOPTER_NAV, NavItem, Navigator
from sitl.autopilot.setup import make_autopilot, true_airframe, vehicle_setups
from sitl.mission import parse_mission
from sitl.vehicle.fleet import Fleet
from sitl.vehicle.state import P

NAN = math.nan
ARM = M.MAV_CMD_COMPONENT_ARM_DISARM


class Sim:
    """One px4 vehicle and its autopilot, stepped by the test."""

    def __init__(self, autopilot="px4"):
        mission = parse_mission({"name": "n", "frame": "ned", "duration_s": 60,
                                 "vehicles": [{"id": "Q1", "start": [0, 0, 0], "goal": [0, 0, -3]}],
                                 "sitl": {"airframe": {"name": "px4_sih_quadx"}, "autopilot": autopilot}})
        su = vehicle_setups(mission)
        self.fleet = Fleet(mission, "auto", true_airframe(mission), [s.autopilot for s in su])
        self.ap = make_autopilot(su[0], mission.spec.sitl)
        self.t = 0.0
        self.top = 0.0  # the highest altitude flown (m up)

    @property
    def p(self):
        return self.fleet.x[0, P].copy()

    def cmd(self, cmd, *params):
        return self.ap.command(self.t, cmd, list(params) + [NAN] * (7 - len(params)), self.p)

    def run(self, seconds, until=None):
        for _ in range(int(round(seconds / self.fleet.dt_tick))):
            self.fleet.step([self.ap.update(self.t, self.p, self.fleet.landed(0))])
            self.t += self.fleet.dt_tick
            self.top = max(self.top, -self.p[2])
            if until is not None and until():
                return True
        return until is None


@pytest.mark.slow  # seconds of closed-loop flight
def test_return_climbs_to_the_cone_altitude_flies_home_lands_and_disarms():
    s = Sim()
    assert s.cmd(ARM, 1, 0) == M.MAV_RESULT_ACCEPTED and s.cmd(M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
    s.run(6.0)
    goal = geodetic_of(s.ap.nav.origin, [0.0, 6.0, s.p[2]])
    assert s.cmd(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, goal.lat_deg, goal.lon_deg, goal.alt_m) == 0
    assert s.run(15.0, lambda: np.linalg.norm(s.p - [0, 6.0, s.ap.nav.leg.goal[2]]) < 0.3)
    s.top = 0.0
    assert s.cmd(M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == M.MAV_RESULT_ACCEPTED and s.ap.mode.label == "Return"
    assert s.run(60.0, lambda: not s.ap.armed)
    # 6 m from home, RTL_CONE_ANG 45: 6 m up (not 2.5, not 60); as PX4's navigator, the return leg
    # starts once within NAV_MC_ALT_RAD (0.8 m) of it
    assert 6.0 - NAV_MC_ALT_RAD - 0.05 <= s.top <= 6.3
    assert np.linalg.norm(s.p[:2]) < 0.3 and s.fleet.landed(0)


def test_return_altitude_follows_px4s_cone():
    nav = Navigator()
    assert nav.return_altitude(1.0) == 2.0  # within NAV_ACC_RAD: 2 d
    assert nav.return_altitude(3.0) == pytest.approx(4.0)  # at least 2 NAV_ACC_RAD
    assert nav.return_altitude(8.0) == pytest.approx(8.0)  # d / tan(45 deg)
    assert nav.return_altitude(50.0) == 60.0  # RTL_RETURN_ALT beyond RTL_MIN_DIST
    assert Navigator(ARDUCOPTER_NAV).return_altitude(50.0) == 15.0  # ArduCopter's RTL_ALT


@pytest.mark.slow  # seconds of closed-loop flight
def test_takeoff_goes_to_param7_above_mis_takeoff_alt_and_again_after_a_landing():
    s = Sim()
    home_amsl = s.ap.nav.home_amsl(s.p)
    s.cmd(ARM, 1, 0)
    assert s.cmd(M.MAV_CMD_NAV_TAKEOFF, NAN, 0, 0, NAN, NAN, NAN, home_amsl + 4.0) == 0
    s.run(12.0)  # PX4's take-off: spool-up, MPC_TKO_RAMP_T, MPC_TKO_SPEED (7.9 s to 2.2 m on real PX4 SIH)
    assert -s.p[2] == pytest.approx(4.0, abs=0.15)  # param7 (AMSL), above MIS_TAKEOFF_ALT 2.5
    s.cmd(M.MAV_CMD_NAV_LAND)
    assert s.run(30.0, lambda: not s.ap.armed)
    assert s.cmd(ARM, 1, 0) == 0
    s.run(0.5)  # armed on the ground in Land for a moment: not disarmed at once
    assert s.ap.armed and s.cmd(M.MAV_CMD_NAV_TAKEOFF) == M.MAV_RESULT_ACCEPTED
    s.run(12.0)
    assert -s.p[2] == pytest.approx(2.5, abs=0.15)


@pytest.mark.slow  # seconds of closed-loop flight
def test_mission_start_arms_and_flies_a_mission_from_the_ground():
    s = Sim()
    assert s.cmd(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_DENIED  # no mission
    s.ap.nav.load([NavItem(0, M.MAV_CMD_NAV_WAYPOINT, np.array([4.0, 0.0, -3.0]), (0, 0.5, 0, NAN)),
                   NavItem(1, M.MAV_CMD_DO_CHANGE_SPEED, np.full(3, NAN), (1, 2.0, -1, 0)),
                   NavItem(2, M.MAV_CMD_NAV_LAND, np.array([4.0, 4.0, NAN]))])
    assert s.cmd(M.MAV_CMD_MISSION_START, 0, 0) == M.MAV_RESULT_ACCEPTED and s.ap.armed
    assert s.run(60.0, lambda: not s.ap.armed)
    assert s.ap.nav.reached == 2 and s.ap.nav.finished and s.ap.nav.speed == 2.0
    assert np.linalg.norm(s.p[:2] - [4.0, 4.0]) < 0.3


def test_change_speed_and_set_home():
    nav = Navigator()
    assert change_speed(nav, 1.0, 3.0) == M.MAV_RESULT_ACCEPTED and nav.speed == 3.0
    assert change_speed(nav, 2.0, 1.0) == M.MAV_RESULT_ACCEPTED and nav.climb == 1.0
    assert change_speed(nav, 1.0, -1.0) == M.MAV_RESULT_ACCEPTED and nav.speed == 3.0  # -1: no change
    assert change_speed(nav, 1.0, -2.0) == M.MAV_RESULT_ACCEPTED and nav.speed is None  # -2: the default
    assert change_speed(nav, 7.0, 3.0) == M.MAV_RESULT_DENIED
    s = Sim()
    g = geodetic_of(s.ap.nav.origin, [10.0, -5.0, 0.0])
    assert s.cmd(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, g.lat_deg, g.lon_deg, g.alt_m) == M.MAV_RESULT_ACCEPTED
    s.cmd(ARM, 1, 0)  # arming keeps a home that was set
    assert s.ap.nav.home == pytest.approx([10.0, -5.0, 0.0], abs=1e-6)
    assert s.cmd(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, NAN, NAN, NAN) == M.MAV_RESULT_DENIED


def test_reposition_is_refused_on_the_ground_and_auto_loiter_is_hold():
    s = Sim()
    assert s.cmd(M.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, 47.4, 8.5, 500.0) == M.MAV_RESULT_TEMPORARILY_REJECTED
    loiter = (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3)  # AUTO.LOITER
    assert s.cmd(M.MAV_CMD_DO_SET_MODE, *loiter) == M.MAV_RESULT_ACCEPTED and s.ap.mode.label == "Hold"


def test_ardupilot_auto_needs_a_takeoff_first_on_the_ground():
    s = Sim("ardupilot")
    s.ap.nav.load([NavItem(0, M.MAV_CMD_NAV_WAYPOINT, np.zeros(3)),
                   NavItem(1, M.MAV_CMD_NAV_WAYPOINT, np.array([3.0, 0, -3.0]))])
    s.cmd(M.MAV_CMD_DO_SET_MODE, 1, 4)
    s.cmd(ARM, 1, 0)
    assert s.cmd(M.MAV_CMD_DO_SET_MODE, 1, 3) == M.MAV_RESULT_FAILED  # "Auto: Missing Takeoff Cmd"
    assert s.cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 3.0) == M.MAV_RESULT_ACCEPTED
