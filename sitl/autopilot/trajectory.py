"""PX4's auto-mode trajectory for one vehicle (v1.15: FlightTaskAuto with lib/motion_planning's
PositionSmoothing and TrajectoryConstraints), what goto, Return, the mission and the take-off fly:

- the unsmoothed velocity points from the trajectory's position to the target (or, turning onto a
  new leg, to the L1 point 5 m along it); its speed is what still stops on the target (or passes a
  corner) with jerk MPC_JERK_AUTO and acceleration MPC_ACC_HOR (``computeMaxSpeedFromDistance``),
  at most MPC_XY_CRUISE, and vertically MPC_Z_V_AUTO_UP/DN with MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX;
- the trajectory follows it jerk-limited on each axis (VelocitySmoothing), its clock slowed while
  the vehicle lags behind it (MPC_XY_ERR_MAX);
- a take-off below MPC_LAND_ALT1 climbs at most MPC_TKO_SPEED with at most MPC_TKO_SPEED /
  MPC_TKO_RAMP_T of acceleration, its altitude setpoint kept at the vehicle's.

The limits carry PX4's names and defaults. Pure: no clocks, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SETTLED = 1e-3  # a reference this close to its goal, this slow, has arrived
TRAJ_SETTLED = 0.02  # the same for PX4's trajectory (its braking comes in exponentially, 1.5 s)


@dataclass
class TrajLimits:
    cruise: float = 5.0  # MPC_XY_CRUISE, m/s
    up: float = 3.0  # MPC_Z_V_AUTO_UP
    down: float = 1.5  # MPC_Z_V_AUTO_DN
    acc_xy: float = 3.0  # MPC_ACC_HOR, m/s^2
    acc_up: float = 4.0  # MPC_ACC_UP_MAX
    acc_down: float = 3.0  # MPC_ACC_DOWN_MAX
    jerk: float = 4.0  # MPC_JERK_AUTO, m/s^3
    accept_xy: float = 2.0  # the target's acceptance radius (NAV_ACC_RAD or the item's)
    accept_z: float = 0.8  # NAV_MC_ALT_RAD
    traj_p: float = 0.5  # MPC_XY_TRAJ_P
    err_max: float = 2.0  # MPC_XY_ERR_MAX, m
    tko_speed: float = 1.5  # MPC_TKO_SPEED
    tko_ramp_s: float = 3.0  # MPC_TKO_RAMP_T
    land_alt1: float = 10.0  # MPC_LAND_ALT1: below it a take-off is slow


def max_speed_from_distance(jerk: float, accel: float, dist: float, final: float) -> float:
    """math::trajectory::computeMaxSpeedFromDistance."""
    b = 4.0 * accel * accel / jerk
    c = -2.0 * accel * dist - final * final
    return max(0.5 * (-b + math.sqrt(b * b - 4.0 * c)), final)


def _unit(v) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-6 else np.zeros_like(v)


def xy_speed(points, lim: TrajLimits) -> float:
    """computeXYSpeedFromWaypoints over (trajectory position, target, next target)."""
    speed = 0.0
    for i in reversed(range(len(points) - 1)):
        start, target, nxt = points[i], points[i + 1], points[min(i + 2, len(points) - 1)]
        at_target = 0.0
        d_next = float(np.linalg.norm((target - nxt)[:2]))
        if d_next > 0.001 and d_next >= lim.accept_xy and abs(target[2] - start[2]) < lim.accept_z \
                and abs(nxt[2] - target[2]) < lim.accept_z:
            cos = float(np.dot(_unit((target - start)[:2]), _unit((target - nxt)[:2])))
            alpha = min(max(math.acos(min(max(cos, -1.0), 1.0)), 0.0), math.pi - 1e-6)
            turn = math.sqrt(lim.traj_p * lim.acc_xy * lim.accept_xy * math.tan(alpha / 2.0))
            at_target = min(turn, speed, lim.cruise)
        dist = float(np.linalg.norm((start - target)[:2]))
        speed = min(lim.cruise, max_speed_from_distance(lim.jerk, lim.acc_xy, dist, at_target))
    return speed


def _clamp(v, max_norm: float, norm: float) -> np.ndarray:
    """clampToXYNorm / clampToZNorm: the whole vector scaled so that one part's norm fits."""
    return v * (max_norm / norm) if norm > 1e-6 and max_norm < norm else v


def _jerk_limited(a, v, v_target, acc_max, jerk, dt):
    """One VelocitySmoothing step per axis: the acceleration that can still come back to zero
    on ``v_target``, approached at most ``jerk`` per second; (a, v, dp)."""
    e = v_target - v
    a_des = np.sign(e) * np.minimum(acc_max, np.sqrt(2.0 * jerk * np.abs(e)))
    a_new = np.clip(a + np.clip(a_des - a, -jerk * dt, jerk * dt), -acc_max, acc_max)
    v_new = v + 0.5 * (a + a_new) * dt
    return a_new, v_new, 0.5 * (v + v_new) * dt


