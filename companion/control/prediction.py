"""Latency compensation: the state predicted to the time a command acts.

A command computed from the state at t_k is held over [t_k, t_k + T_c]
(and reaches the vehicle late over a link). The displaced-point design has
a lightly damped attitude mode (the CoM swinging under p_o at
sqrt(g/|Delta|) ~ 10 rad/s, damped only by D); a hold of T_c acts on it
like a delay of T_c/2, whose negative damping (g/|Delta|) T_c/2 is ~0.49 1/s
at 100 Hz, more than the airframe's d = 0.45 1/s. Evaluating the control law
on the state predicted over the hold's mid-point plus the known latency
removes that first-order delay. The prediction integrates the controller's
own model (eqs 4-7) under the command being held. Pure and batched.
"""

from __future__ import annotations

import numpy as np

from companion.control.saturated import ControllerModel
from companion.frames import cross, skew


def predict_state(model: ControllerModel, p_c, R, v_b, w, wrench, h: float):
    """(p_c, R, v_b, w) after h seconds under the held wrench [T, tau_x, tau_y, tau_z].

    Two-stage (midpoint) integration: accurate to O(h^3), ample for h of a
    few control periods.
    """
    if h <= 0:
        return p_c, R, v_b, w
    wrench = np.asarray(wrench, float)
    J = model.inertia

    def rates(R_, v_, w_):
        w_dot = (wrench[..., 1:] - cross(w_, J * w_)) / J
        v_dot = (model.gravity * R_[..., 2, :] - cross(w_, v_) - model.damping * v_)
        v_dot[..., 2] -= wrench[..., 0] / model.mass
        p_dot = np.einsum("...ij,...j->...i", R_, v_)
        return p_dot, v_dot, w_dot

    p_dot1, v_dot1, w_dot1 = rates(R, v_b, w)
    R_mid = R @ _exp_so3(w * (0.5 * h))
    v_mid = v_b + 0.5 * h * v_dot1
    w_mid = w + 0.5 * h * w_dot1
    p_dot2, v_dot2, w_dot2 = rates(R_mid, v_mid, w_mid)
    return (np.asarray(p_c) + h * p_dot2, R @ _exp_so3(w_mid * h), v_b + h * v_dot2, w + h * w_dot2)


def _exp_so3(phi):
    """Rodrigues' formula, batched."""
    phi = np.asarray(phi, float)
    theta = np.linalg.norm(phi, axis=-1)[..., None, None]
    K = skew(phi)
    small = theta < 1e-9
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(safe) / safe)
    b = np.where(small, 0.5, (1.0 - np.cos(safe)) / (safe * safe))
    return np.eye(3) + a * K + b * (K @ K)
