"""A fused, compiled form of one autopilot tick: rate loop -> mixer -> RK4 steps.

The numpy modules (:mod:`sitl.vehicle.rate_loop`, :mod:`sitl.vehicle.mixer`,
:mod:`sitl.vehicle.dynamics`) are the reference. This file writes the same arithmetic
as scalar loops over vehicles, which numba (optional extra ``fast``) compiles;
numpy's per-call cost then disappears for small batches. Without numba the
functions still run as plain Python (slowly), which the tests use to hold
them to the reference when numba is absent. State rows, wrenches and the other packed
vectors (damping ``D``, PX4's gains ``px4``) are laid out as :mod:`sitl.vehicle.state`
names them (its int constants, which numba freezes as compile-time constants).
"""

from __future__ import annotations

import math

import numpy as np

from companion.lib.layout import stamp
from sitl.vehicle import state
from sitl.vehicle.px4_rate_control import I_FACTOR_RATE  # numba freezes it: its cache misses a change there
from sitl.vehicle.state import (AX, AY, AZ, D_V, D_W, N_ROTORS, PX, PX4_INT_LIM, PX4_K, PX4_TAU_MAX, PY, PZ, QW, QX, QY,
                                QZ, ROTOR0, STATE_SIZE, TAU_X, TAU_Y, TAU_Z, THRUST, VX, VY, VZ, WRENCH_SIZE, WX, WY,
                                WZ)

from companion.lib.jit import numba  # optional (extra fast): None where absent

LAYOUT_STAMP = 0x46F126E8  # stamp(sitl.vehicle.state) these kernels were written (and numba-cached) for
if stamp(state) != LAYOUT_STAMP:  # pragma: no cover - numba's cache is keyed on this file, not on state.py
    raise ImportError("sitl.vehicle.state's layout changed: check the kernels here, then LAYOUT_STAMP")


def _derivative(s, wrench, body_acc, cmd, motor_lag, alloc, eff, inv_m, J, inv_J, D, g, inv_tau, out):
    """x_dot of eqs (4)-(7) for one state row ``s`` (STATE_SIZE,) into ``out``; ``D`` (DAMPING_SIZE,)
    is the translational then the angular damping (1/s; the angular one zero but for SIH's frame)."""
    if motor_lag:  # the wrench follows the lagged rotor speeds
        for r in range(WRENCH_SIZE):
            wrench[r] = 0.0
        for j in range(N_ROTORS):
            w2 = s[ROTOR0 + j] * s[ROTOR0 + j] * eff[j]
            for r in range(WRENCH_SIZE):
                wrench[r] += alloc[r, j] * w2
    vx, vy, vz = s[VX], s[VY], s[VZ]
    qw, qx, qy, qz = s[QW], s[QX], s[QY], s[QZ]
    wx, wy, wz = s[WX], s[WY], s[WZ]
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    out[PX] = r00 * vx + r01 * vy + r02 * vz  # eq (4)
    out[PY] = r10 * vx + r11 * vy + r12 * vz
    out[PZ] = r20 * vx + r21 * vy + r22 * vz
    out[VX] = g * r20 - (wy * vz - wz * vy) - D[D_V + AX] * vx + body_acc[AX]  # eq (5)
    out[VY] = g * r21 - (wz * vx - wx * vz) - D[D_V + AY] * vy + body_acc[AY]
    out[VZ] = g * r22 - (wx * vy - wy * vx) - D[D_V + AZ] * vz + body_acc[AZ] - wrench[THRUST] * inv_m
    out[QW] = 0.5 * (-qx * wx - qy * wy - qz * wz)  # eq (7)
    out[QX] = 0.5 * (qw * wx - qz * wy + qy * wz)
    out[QY] = 0.5 * (qz * wx + qw * wy - qx * wz)
    out[QZ] = 0.5 * (-qy * wx + qx * wy + qw * wz)
    jx, jy, jz = J[AX] * wx, J[AY] * wy, J[AZ] * wz
    out[WX] = inv_J[AX] * (wrench[TAU_X] - (wy * jz - wz * jy)) - D[D_W + AX] * wx  # eq (6)
    out[WY] = inv_J[AY] * (wrench[TAU_Y] - (wz * jx - wx * jz)) - D[D_W + AY] * wy
    out[WZ] = inv_J[AZ] * (wrench[TAU_Z] - (wx * jy - wy * jx)) - D[D_W + AZ] * wz
    for j in range(N_ROTORS):
        out[ROTOR0 + j] = (cmd[j] - s[ROTOR0 + j]) * inv_tau if motor_lag else 0.0