class Trajectory:
    """The trajectory's state (position, velocity, acceleration NED) and its one step."""

    def __init__(self, p, v=None, a=None):
        self.p = np.array(p, float)
        self.v = np.zeros(3) if v is None else np.array(v, float)
        self.a = np.zeros(3) if a is None else np.array(a, float)
        self.unsmoothed = np.zeros(3)
        self._speed_prev = 0.0

    def _turning(self, target, lim: TrajLimits) -> bool:
        u = _unit(self.v[:2])
        to_target = (target - self.p)[:2]
        return bool(np.linalg.norm(self.v[:2]) > 0.2 and float(np.dot(u, _unit(to_target))) < 0.98
                    and np.linalg.norm(to_target) > lim.accept_xy)

    def _crossing(self, prev, target, lim: TrajLimits) -> np.ndarray:
        if prev is None or not self._turning(target, lim):
            return target
        u = _unit(target - prev)  # the L1 point on the new leg
        closest = prev + u * float(np.dot(self.p - prev, u))
        cross = float(np.linalg.norm(closest - self.p))
        l1 = max(lim.accept_xy, 5.0)
        return closest + (math.sqrt(l1 * l1 - cross * cross) if l1 > cross else 0.0) * u

    def velocity_setpoint(self, prev, target, nxt, lim: TrajLimits, vz_max: float, acc_z: float) -> np.ndarray:
        """PositionSmoothing::_generateVelocitySetpoint (xy and z targets both given)."""
        u = _unit(self._crossing(prev, target, lim) - self.p)
        sp_xy = xy_speed([self.p, target, target if nxt is None else nxt], lim)
        if prev is not None and self._turning(target, lim):
            sp_xy = min(self._speed_prev, sp_xy)
        else:
            self._speed_prev = sp_xy
        sp_z = min(vz_max, max_speed_from_distance(lim.jerk, acc_z, abs(target[2] - self.p[2]), 0.0))
        v = u * math.hypot(sp_xy, sp_z)
        v = _clamp(v, sp_xy, float(np.linalg.norm(v[:2])))
        return _clamp(v, sp_z, abs(float(v[2])))

    def step(self, dt: float, position, target, lim: TrajLimits, prev=None, nxt=None, takeoff_from=None) -> None:
        """Advance ``dt`` towards ``target`` (NED); ``prev``/``nxt`` the mission's previous and
        next items; ``takeoff_from``: the home altitude of a take-off (NED z), None otherwise."""
        if dt <= 0:
            return
        target = np.asarray(target, float)
        position = np.asarray(position, float)
        up = self.unsmoothed[2] < 0.0
        vz_max, acc_z = (lim.up, lim.acc_up) if up else (lim.down, lim.acc_down)
        if up and takeoff_from is not None and takeoff_from - position[2] < lim.land_alt1:
            vz_max, acc_z = lim.tko_speed, min(acc_z, lim.tko_speed / lim.tko_ramp_s)
            self.p[2] = position[2]  # forceSetPosition: the altitude setpoint stays at the vehicle's
        self.unsmoothed = self.velocity_setpoint(prev, target, nxt, lim, vz_max, acc_z)
        lag = self.p[:2] - position[:2]
        stretch = 1.0
        if lim.err_max > 0 and float(np.dot(lag, self.v[:2])) >= 0:
            stretch = 1.0 - min(max(float(np.linalg.norm(lag)) / lim.err_max, 0.0), 1.0)
        acc = np.array([lim.acc_xy, lim.acc_xy, acc_z])
        self.a, self.v, dp = _jerk_limited(self.a, self.v, self.unsmoothed, acc, lim.jerk, dt * stretch)
        self.p = self.p + dp


def approach(p, v, goal, vmax: float, acc: float, dt: float):
    """One step of a reference (p, v) towards ``goal``: speed at most ``vmax`` and what still
    stops on the goal within ``acc``; its velocity changes at most ``acc`` dt."""
    d = goal - p
    dist = float(np.linalg.norm(d))
    want = np.zeros_like(v) if dist < 1e-9 else d / dist * min(vmax, math.sqrt(2 * acc * dist), dist / dt)
    dv = want - v
    n = float(np.linalg.norm(dv))
    if n > acc * dt:
        dv *= acc * dt / n
    v = v + dv
    return p + v * dt, v


@dataclass
class Leg:
    """A smooth reference (p, v NED) to ``goal``: horizontal and vertical limits apart."""

    p: np.ndarray
    v: np.ndarray
    goal: np.ndarray
    speed: float
    up: float
    down: float
    acc_h: float
    acc_z: float

    a: np.ndarray = field(default_factory=lambda: np.zeros(3))  # the acceleration of the last step
    traj: Trajectory | None = None  # PX4's trajectory (then p, v, a are its state)
    prev: np.ndarray | None = None  # where the leg began (PX4: the previous waypoint)
    takeoff_from: float | None = None  # a take-off: home's NED z
    accept: float = 2.0  # the goal's acceptance radius (m)

    def step(self, dt: float, position=None) -> None:
        if dt <= 0:
            return
        if self.traj is not None:
            lim = TrajLimits(cruise=self.speed, up=self.up, down=self.down, acc_xy=self.acc_h, accept_xy=self.accept)
            self.traj.step(dt, self.p if position is None else position, self.goal, lim, self.prev,
                           takeoff_from=self.takeoff_from)
            self.p, self.v, self.a = self.traj.p, self.traj.v, self.traj.a
            return
        v0 = self.v.copy()
        self.p[:2], self.v[:2] = approach(self.p[:2], self.v[:2], self.goal[:2], self.speed, self.acc_h, dt)
        vmax = self.up if self.goal[2] < self.p[2] else self.down
        self.p[2:], self.v[2:] = approach(self.p[2:], self.v[2:], self.goal[2:], vmax, self.acc_z, dt)
        self.a = (self.v - v0) / dt

    @property
    def arrived(self) -> bool:
        tol = SETTLED if self.traj is None else TRAJ_SETTLED
        return bool(np.linalg.norm(self.goal - self.p) < tol and np.linalg.norm(self.v) < tol)
