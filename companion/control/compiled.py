"""One vehicle's control step as scalar code, which numba (optional extra ``fast``) compiles.

The numpy modules (:mod:`companion.control.nsb`, :mod:`~companion.control.guidance`,
:mod:`~companion.control.prediction`, :mod:`~companion.control.saturated`,
:mod:`~companion.control.setpoints`, :mod:`companion.core.limits`) are the reference; this
file writes the same arithmetic, in the same order, for a single vehicle, so that numpy's
per-call cost (a few microseconds per small-array operation, hundreds per step) goes.
Without numba the kernel runs as plain Python (slowly), which the tests use to hold it to
the reference where numba is absent. The wrapper is :mod:`companion.control.compiled_step`.

The float64 vectors ``st``, ``des``, ``mem`` (the reference filter), ``tr``, ``c``, ``rm``,
``last`` (a wrench), ``rows`` and ``out`` are laid out as :mod:`companion.lib.layout`
names them (ST, DES, MEM, TR, CST, RM, WRENCH, ROWS, OUT).
Two or more active avoidance rows need a pseudo-inverse (:mod:`companion.control.compiled_pinv`);
where their matrix is too ill-conditioned for two SVDs to agree to 1e-9, the kernel returns
:data:`NEEDS_ROWS` with the rows sorted into ``rows``, the wrapper computes p_r_dot with
numpy's :func:`~companion.control.nsb.combine` and calls again with it (``use_v``).
"""

from __future__ import annotations

import math

from companion.control.compiled_law import control_law
from companion.control.compiled_pinv import clip, combine_rows
from companion.lib import layout
from companion.lib.layout import (CST_ACCEL_MAX, CST_CIRCULATION, CST_DELTA, CST_DT, CST_K_V, CST_L2, CST_LAMBDA1,
                                  CST_NSB, CST_RADIUS, CST_S_MAX1, CST_S_MAX2, CST_SATURATED, CST_TAU, DES_A, DES_P,
                                  DES_V, MEM_A, MEM_P, MEM_STARTED, MEM_V, OUT_ACTIVE, OUT_CIRC, OUT_P2, OUT_PO, OUT_PR,
                                  OUT_PRD, OUT_PRDD, OUT_VC, PLANE_A, PLANE_B, PLANE_ROW, QW, QX, QY, QZ, ROWS_DIST,
                                  ROWS_R, ROWS_RADIUS, ROWS_SIZE, ST_P, ST_Q, TR_C, TR_PHASE, TR_PLANE, TR_R, TR_RATE,
                                  X, Y, Z)

from companion.lib.jit import numba  # optional (extra fast): None where absent

DONE, NEEDS_ROWS = 0, 1
LAYOUT_STAMP = 0x08375984  # layout.stamp(layout) these kernels were written (and numba-cached) for
if layout.stamp(layout) != LAYOUT_STAMP:  # pragma: no cover - a layout changed: see companion.lib.layout
    raise ImportError("companion.lib.layout changed: check compiled's kernels, then its LAYOUT_STAMP")
DBL_MAX = 1.7976931348623157e308


def circle_reference(tr, t, des):
    """mission.Vehicle.reference of a circle (eqs 27-29) into ``des`` (layout.DES); ``tr``: layout.TR."""
    w, r = tr[TR_RATE], tr[TR_R]
    wt = w * t + tr[TR_PHASE]
    cos, sin = math.cos(wt), math.sin(wt)
    for i in range(3):
        a, b = tr[TR_PLANE + PLANE_ROW * i + PLANE_A], tr[TR_PLANE + PLANE_ROW * i + PLANE_B]
        des[DES_P + i] = tr[TR_C + i] + ((r * a) * cos + (r * b) * sin)
        des[DES_V + i] = (r * w * a) * -sin + (r * w * b) * cos
        des[DES_A + i] = (-r * w * w * a) * cos + (-r * w * w * b) * sin


def _nan_to_num(x):
    if x != x:  # noqa: PLR0124 - NaN (numba compiles it as is)
        return 0.0
    if x == math.inf:
        return DBL_MAX
    if x == -math.inf:
        return -DBL_MAX
    return x


