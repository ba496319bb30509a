"""A fused, compiled form of one autopilot tick: rate loop -> mixer -> RK4 steps.

The numpy modules (:mod:`sitl.vehicle.rate_loop`, :mod:`sitl.vehicle.mixer`,
:mod:`sitl.vehicle.dynamics`) are the reference. This file writes the same arithmetic
as scalar loops over vehicles, which numba (optional extra ``fast``) compiles;
numpy's per-call cost then disappears for small batches. Without numba the
functions still run as plain Python (slowly), which the tests use to hold
them to the reference when numba is absent. State rows are laid out as
:mod:`sitl.vehicle.state` (written out as column numbers here: p 0-2, v 3-5,
q 6-9, omega 10-12, rotors 13-16); wrenches are [T, tau_x, tau_y, tau_z].
"""

from __future__ import annotations

import math

import numpy as np

try:  # optional: pip install 'quadswarm[fast]'
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

I_FACTOR_RATE = math.radians(400.0)  # as sitl.vehicle.px4_rate_control


def _derivative(s, wrench, body_acc, cmd, motor_lag, alloc, eff, inv_m, J, inv_J, D, g, inv_tau, out):
    """x_dot of eqs (4)-(7) for one state row ``s`` (17,) into ``out``; ``D`` (6,) is the
    translational then the angular damping (1/s; the angular one zero but for SIH's frame)."""
    if motor_lag:  # the wrench follows the lagged rotor speeds
        for r in range(4):
            wrench[r] = 0.0
        for j in range(4):
            w2 = s[13 + j] * s[13 + j] * eff[j]
            for r in range(4):
                wrench[r] += alloc[r, j] * w2
    vx, vy, vz = s[3], s[4], s[5]
    qw, qx, qy, qz = s[6], s[7], s[8], s[9]
    wx, wy, wz = s[10], s[11], s[12]
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    out[0] = r00 * vx + r01 * vy + r02 * vz  # eq (4)
    out[1] = r10 * vx + r11 * vy + r12 * vz
    out[2] = r20 * vx + r21 * vy + r22 * vz
    out[3] = g * r20 - (wy * vz - wz * vy) - D[0] * vx + body_acc[0]  # eq (5)
    out[4] = g * r21 - (wz * vx - wx * vz) - D[1] * vy + body_acc[1]
    out[5] = g * r22 - (wx * vy - wy * vx) - D[2] * vz + body_acc[2] - wrench[0] * inv_m
    out[6] = 0.5 * (-qx * wx - qy * wy - qz * wz)  # eq (7)
    out[7] = 0.5 * (qw * wx - qz * wy + qy * wz)
    out[8] = 0.5 * (qz * wx + qw * wy - qx * wz)
    out[9] = 0.5 * (-qy * wx + qx * wy + qw * wz)
    jx, jy, jz = J[0] * wx, J[1] * wy, J[2] * wz
    out[10] = inv_J[0] * (wrench[1] - (wy * jz - wz * jy)) - D[3] * wx  # eq (6)
    out[11] = inv_J[1] * (wrench[2] - (wz * jx - wx * jz)) - D[4] * wy
    out[12] = inv_J[2] * (wrench[3] - (wx * jy - wy * jx)) - D[5] * wz
    for j in range(4):
        out[13 + j] = (cmd[j] - s[13 + j]) * inv_tau if motor_lag else 0.0


def _mix(wrench, inv_a, w2_max, out):
    """Rotor speeds for one wrench, as :class:`sitl.vehicle.mixer.Mixer` (yaw given up first)."""
    bad = False
    for j in range(4):
        w2 = inv_a[j, 0] * wrench[0] + inv_a[j, 1] * wrench[1] + inv_a[j, 2] * wrench[2] \
            + inv_a[j, 3] * wrench[3]
        out[j] = w2
        if w2 < 0.0 or w2 > w2_max:
            bad = True
    if bad:
        share = math.inf
        for j in range(4):
            base = inv_a[j, 0] * wrench[0] + inv_a[j, 1] * wrench[1] + inv_a[j, 2] * wrench[2]
            yaw = wrench[3] * inv_a[j, 3]
            if yaw > 0.0:
                lim = (w2_max - base) / yaw if base >= 0.0 else 0.0
            elif yaw < 0.0:
                lim = -base / yaw if base <= w2_max else 0.0
            else:
                lim = math.inf
            share = min(share, lim)
        share = min(max(share, 0.0), 1.0)
        for j in range(4):
            base = inv_a[j, 0] * wrench[0] + inv_a[j, 1] * wrench[1] + inv_a[j, 2] * wrench[2]
            out[j] = base + share * (wrench[3] * inv_a[j, 3])
    for j in range(4):
        out[j] = math.sqrt(min(max(out[j], 0.0), w2_max))


