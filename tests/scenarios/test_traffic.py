"""The traffic guard (:mod:`chmpc.scenarios.traffic`): cars outside the game, predicted, kept clear of.

- the ego's paths end every step where the game's own ``step`` puts the ego;
- the clear table is a plain per-sequence, per-instant, per-car loop of the stated rule, on
  random states and cars (hypothesis);
- what the rule means on the road: a car ahead binds, one behind only in a lane moved into;
- past the horizon the ego must be able to brake behind the cars then ahead of it;
- the crossing check is a plain loop of its rule too (the plane's distance through the
  horizon, then braking for ``after`` s), and at the intersection it holds the ego back from a
  crossing car that reaches the conflict point with it;
- decide(clear=) is decide on the tables' safety times the table: all-clear changes nothing,
  a blocked road leaves the hardest braking.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast, make_tables

from chmpc.core.errors import ConfigError
from chmpc.core.tabular import TabularGame
from chmpc.engine.decision import decide
from chmpc.engine.levelk import LevelKModels
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario
from chmpc.scenarios.rss import SafeDistance
from chmpc.scenarios.starts import sample_start
from chmpc.scenarios.traffic import clear_of_crossing, clear_of_traffic, ego_paths, lanes_occupied

SCENARIOS = {name: load_scenario(name) for name in PAPER_SCENARIOS}


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_ego_paths_end_each_step_where_the_game_steps_the_ego(name: str) -> None:
    sc = SCENARIOS[name]
    game, n = sc.game, sc.spec.horizon
    x0 = sample_start(sc, np.random.default_rng(2))
    xs, ys, v_end = ego_paths(game, x0, n, substeps=4)
    seqs = np.indices((game.n_actions[0],) * n).reshape(n, -1).T
    for s, seq in enumerate(seqs):
        x = x0[None]
        for k, u in enumerate(seq):
            x = game.step(x, np.array([u]), np.array([0]))
            assert xs[s, 4 * k + 3] == pytest.approx(x[0, 0], abs=1e-12)
            assert ys[s, 4 * k + 3] == x[0, 1]
        assert v_end[s] == pytest.approx(x[0, 2], abs=1e-12)


def plain_safe_distance(keep, v_rear, v_front, a):  # noqa: ANN001, ANN201
    """RSS's d_min by frames: one frame of ``a``, then braking to rest frame by frame."""
    dt = keep.frame_dt
    x, v = v_rear * dt, max(v_rear + a * dt, 0.0)
    while v > 0.0:
        step = max(-keep.ego_brake, -v / dt)
        x, v = x + v * dt, v + step * dt
    return max(x - v_front * v_front / (2 * keep.front_brake), 0.0)


def plain_ego_speeds(game, state, horizon, substeps):  # noqa: ANN001, ANN201
    """The ego's speed and acceleration at each instant of each sequence, from game.step's
    speeds at the step ends (constant acceleration within a step)."""
    car = game.cars[0]
    seqs = np.indices((car.actions.n,) * horizon).reshape(horizon, -1).T
    speeds, accels = np.zeros((len(seqs), horizon * substeps)), np.zeros((len(seqs), horizon * substeps))
    for s, seq in enumerate(seqs):
        x = np.asarray(state, dtype=np.float64)[None]
        for k, u in enumerate(seq):
            nxt = game.step(x, np.array([u]), np.array([0]))
            a = (nxt[0, 2] - x[0, 2]) / car.dt
            for j in range(substeps):
                speeds[s, k * substeps + j] = x[0, 2] + a * car.dt * (j + 1) / substeps
                accels[s, k * substeps + j] = a
            x = nxt
    return speeds, accels


