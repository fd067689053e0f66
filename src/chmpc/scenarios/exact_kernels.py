"""The closed-form step checks of :mod:`chmpc.scenarios.exact` as compiled loops, row by row.

Each kernel is one row of the numpy functions it mirrors, written out as scalar arithmetic
with every operation in the same order (IEEE double, no fast-math, no contraction into fused
multiply-adds), so each intermediate value is the numpy path's own and the flags agree bit
for bit (``tests/scenarios/test_exact_kernels.py`` holds them to each other on random rows):

- :func:`distance_pair_safe`: ``intersection_step_pair_safe`` (the triangle-inequality shortcut,
  then ``min_distance_sq``: the closed form on a line, else the cubic's turning points and
  BISECTIONS halvings of each rising piece);
- :func:`highway_pair_safe`: ``highway_step_pair_safe`` (``gap_abs_min`` on the old and new lanes
  and the mixed pairs at the lane change);
- :func:`merging_road_safe`: ``merging_step_road_safe`` (``_x_range`` and ``_leaves_start``).

Where the numpy path is vectorised over rows it already evaluates every candidate of every
row; a row here does the same work without the temporaries, which is what made the checks
the larger part of level 0 and the rewards (many small calls). numba is optional
(``pip install 'chmpc[fast]'``): without it :data:`ENABLED` is False and the numpy functions
run. :data:`ENABLED` may be set False to run the numpy references (the tests do). Like the
rest of :mod:`chmpc.scenarios` this module imports numpy and core only (numba where present).
"""

from __future__ import annotations

import math

import numpy as np

try:
    import numba
except ImportError:  # the numpy functions of chmpc.scenarios.exact are used instead
    numba = None

#: Whether numba is importable.
AVAILABLE = numba is not None
#: Whether chmpc.scenarios.exact dispatches to these kernels (numpy paths when False).
ENABLED = AVAILABLE
#: Halvings of a bracket: chmpc.scenarios.exact.BISECTIONS (repeated: exact imports this module).
BISECTIONS = 40


