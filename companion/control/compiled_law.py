"""The control law of :mod:`companion.control.compiled` for one vehicle, as scalar code:
:func:`~companion.control.prediction.predict_state`, :func:`~companion.control.saturated.control`,
:func:`~companion.control.saturated.yaw_torque`, :func:`~companion.control.setpoints.rate_setpoint`
and :func:`~companion.core.limits.limit_setpoint`, in the numpy reference's order of operations.
``st``, ``last``, ``c``, ``rm`` and ``out`` are laid out as :mod:`companion.lib.layout`'s
ST, WRENCH, CST, RM and OUT."""

from __future__ import annotations

import math

from companion.lib import layout
from companion.lib.layout import (CST_D, CST_DELTA, CST_G, CST_HEADING, CST_HORIZON, CST_J, CST_KD, CST_KP, CST_MASS,
                                  CST_SWING, CST_YAW_KD, CST_YAW_KP, OUT_CLIPPED, OUT_MAX_ABS_RATE, OUT_NOT_FINITE,
                                  OUT_RATES, OUT_THRUST, OUT_WRENCH, RM_BW, RM_GAIN, RM_HOVER, RM_J, RM_MAX_RATE,
                                  RM_MAX_THRUST, RM_ON, ST_P, ST_V, ST_W, WRENCH_T, WRENCH_TAU, X, Y, Z)

from companion.lib.jit import numba  # optional (extra fast): None where absent

LAYOUT_STAMP = 0x08375984  # layout.stamp(layout) these kernels were written (and numba-cached) for
if layout.stamp(layout) != LAYOUT_STAMP:  # pragma: no cover - a layout changed: see companion.lib.layout
    raise ImportError("companion.lib.layout changed: check compiled_law's kernels, then its LAYOUT_STAMP")


def _mv(a00, a01, a02, a10, a11, a12, a20, a21, a22, x, y, z):
    return a00 * x + a01 * y + a02 * z, a10 * x + a11 * y + a12 * z, a20 * x + a21 * y + a22 * z