def plain_clear(game, state, horizon, cars, substeps, keep=None):  # noqa: ANN001, ANN201
    """The rule of the module docstring as loops over sequences, instants and cars."""
    xs, ys, _ = ego_paths(game, state, horizon, substeps)
    speeds, accels = plain_ego_speeds(game, state, horizon, substeps)
    lanes = game.cars[0].lanes

    def occupied(y: float) -> set[int]:
        if lanes is None:
            return {0}
        q = abs(lanes[1] - lanes[0]) / 4
        near = {i for i, c in enumerate(lanes) if abs(y - c) <= q}
        return near or ({0, 1} if min(lanes) < y < max(lanes) else set())

    start = occupied(float(state[1]))
    out = np.ones((horizon, len(xs)), dtype=bool)
    for s in range(len(xs)):
        blocked_from = horizon
        for j in range(horizon * substeps):
            t = game.cars[0].dt * (j + 1) / substeps
            ego = occupied(float(ys[s, j]))
            for x, y, v, a in cars:
                tt = min(t, v / -a) if a < 0 else t
                cx = x + v * tt + 0.5 * a * tt * tt
                shared = ego & occupied(float(y))
                binds = shared if x >= state[0] else shared - start
                if binds and abs(cx - xs[s, j]) < game.separation:
                    blocked_from = min(blocked_from, j // substeps)
                if keep is not None and binds and cx >= xs[s, j]:
                    cv = max(v + a * t, 0.0)
                    if cx - xs[s, j] - keep.length < plain_safe_distance(keep, speeds[s, j], cv, accels[s, j]):
                        blocked_from = min(blocked_from, j // substeps)
        out[blocked_from:, s] = False
    # the braking check after the horizon: the ego brakes hardest to its lowest speed
    car = game.cars[0]
    brake = -min(car.actions.accelerations)
    seqs = np.indices((car.actions.n,) * horizon).reshape(horizon, -1).T
    t_end = car.dt * horizon
    ends = []
    for seq in seqs:
        x = np.asarray(state, dtype=np.float64)[None]
        for u in seq:
            x = game.step(x, np.array([u]), np.array([0]))
        ends.append(x[0, 2])
    span = max(v - car.v_min for v in ends) / brake
    count = int(np.ceil(span / car.dt * substeps))
    for s, v_end in enumerate(ends):
        lane = occupied(float(ys[s, -1]))
        for x, y, v, a in cars:
            def at(t, x=x, v=v, a=a):  # noqa: ANN001, ANN202
                tt = min(t, v / -a) if a < 0 else t
                return x + v * tt + 0.5 * a * tt * tt
            shared = lane & occupied(float(y))
            binds = shared if x >= state[0] else shared - start
            if not binds or at(t_end) < xs[s, -1]:
                continue
            for j in range(1, count + 1):
                t = car.dt * j / substeps
                tb = min(t, (v_end - car.v_min) / brake)
                ego_x = xs[s, -1] + v_end * tb - 0.5 * brake * tb * tb + car.v_min * (t - tb)
                if at(t_end + t) - ego_x < game.separation:
                    out[-1, s] = False
    return out


def random_scene(sc, rng, k, along):  # noqa: ANN001, ANN201
    """A start of ``sc`` and ``k`` cars (x, y, v, a): x within ``along`` of the ego's, any lane
    or between or beyond, speeds 0-12 m/s, accelerations -4..2 m/s^2."""
    x0 = sample_start(sc, rng)
    lanes = sc.game.cars[0].lanes or (x0[1], x0[1])
    w = lanes[1] - lanes[0]
    cars = np.column_stack([x0[0] + rng.uniform(*along, k), rng.choice(np.linspace(lanes[0] - w, lanes[1] + w, 9), k),
                            rng.uniform(0.0, 12.0, k), rng.uniform(-4.0, 2.0, k)])
    return x0, cars


@fast(15)
@given(st.sampled_from(PAPER_SCENARIOS), st.integers(0, 2**32 - 1), st.integers(0, 4))
def test_the_clear_table_is_the_rule_looped_over_sequences_instants_and_cars(name: str, seed: int, k: int) -> None:
    sc = SCENARIOS[name]
    x0, cars = random_scene(sc, np.random.default_rng(seed), k, (-25.0, 40.0))
    got = clear_of_traffic(sc.game, x0, sc.spec.horizon, cars, substeps=5)
    np.testing.assert_array_equal(got, plain_clear(sc.game, x0, sc.spec.horizon, cars, 5))
    assert np.all(got[1:] <= got[:-1])  # clear through step k+1 implies through step k


@fast(15)
@given(st.sampled_from(PAPER_SCENARIOS), st.integers(0, 2**32 - 1), st.integers(1, 4),
       st.sampled_from([SafeDistance(), SafeDistance(ego_brake=2.0, front_brake=8.0, frame_dt=0.05, length=4.0)]))
def test_with_a_safe_distance_the_table_is_the_rule_looped_too(name: str, seed: int, k: int, keep: SafeDistance) -> None:
    """RSS's d_min at every instant behind every binding car ahead (frames looped to rest), on
    top of the separation; it never clears what the separation blocks."""
    sc = SCENARIOS[name]
    x0, cars = random_scene(sc, np.random.default_rng(seed), k, (-10.0, 60.0))
    got = clear_of_traffic(sc.game, x0, sc.spec.horizon, cars, substeps=5, keep=keep)
    np.testing.assert_array_equal(got, plain_clear(sc.game, x0, sc.spec.horizon, cars, 5, keep))
    assert np.all(got <= clear_of_traffic(sc.game, x0, sc.spec.horizon, cars, substeps=5))


def test_the_safe_distance_blocks_closing_in_that_the_separation_allows() -> None:
    """22 m behind a car at 10 m/s in the ego's lane at 14 m/s: holding speed for two steps and
    changing lanes in the third keeps the game's separation (8 m) and, leaving the lane, has
    no car to brake behind at the end; but at 2 s the 14 m between centres are short of d_min
    (9.4 m of bumper gap plus 5 m of car): with RSS's distance it is not clear."""
    sc = SCENARIOS["overtaking"]
    game = sc.game
    right, left = game.cars[0].lanes
    x0 = np.array([0.0, right, 14.0, 300.0, left, 8.0])
    car = [[22.0, right, 10.0, 0.0]]
    acts = game.cars[0].actions
    hold = next(u for u in range(acts.n) if acts.accelerations[u] == 0.0 and not acts.lane_change[u])
    change = next(u for u in range(acts.n) if acts.accelerations[u] == 0.0 and acts.lane_change[u])
    seq = (hold * acts.n + hold) * acts.n + change  # C order, the tables' order
    plain = clear_of_traffic(game, x0, 3, car)
    kept = clear_of_traffic(game, x0, 3, car, keep=SafeDistance())
    assert plain[-1, seq] and kept[0, seq] and not kept[1, seq]
    assert kept[-1].any() and (kept <= plain).all()


def plain_clear_of_crossing(game, state, horizon, cars, substeps, after):  # noqa: ANN001, ANN201
    """clear_of_crossing's rule as loops: the planar distance to each car driving along y at
    constant acceleration (stopping at 0), through the horizon, then along the ego's braking."""
    car = game.cars[0]
    xs, ys, v_ends = ego_paths(game, state, horizon, substeps)
    brake = max(-min(car.actions.accelerations), 0.0)
    out = np.ones((horizon, len(xs)), dtype=bool)

    def car_y(y, v, a, t):  # noqa: ANN001, ANN202
        tt = min(t, v / -a) if a < 0 else t
        return y + v * tt + 0.5 * a * tt * tt

    for s in range(len(xs)):
        blocked_from = horizon
        for j in range(horizon * substeps):
            t = car.dt * (j + 1) / substeps
            for x, y, v, a in cars:
                if (xs[s, j] - x) ** 2 + (ys[s, j] - car_y(y, v, a, t)) ** 2 < game.separation ** 2:
                    blocked_from = min(blocked_from, j // substeps)
        x_e, v_e, t = xs[s, -1], v_ends[s], car.dt * horizon
        for _ in range(int(np.ceil(after / car.dt * substeps))):  # braking to the lowest speed, then holding it
            h = car.dt / substeps
            stop = (v_e - car.v_min) / brake if brake > 0 else np.inf
            used = min(h, stop)
            x_e += v_e * used - 0.5 * brake * used * used + car.v_min * (h - used)
            v_e = max(v_e - brake * used, car.v_min)
            t += h
            for x, y, v, a in cars:
                if (x_e - x) ** 2 + (ys[s, -1] - car_y(y, v, a, t)) ** 2 < game.separation ** 2:
                    blocked_from = min(blocked_from, horizon - 1)
        out[blocked_from:, s] = False
    return out


@fast(15)
@given(st.sampled_from(PAPER_SCENARIOS), st.integers(0, 2**32 - 1), st.integers(0, 3), st.sampled_from([0.0, 2.0, 6.0]))
def test_the_crossing_table_is_its_rule_looped_over_sequences_instants_and_cars(name: str, seed: int, k: int,
                                                                                 after: float) -> None:
    sc = SCENARIOS[name]
    rng = np.random.default_rng(seed)
    x0 = sample_start(sc, rng)
    cars = np.column_stack([x0[0] + rng.uniform(-5.0, 40.0, k), x0[1] + rng.uniform(-40.0, 5.0, k),
                            rng.uniform(0.0, 10.0, k), rng.uniform(-4.0, 2.0, k)])
    got = clear_of_crossing(sc.game, x0, sc.spec.horizon, cars, substeps=4, after=after)
    np.testing.assert_array_equal(got, plain_clear_of_crossing(sc.game, x0, sc.spec.horizon, cars, 4, after))
    assert np.all(got[1:] <= got[:-1])


def test_at_the_intersection_the_crossing_check_holds_the_ego_back_from_a_car_reaching_the_conflict_with_it() -> None:
    """The ego 20 m before the crossing at 8 m/s, a crossing car 24 m before it at 8 m/s: both
    reach it in about 3 s. Holding speed is not clear; braking hard now is; with the car far
    away (200 m) everything is."""
    sc = SCENARIOS["intersection"]
    game = sc.game
    x0 = np.array([-20.0, 0.0, 8.0, 0.0, 60.0, 0.0])
    acts = game.cars[0].actions
    hold = next(u for u in range(acts.n) if acts.accelerations[u] == 0.0)
    brake = int(np.argmin(acts.accelerations))
    n = acts.n
    near = clear_of_crossing(game, x0, 3, [[0.0, -24.0, 8.0, 0.0]])
    assert not near[-1, (hold * n + hold) * n + hold] and near[-1, (brake * n + brake) * n + brake]
    assert clear_of_crossing(game, x0, 3, [[0.0, -200.0, 8.0, 0.0]]).all()
    with pytest.raises(ConfigError) as err:
        clear_of_crossing(game, x0, 3, [[0.0, 1.0, 2.0]])
    assert err.value.field == "crossing"


def test_a_car_ahead_binds_and_one_behind_only_in_a_lane_moved_into() -> None:
    sc = SCENARIOS["overtaking"]
    game = sc.game
    right, left = game.cars[0].lanes
    x0 = np.array([0.0, right, 10.0, 200.0, left, 8.0])  # the human far ahead, out of the way
    seqs = np.indices((game.n_actions[0],) * 3).reshape(3, -1).T
    changes = np.array([[game.cars[0].actions.lane_change[u] for u in seq] for seq in seqs])
    stays = ~changes.any(axis=1)
    ahead = clear_of_traffic(game, x0, 3, [[20.0, right, 0.0, 0.0]])[-1]  # a stopped car 20 m ahead
    assert not ahead[stays].any() and ahead.any()  # staying in lane runs into it within 3 s
    far = clear_of_traffic(game, x0, 3, [[60.0, right, 0.0, 0.0]])  # 60 m: no contact within 3 s ...
    ends = game.step(game.step(game.step(x0[None].repeat(len(seqs), 0), seqs[:, 0], np.zeros(len(seqs), int)),
                               seqs[:, 1], np.zeros(len(seqs), int)), seqs[:, 2], np.zeros(len(seqs), int))
    gap_end = 60.0 - ends[:, 0]
    can_stop = gap_end - ends[:, 2] ** 2 / 4.0 >= game.separation  # braking at 2 m/s^2 from the end speed
    np.testing.assert_array_equal(far[-1][stays], can_stop[stays])  # ... but the ego must be able to stop behind it
    assert far[1][stays].all() and can_stop[stays].any() and not can_stop[stays].all()
    behind_same = clear_of_traffic(game, x0, 3, [[-6.0, right, 10.0, 0.0]])[-1]
    assert behind_same.all()  # a car close behind in the ego's lane: the ego cannot keep it off, it binds not
    behind_other = clear_of_traffic(game, x0, 3, [[-4.0, left, 10.0, 0.0]])[-1]
    assert behind_other[stays].all() and not behind_other[changes[:, 0]].any()  # no cutting in front
    beside = lanes_occupied(game, np.array([right, (right + left) / 2, left, 2 * left - right]))
    np.testing.assert_array_equal(beside, [[True, False], [True, True], [False, True], [False, False]])


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_decide_with_everything_clear_is_decide(name: str) -> None:
    sc = SCENARIOS[name]
    models = LevelKModels(sc.game, sc.spec)
    x0 = sample_start(sc, np.random.default_rng(4))
    b = np.asarray(sc.spec.prior)
    everything = np.ones((sc.spec.horizon, sc.game.n_actions[0] ** sc.spec.horizon), dtype=bool)
    d0, d1 = decide(models, x0, b), decide(models, x0, b, clear=everything)
    assert d0.action == d1.action and d0.value == d1.value and np.array_equal(d0.gamma, d1.gamma)


def test_a_stopped_car_just_ahead_leaves_only_braking() -> None:
    sc = SCENARIOS["intersection"]
    models = LevelKModels(sc.game, sc.spec)
    x0 = sample_start(sc, np.random.default_rng(5))
    b = np.asarray(sc.spec.prior)
    brake = int(np.argmin(sc.game.cars[0].actions.accelerations))
    v = x0[2]
    stop = v * v / (2 * -sc.game.cars[0].actions.accelerations[brake])
    car = [[x0[0] + stop + sc.game.separation + 0.5, x0[1], 0.0, 0.0]]  # just far enough for the hardest braking
    clear = clear_of_traffic(sc.game, x0, sc.spec.horizon, car)
    d = decide(models, x0, b, clear=clear)
    assert d.action == brake and clear[-1].sum() < clear.shape[1]
    assert d.safety <= float(np.max(clear[-1])) + 1e-12


def test_traffic_is_refused_by_name() -> None:
    sc = SCENARIOS["merging"]
    for bad in ([[1.0, 2.0]], [[0.0, 0.0, -1.0, 0.0]], [[np.nan, 0.0, 1.0, 0.0]]):
        with pytest.raises(ConfigError) as err:
            clear_of_traffic(sc.game, sc.x0, 3, bad)
        assert err.value.field == "traffic"
    tab = TabularGame(**make_tables(np.random.default_rng(0), 3, 2, 2, integer_rewards=True, sparse=False,
                                    safe_kind="all"))
    with pytest.raises(ConfigError) as err:
        clear_of_traffic(tab, np.zeros(1), 3, [[0.0, 0.0, 1.0, 0.0]])
    assert err.value.field == "traffic"
    assert clear_of_traffic(sc.game, sc.x0, 3, np.zeros((0, 4))).all()