def _rk4(xi, s, k1, k2, k3, k4, h, lag, r_mid, r_end, wrench, body_acc, cmd, alloc, e, inv_m, J,
         inv_J, D, g, inv_tau):
    """One RK4 step of h on the row ``xi`` in place (rotor columns set exactly with ``lag``)."""
    _derivative(xi, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k1)
    for c in range(17):
        s[c] = xi[c] + (0.5 * h) * k1[c]
    if lag:
        for j in range(4):
            s[13 + j] = r_mid[j]
    _derivative(s, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k2)
    for c in range(17):
        s[c] = xi[c] + (0.5 * h) * k2[c]
    if lag:
        for j in range(4):
            s[13 + j] = r_mid[j]
    _derivative(s, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k3)
    for c in range(17):
        s[c] = xi[c] + h * k3[c]
    if lag:
        for j in range(4):
            s[13 + j] = r_end[j]
    _derivative(s, wrench, body_acc, cmd, lag, alloc, e, inv_m, J, inv_J, D, g, inv_tau, k4)
    for c in range(17):
        xi[c] = xi[c] + (h / 6.0) * (k1[c] + 2.0 * (k2[c] + k3[c]) + k4[c])
    if lag:
        for j in range(4):
            xi[13 + j] = r_end[j]


def rate_mode_tick(x, rate_sp, thrust, active, fixed, idle, force, eff, integral, prev_error,
                   gp, gi, gd, gff, i_limit, px4, dt, substeps, motor_lag, ground, alloc, inv_a, w2_max,
                   w_max, inv_m, J, inv_J, D, g, inv_tau, lag_steps, rotors_out):
    """Advance every row of ``x`` (N, 17) in place by ``substeps`` physics steps of ``dt``.

    Per step: the PID rate loop (rows with ``active``; else the ``fixed`` wrench),
    the mixer, zero rotors for ``idle`` rows, then one RK4 step with the rotor
    command, the NED ``force`` (N, 3) and the rotor ``eff`` (N, 4) held, ground
    contact and a unit quaternion; with ``motor_lag``, ``lag_steps`` RK4 sub-steps. ``integral``/``prev_error`` (N, 3) are the
    rate loop's state. The last rotor command is left in ``rotors_out`` (N, 4). ``px4`` empty:
    the physical PID of :mod:`sitl.vehicle.rate_loop`; else [K(3), INT_LIM(3), tau_max(3)] and PX4's
    structure (:mod:`sitl.vehicle.px4_rate_control`; ``prev_error`` then holds the last rate).
    """
    n = x.shape[0]
    use_d = gd[0] != 0.0 or gd[1] != 0.0 or gd[2] != 0.0
    use_ff = gff[0] != 0.0 or gff[1] != 0.0 or gff[2] != 0.0
    use_px4 = px4.shape[0] > 0
    wrench = np.empty(4)
    cmd = np.empty(4)
    body_acc = np.empty(3)
    s = np.empty(17)
    r_mid, r_end = np.empty(4), np.empty(4)
    h = dt / lag_steps
    lag_half, lag_full = math.exp(-0.5 * h * inv_tau), math.exp(-h * inv_tau)
    k1, k2, k3, k4 = np.empty(17), np.empty(17), np.empty(17), np.empty(17)
    for i in range(n):
        xi = x[i]
        for _ in range(substeps):
            if active[i] and use_px4:  # PX4's RateControl, normalised, times the unit torque
                airborne = xi[2] < 0.0
                wrench[0] = thrust[i]
                for a in range(3):
                    w = xi[10 + a]
                    err = rate_sp[i, a] - w
                    u = px4[a] * (gp[a] * err - gd[a] * (w - prev_error[i, a]) / dt) + integral[i, a] \
                        + gff[a] * rate_sp[i, a]
                    if airborne:
                        f = err / I_FACTOR_RATE
                        f = max(0.0, 1.0 - f * f)
                        lim = px4[3 + a]
                        integral[i, a] = min(max(integral[i, a] + f * px4[a] * gi[a] * err * dt, -lim), lim)
                    prev_error[i, a] = w
                    wrench[1 + a] = px4[6 + a] * min(max(u, -1.0), 1.0)
            elif active[i]:  # body-rate PID -> torques, eq (6) inverted
                wx, wy, wz = xi[10], xi[11], xi[12]
                jx, jy, jz = J[0] * wx, J[1] * wy, J[2] * wz
                cx = wy * jz - wz * jy
                cy = wz * jx - wx * jz
                cz = wx * jy - wy * jx
                wrench[0] = thrust[i]
                for a in range(3):
                    err = rate_sp[i, a] - xi[10 + a]
                    integral[i, a] = min(max(integral[i, a] + (gi[a] * dt) * err, -i_limit), i_limit)
                    acc = gp[a] * err + integral[i, a]
                    if use_d:
                        acc = acc + gd[a] * (err - prev_error[i, a]) / dt
                    if use_ff:
                        acc = acc + gff[a] * rate_sp[i, a]
                    prev_error[i, a] = err
                    wrench[1 + a] = J[a] * acc
                wrench[1] += cx
                wrench[2] += cy
                wrench[3] += cz
            else:
                for r in range(4):
                    wrench[r] = fixed[i, r]
            _mix(wrench, inv_a, w2_max, cmd)
            for j in range(4):
                if idle[i]:
                    cmd[j] = 0.0
                cmd[j] = min(max(cmd[j], 0.0), w_max)
                rotors_out[i, j] = cmd[j]
            if not motor_lag:  # rotor speeds equal the command; the wrench is held
                for j in range(4):
                    xi[13 + j] = cmd[j]
                for r in range(4):
                    wrench[r] = 0.0
                for j in range(4):
                    w2 = cmd[j] * cmd[j] * eff[i, j]
                    for r in range(4):
                        wrench[r] += alloc[r, j] * w2
            # the NED force in body axes, with the attitude at the step start
            qw, qx, qy, qz = xi[6], xi[7], xi[8], xi[9]
            fx, fy, fz = force[i, 0] * inv_m, force[i, 1] * inv_m, force[i, 2] * inv_m
            body_acc[0] = (qw * qw + qx * qx - qy * qy - qz * qz) * fx + 2.0 * (qx * qy + qw * qz) * fy \
                + 2.0 * (qx * qz - qw * qy) * fz
            body_acc[1] = 2.0 * (qx * qy - qw * qz) * fx + (qw * qw - qx * qx + qy * qy - qz * qz) * fy \
                + 2.0 * (qy * qz + qw * qx) * fz
            body_acc[2] = 2.0 * (qx * qz + qw * qy) * fx + 2.0 * (qy * qz - qw * qx) * fy \
                + (qw * qw - qx * qx - qy * qy + qz * qz) * fz
            e = eff[i]
            if motor_lag:  # rotor speeds exact at the stage times (the lag is linear)
                for _ in range(lag_steps):
                    for j in range(4):
                        r_mid[j] = cmd[j] + (xi[13 + j] - cmd[j]) * lag_half
                        r_end[j] = cmd[j] + (xi[13 + j] - cmd[j]) * lag_full
                    _rk4(xi, s, k1, k2, k3, k4, h, True, r_mid, r_end, wrench, body_acc, cmd, alloc, e,
                         inv_m, J, inv_J, D, g, inv_tau)
            else:
                _rk4(xi, s, k1, k2, k3, k4, dt, False, r_mid, r_end, wrench, body_acc, cmd, alloc, e,
                     inv_m, J, inv_J, D, g, inv_tau)
            if ground and xi[2] > 0.0:  # stops at z = 0, level, at its heading
                qw, qx, qy, qz = xi[6], xi[7], xi[8], xi[9]
                yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
                xi[2] = 0.0
                for c in (3, 4, 5, 10, 11, 12, 7, 8):
                    xi[c] = 0.0
                xi[6] = math.cos(yaw / 2)
                xi[9] = math.sin(yaw / 2)
            norm = math.sqrt(xi[6] * xi[6] + xi[7] * xi[7] + xi[8] * xi[8] + xi[9] * xi[9])
            for c in range(6, 10):
                xi[c] /= norm


if numba is not None:
    _jit = numba.njit(cache=True, fastmath=False, nogil=True)
    _derivative = _jit(_derivative)
    _mix = _jit(_mix)
    _rk4 = _jit(_rk4)
    rate_mode_tick_compiled = _jit(rate_mode_tick)
else:
    rate_mode_tick_compiled = None