def _nsb(mem, des, others, others_vel, radius, c, rows, work, out):
    """p_r_dot of nsb.nsb_velocity into out[OUT_VC:] and the active row count, or NEEDS_ROWS."""
    px, py, pz = mem[MEM_P + X], mem[MEM_P + Y], mem[MEM_P + Z]
    d, lam1, s1, s2m = c[CST_RADIUS], c[CST_LAMBDA1], c[CST_S_MAX1], c[CST_S_MAX2]
    sat, circ_gain, k_v = c[CST_SATURATED] > 0.5, c[CST_CIRCULATION], c[CST_K_V]
    m = others.shape[0]
    p2x = des[DES_V + X] + c[CST_L2 + X] * (des[DES_P + X] - px)
    p2y = des[DES_V + Y] + c[CST_L2 + Y] * (des[DES_P + Y] - py)
    p2z = des[DES_V + Z] + c[CST_L2 + Z] * (des[DES_P + Z] - pz)
    if sat:
        s2x, s2y, s2z = clip(p2x, s2m), clip(p2y, s2m), clip(p2z, s2m)
    else:
        s2x, s2y, s2z = p2x, p2y, p2z
    cx = cy = cz = 0.0
    count = 0
    for j in range(m):
        dx, dy, dz = px - others[j, X], py - others[j, Y], pz - others[j, Z]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        if not math.isfinite(dist):
            dist = math.inf
        rad = d if radius.shape[0] == 0 else radius[j]
        if k_v > 0.0:
            if others_vel.shape[0] == 0:
                rx, ry, rz = mem[MEM_V + X] - 0.0, mem[MEM_V + Y] - 0.0, mem[MEM_V + Z] - 0.0
            else:
                rx = mem[MEM_V + X] - _nan_to_num(others_vel[j, X])
                ry = mem[MEM_V + Y] - _nan_to_num(others_vel[j, Y])
                rz = mem[MEM_V + Z] - _nan_to_num(others_vel[j, Z])
            dot = _nan_to_num(dx) * rx + _nan_to_num(dy) * ry + _nan_to_num(dz) * rz
            closing = _nan_to_num(-dot / dist) if dist != 0.0 else _nan_to_num(-dot * math.inf if dot != 0.0
                                                                                 else math.nan)
            rad = rad + k_v * max(0.0, closing)
        if circ_gain > 0.0:
            rad2 = 2.0 * rad
            if dist < rad2 and dist > 1e-9:
                r0, r1 = dx / dist, dy / dist
                norm = math.sqrt(r1 * r1 + r0 * r0 + 0.0)
                if norm > 1e-9:
                    sx, sy = r1 / norm, -r0 / norm
                else:
                    sx = sy = 0.0
                w = (rad2 - dist) / rad2
                cx += w * sx
                cy += w * sy
        if dist < rad and dist > 1e-9:
            # insertion (stable) by distance, for the general case
            k = count
            while k > 0 and rows[k - 1, ROWS_DIST] > dist:
                for col in range(ROWS_SIZE):
                    rows[k, col] = rows[k - 1, col]
                k -= 1
            rows[k, ROWS_R + X], rows[k, ROWS_R + Y], rows[k, ROWS_R + Z] = dx / dist, dy / dist, dz / dist
            rows[k, ROWS_DIST], rows[k, ROWS_RADIUS] = dist, rad
            count += 1
    cx, cy, cz = circ_gain * cx, circ_gain * cy, circ_gain * cz
    if circ_gain <= 0.0:
        cx = cy = cz = 0.0
    out[OUT_ACTIVE] = count
    out[OUT_P2 + X], out[OUT_P2 + Y], out[OUT_P2 + Z] = p2x, p2y, p2z
    out[OUT_CIRC + X], out[OUT_CIRC + Y], out[OUT_CIRC + Z] = cx, cy, cz
    if count == 0:
        out[OUT_VC + X], out[OUT_VC + Y], out[OUT_VC + Z] = s2x, s2y, s2z
    elif count == 1:
        j = 0
        rx, ry, rz = rows[j, ROWS_R + X], rows[j, ROWS_R + Y], rows[j, ROWS_R + Z]
        dist, rad = rows[j, ROWS_DIST], rows[j, ROWS_RADIUS]
        gain = lam1 * (rad - dist)
        p1x, p1y, p1z = rx * gain, ry * gain, rz * gain
        if sat:
            p1x, p1y, p1z = clip(p1x, s1), clip(p1y, s1), clip(p1z, s1)
        lx, ly, lz = s2x + cx, s2y + cy, s2z + cz
        dot = rx * lx + ry * ly + rz * lz
        out[OUT_VC + X] = p1x + lx - rx * dot
        out[OUT_VC + Y] = p1y + ly - ry * dot
        out[OUT_VC + Z] = p1z + lz - rz * dot
    elif not combine_rows(rows, count, c, p2x, p2y, p2z, cx, cy, cz, work, out):
        return NEEDS_ROWS
    return DONE


