"""The safe set over the whole step, in closed form (Eq. AV_chance between the samples).

Within a step, t in [0, 1] the fraction of it, car i moves at its effective acceleration along
its heading h_i (chmpc.scenarios.vehicle):  s_i(t) = s_i + h_i (v_i t + a_i t^2 / 2), with v_i
and a_i in step units (speed [m/s] times dt, acceleration [m/s^2] times dt^2; see
:meth:`StepPath.of_motion`), so that nothing below depends on the sampling period.

Distance (the intersection's ||s^1 - s^2|| >= 1.2 l_car). The relative position is the
quadratic curve r(t) = r0 + w t + q t^2 / 2 with r0 = s_1 - s_2, w = h_1 v_1 - h_2 v_2,
q = h_1 a_1 - h_2 a_2, so D(t) = |r(t)|^2 is the quartic

    D(t) = |q|^2/4 t^4 + (w.q) t^3 + (|w|^2 + r0.q) t^2 + 2 (r0.w) t + |r0|^2,
    D'(t) = 2 f(t),  f(t) = r.r' = |q|^2/2 t^3 + 3/2 (w.q) t^2 + (|w|^2 + r0.q) t + r0.w.

Where w and q are exactly parallel (one car at rest, as level 0's frozen other is, or both on
one heading) r(t) runs along a line and the minimiser has a closed form
(:func:`_line_candidates`: no bisection). Otherwise: its minimum over [lo, hi] is at lo, hi or
a root of the cubic f. The roots of f' (a quadratic,
closed form) cut [lo, hi] into at most three pieces on which f is monotone; a piece on which f
rises from < 0 to > 0 brackets a local minimum of D, found by BISECTIONS halvings. D is then
evaluated, as the safe set evaluates it (dx^2 + dy^2 of the two positions), at the piece ends
and the bracketed points, and the least value is returned with its time. Degenerate cubics
(q = 0: f linear; equal accelerations on a common heading; repeated or no roots) need no
special case: a piece without a sign change contributes its ends only.

Error bound. The value returned is D at the returned time, so it is never below the true
minimum by more than one evaluation's rounding. Above it: D is flat at an interior minimiser
t*, so any t in the final bracket (width delta <= 2^-BISECTIONS) has D(t) - D(t*) <=
max|D''| delta^2 / 2, and where rounding misjudges the sign of f (|f| <= eta) the bracket
can drift by at most 2 eta in D; misplaced piece ends are candidates themselves. For
positions within +-300 m, speeds within +-30 m and accelerations within +-10 m per step (step
units: m/s and m/s^2 at dt = 1 s) all of this stays below MIN_DISTANCE_SQ_BOUND = 1e-9 m^2
(tests check it against an exact rational branch and bound; the excess seen there is below
1e-12 m^2).

Highway (Eq. safety_overtake, first bracket of Eq. safety_merge). Both cars head east; the gap
g(t) = x_1(t) - x_2(t) is a quadratic, and the pair is unsafe at t iff |g(t)| < 1.6 l_car and
|y_1 - y_2| < w_lane - tol. min |g| over an interval is 0 if g changes sign on it, else the
least |g| at its ends and its vertex (the vertex splits it into two monotone pieces).

Road (second bracket of Eq. safety_merge): in the right lane the ego needs x <= x_end, in the
left lane x > x_start; x_1(t) is a quadratic (non-decreasing when v >= 0 and v + a >= 0, but
its vertex is handled anyway), so its extremes on an interval are at the ends or the vertex.

Lane changes happen at the fraction c of the step (SafetyConfig.lane_change_at) and follow
chmpc.scenarios.base.CheckPoints: lanes are the old ones on (0, c), the new ones on (c, 1],
and at c every old/new combination counts; t = 0 is the previous step's end and is not
re-checked (at c = 0 the pairs that involve a new lane are). The pairwise and the right-lane
violation sets are open in t, so an open piece may be replaced by its closure; the left
lane's (x <= x_start) is closed, so on (0, c] its start is treated exactly. One consequence:
a step that starts strictly outside an open safe-set condition is unsafe here (the violation
lasts into t > 0), which a sampled check skipping t = 0 may not see.

Games: :func:`exact_step_safe` (game, states, u1, u2) -> (pairwise, road), the counterpart of
DrivingGame.step_is_safe's two parts, uses the game's ``exact_pair_safe`` / ``exact_road_safe``
(defined alongside the sampled rules they replace: a subclass that changes ``pair_safe``
without its exact form is refused, never given the parent's).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray, IntArray
from chmpc.scenarios import exact_kernels as kernels
from chmpc.scenarios.vehicle import path_along, step_units

if TYPE_CHECKING:  # base may import this module to wire the exact check in: no import cycle
    from chmpc.scenarios.base import DrivingGame

#: Halvings of a bracket around a minimiser of D: width 2^-40, D error ~ 1e-24 |D''| (one
#: constant for the numpy path and the compiled one).
BISECTIONS = kernels.BISECTIONS
#: The largest amount min_distance_sq may exceed the true minimum by [m^2] (module docstring).
MIN_DISTANCE_SQ_BOUND = 1e-9


@dataclass(frozen=True, eq=False)
class StepPath:
    """One car over one step: s(t) = (x, y) + h (v t + a t^2 / 2), y -> y_new at the change.

    t in [0, 1] is the FRACTION of the step, so ``v`` and ``a`` are in step units: for a step
    of dt seconds at speed v' [m/s] and effective acceleration a' [m/s^2], v = v' dt [m per
    step] and a = a' dt^2, which makes s(t) the double integrator's position at time t dt
    (build it with :meth:`of_motion`; with dt = 1 the physical values themselves). Arrays of
    one shape (n,), one row per step; ``y_new`` is the lateral position after a lane change
    (equal to y without one).
    """

    x: FloatArray
    y: FloatArray
    v: FloatArray
    a: FloatArray
    y_new: FloatArray
    heading: tuple[float, float]

    def __post_init__(self) -> None:
        arrays = [np.asarray(getattr(self, f), dtype=np.float64) for f in ("x", "y", "v", "a", "y_new")]
        if arrays[0].ndim == 1 and all(arr.shape == arrays[0].shape for arr in arrays):
            arrays = [np.ascontiguousarray(b) for b in arrays]  # what broadcasting equal shapes gives
        else:
            try:
                arrays = [np.ascontiguousarray(b) for b in np.broadcast_arrays(*arrays)]
            except ValueError:
                raise ConfigError("x", "x, y, v, a and y_new must have broadcastable shapes") from None
        if arrays[0].ndim != 1:
            raise ConfigError("x", f"must be one-dimensional (one row per step), got shape {arrays[0].shape}")
        # a finite sum has finite terms: one check where all is well, each array's otherwise
        if not np.isfinite(arrays[0] + arrays[1] + arrays[2] + arrays[3] + arrays[4]).all():
            for name, arr in zip(("x", "y", "v", "a", "y_new"), arrays):
                if not np.isfinite(arr).all():
                    raise ConfigError(name, "must be finite")
        for name, arr in zip(("x", "y", "v", "a", "y_new"), arrays):
            object.__setattr__(self, name, arr)
        hx, hy = (float(h) for h in self.heading)
        if not (np.isfinite(hx) and np.isfinite(hy)):
            raise ConfigError("heading", f"must be finite, got {self.heading!r}")
        object.__setattr__(self, "heading", (hx, hy))

    @classmethod
    def of_motion(cls, x: FloatArray, y: FloatArray, v: FloatArray, a: FloatArray, y_new: FloatArray,
                  heading: tuple[float, float], dt: float) -> StepPath:
        """The step of dt seconds from speed v [m/s] at effective acceleration a [m/s^2]:
        v and a scaled to step units (v dt, a dt^2), as chmpc.scenarios.vehicle.step_units does
        for the motion itself, so that x_at / y_at are bit for bit the sampled check's positions."""
        v_step, a_step = step_units(np.asarray(v, dtype=np.float64), np.asarray(a, dtype=np.float64), dt)
        return cls(x, y, v_step, a_step, y_new, heading)

    @property
    def n(self) -> int:
        return len(self.x)

    def take(self, rows: IntArray) -> StepPath:
        """The same paths restricted to the given rows (checked already: not checked again)."""
        out = object.__new__(StepPath)
        for name in ("x", "y", "v", "a", "y_new"):
            object.__setattr__(out, name, np.ascontiguousarray(getattr(self, name)[rows]))
        object.__setattr__(out, "heading", self.heading)
        return out

    def x_at(self, t: FloatArray) -> FloatArray:
        """x(t) = x + h_x (v t + a t^2 / 2), t of shape (n,) or (n, K), as car_points computes it."""
        t = np.asarray(t, dtype=np.float64)
        return _lift(self.x, t) + self.heading[0] * path_along(_lift(self.v, t), _lift(self.a, t), t)

    def y_at(self, t: FloatArray, new: bool = False) -> FloatArray:
        """y(t) = y + h_y (v t + a t^2 / 2) in the old (or new) lane."""
        t = np.asarray(t, dtype=np.float64)
        base = self.y_new if new else self.y
        return _lift(base, t) + self.heading[1] * path_along(_lift(self.v, t), _lift(self.a, t), t)