def _mix(wrench, inv_a, w2_max, out):
    """Rotor speeds for one wrench, as :class:`sitl.vehicle.mixer.Mixer` (yaw given up first)."""
    bad = False
    for j in range(N_ROTORS):
        w2 = inv_a[j, THRUST] * wrench[THRUST] + inv_a[j, TAU_X] * wrench[TAU_X] \
            + inv_a[j, TAU_Y] * wrench[TAU_Y] + inv_a[j, TAU_Z] * wrench[TAU_Z]
        out[j] = w2
        if w2 < 0.0 or w2 > w2_max:
            bad = True
    if bad:
        share = math.inf
        for j in range(N_ROTORS):
            base = inv_a[j, THRUST] * wrench[THRUST] + inv_a[j, TAU_X] * wrench[TAU_X] \
                + inv_a[j, TAU_Y] * wrench[TAU_Y]
            yaw = wrench[TAU_Z] * inv_a[j, TAU_Z]
            if yaw > 0.0:
                lim = (w2_max - base) / yaw if base >= 0.0 else 0.0
            elif yaw < 0.0:
                lim = -base / yaw if base <= w2_max else 0.0
            else:
                lim = math.inf
            share = min(share, lim)
        share = min(max(share, 0.0), 1.0)
        for j in range(N_ROTORS):
            base = inv_a[j, THRUST] * wrench[THRUST] + inv_a[j, TAU_X] * wrench[TAU_X] \
                + inv_a[j, TAU_Y] * wrench[TAU_Y]
            out[j] = base + share * (wrench[TAU_Z] * inv_a[j, TAU_Z])
    for j in range(N_ROTORS):
        out[j] = math.sqrt(min(max(out[j], 0.0), w2_max))


def _rk4(xi, s, k1, k2, k3, k4, h, lag, r_mid, r_end, wrench, body_acc, cmd, alloc, e, inv_m, J,
         inv_J, D, g, inv_tau):
    """One RK4 step of h on the row ``xi`` in place (rotor columns set exactly with ``lag``)."""
    _derivative(xi, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k1)
    for c in range(STATE_SIZE):
        s[c] = xi[c] + (0.5 * h) * k1[c]
    if lag:
        for j in range(N_ROTORS):
            s[ROTOR0 + j] = r_mid[j]
    _derivative(s, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k2)
    for c in range(STATE_SIZE):
        s[c] = xi[c] + (0.5 * h) * k2[c]
    if lag:
        for j in range(N_ROTORS):
            s[ROTOR0 + j] = r_mid[j]
    _derivative(s, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k3)
    for c in range(STATE_SIZE):
        s[c] = xi[c] + h * k3[c]
    if lag:
        for j in range(N_ROTORS):
            s[ROTOR0 + j] = r_end[j]
    _derivative(s, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k4)
    for c in range(STATE_SIZE):
        xi[c] = xi[c] + (h / 6.0) * (k1[c] + 2.0 * (k2[c] + k3[c]) + k4[c])
    if lag:
        for j in range(N_ROTORS):
            xi[ROTOR0 + j] = r_end[j]