def control_step(st, des, others, others_vel, radius, mem, last, c, rm, v_in, use_v, rows, work, out):
    """One control step (core.step.ControlCore.step for one vehicle) into ``out``; ``mem``
    (the reference filter) advances. Returns DONE, or NEEDS_ROWS before changing anything
    but the filter's start (call again with ``use_v`` and p_r_dot in ``v_in``)."""
    delta, dt = c[CST_DELTA], c[CST_DT]
    qw, qx, qy, qz = st[ST_Q + QW], st[ST_Q + QX], st[ST_Q + QY], st[ST_Q + QZ]
    # frames.quat_to_rotation
    r00 = qw * qw + qx * qx - qy * qy - qz * qz
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = qw * qw - qx * qx + qy * qy - qz * qz
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = qw * qw - qx * qx - qy * qy + qz * qz
    pox = st[ST_P + X] + delta * r02  # displaced_point
    poy = st[ST_P + Y] + delta * r12
    poz = st[ST_P + Z] + delta * r22
    out[OUT_PO + X], out[OUT_PO + Y], out[OUT_PO + Z] = pox, poy, poz
    nsb = c[CST_NSB] > 0.5
    if nsb:
        if mem[MEM_STARTED] == 0.0:  # the filter starts where the vehicle is
            mem[MEM_P + X], mem[MEM_P + Y], mem[MEM_P + Z] = pox, poy, poz
            for i in range(3):
                mem[MEM_V + i] = 0.0
                mem[MEM_A + i] = 0.0
            mem[MEM_STARTED] = 1.0
        if use_v:
            vcx, vcy, vcz = v_in[X], v_in[Y], v_in[Z]
        else:
            if _nsb(mem, des, others, others_vel, radius, c, rows, work, out) == NEEDS_ROWS:
                return NEEDS_ROWS
            vcx, vcy, vcz = out[OUT_VC + X], out[OUT_VC + Y], out[OUT_VC + Z]
        # nsb.ReferenceGenerator.step: the reference is the state before the step
        prx, pry, prz = mem[MEM_P + X], mem[MEM_P + Y], mem[MEM_P + Z]
        vrx, vry, vrz = mem[MEM_V + X], mem[MEM_V + Y], mem[MEM_V + Z]
        arx, ary, arz = mem[MEM_A + X], mem[MEM_A + Y], mem[MEM_A + Z]
        wf = 1.0 / max(c[CST_TAU], 2.0 * dt)
        jkx = wf * wf * (vcx - vrx) - 2.0 * wf * arx
        jky = wf * wf * (vcy - vry) - 2.0 * wf * ary
        jkz = wf * wf * (vcz - vrz) - 2.0 * wf * arz
        anx, any_, anz = arx + jkx * dt, ary + jky * dt, arz + jkz * dt
        norm = math.sqrt(anx * anx + any_ * any_ + anz * anz)
        if norm > c[CST_ACCEL_MAX]:
            s = c[CST_ACCEL_MAX] / max(norm, 1e-300)
            anx, any_, anz = anx * s, any_ * s, anz * s
            jkx, jky, jkz = (anx - arx) / dt, (any_ - ary) / dt, (anz - arz) / dt
        mem[MEM_P + X] = prx + dt * (vrx + dt * (0.5 * arx + dt * jkx / 6.0))
        mem[MEM_P + Y] = pry + dt * (vry + dt * (0.5 * ary + dt * jky / 6.0))
        mem[MEM_P + Z] = prz + dt * (vrz + dt * (0.5 * arz + dt * jkz / 6.0))
        mem[MEM_V + X] = vrx + dt * (arx + 0.5 * dt * jkx)
        mem[MEM_V + Y] = vry + dt * (ary + 0.5 * dt * jky)
        mem[MEM_V + Z] = vrz + dt * (arz + 0.5 * dt * jkz)
        mem[MEM_A + X], mem[MEM_A + Y], mem[MEM_A + Z] = anx, any_, anz
    else:
        out[OUT_ACTIVE] = 0.0
        prx, pry, prz = des[DES_P + X], des[DES_P + Y], des[DES_P + Z]
        vrx, vry, vrz = des[DES_V + X], des[DES_V + Y], des[DES_V + Z]
        arx, ary, arz = des[DES_A + X], des[DES_A + Y], des[DES_A + Z]
    out[OUT_PR + X], out[OUT_PR + Y], out[OUT_PR + Z] = prx, pry, prz
    out[OUT_PRD + X], out[OUT_PRD + Y], out[OUT_PRD + Z] = vrx, vry, vrz
    out[OUT_PRDD + X], out[OUT_PRDD + Y], out[OUT_PRDD + Z] = arx, ary, arz
    control_law(st, last, c, rm, r00, r01, r02, r10, r11, r12, r20, r21, r22,
                prx, pry, prz, vrx, vry, vrz, arx, ary, arz, out)
    return DONE


if numba is not None:
    _jit = numba.njit(cache=True, fastmath=False, nogil=True)
    _nan_to_num = _jit(_nan_to_num)
    _nsb = _jit(_nsb)
    control_step_compiled = _jit(control_step)
    circle_reference_compiled = _jit(circle_reference)
else:
    control_step_compiled = circle_reference_compiled = None