def _lift(arr: FloatArray, t: FloatArray) -> FloatArray:
    """arr (n,) shaped to broadcast against t of shape (n,), (n, K) or ()."""
    return arr.reshape(arr.shape + (1,) * max(0, t.ndim - arr.ndim))


def _interval(lo: FloatArray | float, hi: FloatArray | float, n: int) -> tuple[FloatArray, FloatArray]:
    lo_a = np.broadcast_to(np.asarray(lo, dtype=np.float64), (n,)).copy()
    hi_a = np.broadcast_to(np.asarray(hi, dtype=np.float64), (n,)).copy()
    if np.any(~(lo_a <= hi_a)) or np.any(lo_a < 0.0) or np.any(hi_a > 1.0):
        raise ConfigError("lo", "the interval must satisfy 0 <= lo <= hi <= 1")
    return lo_a, hi_a


# -- distance: the quartic ---------------------------------------------------------------
def distance_cubic(p1: StepPath, p2: StepPath) -> FloatArray:
    """Coefficients (c3, c2, c1, c0) of f = D'/2 = r.r', shape (n, 4) (module docstring)."""
    (h1x, h1y), (h2x, h2y) = p1.heading, p2.heading
    rx, ry = p1.x - p2.x, p1.y - p2.y
    wx, wy = h1x * p1.v - h2x * p2.v, h1y * p1.v - h2y * p2.v
    qx, qy = h1x * p1.a - h2x * p2.a, h1y * p1.a - h2y * p2.a
    return np.stack([0.5 * (qx * qx + qy * qy), 1.5 * (wx * qx + wy * qy),
                     wx * wx + wy * wy + rx * qx + ry * qy, rx * wx + ry * wy], axis=-1)


