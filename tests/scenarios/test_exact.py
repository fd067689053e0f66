"""The closed-form safety check against dense sampling, scipy and an exact rational search."""

from __future__ import annotations

import heapq
from fractions import Fraction
from math import comb
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from chmpc.core.errors import ConfigError
from chmpc.scenarios import CheckPoints, load_scenario
from chmpc.scenarios.base import GEOMETRY_TOL as TOL
from chmpc.scenarios.base import Motion, car_points
from chmpc.scenarios.exact import (MIN_DISTANCE_SQ_BOUND, StepPath, distance_sq_at, exact_step_safe,
                                   gap_abs_min, highway_step_pair_safe, intersection_min_distance_sq,
                                   intersection_step_pair_safe, merging_step_road_safe,
                                   min_distance_sq, step_paths)

DENSE = 2048  # sub-steps of the dense reference: dyadic instants, exact on the lattice
RIGHT, LEFT, WIDTH = 1.8, 5.4, 3.6
PROPS = settings(max_examples=150, deadline=None)


# -- references ---------------------------------------------------------------------------
def rational_quartic(p1: StepPath, p2: StepPath, i: int) -> list[Fraction]:
    """Exact coefficients d0..d4 of D(t) = |r0 + w t + q t^2 / 2|^2 for row i."""
    (h1x, h1y), (h2x, h2y) = (tuple(Fraction(h) for h in p.heading) for p in (p1, p2))
    f = [Fraction(float(arr[i])) for arr in (p1.x, p1.y, p1.v, p1.a, p2.x, p2.y, p2.v, p2.a)]
    x1, y1, v1, a1, x2, y2, v2, a2 = f
    r = (x1 - x2, y1 - y2)
    w = (h1x * v1 - h2x * v2, h1y * v1 - h2y * v2)
    q = (h1x * a1 - h2x * a2, h1y * a1 - h2y * a2)

    def dot(u: tuple, z: tuple) -> Fraction:
        return u[0] * z[0] + u[1] * z[1]

    return [dot(r, r), 2 * dot(r, w), dot(w, w) + dot(r, q), dot(w, q), dot(q, q) / 4]


def taylor(d: list[Fraction], m: Fraction) -> list[Fraction]:
    return [sum(comb(k, j) * d[k] * m ** (k - j) for k in range(j, 5)) for j in range(5)]


def rational_min(d: list[Fraction], tol: Fraction = Fraction(1, 10**13)) -> tuple[Fraction, Fraction]:
    """Bounds lb <= min_{[0,1]} D <= ub, ub - lb <= tol, by exact branch and bound.

    On [m - r, m + r], D >= T0 - sum_j |T_j| r^j (T_j the Taylor coefficients at m).
    """
    def lower(a: Fraction, b: Fraction) -> tuple[Fraction, Fraction]:
        m, r = (a + b) / 2, (b - a) / 2
        t = taylor(d, m)
        return t[0] - sum(abs(t[j]) * r**j for j in range(1, 5)), t[0]

    best = min(d[0], sum(d))
    lb0, mid0 = lower(Fraction(0), Fraction(1))
    best = min(best, mid0)
    heap = [(lb0, Fraction(0), Fraction(1))]
    while heap:
        lb, a, b = heapq.heappop(heap)
        if best - lb <= tol:  # pruned pieces all had lower bounds >= best - tol
            return min(lb, best - tol), best
        m = (a + b) / 2
        for lo, hi in ((a, m), (m, b)):
            lb2, centre = lower(lo, hi)
            best = min(best, centre)
            if lb2 < best - tol:
                heapq.heappush(heap, (lb2, lo, hi))
    return best - tol, best


def rational_d(d: list[Fraction], t: float) -> Fraction:
    tt = Fraction(t)
    return sum(dk * tt**k for k, dk in enumerate(d))


def dense_tau() -> np.ndarray:
    return np.arange(DENSE + 1, dtype=np.float64) / DENSE


def dense_distance_sq(p1: StepPath, p2: StepPath) -> np.ndarray:
    t = np.broadcast_to(dense_tau(), (p1.n, DENSE + 1))
    return distance_sq_at(p1, p2, t)


def scipy_min(p1: StepPath, p2: StepPath, i: int) -> float:
    """Least of bounded scalar minimisations over 8 sub-intervals of [0, 1] and the ends."""
    d = [float(c) for c in rational_quartic(p1, p2, i)]

    def quartic(t: float) -> float:
        return (((d[4] * t + d[3]) * t + d[2]) * t + d[1]) * t + d[0]

    vals = [quartic(0.0), quartic(1.0)]
    for k in range(8):
        res = minimize_scalar(quartic, bounds=(k / 8, (k + 1) / 8), method="bounded",
                              options={"xatol": 1e-12})
        vals.append(float(res.fun))
    return min(vals)


