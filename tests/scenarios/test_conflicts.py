"""Path conflicts (:mod:`chmpc.scenarios.conflicts`): the conflict set of two cars on fixed paths.

- the separating-axis overlap is the plain polygon test (an edge of one crosses an edge of the
  other, or a corner of one lies inside the other) on random rectangles (hypothesis);
- the grid is that test at every pair of path samples (the distance prefilter drops nothing);
- the clear table is a plain per-sequence, per-instant loop of its rule (the ego's progress and
  the car's, rounded onto the grid, through the horizon, then braking for ``after`` s);
- at the intersection a car that will sit in the conflict area holds the ego back, a car past
  it does not; bad input is refused by name.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, example, given
from hypothesis import strategies as st

from chmpc.core.errors import ConfigError
from chmpc.scenarios import load_scenario
from chmpc.scenarios.conflicts import PathConflict, clear_of_conflicts, conflict_grid, rectangles_overlap
from chmpc.scenarios.starts import sample_start
from chmpc.scenarios.traffic import ego_paths

INTERSECTION = load_scenario("intersection")


def corners(c, u, half):  # noqa: ANN001, ANN201
    n = np.array([-u[1], u[0]])
    return [c + sx * half[0] * u + sy * half[1] * n for sx, sy in ((1, 1), (1, -1), (-1, -1), (-1, 1))]


def segments_cross(p, p2, q, q2) -> bool:  # noqa: ANN001
    def orient(a, b, c):  # noqa: ANN001, ANN202
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])
    d1, d2, d3, d4 = orient(p, p2, q), orient(p, p2, q2), orient(q, q2, p), orient(q, q2, p2)
    if d1 == d2 == 0.0:  # collinear: they cross where their extents overlap
        return all(min(p[k], p2[k]) <= max(q[k], q2[k]) and min(q[k], q2[k]) <= max(p[k], p2[k]) for k in range(2))
    return d1 * d2 <= 0 and d3 * d4 <= 0


def inside(point, poly) -> bool:  # noqa: ANN001
    signs = [np.sign((b[0] - a[0]) * (point[1] - a[1]) - (b[1] - a[1]) * (point[0] - a[0]))
             for a, b in zip(poly, poly[1:] + poly[:1])]
    return all(s >= 0 for s in signs) or all(s <= 0 for s in signs)


def plain_overlap(c1, u1, c2, u2, half1, half2) -> bool:  # noqa: ANN001
    a, b = corners(c1, u1, half1), corners(c2, u2, half2)
    edges_cross = any(segments_cross(a[i], a[(i + 1) % 4], b[j], b[(j + 1) % 4]) for i in range(4) for j in range(4))
    return edges_cross or inside(a[0], b) or inside(b[0], a)


def unit(angle: float) -> np.ndarray:
    return np.array([np.cos(angle), np.sin(angle)])


poses = st.tuples(st.floats(-8, 8), st.floats(-8, 8), st.floats(0, 2 * np.pi))
halves = st.tuples(st.floats(0.5, 3.0), st.floats(0.3, 1.5))


@given(poses, poses, halves, halves)
@example((0.0, 0.0, 0.0), (1.4, -2.3, 0.26), (0.5, 1.3), (2.8, 1.0))  # apart along the second's normal only
def test_the_separating_axis_overlap_is_the_plain_polygon_test(p1, p2, h1, h2) -> None:  # noqa: ANN001
    c1, c2, u1, u2 = np.array(p1[:2]), np.array(p2[:2]), unit(p1[2]), unit(p2[2])
    grown = plain_overlap(c1, u1, c2, u2, (h1[0] * 1.001, h1[1] * 1.001), (h2[0] * 1.001, h2[1] * 1.001))
    shrunk = plain_overlap(c1, u1, c2, u2, (h1[0] * 0.999, h1[1] * 0.999), (h2[0] * 0.999, h2[1] * 0.999))
    assume(grown == shrunk)  # not touching within the test's rounding
    assert bool(rectangles_overlap(c1, u1, c2, u2, h1, h2)) == grown


@given(st.integers(0, 2**32 - 1), st.floats(0.0, 1.0))
def test_the_grid_is_the_overlap_at_every_pair_of_samples(seed: int, margin: float) -> None:
    rng = np.random.default_rng(seed)

    def path(n):  # noqa: ANN001, ANN202
        heading = np.cumsum(rng.normal(0.0, 0.3, n)) + rng.uniform(0, 2 * np.pi)
        points = np.cumsum(0.5 * np.column_stack([np.cos(heading), np.sin(heading)]), axis=0) + rng.uniform(-6, 6, 2)
        return points, np.column_stack([np.cos(heading), np.sin(heading)])

    (pe, he), (pc, hc) = path(int(rng.integers(2, 30))), path(int(rng.integers(2, 30)))
    size = (float(rng.uniform(3, 6)), float(rng.uniform(1.5, 2.5)))
    grid = conflict_grid(pe, he, pc, hc, size, margin)
    half = (size[0] / 2 + margin, size[1] / 2 + margin)
    plain = [[bool(rectangles_overlap(pe[i], he[i], pc[j], hc[j], half, half)) for j in range(len(pc))]
             for i in range(len(pe))]
    np.testing.assert_array_equal(grid, plain)


def plain_clear(game, state, horizon, conflicts, substeps, after):  # noqa: ANN001, ANN201
    """clear_of_conflicts' rule as loops: at every instant the ego's x and each arc the car can
    be at (between its two constant-acceleration predictions), rounded to the nearest grid
    point, must miss the set; after the horizon, the ego braking hardest to its lowest speed,
    then holding it."""
    car = game.cars[0]
    xs, _, v_end = ego_paths(game, state, horizon, substeps)
    brake = -min(car.actions.accelerations)
    dt = car.dt / substeps

    def arc(v, a, t):  # noqa: ANN001, ANN202
        t_stop = v / -a if a < 0 else np.inf
        tc = min(t, t_stop)
        return v * tc + 0.5 * a * tc * tc

    def blocked(c, x, t) -> bool:  # noqa: ANN001
        i = int(np.rint((x - c.x0) / c.step))
        lo = int(np.rint((arc(c.speed, c.acceleration_low, t) - c.s0) / c.step))
        hi = int(np.rint((arc(c.speed, c.acceleration_high, t) - c.s0) / c.step))
        return 0 <= i < c.blocked.shape[0] and any(bool(c.blocked[i, j]) for j in range(lo, hi + 1)
                                                   if 0 <= j < c.blocked.shape[1])

    out = np.ones((horizon, len(xs)), dtype=bool)
    for s in range(len(xs)):
        for k in range(horizon):
            hit = any(blocked(c, xs[s, q], (q + 1) * dt) for c in conflicts for q in range(k * substeps, (k + 1) * substeps))
            if k == horizon - 1:
                t_end, x, v = horizon * car.dt, xs[s, -1], v_end[s]
                for q in range(1, int(np.ceil(after / car.dt * substeps)) + 1):
                    tb = min(q * dt, (v - car.v_min) / brake)
                    xb = x + v * tb - 0.5 * brake * tb * tb + car.v_min * (q * dt - tb)
                    hit = hit or any(blocked(c, xb, t_end + q * dt) for c in conflicts)
            if hit:
                out[k:, s] = False
                break
    return out


@given(st.integers(0, 2**32 - 1), st.integers(1, 3), st.sampled_from([0.0, 3.0]), st.booleans())
def test_the_clear_table_is_its_rule_looped_over_sequences_and_instants(seed: int, k: int, after: float,
                                                                       spread: bool) -> None:
    rng = np.random.default_rng(seed)
    sc = INTERSECTION
    x0 = sample_start(sc, rng)
    conflicts = []
    for _ in range(k):
        a = float(rng.uniform(-4, 2))
        low, high = (min(a, 0.0), max(a, 0.0)) if spread else (a, a)
        conflicts.append(PathConflict(x0=float(x0[0] + rng.uniform(-5, 30)), s0=float(rng.uniform(-20, 5)), step=0.5,
                                      blocked=rng.random((int(rng.integers(5, 40)), int(rng.integers(5, 60)))) < 0.05,
                                      speed=float(rng.uniform(0, 10)), acceleration_low=low, acceleration_high=high))
    got = clear_of_conflicts(sc.game, x0, sc.spec.horizon, conflicts, substeps=4, after=after)
    np.testing.assert_array_equal(got, plain_clear(sc.game, x0, sc.spec.horizon, conflicts, 4, after))


def test_a_car_that_will_sit_in_the_conflict_area_holds_the_ego_back() -> None:
    """The ego 20 m before a conflict area 4 m long on its path, a car that enters it in 2 s and
    stops there: every sequence that reaches the area is blocked, braking at once is not; the
    same car already past the area blocks nothing; a car braking to stop short of the area
    blocks nothing as predicted, and blocks the area when it may also drive on."""
    game = INTERSECTION.game
    x0 = np.array([-20.0, 0.0, 8.0, 0.0, -30.0, 6.0])
    grid = np.zeros((80, 80), dtype=bool)
    grid[36:44, 20:40] = True  # ego x in [-2, 2], the car's arc in [10, 20) m from where it is now
    sitting = PathConflict(-20.0, 0.0, 0.5, grid, speed=6.0, acceleration_low=-1.2, acceleration_high=-1.2)  # stops at 15 m
    clear = clear_of_conflicts(game, x0, 3, [sitting])
    xs, _, v_end = ego_paths(game, x0, 3)
    reaches = xs.max(axis=1) >= -2.0 - 0.25
    assert reaches.any() and not clear[-1][reaches].any()
    n = game.cars[0].actions.n
    brake = int(np.argmin(game.cars[0].actions.accelerations))
    assert clear[-1][brake * n * n + brake * n + brake]
    passed = PathConflict(-20.0, -40.0, 0.5, grid, speed=6.0, acceleration_low=0.0, acceleration_high=0.0)
    assert clear_of_conflicts(game, x0, 3, [passed]).all()
    short = PathConflict(-20.0, 0.0, 0.5, grid, speed=6.0, acceleration_low=-3.0, acceleration_high=-3.0)  # stops at 6 m
    assert clear_of_conflicts(game, x0, 3, [short]).all()
    may_go = PathConflict(-20.0, 0.0, 0.5, grid, speed=6.0, acceleration_low=-3.0, acceleration_high=0.0)
    assert not clear_of_conflicts(game, x0, 3, [may_go])[-1][reaches].any()


def test_bad_conflicts_are_refused_by_name() -> None:
    ok = dict(x0=0.0, s0=0.0, step=0.5, blocked=np.zeros((2, 2), dtype=bool), speed=1.0, acceleration_low=-1.0,
              acceleration_high=0.0)
    for field, value in [("step", 0.0), ("speed", -1.0), ("x0", np.nan), ("blocked", np.zeros(3, dtype=bool)),
                         ("blocked", np.zeros((2, 2))), ("acceleration_low", 1.0), ("acceleration_high", np.inf)]:
        with pytest.raises(ConfigError) as err:
            PathConflict(**{**ok, field: value})
        assert err.value.field == field
    with pytest.raises(ConfigError) as err:
        clear_of_conflicts(load_scenario("merging").game, load_scenario("merging").x0, 3, [PathConflict(**ok)])
    assert err.value.field == "conflicts"
    with pytest.raises(ConfigError) as err:
        conflict_grid(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2)), np.ones((1, 2)), margin=-1.0)
    assert err.value.field == "margin"
