"""Null-space-based behavioural supervisor of Section 5, with CLIK reference.

Task 1, collision avoidance (eq 44), against every peer or obstacle closer
than d: one row r_hat^T per obstacle in J1 (nearest first), and
    p1_dot = J1^+ lambda1 (d - ||p - p_obs||).
Task 2, move to a goal or follow a trajectory (eq 45):
    p2_dot = p_d_dot + Lambda2 (p_d - p).
Combination: saturated (eq 35) or regular (eq 34)
    p_r_dot = sigma1(p1_dot) + (I - J1^+ J1) sigma2(p2_dot)
where sigma_i clips each component at +-s_max,i (eq 36).

The tasks are evaluated at the vehicle's reference position p_r (closed-loop
inverse kinematics); :class:`ReferenceGenerator` integrates p_r and gives
the controller a consistent (p_r, p_r_dot, p_r_ddot). Pure code.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class NsbParams:
    d: float  # protective sphere radius, m
    lambda1: float  # 1/s
    lambda2: np.ndarray  # (3,) diag Lambda2, 1/s
    s_max1: float  # m/s
    s_max2: float  # m/s
    saturated: bool = True  # eq (35); False gives the regular eq (34)


@dataclass(frozen=True)
class NsbOutput:
    velocity: np.ndarray  # p_r_dot, NED, m/s
    active: int  # number of active avoidance rows
    nearest: float  # distance to the nearest peer/obstacle, m (inf if none)


def clip_components(v, limit: float):
    """sigma_i of eq (36), component-wise."""
    return np.clip(v, -limit, limit)


def avoidance_task(p, others, d: float):
    """Rows r_hat (k, 3), nearest first, and distances (k,) of the others inside d."""
    others = np.asarray(others, float).reshape(-1, 3)
    diff = np.asarray(p, float) - others
    dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
    inside = np.flatnonzero((dist < d) & (dist > 1e-9))
    order = inside[np.argsort(dist[inside], kind="stable")]
    return diff[order] / dist[order, None], dist[order], (float(dist.min()) if dist.size else np.inf)


def combine(p1_dot, J1, p2_dot, params: NsbParams):
    """Eq (35) (saturated) or eq (34) (regular)."""
    if J1.shape[0] == 0:
        return clip_components(p2_dot, params.s_max2) if params.saturated else p2_dot
    null = np.eye(3) - np.linalg.pinv(J1) @ J1
    if params.saturated:
        return clip_components(p1_dot, params.s_max1) + null @ clip_components(p2_dot, params.s_max2)
    return p1_dot + null @ p2_dot


def nsb_velocity(p, p_d, p_d_dot, others, params: NsbParams) -> NsbOutput:
    """The supervisor's reference velocity at the (reference) position p."""
    p = np.asarray(p, float)
    r_hat, dist, nearest = avoidance_task(p, others, params.d)
    p2_dot = np.asarray(p_d_dot, float) + params.lambda2 * (np.asarray(p_d, float) - p)
    if r_hat.shape[0]:
        p1_dot = np.linalg.pinv(r_hat) @ (params.lambda1 * (params.d - dist))
    else:
        p1_dot = np.zeros(3)
    return NsbOutput(combine(p1_dot, r_hat, p2_dot, params), int(r_hat.shape[0]), nearest)


@dataclass
class ReferenceGenerator:
    """Integrates p_r from a commanded velocity through a critically damped
    second-order filter of time constant tau, with |p_r_ddot| <= accel_max.

    The acceleration is continuous (bounded jerk). That matters: the
    displaced-point design keeps p_o on the reference exactly, so a step in
    p_r_ddot makes the lightly damped attitude mode (the CoM swinging under
    p_o) overshoot the tilt it needs by up to 2x. Jerk is piecewise constant,
    so (p_r, p_r_dot, p_r_ddot) stay exactly consistent.
    """

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(3))
    tau: float = 0.3
    accel_max: float = np.inf

    def step(self, v_cmd, dt: float):
        """(p_r, p_r_dot, p_r_ddot) for now, then advance the state by dt."""
        now = (self.position, self.velocity, self.acceleration)
        wf = 1.0 / max(self.tau, 2.0 * dt)
        a = self.acceleration
        jerk = wf * wf * (np.asarray(v_cmd, float) - self.velocity) - 2.0 * wf * a
        a_next = a + jerk * dt
        norm = float(np.sqrt(a_next @ a_next))
        if norm > self.accel_max:
            jerk = (a_next * (self.accel_max / norm) - a) / dt
        self.position = self.position + dt * (self.velocity + dt * (0.5 * a + dt * jerk / 6.0))
        self.velocity = self.velocity + dt * (a + 0.5 * dt * jerk)
        self.acceleration = a + dt * jerk
        return now
