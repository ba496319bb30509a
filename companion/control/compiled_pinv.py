"""Two or more active avoidance rows in the compiled step: eq (35)/(34) with J1^+ from a
one-sided Jacobi SVD, the scalar counterpart of :func:`companion.control.nsb.combine` with
:func:`~companion.control.nsb.avoidance_velocity` (numpy's ``pinv``: singular values below
1e-15 of the largest dropped).

The rows' matrix is ill-conditioned when the peers inside d lie nearly in one plane or
line (a swarm at one altitude); there two SVDs agree only to about 1e-16 cond(J1)^2 |p1|,
and a rank-deficient J1 is decided by rounding (numpy's cut-off), so above :data:`MAX_COND`
this gives up and the numpy reference itself decides.
"""

from __future__ import annotations

import math

from companion.lib import layout
from companion.lib.layout import (CST_LAMBDA1, CST_S_MAX1, CST_S_MAX2, CST_SATURATED, OUT_VC, ROWS_DIST, ROWS_RADIUS,
                                  WORK_NULL, WORK_P1, WORK_S, WORK_SIZE, WORK_W, X, Y, Z)

from companion.lib.jit import numba  # optional (extra fast): None where absent

MAX_COND = 1e2  # regular mode (unclipped, |p1| ~ cond): SVDs differ by ~4e-10 here
LAYOUT_STAMP = 0x08375984  # layout.stamp(layout) these kernels were written (and numba-cached) for
if layout.stamp(layout) != LAYOUT_STAMP:  # pragma: no cover - a layout changed: see companion.lib.layout
    raise ImportError("companion.lib.layout changed: check compiled_pinv's kernels, then its LAYOUT_STAMP")


def combine_rows(rows, k, c, p2x, p2y, p2z, cx, cy, cz, work, out):
    """p_r_dot into out[OUT_VC:] for the k sorted ``rows`` (layout.ROWS, k >= 2); False
    where J1 is too ill-conditioned to agree with numpy's pinv to 1e-9 (out untouched).
    ``work``: (max(k, 3) + WORK_SIZE, 3) scratch, its rows below B as layout.WORK."""
    tall = k >= 3  # B = J1 (k x 3) or J1^T (3 x k); columns of B orthogonalised by rotations W
    nr, nc = (k, 3) if tall else (3, k)
    for i in range(nr):
        for j in range(nc):
            work[i, j] = rows[i, j] if tall else rows[j, i]
    w = work[nr + WORK_W:nr + WORK_S]  # W (nc x nc) in the rows below B (WORK_S: the next field)
    for i in range(3):
        for j in range(3):
            w[i, j] = 1.0 if i == j else 0.0
    for _ in range(60):
        off = 0.0
        for p in range(nc - 1):
            for q in range(p + 1, nc):
                a = b = g = 0.0
                for i in range(nr):
                    a += work[i, p] * work[i, p]
                    b += work[i, q] * work[i, q]
                    g += work[i, p] * work[i, q]
                if g == 0.0 or a * b == 0.0:
                    continue
                off = max(off, abs(g) / math.sqrt(a * b))
                zeta = (b - a) / (2.0 * g)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + math.sqrt(1.0 + zeta * zeta))
                cs = 1.0 / math.sqrt(1.0 + t * t)
                sn = cs * t
                for i in range(nr):
                    x, y = work[i, p], work[i, q]
                    work[i, p], work[i, q] = cs * x - sn * y, sn * x + cs * y
                for i in range(nc):
                    x, y = w[i, p], w[i, q]
                    w[i, p], w[i, q] = cs * x - sn * y, sn * x + cs * y
        if off < 1e-15:
            break
    s_max = s_min = 0.0
    for j in range(nc):
        s = 0.0
        for i in range(nr):
            s += work[i, j] * work[i, j]
        s = math.sqrt(s)
        work[nr + WORK_S, j] = s
        s_max = max(s_max, s)
        s_min = s if j == 0 else min(s_min, s)
    if not (s_min > 0.0 and s_max < MAX_COND * s_min):
        return False
    lam1, sat, s1, s2 = c[CST_LAMBDA1], c[CST_SATURATED] > 0.5, c[CST_S_MAX1], c[CST_S_MAX2]
    p1, null = work[nr + WORK_P1], work[nr + WORK_NULL:nr + WORK_SIZE]  # p1 (3,) and I - J1^+ J1 (3, 3)
    for m in range(3):
        p1[m] = 0.0
        for n in range(3):
            null[m, n] = 1.0 if m == n else 0.0
    for j in range(nc):
        s = work[nr + WORK_S, j]
        # J1^+ b = sum_j x_j (y_j . b) / s_j and J1^+ J1 = sum_j x_j x_j^T, x in R^3, y in R^k
        dot = 0.0
        for i in range(k):
            yi = work[i, j] / s if tall else w[i, j]
            dot += yi * (lam1 * (rows[i, ROWS_RADIUS] - rows[i, ROWS_DIST]))
        for m in range(3):
            xm = w[m, j] if tall else work[m, j] / s
            p1[m] += xm * dot / s
            for n in range(3):
                null[m, n] -= xm * (w[n, j] if tall else work[n, j] / s)
    if sat:
        lx, ly, lz = clip(p2x, s2) + cx, clip(p2y, s2) + cy, clip(p2z, s2) + cz
        for m in range(3):
            p1[m] = clip(p1[m], s1)
    else:
        lx, ly, lz = p2x + cx, p2y + cy, p2z + cz
    for m in range(3):
        out[OUT_VC + m] = p1[m] + (null[m, X] * lx + null[m, Y] * ly + null[m, Z] * lz)
    return True


def clip(x, lim):
    """np.clip(x, -lim, lim), NaN kept (the kernels' one clip)."""
    if x < -lim:
        return -lim
    if x > lim:
        return lim
    return x


if numba is not None:
    _jit = numba.njit(cache=True, fastmath=False, nogil=True)
    clip = _jit(clip)
    combine_rows = _jit(combine_rows)