def rate_mode_tick(x, rate_sp, thrust, active, fixed, idle, force, eff, integral, prev_error,
                   gp, gi, gd, gff, i_limit, px4, dt, substeps, motor_lag, ground, alloc, inv_a, w2_max,
                   w_max, inv_m, J, inv_J, D, g, inv_tau, lag_steps, rotors_out):
    """Advance every row of ``x`` (N, STATE_SIZE) in place by ``substeps`` physics steps of ``dt``.

    Per step: the PID rate loop (rows with ``active``; else the ``fixed`` wrench),
    the mixer, zero rotors for ``idle`` rows, then one RK4 step with the rotor
    command, the NED ``force`` (N, 3) and the rotor ``eff`` (N, 4) held, ground
    contact and a unit quaternion; with ``motor_lag``, ``lag_steps`` RK4 sub-steps.
    ``integral``/``prev_error`` (N, 3) are the
    rate loop's state. The last rotor command is left in ``rotors_out`` (N, 4). ``px4`` empty:
    the physical PID of :mod:`sitl.vehicle.rate_loop`; else PX4's gains (``PX4_K`` ...) and PX4's
    structure (:mod:`sitl.vehicle.px4_rate_control`; ``prev_error`` then holds the last rate).
    """
    n = x.shape[0]
    use_d = gd[AX] != 0.0 or gd[AY] != 0.0 or gd[AZ] != 0.0
    use_ff = gff[AX] != 0.0 or gff[AY] != 0.0 or gff[AZ] != 0.0
    use_px4 = px4.shape[0] > 0
    wrench = np.empty(WRENCH_SIZE)
    cmd = np.empty(N_ROTORS)
    body_acc = np.empty(3)
    s = np.empty(STATE_SIZE)
    r_mid, r_end = np.empty(N_ROTORS), np.empty(N_ROTORS)
    h = dt / lag_steps
    lag_half, lag_full = math.exp(-0.5 * h * inv_tau), math.exp(-h * inv_tau)
    k1, k2, k3, k4 = np.empty(STATE_SIZE), np.empty(STATE_SIZE), np.empty(STATE_SIZE), np.empty(STATE_SIZE)
    for i in range(n):
        xi = x[i]
        for _ in range(substeps):
            if active[i] and use_px4:  # PX4's RateControl, normalised, times the unit torque
                airborne = xi[PZ] < 0.0
                wrench[THRUST] = thrust[i]
                for a in range(3):
                    w = xi[WX + a]
                    err = rate_sp[i, a] - w
                    u = px4[PX4_K + a] * (gp[a] * err - gd[a] * (w - prev_error[i, a]) / dt) + integral[i, a] \
                        + gff[a] * rate_sp[i, a]
                    if airborne:
                        f = err / I_FACTOR_RATE
                        f = max(0.0, 1.0 - f * f)
                        lim = px4[PX4_INT_LIM + a]
                        integral[i, a] = min(max(integral[i, a] + f * px4[PX4_K + a] * gi[a] * err * dt, -lim),
                                             lim)
                    prev_error[i, a] = w
                    wrench[TAU_X + a] = px4[PX4_TAU_MAX + a] * min(max(u, -1.0), 1.0)
            elif active[i]:  # body-rate PID -> torques, eq (6) inverted
                wx, wy, wz = xi[WX], xi[WY], xi[WZ]
                jx, jy, jz = J[AX] * wx, J[AY] * wy, J[AZ] * wz
                cx = wy * jz - wz * jy
                cy = wz * jx - wx * jz
                cz = wx * jy - wy * jx
                wrench[THRUST] = thrust[i]
                for a in range(3):
                    err = rate_sp[i, a] - xi[WX + a]
                    integral[i, a] = min(max(integral[i, a] + (gi[a] * dt) * err, -i_limit), i_limit)
                    acc = gp[a] * err + integral[i, a]
                    if use_d:
                        acc = acc + gd[a] * (err - prev_error[i, a]) / dt
                    if use_ff:
                        acc = acc + gff[a] * rate_sp[i, a]
                    prev_error[i, a] = err
                    wrench[TAU_X + a] = J[a] * acc
                wrench[TAU_X] += cx
                wrench[TAU_Y] += cy
                wrench[TAU_Z] += cz
            else:
                for r in range(WRENCH_SIZE):
                    wrench[r] = fixed[i, r]
            _mix(wrench, inv_a, w2_max, cmd)
            for j in range(N_ROTORS):
                if idle[i]:
                    cmd[j] = 0.0
                cmd[j] = min(max(cmd[j], 0.0), w_max)
                rotors_out[i, j] = cmd[j]
            if not motor_lag:  # rotor speeds equal the command; the wrench is held
                for j in range(N_ROTORS):
                    xi[ROTOR0 + j] = cmd[j]
                for r in range(WRENCH_SIZE):
                    wrench[r] = 0.0
                for j in range(N_ROTORS):
                    w2 = cmd[j] * cmd[j] * eff[i, j]
                    for r in range(WRENCH_SIZE):
                        wrench[r] += alloc[r, j] * w2
            # the NED force in body axes, with the attitude at the step start
            qw, qx, qy, qz = xi[QW], xi[QX], xi[QY], xi[QZ]
            fx, fy, fz = force[i, AX] * inv_m, force[i, AY] * inv_m, force[i, AZ] * inv_m
            body_acc[AX] = (qw * qw + qx * qx - qy * qy - qz * qz) * fx + 2.0 * (qx * qy + qw * qz) * fy \
                + 2.0 * (qx * qz - qw * qy) * fz
            body_acc[AY] = 2.0 * (qx * qy - qw * qz) * fx + (qw * qw - qx * qx + qy * qy - qz * qz) * fy \
                + 2.0 * (qy * qz + qw * qx) * fz
            body_acc[AZ] = 2.0 * (qx * qz + qw * qy) * fx + 2.0 * (qy * qz - qw * qx) * fy \
                + (qw * qw - qx * qx - qy * qy + qz * qz) * fz
            e = eff[i]
            if motor_lag:  # rotor speeds exact at the stage times (the lag is linear)
                for _ in range(lag_steps):
                    for j in range(N_ROTORS):
                        r_mid[j] = cmd[j] + (xi[ROTOR0 + j] - cmd[j]) * lag_half
                        r_end[j] = cmd[j] + (xi[ROTOR0 + j] - cmd[j]) * lag_full
                    _rk4(xi, s, k1, k2, k3, k4, h, True, r_mid, r_end, wrench, body_acc, cmd, alloc, e,
                         inv_m, J, inv_J, D, g, inv_tau)
            else:
                _rk4(xi, s, k1, k2, k3, k4, dt, False, r_mid, r_end, wrench, body_acc, cmd, alloc, e,
                     inv_m, J, inv_J, D, g, inv_tau)
            if ground and xi[PZ] > 0.0:  # stops at z = 0, level, at its heading
                qw, qx, qy, qz = xi[QW], xi[QX], xi[QY], xi[QZ]
                yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
                xi[PZ] = 0.0
                for c in (VX, VY, VZ, WX, WY, WZ, QX, QY):
                    xi[c] = 0.0
                xi[QW] = math.cos(yaw / 2)
                xi[QZ] = math.sin(yaw / 2)
            norm = math.sqrt(xi[QW] * xi[QW] + xi[QX] * xi[QX] + xi[QY] * xi[QY] + xi[QZ] * xi[QZ])
            for c in (QW, QX, QY, QZ):
                xi[c] /= norm


if numba is not None:
    _jit = numba.njit(cache=True, fastmath=False, nogil=True)
    _derivative = _jit(_derivative)
    _mix = _jit(_mix)
    _rk4 = _jit(_rk4)
    rate_mode_tick_compiled = _jit(rate_mode_tick)
else:
    rate_mode_tick_compiled = None