def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def control_law(st, last, c, rm, r00, r01, r02, r10, r11, r12, r20, r21, r22,
                prx, pry, prz, vrx, vry, vrz, arx, ary, arz, out):
    """The wrench out[OUT_WRENCH:] and, with a rate-loop model (rm[RM_ON]), the limited rate
    setpoint, thrust and limit flags (out[OUT_RATES:OUT_ACTIVE], out[OUT_NOT_FINITE:OUT_P2])."""
    mass, jx, jy, jz = c[CST_MASS], c[CST_J + X], c[CST_J + Y], c[CST_J + Z]
    dx, dy, dz, delta = c[CST_D + X], c[CST_D + Y], c[CST_D + Z], c[CST_DELTA]
    g, h = c[CST_G], c[CST_HORIZON]
    vx, vy, vz, wx, wy, wz = st[ST_V + X], st[ST_V + Y], st[ST_V + Z], st[ST_W + X], st[ST_W + Y], st[ST_W + Z]
    # prediction.predict_state under the held wrench
    gx, gy, gz = _cross(wx, wy, wz, jx * wx, jy * wy, jz * wz)
    wdx = (last[WRENCH_TAU + X] - gx) / jx
    wdy = (last[WRENCH_TAU + Y] - gy) / jy
    wdz = (last[WRENCH_TAU + Z] - gz) / jz
    cx, cy, cz = _cross(wx, wy, wz, vx, vy, vz)
    vdx = g * r20 - cx - dx * vx
    vdy = g * r21 - cy - dy * vy
    vdz = g * r22 - cz - dz * vz
    vdz -= last[WRENCH_T] / mass
    hh = 0.5 * h
    px_, py_, pz_ = _mv(r00, r01, r02, r10, r11, r12, r20, r21, r22,
                        vx + hh * (vdx + cx), vy + hh * (vdy + cy), vz + hh * (vdz + cz))
    hh2 = 0.5 * h * h
    f0, f1, f2 = h * wx + hh2 * wdx, h * wy + hh2 * wdy, h * wz + hh2 * wdz
    # _exp_so3: I + K + K K / 2 with K = S(phi)
    k00, k01, k02 = 0.0, -f2, f1
    k10, k11, k12 = f2, 0.0, -f0
    k20, k21, k22 = -f1, f0, 0.0
    e00 = 1.0 + k00 + 0.5 * (k00 * k00 + k01 * k10 + k02 * k20)
    e01 = 0.0 + k01 + 0.5 * (k00 * k01 + k01 * k11 + k02 * k21)
    e02 = 0.0 + k02 + 0.5 * (k00 * k02 + k01 * k12 + k02 * k22)
    e10 = 0.0 + k10 + 0.5 * (k10 * k00 + k11 * k10 + k12 * k20)
    e11 = 1.0 + k11 + 0.5 * (k10 * k01 + k11 * k11 + k12 * k21)
    e12 = 0.0 + k12 + 0.5 * (k10 * k02 + k11 * k12 + k12 * k22)
    e20 = 0.0 + k20 + 0.5 * (k20 * k00 + k21 * k10 + k22 * k20)
    e21 = 0.0 + k21 + 0.5 * (k20 * k01 + k21 * k11 + k22 * k21)
    e22 = 1.0 + k22 + 0.5 * (k20 * k02 + k21 * k12 + k22 * k22)
    a00, a10, a20 = _mv(r00, r01, r02, r10, r11, r12, r20, r21, r22, e00, e10, e20)
    a01, a11, a21 = _mv(r00, r01, r02, r10, r11, r12, r20, r21, r22, e01, e11, e21)
    a02, a12, a22 = _mv(r00, r01, r02, r10, r11, r12, r20, r21, r22, e02, e12, e22)
    pcx, pcy, pcz = st[ST_P + X] + h * px_, st[ST_P + Y] + h * py_, st[ST_P + Z] + h * pz_
    vx, vy, vz = vx + h * vdx, vy + h * vdy, vz + h * vdz
    wx, wy, wz = wx + h * wdx, wy + h * wdy, wz + h * wdz
    # tracking errors on the predicted state and reference
    e1x = (pcx + delta * a02) - (prx + h * vrx + hh2 * arx)
    e1y = (pcy + delta * a12) - (pry + h * vry + hh2 * ary)
    e1z = (pcz + delta * a22) - (prz + h * vrz + hh2 * arz)
    ox, oy, oz = _cross(wx, wy, wz, 0.0, 0.0, delta)
    qx, qy, qz = _mv(a00, a01, a02, a10, a11, a12, a20, a21, a22, vx + ox, vy + oy, vz + oz)
    e2x, e2y, e2z = qx - (vrx + h * arx), qy - (vry + h * ary), qz - (vrz + h * arz)
    # saturated.control
    kp, ks = c[CST_KP], c[CST_SWING]
    t0, t1, t2 = math.tanh(e1x), math.tanh(e1y), math.tanh(e1z)
    wlx = arx + (-kp * ((1.0 - t0 * t0) * e1x + t0) - c[CST_KD + X] * math.tanh(e2x))
    wly = ary + (-kp * ((1.0 - t1 * t1) * e1y + t1) - c[CST_KD + Y] * math.tanh(e2y))
    wlz = arz + (-kp * ((1.0 - t2 * t2) * e1z + t2) - c[CST_KD + Z] * math.tanh(e2z))
    if ks != 0.0:
        sx, sy, sz = _mv(a00, a01, a02, a10, a11, a12, a20, a21, a22, ox, oy, oz)
        wlx, wly, wlz = wlx + -ks * sx, wly + -ks * sy, wlz + -ks * sz
    else:
        wlx, wly, wlz = wlx + 0.0, wly + 0.0, wlz + 0.0
    gx, gy, gz = _cross(wx, wy, wz, jx * wx, jy * wy, jz * wz)
    gx, gy, gz = gx / jx, gy / jy, gz / jz
    w2x, w2y, w2z = _cross(wx, wy, wz, ox, oy, oz)
    bx, by, bz = _cross(0.0, 0.0, delta, gx, gy, gz)
    drx = w2x + g * a20 - dx * vx + bx
    dry = w2y + g * a21 - dy * vy + by
    drz = w2z + g * a22 - dz * vz + bz
    te0, te1, te2 = _mv(a00, a10, a20, a01, a11, a21, a02, a12, a22, e2x, e2y, e2z)
    tw0, tw1, tw2 = _mv(a00, a10, a20, a01, a11, a21, a02, a12, a22, wlx, wly, wlz)
    y0 = -drx - dx * te0 + tw0
    y1 = -dry - dy * te1 + tw1
    y2 = -drz - dz * te2 + tw2
    thrust, tau_x, tau_y = -mass * y2, -jx * y1 / delta, jy * y0 / delta
    # saturated.yaw_torque
    yaw = math.atan2(a10, a00)
    e = c[CST_HEADING] - yaw
    err = math.atan2(math.sin(e), math.cos(e))
    tau_z = jz * (c[CST_YAW_KP] * err - c[CST_YAW_KD] * wz) + (jy - jx) * wx * wy
    out[OUT_WRENCH + WRENCH_T] = thrust
    out[OUT_WRENCH + WRENCH_TAU + X] = tau_x
    out[OUT_WRENCH + WRENCH_TAU + Y] = tau_y
    out[OUT_WRENCH + WRENCH_TAU + Z] = tau_z
    if rm[RM_ON] > 0.5:
        _rates(rm, thrust, tau_x, tau_y, tau_z, wx, wy, wz, out)