def dense_checks(c: float) -> CheckPoints:
    """CheckPoints' own lane semantics at DENSE sub-steps and lane change at c."""
    return CheckPoints.from_config(SimpleNamespace(check="between_samples", substeps=DENSE,
                                                   lane_change_at=c), lane_changes=True)


def dense_positions(p: StepPath, checks: CheckPoints, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.broadcast_to(checks.tau, (p.n, checks.n))
    return p.x_at(t), np.where(new, p.y_at(t, new=True), p.y_at(t))


# -- strategies ---------------------------------------------------------------------------
quarter = st.integers(-1200, 1200).map(lambda k: k / 4)
speed = st.floats(-30.0, 30.0, allow_nan=False)
accel = st.floats(-10.0, 10.0, allow_nan=False)
lattice_accel = st.sampled_from([-4.0, -2.0, 0.0, 2.0, 4.0])


@st.composite
def heading(draw: st.DrawFn) -> tuple[float, float]:
    return draw(st.sampled_from([(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.6, 0.8), (0.0, -1.0)]))


@st.composite
def encounters(draw: st.DrawFn) -> tuple[StepPath, StepPath]:
    """Two cars on fixed headings whose relative path passes near the origin at some t0."""
    h1, h2 = draw(heading()), draw(heading())
    v1, v2, a1, a2 = draw(speed), draw(speed), draw(accel), draw(accel)
    t0 = draw(st.floats(0.0, 1.0))
    miss = (draw(st.floats(-8.0, 8.0)), draw(st.floats(-8.0, 8.0)))
    x2, y2 = draw(st.floats(-300.0, 300.0)), draw(st.floats(-300.0, 300.0))
    d1, d2 = v1 * t0 + a1 * t0 * t0 / 2, v2 * t0 + a2 * t0 * t0 / 2
    x1 = x2 + h2[0] * d2 - h1[0] * d1 + miss[0]
    y1 = y2 + h2[1] * d2 - h1[1] * d1 + miss[1]
    assume(abs(x1) <= 300.0 and abs(y1) <= 300.0)
    p1 = StepPath(np.array([x1]), np.array([y1]), np.array([v1]), np.array([a1]), np.array([y1]), h1)
    p2 = StepPath(np.array([x2]), np.array([y2]), np.array([v2]), np.array([a2]), np.array([y2]), h2)
    return p1, p2


@st.composite
def flat_minima(draw: st.DrawFn) -> tuple[StepPath, StepPath]:
    """Two cars on one heading u with r(t) = alpha (t - t0)^2 u + k n (n normal to u), up to the
    rounding of building it: D = alpha^2 (t - t0)^4 + k^2 has a triple critical point at t0."""
    u = draw(st.sampled_from([(1.0, 0.0), (0.0, 1.0), (0.6, 0.8)]))
    alpha, t0, k = draw(st.floats(0.1, 5.0)), draw(st.floats(0.0, 1.0)), draw(st.floats(-8.0, 8.0))
    v1, a1 = draw(st.floats(0.0, 20.0)), draw(st.floats(-5.0, 5.0))
    x2, y2 = draw(st.floats(-100.0, 100.0)), draw(st.floats(-100.0, 100.0))
    along = alpha * t0 * t0
    x1, y1 = x2 + along * u[0] - k * u[1], y2 + along * u[1] + k * u[0]
    p1 = StepPath(np.array([x1]), np.array([y1]), np.array([v1]), np.array([a1]), np.array([y1]), u)
    p2 = StepPath(np.array([x2]), np.array([y2]), np.array([v1 + 2 * alpha * t0]),
                  np.array([a1 - 2 * alpha]), np.array([y2]), u)
    return p1, p2


@st.composite
def along_a_line(draw: st.DrawFn) -> tuple[StepPath, StepPath]:
    """Relative motion on a straight line (w parallel to q): a car at rest beside a moving one
    (level 0's frozen other), or two cars on one heading; the closed form without bisection."""
    h1 = draw(heading())
    v1, a1 = draw(speed), draw(accel)
    x2, y2 = draw(st.floats(-300.0, 300.0)), draw(st.floats(-300.0, 300.0))
    t0 = draw(st.floats(0.0, 1.0))
    miss = (draw(st.floats(-8.0, 8.0)), draw(st.floats(-8.0, 8.0)))
    d1 = v1 * t0 + a1 * t0 * t0 / 2
    x1, y1 = x2 - h1[0] * d1 + miss[0], y2 - h1[1] * d1 + miss[1]
    assume(abs(x1) <= 300.0 and abs(y1) <= 300.0)
    same_road = draw(st.booleans())
    h2, v2, a2 = (h1, draw(speed), draw(accel)) if same_road else (draw(heading()), 0.0, 0.0)
    if same_road:  # keep w and q parallel: equal speeds and accelerations in proportion
        v2, a2 = v1 - draw(st.sampled_from([0.0, 1.0, -2.0])) * v1, a1 - draw(st.sampled_from([0.0, 1.0, 0.5])) * a1
    p1 = StepPath(np.array([x1]), np.array([y1]), np.array([v1]), np.array([a1]), np.array([y1]), h1)
    p2 = StepPath(np.array([x2]), np.array([y2]), np.array([v2]), np.array([a2]), np.array([y2]), h2)
    return p1, p2


@st.composite
def crossing_lattice(draw: st.DrawFn) -> tuple[StepPath, StepPath]:
    """The intersection on its lattice: the ego east along y = 0, the human north along x = 0."""
    x1, y2 = draw(st.integers(-120, 40).map(lambda k: k / 4)), draw(st.integers(-120, 40).map(lambda k: k / 4))
    v1, v2 = draw(st.integers(0, 8)), draw(st.integers(0, 8))
    a1 = min(max(v1 + draw(lattice_accel), 0.0), 8.0) - v1
    a2 = min(max(v2 + draw(lattice_accel), 0.0), 8.0) - v2
    z = np.zeros(1)
    p1 = StepPath(np.array([x1]), z, np.array([float(v1)]), np.array([a1]), z, (1.0, 0.0))
    p2 = StepPath(z, np.array([y2]), np.array([float(v2)]), np.array([a2]), np.array([y2]), (0.0, 1.0))
    return p1, p2


@st.composite
def highway_pair(draw: st.DrawFn, lattice: bool) -> tuple[StepPath, StepPath, float]:
    """Two east-bound cars, either of which may change lane, and the lane-change fraction."""
    paths = []
    for _ in range(2):
        if lattice:
            x = draw(st.integers(-80, 80).map(lambda k: k / 4))
            v = float(draw(st.integers(0, 14)))
            a = draw(st.sampled_from([-2.0, 0.0, 2.0]))
        else:
            x, v, a = draw(st.floats(-20.0, 20.0)), draw(st.floats(0.0, 14.0)), draw(st.floats(-4.0, 4.0))
        y = draw(st.sampled_from([RIGHT, LEFT]))
        y_new = draw(st.sampled_from([y, LEFT if y == RIGHT else RIGHT]))
        paths.append(StepPath(np.array([x]), np.array([y]), np.array([v]), np.array([a]),
                              np.array([y_new]), (1.0, 0.0)))
    c = draw(st.sampled_from([0.0, 0.25, 0.5, 1.0]) | st.floats(0.0, 1.0))
    return paths[0], paths[1], c


@st.composite
def merging_ego(draw: st.DrawFn, lattice: bool) -> tuple[StepPath, float]:
    if lattice:
        x = draw(st.integers(40, 440).map(lambda k: k / 4))
        v = float(draw(st.integers(0, 12)))
        a = draw(st.sampled_from([-4.0, -2.0, 0.0, 2.0]))  # v + a < 0 too: x(t) then turns back
    else:
        x, v = draw(st.floats(5.0, 110.0)), draw(st.floats(0.0, 12.0))
        a = draw(st.floats(-v, 4.0) | st.floats(-v - 4.0, 4.0))  # mostly v + a >= 0, as in the games
    y = draw(st.sampled_from([RIGHT, LEFT]))
    y_new = draw(st.sampled_from([y, LEFT if y == RIGHT else RIGHT]))
    c = draw(st.sampled_from([0.0, 0.25, 0.5, 1.0]) | st.floats(0.0, 1.0))
    return StepPath(np.array([x]), np.array([y]), np.array([v]), np.array([a]), np.array([y_new]),
                    (1.0, 0.0)), c


#: The packaged games with today's sampled check (4 sub-steps), to hold the exact check against.
SAMPLED = {"safety": {"check": "between_samples"}}


def _games() -> dict[str, object]:
    return {name: load_scenario(name, SAMPLED).game for name in ("intersection", "overtaking", "merging")}


GAMES = _games()


def dense_highway_pair(p1: StepPath, p2: StepPath, c: float) -> bool:
    checks = dense_checks(c)
    x1, y1 = dense_positions(p1, checks, checks.new1)
    x2, y2 = dense_positions(p2, checks, checks.new2)
    return bool(GAMES["overtaking"].pair_safe(x1, y1, x2, y2).all())


def dense_merging_road(p1: StepPath, c: float) -> bool:
    checks = dense_checks(c)
    x1, y1 = dense_positions(p1, checks, checks.new1)
    return bool(GAMES["merging"].road_safe(x1, y1).all())


# -- the distance minimum -----------------------------------------------------------------
@PROPS
@given(pair=encounters() | flat_minima() | along_a_line())
def test_min_distance_within_the_bound_of_the_exact_minimum(pair: tuple[StepPath, StepPath]) -> None:
    p1, p2 = pair
    d2, t = min_distance_sq(p1, p2)
    d = rational_quartic(p1, p2, 0)
    lb, ub = rational_min(d)
    assert 0.0 <= t[0] <= 1.0
    assert Fraction(float(d2[0])) <= ub + Fraction(MIN_DISTANCE_SQ_BOUND)
    assert Fraction(float(d2[0])) >= lb - Fraction(MIN_DISTANCE_SQ_BOUND)
    assert rational_d(d, float(t[0])) <= ub + Fraction(MIN_DISTANCE_SQ_BOUND)  # t is a minimiser


@PROPS
@given(pair=encounters() | flat_minima() | along_a_line())
def test_min_distance_at_most_dense_sampling_and_scipy(pair: tuple[StepPath, StepPath]) -> None:
    p1, p2 = pair
    d2, t = min_distance_sq(p1, p2)
    assert d2[0] <= dense_distance_sq(p1, p2).min() + MIN_DISTANCE_SQ_BOUND
    assert d2[0] <= scipy_min(p1, p2, 0) + MIN_DISTANCE_SQ_BOUND
    assert d2[0] == distance_sq_at(p1, p2, t)[0]


@PROPS
@given(pair=crossing_lattice())
def test_intersection_check_never_more_permissive_than_dense_and_witnessed(
        pair: tuple[StepPath, StepPath]) -> None:
    p1, p2 = pair
    game = GAMES["intersection"]
    ok = intersection_step_pair_safe(p1, p2, game.separation)[0]
    d2, t = min_distance_sq(p1, p2)
    assert ok == (d2[0] >= game.separation**2)  # the triangle-bound shortcut changes nothing
    dense = np.broadcast_to(dense_tau(), (1, DENSE + 1))
    dense_ok = bool(game.pair_safe(*_xy(p1, dense), *_xy(p2, dense)).all())
    if not dense_ok:
        assert not ok
    if not ok:  # a violation is real: the game's own safe set fails at the returned time
        assert not game.pair_safe(*_xy(p1, t), *_xy(p2, t))[0]


def _xy(p: StepPath, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return p.x_at(t), p.y_at(t)


def test_equal_accelerations_on_a_common_heading_leave_a_quadratic() -> None:
    # q = 0: D = (-10 + 2 t)^2 + 1, least at the end t = 1
    p1 = StepPath(np.array([0.0]), np.array([0.0]), np.array([3.0]), np.array([2.0]), np.array([0.0]), (1.0, 0.0))
    p2 = StepPath(np.array([10.0]), np.array([1.0]), np.array([1.0]), np.array([2.0]), np.array([1.0]), (1.0, 0.0))
    d2, t = min_distance_sq(p1, p2)
    assert (d2[0], t[0]) == (65.0, 1.0)


def test_coasting_crossing_has_the_closed_form_minimum() -> None:
    # a1 = a2 = 0 at the intersection: D = (x1 + v1 t)^2 + (y2 + v2 t)^2, t* = -(x1 v1 + y2 v2) / (v1^2 + v2^2)
    d2, t = intersection_min_distance_sq(-6.0, 8.0, 0.0, -2.0, 4.0, 0.0)
    t_star = (6.0 * 8.0 + 2.0 * 4.0) / (64.0 + 16.0)
    assert abs(t[0] - t_star) < 1e-9
    assert abs(d2[0] - ((-6.0 + 8.0 * t_star) ** 2 + (-2.0 + 4.0 * t_star) ** 2)) < 1e-12


def test_triple_critical_point() -> None:
    # r(t) = (t - 1/2)^2 e_x + 3 e_y: D = (t - 1/2)^4 + 9, f = 2 (t - 1/2)^3, f' with a double root
    p1 = StepPath(np.array([0.25]), np.array([3.0]), np.array([0.0]), np.array([2.0]), np.array([3.0]), (1.0, 0.0))
    p2 = StepPath(np.zeros(1), np.zeros(1), np.array([1.0]), np.zeros(1), np.zeros(1), (1.0, 0.0))
    d2, t = min_distance_sq(p1, p2)
    assert d2[0] == 9.0 and abs(t[0] - 0.5) < 1e-3


def test_both_stopped_is_the_constant_distance() -> None:
    d2, t = intersection_min_distance_sq(-3.0, 0.0, 0.0, -4.0, 0.0, 0.0)
    assert d2[0] == 25.0 and 0.0 <= t[0] <= 1.0


def test_braking_to_a_stop_within_the_step() -> None:
    # ego 4 m/s braking at 4 m/s^2 stops exactly at t = 1 at x = -8 + 2 = -6; the human is parked at the point
    d2, t = intersection_min_distance_sq(-8.0, 4.0, -4.0, 0.0, 0.0, 0.0)
    assert (d2[0], t[0]) == (36.0, 1.0)
    # a path that would reverse (v + a < 0) turns at t = v / |a| = 0.5, x = -8 + 1 - 0.5 = -7.5
    d2, t = intersection_min_distance_sq(-8.0, 2.0, -4.0, 0.0, 0.0, 0.0)
    assert d2[0] == 56.25 and abs(t[0] - 0.5) < 1e-9


@pytest.mark.parametrize("x1, safe", [(-6.0, True), (-5.75, False)])
def test_tangent_touch_at_the_separation_is_safe(x1: float, safe: bool) -> None:
    # the ego parked at (x1, 0); the human passes x = 0 from y = -6 at 20 m/s: closest |x1| at t = 0.3
    game = GAMES["intersection"]
    d2, t = intersection_min_distance_sq(x1, 0.0, 0.0, -6.0, 20.0, 0.0)
    assert abs(t[0] - 0.3) < 1e-9 and abs(d2[0] - x1 * x1) < 1e-12
    z = np.zeros(1)
    p1 = StepPath(np.array([x1]), z, z, z, z, (1.0, 0.0))
    p2 = StepPath(z, np.array([-6.0]), np.array([20.0]), z, np.array([-6.0]), (0.0, 1.0))
    assert intersection_step_pair_safe(p1, p2, game.separation)[0] == safe


def test_bad_inputs_name_the_field() -> None:
    one = np.ones(1)
    with pytest.raises(ConfigError, match="p1.y_new"):
        min_distance_sq(StepPath(one, one, one, one, 2 * one, (1.0, 0.0)), StepPath(one, one, one, one, one, (0.0, 1.0)))
    with pytest.raises(ConfigError, match="^v:"):
        StepPath(one, one, np.array([np.nan]), one, one, (1.0, 0.0))
    with pytest.raises(ConfigError, match="lo"):
        min_distance_sq(StepPath(one, one, one, one, one, (1.0, 0.0)), StepPath(one, one, one, one, one, (0.0, 1.0)), 0.5, 0.2)
    with pytest.raises(ConfigError, match="p1.heading"):
        highway_step_pair_safe(StepPath(one, one, one, one, one, (0.0, 1.0)),
                               StepPath(one, one, one, one, one, (1.0, 0.0)), 8.0, WIDTH, TOL, 0.5)
    with pytest.raises(ConfigError, match="lane_change_at"):
        merging_step_road_safe(StepPath(one, one, one, one, one, (1.0, 0.0)), 20.0, 100.0, WIDTH, 1.5)


# -- the highway --------------------------------------------------------------------------
@PROPS
@given(case=highway_pair(lattice=True))
def test_highway_pair_equals_dense_sampling_on_the_lattice(case: tuple[StepPath, StepPath, float]) -> None:
    p1, p2, c = case
    assert highway_step_pair_safe(p1, p2, 8.0, WIDTH, TOL, c)[0] == dense_highway_pair(p1, p2, c)


@PROPS
@given(case=highway_pair(lattice=False))
def test_highway_pair_never_more_permissive_than_dense_sampling(case: tuple[StepPath, StepPath, float]) -> None:
    p1, p2, c = case
    if highway_step_pair_safe(p1, p2, 8.0, WIDTH, TOL, c)[0]:
        assert dense_highway_pair(p1, p2, c)


@PROPS
@given(case=highway_pair(lattice=False), lo=st.floats(0.0, 1.0), hi=st.floats(0.0, 1.0))
def test_gap_abs_min_against_dense_sampling(case: tuple[StepPath, StepPath, float], lo: float, hi: float) -> None:
    p1, p2, _ = case
    lo, hi = min(lo, hi), max(lo, hi)
    t = np.linspace(lo, hi, DENSE + 1)[None, :]
    sampled = np.abs(p1.x_at(t) - p2.x_at(t)).min()
    got = gap_abs_min(p1, p2, lo, hi)[0]
    assert got <= sampled + 1e-12
    # |g| is Lipschitz with |g'| <= |v1 - v2| + |a1 - a2|: the truth is within half a spacing of a sample
    lipschitz = abs(p1.v[0] - p2.v[0]) + abs(p1.a[0] - p2.a[0])
    assert got >= sampled - lipschitz * (hi - lo) / (2 * DENSE) - 1e-12


@pytest.mark.parametrize("c, safe", [(0.0, True), (0.25, True), (1 / 3, True), (0.5, False), (1.0, False)])
def test_lane_change_instant_decides_a_pull_out(c: float, safe: bool) -> None:
    # the ego, 10 m behind in the right lane and 6 m/s faster, pulls out left: g(t) = -10 + 6 t,
    # so sharing the right lane after t = 1/3 violates the 8 m gap
    ego = StepPath(np.array([-10.0]), np.array([RIGHT]), np.array([14.0]), np.zeros(1), np.array([LEFT]), (1.0, 0.0))
    hum = StepPath(np.zeros(1), np.array([RIGHT]), np.array([8.0]), np.zeros(1), np.array([RIGHT]), (1.0, 0.0))
    assert highway_step_pair_safe(ego, hum, 8.0, WIDTH, TOL, c)[0] == safe
    assert dense_highway_pair(ego, hum, c) == safe


@pytest.mark.parametrize("c", [0.0, 0.5, 1.0])
def test_cut_in_is_unsafe_whenever_it_happens(c: float) -> None:
    # the ego 5 m ahead cuts into the human's lane: at c (and after) the gap is 5 m < 8 m
    ego = StepPath(np.array([5.0]), np.array([LEFT]), np.array([8.0]), np.zeros(1), np.array([RIGHT]), (1.0, 0.0))
    hum = StepPath(np.zeros(1), np.array([RIGHT]), np.array([8.0]), np.zeros(1), np.array([RIGHT]), (1.0, 0.0))
    assert not highway_step_pair_safe(ego, hum, 8.0, WIDTH, TOL, c)[0]
    apart = StepPath(np.array([5.0]), np.array([LEFT]), np.array([8.0]), np.zeros(1), np.array([LEFT]), (1.0, 0.0))
    assert highway_step_pair_safe(apart, hum, 8.0, WIDTH, TOL, c)[0]


# -- the merging road -----------------------------------------------------------------------
@PROPS
@given(case=merging_ego(lattice=True))
def test_merging_road_equals_dense_sampling_on_the_lattice(case: tuple[StepPath, float]) -> None:
    p1, c = case
    assert merging_step_road_safe(p1, 20.0, 100.0, WIDTH, c)[0] == dense_merging_road(p1, c)


@PROPS
@given(case=merging_ego(lattice=False))
def test_merging_road_never_more_permissive_than_dense_sampling(case: tuple[StepPath, float]) -> None:
    p1, c = case
    if merging_step_road_safe(p1, 20.0, 100.0, WIDTH, c)[0]:
        assert dense_merging_road(p1, c)


@pytest.mark.parametrize("x, v, a, lane, new_lane, c, safe", [
    (20.0, 0.0, 0.0, LEFT, LEFT, 0.5, False),    # parked on x = 20 in the left lane: x > 20 fails throughout
    (20.0, 0.0, 2.0, LEFT, LEFT, 0.5, True),     # starting there but moving off: x > 20 for every t > 0
    (19.0, 2.0, 0.0, RIGHT, LEFT, 0.5, False),   # changing lane exactly at x(c) = 20: too early
    (19.25, 2.0, 0.0, RIGHT, LEFT, 0.5, True),   # x(c) = 20.25: inside the section
    (20.0, 0.0, 2.0, RIGHT, LEFT, 0.0, False),   # c = 0: the new (left) lane counts at t = 0, x = 20
    (20.0, 0.0, 2.0, LEFT, RIGHT, 0.0, False),   # c = 0: so does the old lane at t = 0 itself
    (18.0, 4.0, -4.0, LEFT, LEFT, 1.0, False),   # braking to a stop at x(1) = 20, left lane: never past 20
    (18.0, 4.0, -4.0, RIGHT, RIGHT, 1.0, True),  # the same in the right lane before the section
])
def test_merging_road_at_the_section_start(x: float, v: float, a: float, lane: float, new_lane: float,
                                           c: float, safe: bool) -> None:
    p1 = StepPath(np.array([x]), np.array([lane]), np.array([v]), np.array([a]), np.array([new_lane]), (1.0, 0.0))
    assert merging_step_road_safe(p1, 20.0, 100.0, WIDTH, c)[0] == safe
    assert dense_merging_road(p1, c) == safe


def test_merging_road_right_lane_end() -> None:
    # right lane, braking 4 m/s -> 0 from x = 98: x(1) = 100 exactly is allowed, x = 98.25 start is not
    p1 = StepPath(np.array([98.0, 98.25]), np.full(2, RIGHT), np.full(2, 4.0), np.full(2, -4.0), np.full(2, RIGHT), (1.0, 0.0))
    assert merging_step_road_safe(p1, 20.0, 100.0, WIDTH, 0.5).tolist() == [True, False]


# -- the games -----------------------------------------------------------------------------
def random_steps(game, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # noqa: ANN001
    """Lattice states near a conflict and random actions of the game's own action sets."""
    ego, hum = game.cars
    s = np.zeros((n, 6))
    if hasattr(game, "highway"):
        s[:, 0] = rng.integers(-60, 460, n) / 4
        s[:, 3] = s[:, 0] + rng.integers(-60, 61, n) / 4
        s[:, 1] = rng.choice(ego.lanes, n)
        s[:, 4] = rng.choice(game.highway.lane_centres, n)
    else:
        s[:, 0], s[:, 4] = rng.integers(-100, 41, n) / 4, rng.integers(-100, 41, n) / 4
    s[:, 2] = rng.integers(ego.v_min, ego.v_max + 1, n)
    s[:, 5] = rng.integers(hum.v_min, hum.v_max + 1, n)
    return s, rng.integers(0, ego.actions.n, n), rng.integers(0, hum.actions.n, n)


@pytest.mark.parametrize("name", ["intersection", "overtaking", "merging"])
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_exact_never_more_permissive_than_the_4_substep_check(name: str, seed: int) -> None:
    game = GAMES[name]
    s, u1, u2 = random_steps(game, np.random.default_rng(seed), 4000)
    pair, road = exact_step_safe(game, s, u1, u2)
    sampled = game.step_is_safe(s, u1, u2, 0)
    assert not np.any(pair & road & ~sampled)


@pytest.mark.parametrize("name", ["overtaking", "merging"])
@settings(max_examples=5, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_exact_equals_dense_sampling_on_highway_games(name: str, seed: int) -> None:
    game = GAMES[name]
    s, u1, u2 = random_steps(game, np.random.default_rng(seed), 300)
    pair, road = exact_step_safe(game, s, u1, u2)
    checks = dense_checks(game.safety.lane_change_at)
    m1 = Motion.of(game.cars[0], s[:, 1], s[:, 2], u1)
    m2 = Motion.of(game.cars[1], s[:, 4], s[:, 5], u2)
    x1, y1 = car_points(game.cars[0], s[:, 0], s[:, 1], s[:, 2], m1, checks, checks.new1)
    x2, y2 = car_points(game.cars[1], s[:, 3], s[:, 4], s[:, 5], m2, checks, checks.new2)
    assert np.array_equal(pair, game.pair_safe(x1, y1, x2, y2).all(axis=-1))
    assert np.array_equal(road, game.road_safe(x1, y1).all(axis=-1))


@pytest.mark.parametrize("name", ["intersection", "overtaking", "merging"])
def test_step_paths_follow_the_game(name: str) -> None:
    game = GAMES[name]
    s, u1, u2 = random_steps(game, np.random.default_rng(7), 500)
    p1, p2 = step_paths(game, s, u1, u2)
    nxt = game.step(s, u1, u2)
    one = np.ones(len(s))
    for p, i in ((p1, 0), (p2, 3)):
        assert np.array_equal(p.x_at(one), nxt[:, i])
        assert np.array_equal(p.y_at(one, new=True), nxt[:, i + 1])
        assert np.array_equal(p.v + p.a, nxt[:, i + 2])
    # and the positions between samples are bit for bit those the sampled check uses
    m1 = Motion.of(game.cars[0], s[:, 1], s[:, 2], u1)
    xs, ys = car_points(game.cars[0], s[:, 0], s[:, 1], s[:, 2], m1, game.checks, game.checks.new1)
    tau = np.broadcast_to(game.checks.tau, xs.shape)
    assert np.array_equal(xs, p1.x_at(tau))
    assert np.array_equal(ys, np.where(game.checks.new1, p1.y_at(tau, new=True), p1.y_at(tau)))


def test_documented_intersection_miss_is_flagged() -> None:
    """From ego (x=-17.5, v=8), human (y=-16, v=6), every action pair of intersection.toml over
    the horizon N = 3: the steps that dip below 6 m while all four sub-step samples are >= 6 m."""
    sc = load_scenario("intersection", SAMPLED)
    game = sc.game
    n1, n2 = game.n_actions
    states = np.array([[-17.5, 0.0, 8.0, 0.0, -16.0, 6.0]])
    missed = []
    for _ in range(sc.spec.horizon):
        s = np.repeat(states, n1 * n2, axis=0)
        u1 = np.tile(np.repeat(np.arange(n1), n2), len(states))
        u2 = np.tile(np.tile(np.arange(n2), n1), len(states))
        dense = _dense_intersection_min(game, s, u1, u2)
        sampled = game.step_is_safe(s, u1, u2, 0)
        pair, road = exact_step_safe(game, s, u1, u2)
        hidden = (dense < game.separation**2) & sampled
        assert not np.any(pair[hidden] & road[hidden])  # every miss the samples let through is flagged
        missed += [(tuple(s[i]), int(u1[i]), int(u2[i])) for i in np.flatnonzero(hidden)]
        states = np.unique(game.step(s, u1, u2), axis=0)
    assert missed  # the 4-sub-step check does let some through
    example = ((-6.5, 0.0, 2.0, 0.0, -1.0, 8.0), 3, 2)  # two steps in: ego a = +2, human at top speed
    assert example in missed
    s = np.array([example[0]])
    d2, t = min_distance_sq(*step_paths(game, s, np.array([example[1]]), np.array([example[2]])))
    assert 5.95 < np.sqrt(d2[0]) < 5.96 and 0.3 < t[0] < 0.4


class _ExactIntersection(type(GAMES["intersection"])):
    def exact_pair_safe(self, p1: StepPath, p2: StepPath) -> np.ndarray:
        return intersection_step_pair_safe(p1, p2, self.separation)


class _ExactOvertaking(type(GAMES["overtaking"])):
    def exact_pair_safe(self, p1: StepPath, p2: StepPath) -> np.ndarray:
        return highway_step_pair_safe(p1, p2, self.separation, self.highway.lane_width, TOL,
                                      self.safety.lane_change_at)


class _ExactMerging(type(GAMES["merging"])):
    def exact_pair_safe(self, p1: StepPath, p2: StepPath) -> np.ndarray:
        return ~highway_step_pair_safe(p1, p2, self.separation, self.highway.lane_width, TOL,
                                       self.safety.lane_change_at)  # negated: proves it is called

    def exact_road_safe(self, p1: StepPath) -> np.ndarray:
        sec = self.road.section
        return merging_step_road_safe(p1, sec.x_start, sec.x_end, self.highway.lane_width,
                                      self.lane_change_at)


@pytest.mark.parametrize("name, cls", [("intersection", _ExactIntersection), ("overtaking", _ExactOvertaking),
                                       ("merging", _ExactMerging)])
def test_a_games_own_exact_methods_are_used(name: str, cls: type) -> None:
    game, own = GAMES[name], cls(load_scenario(name, {"safety": {"check": "exact"}}).config)
    s, u1, u2 = random_steps(game, np.random.default_rng(11), 2000)
    pair, road = exact_step_safe(game, s, u1, u2)  # rules read from the geometry
    own_pair, own_road = exact_step_safe(own, s, u1, u2)
    assert np.array_equal(own_pair, ~pair if name == "merging" else pair)
    assert np.array_equal(own_road, road)
    assert 0 < pair.sum() < len(pair)


class _OtherPairRule(type(GAMES["intersection"])):
    def pair_safe(self, x1: np.ndarray, y1: np.ndarray, x2: np.ndarray, y2: np.ndarray) -> np.ndarray:
        return np.abs(x1 - x2) + np.abs(y1 - y2) >= self.separation


class _OtherRoadRule(type(GAMES["overtaking"])):
    def road_safe(self, x1: np.ndarray, y1: np.ndarray) -> np.ndarray:
        return x1 <= 100.0


@pytest.mark.parametrize("name, cls, part", [("intersection", _OtherPairRule, "exact_pair_safe"),
                                             ("overtaking", _OtherRoadRule, "exact_road_safe")])
def test_a_rule_without_an_exact_form_is_refused(name: str, cls: type, part: str) -> None:
    with pytest.raises(ConfigError, match=f"^safety.check: 'exact' needs {cls.__name__}"):
        cls(load_scenario(name, {"safety": {"check": "exact"}}).config)  # refused on construction
    game = cls(load_scenario(name, SAMPLED).config)
    s, u1, u2 = random_steps(game, np.random.default_rng(5), 10)
    with pytest.raises(ConfigError, match=f"^safety.check: {cls.__name__} states no {part}"):
        exact_step_safe(game, s, u1, u2)


def _dense_intersection_min(game, s: np.ndarray, u1: np.ndarray, u2: np.ndarray) -> np.ndarray:  # noqa: ANN001
    out = np.empty(len(s))
    for start in range(0, len(s), 2000):
        sl = slice(start, start + 2000)
        p1, p2 = step_paths(game, s[sl], u1[sl], u2[sl])
        out[sl] = dense_distance_sq(p1, p2).min(axis=1)
    return out