def _cubic_at(coef: FloatArray, t: FloatArray) -> FloatArray:
    c = [_lift(coef[:, k], t) for k in range(4)]
    return ((c[0] * t + c[1]) * t + c[2]) * t + c[3]


def _turning_points(coef: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """lo, hi and the roots of f' = 3 c3 t^2 + 2 c2 t + c1 clipped to [lo, hi], sorted: (n, 4).

    A missing root is replaced by lo; the stable form s = -(B + sign(B) sqrt(disc)) / 2,
    roots s / A and C / s, avoids cancellation.
    """
    big_a, big_b, big_c = 3.0 * coef[:, 0], 2.0 * coef[:, 1], coef[:, 2]
    disc = big_b * big_b - 4.0 * big_a * big_c
    quad = (big_a != 0.0) & (disc >= 0.0)
    lin = (big_a == 0.0) & (big_b != 0.0)  # |q|^2 underflowed while w.q did not
    s = -0.5 * (big_b + np.copysign(np.sqrt(np.where(quad, disc, 0.0)), big_b))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # huge roots are clipped
        r1 = np.where(quad, s / np.where(quad, big_a, 1.0), np.where(lin, -big_c / np.where(lin, big_b, 1.0), lo))
        r2 = np.where(quad & (s != 0.0), big_c / np.where(s != 0.0, s, 1.0), lo)
    pts = np.stack([lo, np.clip(r1, lo, hi), np.clip(r2, lo, hi), hi], axis=-1)
    return np.sort(pts, axis=-1)


def _bracketed_minima(coef: FloatArray, pts: FloatArray) -> FloatArray:
    """Per piece [pts_k, pts_k+1], a point within 2^-BISECTIONS of the root of a rising f.

    A piece where f does not rise from < 0 to > 0 holds no interior minimum of D; its start
    is returned (it is a candidate already).
    """
    left, right = pts[:, :-1], pts[:, 1:]
    rising = (_cubic_at(coef, left) < 0.0) & (_cubic_at(coef, right) > 0.0)
    out = left.copy()
    rows, piece = np.nonzero(rising)
    lo, hi, c = left[rows, piece], right[rows, piece], coef[rows]
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        below = _cubic_at(c, mid) <= 0.0
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    out[rows, piece] = lo
    return out


def distance_sq_at(p1: StepPath, p2: StepPath, t: FloatArray) -> FloatArray:
    """D(t) = dx^2 + dy^2 of the two positions at t (shape (n,) or (n, K))."""
    dx = p1.x_at(t) - p2.x_at(t)
    dy = p1.y_at(t) - p2.y_at(t)
    return dx * dx + dy * dy


def min_distance_sq(p1: StepPath, p2: StepPath, lo: FloatArray | float = 0.0,
                    hi: FloatArray | float = 1.0) -> tuple[FloatArray, FloatArray]:
    """(min over t in [lo, hi] of ||s_1(t) - s_2(t)||^2, the t attaining it), per row.

    Any fixed headings; no lane change (y_new must equal y). Exceeds the true minimum by at
    most MIN_DISTANCE_SQ_BOUND on the domain of the module docstring.
    """
    for name, p in (("p1.y_new", p1), ("p2.y_new", p2)):
        if np.any(p.y_new != p.y):
            raise ConfigError(name, "the distance safe set has no lane changes: y_new must equal y")
    if p1.n != p2.n:
        raise ConfigError("p2", f"must have as many rows as p1 ({p1.n}), got {p2.n}")
    lo_a, hi_a = _interval(lo, hi, p1.n)
    (h1x, h1y), (h2x, h2y) = p1.heading, p2.heading
    w = (h1x * p1.v - h2x * p2.v, h1y * p1.v - h2y * p2.v)
    q = (h1x * p1.a - h2x * p2.a, h1y * p1.a - h2y * p2.a)
    on_a_line = w[0] * q[1] - w[1] * q[0] == 0.0  # exactly parallel (a car at rest, one road)
    cand = np.empty((p1.n, 7))
    line = np.flatnonzero(on_a_line)
    if len(line):
        cand[line] = _line_candidates(p1.take(line), p2.take(line), w, q, line, lo_a[line], hi_a[line])
    curve = np.flatnonzero(~on_a_line)
    if len(curve):
        c1, c2 = p1.take(curve), p2.take(curve)
        coef = distance_cubic(c1, c2)
        pts = _turning_points(coef, lo_a[curve], hi_a[curve])
        cand[curve] = np.concatenate([pts, _bracketed_minima(coef, pts)], axis=1)  # 4 ends, 3 brackets
    d2 = distance_sq_at(p1, p2, cand)
    best = np.argmin(d2, axis=1)
    rows = np.arange(p1.n)
    return d2[rows, best], cand[rows, best]


def _line_candidates(p1: StepPath, p2: StepPath, w: tuple[FloatArray, FloatArray],
                     q: tuple[FloatArray, FloatArray], rows: IntArray, lo: FloatArray, hi: FloatArray
                     ) -> FloatArray:
    """Where D can be least on [lo, hi] when w and q are parallel, in closed form: (n, 7).

    Then r(t) = r0 + e s(t) along one direction e (the larger of w and q, scaled), with the scalar
    s(t) = alpha t + beta t^2 / 2 (alpha = w.e / |e|^2, beta = q.e / |e|^2), and
    D'(t) = 2 s'(t) (r0.e + s(t) |e|^2) vanishes at the vertex of s or where s(t) equals
    s* = -r0.e / |e|^2 (the foot of the perpendicular from the origin): lo, hi, the vertex
    and both roots of beta t^2 / 2 + alpha t - s* = 0, each clipped to [lo, hi] (a missing
    one replaced by lo). No bisection: exact up to the rounding of those roots.
    """
    wx, wy, qx, qy = w[0][rows], w[1][rows], q[0][rows], q[1][rows]
    w_size, q_size = np.maximum(np.abs(wx), np.abs(wy)), np.maximum(np.abs(qx), np.abs(qy))
    use_w = w_size >= q_size
    size = np.where(use_w, w_size, q_size)
    moving = size > 0.0
    size1 = np.where(moving, size, 1.0)  # e scaled to a largest component of 1: no underflow
    ex, ey = np.where(use_w, wx, qx) / size1, np.where(use_w, wy, qy) / size1
    ee = ex * ex + ey * ey
    ee1 = np.where(moving, ee, 1.0)
    alpha = (wx * ex + wy * ey) / ee1
    beta = (qx * ex + qy * ey) / ee1
    s_star = -((p1.x - p2.x) * ex + (p1.y - p2.y) * ey) / ee1
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # far roots are clipped
        vertex = np.where(beta != 0.0, -alpha / np.where(beta != 0.0, beta, 1.0), lo)
        # beta/2 t^2 + alpha t - s* = 0, in the stable form (as _turning_points)
        half = 0.5 * beta
        disc = alpha * alpha + 4.0 * half * s_star
        quad = (half != 0.0) & (disc >= 0.0)
        lin = (half == 0.0) & (alpha != 0.0)
        sq = -0.5 * (alpha + np.copysign(np.sqrt(np.where(quad, disc, 0.0)), alpha))
        r1 = np.where(quad, sq / np.where(quad, half, 1.0), np.where(lin, s_star / np.where(lin, alpha, 1.0), lo))
        r2 = np.where(quad & (sq != 0.0), -s_star / np.where(sq != 0.0, sq, 1.0), lo)
    pts = [lo, hi, vertex, r1, r2]
    pts = [np.where(moving & np.isfinite(t), np.clip(t, lo, hi), lo) for t in pts]
    return np.stack(pts + [lo, lo], axis=-1)


def intersection_min_distance_sq(x1: FloatArray, v1: FloatArray, a1: FloatArray, y2: FloatArray,
                                 v2: FloatArray, a2: FloatArray, y1: FloatArray | float = 0.0,
                                 x2: FloatArray | float = 0.0) -> tuple[FloatArray, FloatArray]:
    """min_distance_sq for the ego heading east along y = y1 and the human north along x = x2
    (speeds and accelerations in step units, as StepPath holds them)."""
    x1, v1, a1, y2, v2, a2, y1, x2 = (np.atleast_1d(b) for b in np.broadcast_arrays(
        *(np.asarray(z, dtype=np.float64) for z in (x1, v1, a1, y2, v2, a2, y1, x2))))
    return min_distance_sq(StepPath(x1, y1, v1, a1, y1, (1.0, 0.0)), StepPath(x2, y2, v2, a2, y2, (0.0, 1.0)))


def intersection_step_pair_safe(p1: StepPath, p2: StepPath, separation: float) -> BoolArray:
    """||s_1(t) - s_2(t)|| >= separation for every t of the step (>= as pair_safe compares).

    Rows whose triangle-inequality lower bound |r0| - |w| - |q|/2 clears the separation by a
    rounding margin are safe without root finding; the others get min_distance_sq. Compiled
    row by row where :data:`exact_kernels.ENABLED` (the same flags, bit for bit).
    """
    if kernels.ENABLED and p1.n == p2.n:
        out = np.empty(p1.n, dtype=np.bool_)
        bad = kernels.distance_pair_safe(p1.x, p1.y, p1.v, p1.a, p1.y_new, *p1.heading,
                                         p2.x, p2.y, p2.v, p2.a, p2.y_new, *p2.heading, float(separation), out)
        if bad:
            raise ConfigError(f"p{bad}.y_new", "the distance safe set has no lane changes: y_new must equal y")
        return out
    (h1x, h1y), (h2x, h2y) = p1.heading, p2.heading
    r0 = np.hypot(p1.x - p2.x, p1.y - p2.y)
    w = np.hypot(h1x * p1.v - h2x * p2.v, h1y * p1.v - h2y * p2.v)
    q = np.hypot(h1x * p1.a - h2x * p2.a, h1y * p1.a - h2y * p2.a)
    clear = r0 - w - 0.5 * q > separation * (1.0 + 1e-9) + 1e-9
    ok = np.ones(p1.n, dtype=np.bool_)
    rows = np.flatnonzero(~clear)
    if len(rows):
        d2, _ = min_distance_sq(p1.take(rows), p2.take(rows))
        ok[rows] = d2 >= separation * separation
    return ok


# -- highway: quadratic gaps, piecewise lanes ----------------------------------------------
def _quadratic_extremes(xa: FloatArray, va: FloatArray, aa: FloatArray, lo: FloatArray, hi: FloatArray,
                        value_at: Callable[[FloatArray], FloatArray]
                        ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """value_at at lo, at the vertex of xa + va t + aa t^2 / 2 clipped to [lo, hi], at hi."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # far vertices are clipped
        vertex = np.where(aa != 0.0, -va / np.where(aa != 0.0, aa, 1.0), lo)
    vertex = np.clip(vertex, lo, hi)
    return value_at(lo), value_at(vertex), value_at(hi)


def _require_east(p: StepPath, name: str) -> None:
    if p.heading[1] != 0.0:
        raise ConfigError(f"{name}.heading", f"the highway safe set needs h_y = 0, got {p.heading!r}")


def gap_abs_min(p1: StepPath, p2: StepPath, lo: FloatArray | float, hi: FloatArray | float) -> FloatArray:
    """min over t in [lo, hi] of |x_1(t) - x_2(t)|: 0 on a sign change, else ends and vertex."""
    lo_a, hi_a = _interval(lo, hi, p1.n)
    hx1, hx2 = p1.heading[0], p2.heading[0]
    g_lo, g_v, g_hi = _quadratic_extremes(p1.x - p2.x, hx1 * p1.v - hx2 * p2.v, hx1 * p1.a - hx2 * p2.a,
                                         lo_a, hi_a, lambda t: p1.x_at(t) - p2.x_at(t))
    crosses = (np.sign(g_lo) * np.sign(g_v) <= 0.0) | (np.sign(g_v) * np.sign(g_hi) <= 0.0)
    least = np.minimum(np.minimum(np.abs(g_lo), np.abs(g_v)), np.abs(g_hi))
    return np.where(crosses, 0.0, least)


def highway_step_pair_safe(p1: StepPath, p2: StepPath, separation: float, lane_width: float,
                           lane_tol: float, lane_change_at: float) -> BoolArray:
    """Eq. safety_overtake at every t in (0, 1] (CheckPoints' lane semantics), exactly.

    Unsafe at t iff |g(t)| < separation and |y_1 - y_2| < lane_width - lane_tol; checked on
    [0, c] in the old lanes (if c > 0), on [c, 1] in the new lanes, and at c in each mixed pair.
    """
    _require_east(p1, "p1")
    _require_east(p2, "p2")
    c = float(lane_change_at)
    if not 0.0 <= c <= 1.0:
        raise ConfigError("lane_change_at", f"must lie in [0, 1], got {lane_change_at}")
    if kernels.ENABLED and p1.n == p2.n:  # compiled row by row: the same flags, bit for bit
        out = np.empty(p1.n, dtype=np.bool_)
        kernels.highway_pair_safe(p1.x, p1.y, p1.v, p1.a, p1.y_new, p1.heading[0], p2.x, p2.y, p2.v, p2.a,
                                  p2.y_new, p2.heading[0], float(separation), float(lane_width), float(lane_tol),
                                  c, out)
        return out

    def share(ya: FloatArray, yb: FloatArray) -> BoolArray:
        return np.abs(ya - yb) < lane_width - lane_tol

    ok = ~share(p1.y_new, p2.y_new) | (gap_abs_min(p1, p2, c, 1.0) >= separation)
    if c > 0.0:
        ok &= ~share(p1.y, p2.y) | (gap_abs_min(p1, p2, 0.0, c) >= separation)
    at_c = np.full(p1.n, c)
    far_at_c = np.abs(p1.x_at(at_c) - p2.x_at(at_c)) >= separation
    for ya, yb in ((p1.y, p2.y_new), (p1.y_new, p2.y)):
        ok &= ~share(ya, yb) | far_at_c
    return ok


def _x_range(p: StepPath, lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(min, max) of x(t) over [lo, hi]."""
    hx = p.heading[0]
    vals = _quadratic_extremes(p.x, hx * p.v, hx * p.a, lo, hi, p.x_at)
    return np.minimum(np.minimum(*vals[:2]), vals[2]), np.maximum(np.maximum(*vals[:2]), vals[2])


def _leaves_start(p: StepPath, lo: FloatArray, hi: FloatArray) -> BoolArray:
    """x(t) > x(lo) for every t in (lo, hi]: x - x(lo) = u s + b s^2 / 2 > 0 for s in (0, H]."""
    hx = p.heading[0]
    u = hx * (p.v + p.a * lo)
    return (u >= 0.0) & (u + 0.5 * hx * p.a * (hi - lo) > 0.0)


def merging_step_road_safe(p1: StepPath, x_start: float, x_end: float, lane_width: float,
                           lane_change_at: float) -> BoolArray:
    """The road bracket of Eq. safety_merge for the ego at every t in (0, 1], exactly.

    Right lane (y <= lane_width, as MergingGame.road_safe tells lanes): x(t) <= x_end; left
    lane: x(t) > x_start. The old lane holds on (0, c] ({0} if c = 0), the new one on [c, 1].
    """
    _require_east(p1, "p1")
    c = float(lane_change_at)
    if not 0.0 <= c <= 1.0:
        raise ConfigError("lane_change_at", f"must lie in [0, 1], got {lane_change_at}")
    if kernels.ENABLED:  # compiled row by row: the same flags, bit for bit
        out = np.empty(p1.n, dtype=np.bool_)
        kernels.merging_road_safe(p1.x, p1.y, p1.v, p1.a, p1.y_new, p1.heading[0], float(x_start), float(x_end),
                                  float(lane_width), c, out)
        return out
    n = p1.n
    zero, c_a, one = np.zeros(n), np.full(n, c), np.ones(n)
    lo_new, hi_new = _x_range(p1, c_a, one)
    ok = np.where(p1.y_new > lane_width, lo_new > x_start, hi_new <= x_end)
    if c > 0.0:
        lo_old, hi_old = _x_range(p1, zero, c_a)
        # starting on x_start and moving off is safe for t > 0; at c the position is also
        # evaluated as the sampled check evaluates it (a tiny c may round x(c) to x_start)
        left_ok = (lo_old > x_start) | ((p1.x == x_start) & _leaves_start(p1, zero, c_a)
                                        & (p1.x_at(c_a) > x_start))
    else:
        lo_old = hi_old = p1.x
        left_ok = lo_old > x_start
    return ok & np.where(p1.y > lane_width, left_ok, hi_old <= x_end)


# -- the games ----------------------------------------------------------------------------
def step_paths(game: DrivingGame, states: FloatArray, u1: IntArray, u2: IntArray) -> tuple[StepPath, StepPath]:
    """Both cars' StepPath for each row of (states, u1, u2) of a DrivingGame."""
    from chmpc.scenarios.base import Motion  # here, so that base may import this module

    s = np.asarray(states, dtype=np.float64).reshape(-1, 6)
    paths = []
    for i, (car, u) in enumerate(zip(game.cars, (u1, u2))):
        x, y, v = s[:, 3 * i], s[:, 3 * i + 1], s[:, 3 * i + 2]
        m = Motion.of(car, y, v, np.asarray(u, dtype=np.int64).reshape(-1))
        paths.append(StepPath.of_motion(x, y, v, m.a, m.y_new, car.heading, car.dt))
    return paths[0], paths[1]


def _own_exact_form(game: DrivingGame, exact: str, sampled: str) -> Callable | None:
    """game.<exact> if it is defined on the class that defines game.<sampled> or below it: a
    subclass that changes the sampled rule without its exact form does not inherit the old one."""
    mro = type(game).__mro__
    where_exact = next((k for k in mro if exact in vars(k)), None)
    where_sampled = next(k for k in mro if sampled in vars(k))
    if where_exact is None or not issubclass(where_exact, where_sampled):
        return None
    return getattr(game, exact)


def has_exact_forms(game: DrivingGame) -> bool:
    """Whether the game states its safe set over a whole step exactly (``exact_pair_safe``
    and ``exact_road_safe`` defined alongside the sampled rules they replace)."""
    return (_own_exact_form(game, "exact_pair_safe", "pair_safe") is not None
            and _own_exact_form(game, "exact_road_safe", "road_safe") is not None)


def pair_safe_over_step(game: DrivingGame, p1: StepPath, p2: StepPath) -> BoolArray:
    """The pairwise safe set over the step, by the game's own ``exact_pair_safe`` (see
    _own_exact_form); a game without one is refused."""
    own = _own_exact_form(game, "exact_pair_safe", "pair_safe")
    if own is None:
        raise ConfigError("safety.check", f"{type(game).__name__} states no exact_pair_safe for its pair_safe; "
                                          "use 'between_samples'")
    return own(p1, p2)


def road_safe_over_step(game: DrivingGame, p1: StepPath) -> BoolArray:
    """The ego's road constraint over the step, by the game's own ``exact_road_safe``; a game
    without one is refused."""
    own = _own_exact_form(game, "exact_road_safe", "road_safe")
    if own is None:
        raise ConfigError("safety.check", f"{type(game).__name__} states no exact_road_safe for its road_safe; "
                                          "use 'between_samples'")
    return own(p1)


def exact_step_safe(game: DrivingGame, states: FloatArray, u1: IntArray, u2: IntArray
                    ) -> tuple[BoolArray, BoolArray]:
    """(pairwise safe set, ego's road constraint) held at every t in (0, 1] of each step.

    The exact counterpart of DrivingGame.step_is_safe's sampled parts: never more permissive
    than any sampling of the step.
    """
    p1, p2 = step_paths(game, states, u1, u2)
    return pair_safe_over_step(game, p1, p2), road_safe_over_step(game, p1)