def jit(fn):  # noqa: ANN001, ANN202
    """numba.njit with numpy's floating-point error model (division by zero gives inf, as in
    numpy; no exception), cached on disk; ``fn`` itself without numba."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn) if AVAILABLE else fn


@jit
def _clip(t: float, lo: float, hi: float) -> float:
    """np.clip of one float (NaN passes through)."""
    if t != t:
        return t
    if t < lo:
        return lo
    if t > hi:
        return hi
    return t


@jit
def _sign(g: float) -> float:
    """np.sign of one float."""
    if g > 0.0:
        return 1.0
    if g < 0.0:
        return -1.0
    return g  # 0.0, -0.0 or NaN, as np.sign returns them (a signed zero compares as zero)


@jit
def _along(x: float, h: float, v: float, a: float, t: float) -> float:
    """StepPath.x_at / y_at of one row: x + h (v t + 0.5 a t t) (path_along's order)."""
    return x + h * (v * t + 0.5 * a * t * t)


@jit
def _cubic(c3: float, c2: float, c1: float, c0: float, t: float) -> float:
    """exact._cubic_at of one row."""
    return ((c3 * t + c2) * t + c1) * t + c0


@jit
def _d2(x1: float, y1: float, v1: float, a1: float, h1x: float, h1y: float,
        x2: float, y2: float, v2: float, a2: float, h2x: float, h2y: float, t: float) -> float:
    """exact.distance_sq_at of one row at t."""
    dx = _along(x1, h1x, v1, a1, t) - _along(x2, h2x, v2, a2, t)
    dy = _along(y1, h1y, v1, a1, t) - _along(y2, h2y, v2, a2, t)
    return dx * dx + dy * dy


@jit
def _line_min(x1: float, y1: float, v1: float, a1: float, h1x: float, h1y: float,
              x2: float, y2: float, v2: float, a2: float, h2x: float, h2y: float,
              wx: float, wy: float, qx: float, qy: float, lo: float, hi: float) -> float:
    """The least D over exact._line_candidates' seven candidates of one row."""
    w_size = max(abs(wx), abs(wy))
    q_size = max(abs(qx), abs(qy))
    use_w = w_size >= q_size
    size = w_size if use_w else q_size
    moving = size > 0.0
    size1 = size if moving else 1.0
    ex = (wx if use_w else qx) / size1
    ey = (wy if use_w else qy) / size1
    ee = ex * ex + ey * ey
    ee1 = ee if moving else 1.0
    alpha = (wx * ex + wy * ey) / ee1
    beta = (qx * ex + qy * ey) / ee1
    s_star = -((x1 - x2) * ex + (y1 - y2) * ey) / ee1
    vertex = -alpha / beta if beta != 0.0 else lo
    half = 0.5 * beta
    disc = alpha * alpha + 4.0 * half * s_star
    quad = (half != 0.0) and (disc >= 0.0)
    lin = (half == 0.0) and (alpha != 0.0)
    sq = -0.5 * (alpha + math.copysign(math.sqrt(disc if quad else 0.0), alpha))
    if quad:
        r1 = sq / half
    elif lin:
        r1 = s_star / alpha
    else:
        r1 = lo
    r2 = -s_star / sq if (quad and sq != 0.0) else lo
    best = math.inf
    for k in range(5):
        t = lo if k == 0 else hi if k == 1 else vertex if k == 2 else r1 if k == 3 else r2
        t = _clip(t, lo, hi) if (moving and math.isfinite(t)) else lo
        d = _d2(x1, y1, v1, a1, h1x, h1y, x2, y2, v2, a2, h2x, h2y, t)
        if d != d:
            return d  # np.argmin picks the first NaN
        if d < best:
            best = d
    return best  # the two padding candidates are lo, already counted


@jit
def _curve_min(x1: float, y1: float, v1: float, a1: float, h1x: float, h1y: float,
               x2: float, y2: float, v2: float, a2: float, h2x: float, h2y: float,
               wx: float, wy: float, qx: float, qy: float, lo: float, hi: float) -> float:
    """The least D over the turning points and bracketed minima of one row (the cubic)."""
    rx, ry = x1 - x2, y1 - y2
    c3 = 0.5 * (qx * qx + qy * qy)
    c2 = 1.5 * (wx * qx + wy * qy)
    c1 = wx * wx + wy * wy + rx * qx + ry * qy
    c0 = rx * wx + ry * wy
    big_a, big_b, big_c = 3.0 * c3, 2.0 * c2, c1
    disc = big_b * big_b - 4.0 * big_a * big_c
    quad = (big_a != 0.0) and (disc >= 0.0)
    lin = (big_a == 0.0) and (big_b != 0.0)
    s = -0.5 * (big_b + math.copysign(math.sqrt(disc if quad else 0.0), big_b))
    if quad:
        r1 = s / big_a
    elif lin:
        r1 = -big_c / big_b
    else:
        r1 = lo
    r2 = big_c / s if (quad and s != 0.0) else lo
    pts = np.empty(4)
    pts[0], pts[1], pts[2], pts[3] = lo, _clip(r1, lo, hi), _clip(r2, lo, hi), hi
    for i in range(1, 4):  # insertion sort: the values np.sort gives (NaN last)
        p = pts[i]
        j = i - 1
        while j >= 0 and (pts[j] > p or (pts[j] != pts[j] and p == p)):
            pts[j + 1] = pts[j]
            j -= 1
        pts[j + 1] = p
    best = math.inf
    for k in range(4):
        d = _d2(x1, y1, v1, a1, h1x, h1y, x2, y2, v2, a2, h2x, h2y, pts[k])
        if d != d:
            return d  # np.argmin picks the first NaN
        if d < best:
            best = d
    for k in range(3):
        left, right = pts[k], pts[k + 1]
        t = left
        if _cubic(c3, c2, c1, c0, left) < 0.0 and _cubic(c3, c2, c1, c0, right) > 0.0:
            b_lo, b_hi = left, right
            for _ in range(BISECTIONS):
                mid = 0.5 * (b_lo + b_hi)
                if _cubic(c3, c2, c1, c0, mid) <= 0.0:
                    b_lo = mid
                else:
                    b_hi = mid
            t = b_lo
        d = _d2(x1, y1, v1, a1, h1x, h1y, x2, y2, v2, a2, h2x, h2y, t)
        if d != d:
            return d
        if d < best:
            best = d
    return best


@jit
def _min_d2(x1: float, y1: float, v1: float, a1: float, h1x: float, h1y: float,
            x2: float, y2: float, v2: float, a2: float, h2x: float, h2y: float) -> float:
    """exact.min_distance_sq of one row over [0, 1] (the least value; NaN where numpy's
    argmin would pick a NaN: any NaN candidate, as np.argmin returns the first NaN)."""
    wx, wy = h1x * v1 - h2x * v2, h1y * v1 - h2y * v2
    qx, qy = h1x * a1 - h2x * a2, h1y * a1 - h2y * a2
    if wx * qy - wy * qx == 0.0:
        return _line_min(x1, y1, v1, a1, h1x, h1y, x2, y2, v2, a2, h2x, h2y, wx, wy, qx, qy, 0.0, 1.0)
    return _curve_min(x1, y1, v1, a1, h1x, h1y, x2, y2, v2, a2, h2x, h2y, wx, wy, qx, qy, 0.0, 1.0)


@jit
def distance_row_safe(x1: float, y1: float, v1: float, a1: float, h1x: float, h1y: float,
                      x2: float, y2: float, v2: float, a2: float, h2x: float, h2y: float, separation: float) -> bool:
    """exact.intersection_step_pair_safe of one row without lane changes."""
    r0 = math.hypot(x1 - x2, y1 - y2)
    w = math.hypot(h1x * v1 - h2x * v2, h1y * v1 - h2y * v2)
    q = math.hypot(h1x * a1 - h2x * a2, h1y * a1 - h2y * a2)
    if r0 - w - 0.5 * q > separation * (1.0 + 1e-9) + 1e-9:
        return True
    return _min_d2(x1, y1, v1, a1, h1x, h1y, x2, y2, v2, a2, h2x, h2y) >= separation * separation


@jit
def distance_pair_safe(x1, y1, v1, a1, yn1, h1x, h1y, x2, y2, v2, a2, yn2, h2x, h2y,  # noqa: ANN001, ANN201
                       separation, out):
    """exact.intersection_step_pair_safe into ``out`` (bool, per row). Returns 1 (2) when a
    row that needs min_distance_sq has p1's (p2's) y_new != y, which the numpy path refuses
    (p1 reported first, as it checks p1 first), else 0."""
    bad1, bad2 = False, False
    lim = separation * (1.0 + 1e-9) + 1e-9
    for i in range(len(out)):
        r0 = math.hypot(x1[i] - x2[i], y1[i] - y2[i])
        w = math.hypot(h1x * v1[i] - h2x * v2[i], h1y * v1[i] - h2y * v2[i])
        q = math.hypot(h1x * a1[i] - h2x * a2[i], h1y * a1[i] - h2y * a2[i])
        if r0 - w - 0.5 * q > lim:
            out[i] = True
            continue
        bad1 = bad1 or yn1[i] != y1[i]
        bad2 = bad2 or yn2[i] != y2[i]
        out[i] = distance_row_safe(x1[i], y1[i], v1[i], a1[i], h1x, h1y, x2[i], y2[i], v2[i], a2[i], h2x, h2y,
                                   separation)
    return 1 if bad1 else 2 if bad2 else 0


@jit
def _gap_abs_min(x1: float, v1: float, a1: float, hx1: float, x2: float, v2: float, a2: float, hx2: float,
                 lo: float, hi: float) -> float:
    """exact.gap_abs_min of one row."""
    va = hx1 * v1 - hx2 * v2
    aa = hx1 * a1 - hx2 * a2
    vertex = _clip(-va / aa if aa != 0.0 else lo, lo, hi)
    g_lo = _along(x1, hx1, v1, a1, lo) - _along(x2, hx2, v2, a2, lo)
    g_v = _along(x1, hx1, v1, a1, vertex) - _along(x2, hx2, v2, a2, vertex)
    g_hi = _along(x1, hx1, v1, a1, hi) - _along(x2, hx2, v2, a2, hi)
    if _sign(g_lo) * _sign(g_v) <= 0.0 or _sign(g_v) * _sign(g_hi) <= 0.0:
        return 0.0
    return min(min(abs(g_lo), abs(g_v)), abs(g_hi))


@jit
def highway_row_safe(x1: float, y1: float, v1: float, a1: float, yn1: float, hx1: float,
                     x2: float, y2: float, v2: float, a2: float, yn2: float, hx2: float,
                     separation: float, lane_width: float, lane_tol: float, c: float) -> bool:
    """exact.highway_step_pair_safe of one row."""
    limit = lane_width - lane_tol
    ok = not (abs(yn1 - yn2) < limit) or (_gap_abs_min(x1, v1, a1, hx1, x2, v2, a2, hx2, c, 1.0) >= separation)
    if c > 0.0:
        ok = ok and (not (abs(y1 - y2) < limit) or (
            _gap_abs_min(x1, v1, a1, hx1, x2, v2, a2, hx2, 0.0, c) >= separation))
    far = abs(_along(x1, hx1, v1, a1, c) - _along(x2, hx2, v2, a2, c)) >= separation
    ok = ok and (not (abs(y1 - yn2) < limit) or far)
    return ok and (not (abs(yn1 - y2) < limit) or far)


@jit
def highway_pair_safe(x1, y1, v1, a1, yn1, hx1, x2, y2, v2, a2, yn2, hx2,  # noqa: ANN001, ANN201
                      separation, lane_width, lane_tol, c, out):
    """exact.highway_step_pair_safe into ``out`` (bool, per row); headings east (checked by the caller)."""
    for i in range(len(out)):
        out[i] = highway_row_safe(x1[i], y1[i], v1[i], a1[i], yn1[i], hx1, x2[i], y2[i], v2[i], a2[i], yn2[i], hx2,
                                  separation, lane_width, lane_tol, c)


@jit
def _x_lo_hi(x: float, v: float, a: float, hx: float, lo: float, hi: float) -> tuple[float, float]:
    """exact._x_range of one row: (min, max) of x(t) over [lo, hi]."""
    va, aa = hx * v, hx * a
    vertex = _clip(-va / aa if aa != 0.0 else lo, lo, hi)
    g0, g1, g2 = _along(x, hx, v, a, lo), _along(x, hx, v, a, vertex), _along(x, hx, v, a, hi)
    return min(min(g0, g1), g2), max(max(g0, g1), g2)


@jit
def merging_row_safe(x: float, y: float, v: float, a: float, yn: float, hx: float, x_start: float, x_end: float,
                     lane_width: float, c: float) -> bool:
    """exact.merging_step_road_safe of one row."""
    lo_new, hi_new = _x_lo_hi(x, v, a, hx, c, 1.0)
    ok = lo_new > x_start if yn > lane_width else hi_new <= x_end
    if c > 0.0:
        lo_old, hi_old = _x_lo_hi(x, v, a, hx, 0.0, c)
        u = hx * (v + a * 0.0)
        leaves = (u >= 0.0) and (u + 0.5 * hx * a * (c - 0.0) > 0.0)
        left_ok = (lo_old > x_start) or ((x == x_start) and leaves and (_along(x, hx, v, a, c) > x_start))
    else:
        lo_old = hi_old = x
        left_ok = lo_old > x_start
    return ok and (left_ok if y > lane_width else hi_old <= x_end)


@jit
def merging_road_safe(x, y, v, a, yn, hx, x_start, x_end, lane_width, c, out):  # noqa: ANN001, ANN201
    """exact.merging_step_road_safe into ``out`` (bool, per row); heading east (checked by the caller)."""
    for i in range(len(out)):
        out[i] = merging_row_safe(x[i], y[i], v[i], a[i], yn[i], hx, x_start, x_end, lane_width, c)
