"""Per-vehicle guidance: turns the mission's goal or trajectory, and what the
vehicle knows of its peers and obstacles, into the controller's reference.

Pure: time comes in as an argument (the autopilot's clock in the companion,
simulation time in the in-process runner).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.control.nsb import NsbParams, ReferenceGenerator, nsb_velocity
from companion.control.saturated import ControllerModel, YawGains


@dataclass(frozen=True)
class Reference:
    position: np.ndarray  # p_r, NED, m
    velocity: np.ndarray  # p_r_dot, m/s
    acceleration: np.ndarray  # p_r_ddot, m/s^2
    active_tasks: int  # active avoidance rows (0 when the NSB is off or idle)
    nearest: float  # distance from p_r to the nearest peer/obstacle, m


class Guidance:
    """With NSB parameters: the supervisor of Section 5 and CLIK. Without:
    p_r is the goal or the trajectory itself, as in Section 4.1."""

    def __init__(self, vehicle, nsb: NsbParams | None, filter_tau: float = 0.3,
                 accel_max: float = np.inf):
        self.vehicle = vehicle
        self.nsb = nsb
        self.filter_tau = filter_tau
        self.accel_max = accel_max
        self._generator: ReferenceGenerator | None = None

    def reference(self, t: float, p_o, others, dt: float) -> Reference:
        """The reference at time t; ``others`` (k, 3) are peer and obstacle positions."""
        p_d, p_d_dot, p_d_ddot = self.vehicle.reference(t)
        if self.nsb is None:
            nearest = _nearest(p_d, others)
            return Reference(p_d, p_d_dot, p_d_ddot, 0, nearest)
        if self._generator is None:  # CLIK starts where the vehicle is
            self._generator = ReferenceGenerator(np.array(p_o, float), tau=self.filter_tau,
                                                 accel_max=self.accel_max)
        out = nsb_velocity(self._generator.position, p_d, p_d_dot, others, self.nsb)
        p_r, v_r, a_r = self._generator.step(out.velocity, dt)
        return Reference(p_r, v_r, a_r, out.active, out.nearest)


def _nearest(p, others) -> float:
    others = np.asarray(others, float).reshape(-1, 3)
    if not others.size:
        return float("inf")
    return float(np.sqrt(((others - p) ** 2).sum(axis=1)).min())


def controller_model(mission) -> ControllerModel:
    """The controller's model from the mission: airframe and gains, one place."""
    af, c = mission.airframe, mission.spec.controller
    return ControllerModel(mass=af.mass, inertia=af.inertia, damping=af.damping,
                           delta=c.delta_m, kp=c.kp, kd=np.array(c.kd, float),
                           swing_damping=c.swing_damping_per_s)


def yaw_gains(mission, vehicle) -> YawGains:
    y = mission.spec.controller.yaw
    return YawGains(heading=np.radians(y.heading_deg), kp=y.kp_per_s2, kd=y.kd_per_s)


def nsb_params(mission) -> NsbParams | None:
    n = mission.spec.nsb
    if n is None:
        return None
    return NsbParams(d=n.d_m, lambda1=n.lambda1, lambda2=np.array(n.lambda2, float),
                     s_max1=n.s_max1_m_s, s_max2=n.s_max2_m_s, saturated=n.mode == "saturated")


def make_guidance(mission, vehicle) -> Guidance:
    n = mission.spec.nsb
    if n is None:
        return Guidance(vehicle, None)
    return Guidance(vehicle, nsb_params(mission), n.reference_filter_tau_s, n.reference_accel_max_m_s2)