def _rates(rm, thrust, tau_x, tau_y, tau_z, wx, wy, wz, out):
    """setpoints.rate_setpoint then core.limits.limit_setpoint."""
    jx, jy, jz = rm[RM_J + X], rm[RM_J + Y], rm[RM_J + Z]
    gx, gy, gz = _cross(wx, wy, wz, jx * wx, jy * wy, jz * wz)
    rx = (wx + (tau_x - gx) / jx / rm[RM_BW + X]) / rm[RM_GAIN + X]
    ry = (wy + (tau_y - gy) / jy / rm[RM_BW + Y]) / rm[RM_GAIN + Y]
    rz = (wz + (tau_z - gz) / jz / rm[RM_BW + Z]) / rm[RM_GAIN + Z]
    f = thrust / rm[RM_MAX_THRUST]
    if f == f:  # noqa: PLR0124 - not NaN (numba compiles it as is)
        f = min(max(f, 0.0), 1.0)
    lim = rm[RM_MAX_RATE]
    out[OUT_NOT_FINITE] = out[OUT_CLIPPED] = 0.0
    if not (math.isfinite(rx) and math.isfinite(ry) and math.isfinite(rz) and math.isfinite(f)):
        out[OUT_RATES + X] = out[OUT_RATES + Y] = out[OUT_RATES + Z] = 0.0
        out[OUT_THRUST] = rm[RM_HOVER]
        out[OUT_NOT_FINITE] = 1.0
        return
    big = max(abs(rx), abs(ry), abs(rz))
    out[OUT_MAX_ABS_RATE] = big
    if big > lim:
        out[OUT_CLIPPED] = 1.0
    out[OUT_RATES + X] = min(max(rx, -lim), lim)
    out[OUT_RATES + Y] = min(max(ry, -lim), lim)
    out[OUT_RATES + Z] = min(max(rz, -lim), lim)
    out[OUT_THRUST] = f


if numba is not None:
    _jit = numba.njit(cache=True, fastmath=False, nogil=True)
    _mv = _jit(_mv)
    _cross = _jit(_cross)
    _rates = _jit(_rates)
    control_law = _jit(control_law)
