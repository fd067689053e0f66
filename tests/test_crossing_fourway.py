"""The crossing with humans from both approaches of the crossing road (issue 13, the four-way
intersection): the north lane's pair game against the south one moved east, one north car
against the two-player engine on the same row, the per-approach rules (following, human-human
checks, the predicted order), the outcome per conflict point, the starts, the config and the CLI."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st
from strategies import fast

from chmpc.cli import main
from chmpc.core.errors import ConfigError
from chmpc.engine.decision import SolverOptions, decide
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.multi import PairwiseModels, decide_pairwise
from chmpc.scenarios.crossing import (
    CrossingStarts,
    config_with_roads,
    crossing_config,
    crossing_outcome,
    follow_action,
    idm_action,
    lane_lead,
    load_crossing,
    make,
    mix_claims,
    parse_roads,
    predicted_ego_first,
    world_poses,
)
from chmpc.scenarios.paired import leader
from chmpc.studies.crossing import check_mix, crossing_spec
from chmpc.studies.crossing_campaign import CrossingCampaignSpec, campaign_head

SPEEDS = [0, 2, 4, 6, 8]


def two_way(roads=("south", "north"), overrides=None):
    config = config_with_roads(load_crossing(overrides=overrides), roads, overrides=overrides)
    game, x0 = make(config)
    return config, game, x0


@pytest.fixture(scope="module")
def south_north():
    config, game, x0 = two_way()
    return config, game, x0, PairwiseModels(game, crossing_spec(config))


# -- the north pair is the south pair moved east by the lane width --------------------------------
@pytest.fixture(scope="module")
def narrow():
    """A 3.5 m road: the lanes' offset lies on the position lattice, so moving a row east by it
    is exact in floating point and the two rows' models can be compared bit for bit."""
    overrides = {"road": {"lane_width": 3.5}}
    config, game, _ = two_way(overrides=overrides)
    return game, LevelKModels(game.pair, crossing_spec(config).pair_spec(1))


@fast(25)
@given(x0=st.integers(-60, 10), v0=st.sampled_from(SPEEDS), y=st.integers(-60, 10), v=st.sampled_from(SPEEDS))
def test_a_north_pair_has_the_models_of_the_south_pair_moved_east(narrow, x0, v0, y, v):
    """pi^{2,k} and pi^{1,k} of the row (x^0, 0, v^0, c, y, v) with the human in the north lane
    c = -lane_width equal those of (x^0 - c, 0, v^0, 0, y, v) (the ego's rewards differ by a
    constant per step, which no softmax or argmax reads); the terminal set too."""
    game, models = narrow
    c = game.lanes[1]
    assert c == -3.5
    north = np.array([[x0 / 2, 0.0, v0, c, y / 2, v]])
    south = north.copy()
    south[:, [0, 3]] -= c
    for player, k in itertools.product((1, 2), (0, 1, 2)):
        a, b = models.policy(player, k, north), models.policy(player, k, south)
        assert np.allclose(a, b, rtol=0.0, atol=1e-12), (player, k)
    horizon = models.spec.horizon
    assert np.array_equal(game.pair.ego_terminal_ok(north, horizon), game.pair.ego_terminal_ok(south, horizon))


def test_one_north_car_decides_as_the_two_player_engine_on_its_row() -> None:
    """M = 1 with the human from the north: decide_pairwise on the joint row equals the
    two-player engine (LevelKModels of the intersection game, DM_3) on the same row, bit for bit."""
    config, game, x0 = two_way(roads=("north",))
    assert x0[3] == -3.6 and x0[4] == -21.5  # as far before its conflict point as the ego, on the lattice
    ours = PairwiseModels(game, crossing_spec(config))
    theirs = LevelKModels(game.pair, crossing_spec(config).pair_spec(1))
    rng = np.random.default_rng(5)
    rows = [x0] + [CrossingStarts().sample(rng, game) for _ in range(3)]
    for x, terminal in itertools.product(rows, (False, True)):
        options = SolverOptions(terminal=terminal)
        for b in (np.array([0.5, 0.5]), np.array([0.9, 0.1])):
            a = decide_pairwise(ours, x, (b,), options=options).decision
            t = decide(theirs, x, b, options=options)
            assert np.array_equal(a.gamma, t.gamma)
            assert (a.value, a.safety, a.feasible, a.fallback) == (t.value, t.safety, t.feasible, t.fallback)


# -- the per-approach rules -----------------------------------------------------------------------
def test_cars_of_different_approaches_are_not_checked_against_each_other(south_north) -> None:
    """A south car and a north car passing side by side (3.6 m apart, inside the 6 m circle)
    count no human-human violation and do not follow each other; two cars of one approach do."""
    _, game, x0, _ = south_north
    x = x0.copy()
    x[0] = -50.0  # the ego far away
    x[4], x[5], x[7], x[8] = -2.0, 4.0, -2.0, 4.0  # facing each other in their lanes, 4 m apart along y
    x1 = game.step(x, (2, 2, 2))
    assert np.hypot(*(world_poses(game, x1)[1, :2] - world_poses(game, x1)[2, :2])) < game.separation
    assert crossing_outcome(game, np.array([x, x1]), np.array([[2, 2, 2]]), 0).n_human_collisions == 0
    assert leader(game, x, 1) is None and leader(game, x, 2) is None
    assert all(follow_action(game, x, j, u) == u for j in (1, 2) for u in range(5))
    _, same, y0 = two_way(roads=("north", "north"))
    y = y0.copy()
    y[4], y[5], y[7], y[8] = -30.0, 0.0, -37.0, 8.0  # the second north car runs into the standing first
    assert leader(same, y, 2) == 1
    y1 = same.step(y, (2, 2, 2))
    assert crossing_outcome(same, np.array([y, y1]), np.array([[2, 2, 2]]), 0).human_collisions == ((0, 1, 2),)


def test_world_poses_mirror_the_north_cars() -> None:
    _, game, x0 = two_way(roads=("south", "north", "north"))
    poses = world_poses(game, x0)
    assert np.allclose(poses[:, 0], [-25.0, 0.0, -3.6, -3.6])
    assert np.allclose(poses[:, 1], [0.0, -25.0, 21.5, 33.5])  # north cars north of the crossing
    assert np.allclose(np.sin(poses[:, 2]), [0.0, 1.0, -1.0, -1.0])  # east, north, south, south


def test_the_outcome_reads_each_human_at_its_own_conflict_point(south_north) -> None:
    """The ego passes the north lane's conflict point (-3.6, 0) before the south lane's: with the
    ego at x = -2 and the north car not yet across, the ego went first with it; ego_cross_step
    waits for the last conflict point."""
    _, game, x0, _ = south_north
    a = x0.copy()
    a[0], a[4], a[7] = -6.0, -10.0, -5.0
    b = a.copy()
    b[0], b[4], b[7] = -2.0, -9.0, -4.0
    c = b.copy()
    c[0], c[4], c[7] = 3.0, -8.0, 1.0
    states, actions = np.array([a, b, c]), np.array([[2, 2, 2], [2, 2, 2]])
    outcome = crossing_outcome(game, states, actions, 0)
    assert outcome.ego_first == (True, True) and outcome.ego_cross_step == 2
    assert outcome.human_cross_steps == (None, 2)
    tie = c.copy()
    tie[0], tie[7] = -1.0, 1.0  # both past (-3.6, 0) on step 2: the ego 2.6 m past, the car 1 m
    assert crossing_outcome(game, np.array([a, a, tie]), actions, 0).ego_first[1] is True
    tie[7] = 3.0
    assert crossing_outcome(game, np.array([a, a, tie]), actions, 0).ego_first[1] is False


def test_the_idm_north_car_measures_the_ego_from_its_own_conflict_point(south_north) -> None:
    """The IDM human yields while the ego is in its conflict zone (within the separation of its
    conflict point): for a north car that is around x = -3.6, not 0."""
    _, game, x0, _ = south_north
    x = x0.copy()
    x[0], x[2], x[7], x[8] = -8.0, 2.0, -14.0, 6.0  # the ego 4.4 m before the north conflict point
    acc = game.pair.cars[1].actions.accel_array
    assert acc[idm_action(game, x, 2)] < 0.0  # brakes for the ego in its zone
    x[0] = -2.0 - 20.0 - 3.6 - 20  # the ego far before both points, slow: the road is free
    x[2] = 0.0
    assert acc[idm_action(game, x, 2)] >= 0.0


def test_the_predicted_order_reads_each_approach_queue_on_its_own() -> None:
    positions = (-25.0, -21.5, -33.5)
    roads = ("south", "north", "north")
    assert predicted_ego_first((2, 1, 2), positions, roads) == (False, True, True)
    assert predicted_ego_first((1, 2, 1), positions, roads) == (True, False, True)
    assert predicted_ego_first((2, 1, 2), positions) == (True, True, True)  # one queue: the level-1 human 2 in front
    assert predicted_ego_first((1, "idm", 2), positions, roads) is None


@pytest.mark.parametrize("claim", mix_claims(two_way()[0]), ids=lambda c: "levels" + "".join(map(str, c.levels)))
def test_level_mixes_hold_on_the_four_way_start(claim, south_north) -> None:
    """A south and a north car at the ego's distance from their conflict points: the ego goes
    before each level-1 car and after each level-2 car, safely (seed 0)."""
    config, _, _, models = south_north
    holds, run = check_mix(config, claim, seed=0, models=models)
    assert holds, run.outcome
    assert run.outcome.n_human_collisions == 0


# -- the starts -------------------------------------------------------------------------------------
def test_the_south_only_support_is_the_one_road_crossing_s() -> None:
    """All humans from the south: the pair rows are those of the one-road formula (so its
    region tables keep their key); with a north car the north lane's rows join them."""
    config = load_crossing()
    game, _ = make(config)
    starts = CrossingStarts()
    one = starts.pair_support(game, 2)
    d, off, sp = np.meshgrid(np.arange(36, 65) / 2, np.arange(-8, 9) / 2, np.arange(16, 25) / 2, indexing="ij")
    along = np.unique((d + off + sp).ravel())
    assert np.array_equal(np.unique(one[:, 3]), [0.0]) and set(-one[:, 4] + one[:, 0]) == set(
        np.unique((off + sp).ravel()))
    assert len(np.unique(-one[:, 4])) == len(along)
    _, mixed, _ = two_way()
    both = starts.pair_support(mixed, 2)
    assert set(np.unique(both[:, 3])) == {0.0, -3.6}
    assert np.array_equal(both[both[:, 3] == 0.0], one)
    north = both[both[:, 3] == -3.6]
    assert np.array_equal(north[:, [0, 1, 2, 5]], one[:, [0, 1, 2, 5]])
    assert np.array_equal(north[:, 4], one[:, 4] - lane_lead(-3.6))


@fast(30)
@given(seed=st.integers(0, 2**32 - 1), roads=st.lists(st.sampled_from(["south", "north"]), min_size=1, max_size=4))
def test_drawn_starts_lie_in_the_support_and_keep_each_queue_apart(seed, roads) -> None:
    starts = CrossingStarts()
    if max(roads.count(r) for r in roads) > 3:  # the most one approach holds (max_humans)
        with pytest.raises(ConfigError, match="roads|on one approach"):  # the file's queue or the draw's off the road
            _, game, _ = two_way(roads=tuple(roads))
            starts.sample(np.random.default_rng(seed), game)
        return
    _, game, _ = two_way(roads=tuple(roads))
    assert starts.max_humans(game) == 3
    x = starts.sample(np.random.default_rng(seed), game)
    starts.check_on_road(game, x)
    assert np.array_equal(x[3::3], game.lanes)
    for j in range(1, game.n_agents + 1):
        queue = game.roads[:j - 1].count(game.roads[j - 1]) + 1  # j's place in its approach's queue
        assert (starts.pair_support(game, queue) == game.pair_state(x, j)).all(axis=1).any()


def test_south_only_draws_are_unchanged() -> None:
    """The draw order is the one-road crossing's: the same seed gives the same south starts
    with or without the approach machinery (a literal copy of the one-road draw)."""
    from chmpc.scenarios.starts import draw_position, draw_speed

    game, _ = make(load_crossing(overrides={"initial": {"humans": [{"position": -25.0, "speed": 8},
                                                                    {"position": -37.0, "speed": 8},
                                                                    {"position": -49.0, "speed": 8}]}}))
    s = CrossingStarts()
    for seed in range(20):
        rng = np.random.default_rng(seed)
        ego, human = game.pair.cars
        d = draw_position(rng, *s.ego_distance)
        row = [-d, 0.0, draw_speed(rng, *s.ego_speed, ego)]
        along = d + draw_position(rng, *s.human_offset)
        for j in range(3):
            if j:
                along += draw_position(rng, *s.spacing)
            row += [0.0, -along, draw_speed(rng, *s.human_speed, human)]
        assert np.array_equal(s.sample(np.random.default_rng(seed), game), np.array(row))


# -- the config, the campaign and the CLI -----------------------------------------------------------
def test_roads_in_the_file_the_config_and_their_errors() -> None:
    config = load_crossing(overrides={"initial": {"humans": [{"position": -25.0, "speed": 8},
                                                             {"position": -27.0, "speed": 8, "road": "north"}]}})
    assert config.initial.roads == ("south", "north")  # 2 m apart but on different approaches
    with pytest.raises(ConfigError, match=r"initial.humans\[0\].road"):
        load_crossing(overrides={"initial": {"humans": [{"position": -25.0, "speed": 8, "road": "east"}]}})
    with pytest.raises(ConfigError, match="initial.humans"):
        load_crossing(overrides={"initial": {"humans": [{"position": -25.0, "speed": 8, "road": "north"},
                                                        {"position": -27.0, "speed": 8, "road": "north"}]}})
    assert crossing_config(roads=("north", "south", "north")).initial.roads == ("north", "south", "north")
    too_many, _ = make(crossing_config(roads=("south", "north") * 2))
    CrossingStarts().check_room(too_many)  # 2 + 2: each queue fits
    with pytest.raises(ConfigError, match="on one approach"):
        CrossingStarts(spacing=(26.0, 30.0)).sample(np.random.default_rng(0), too_many)
    with pytest.raises(ConfigError, match="roads"):
        crossing_config(cars=2, roads=("north",))
    with pytest.raises(ConfigError, match="roads"):
        parse_roads("south,west")
    with pytest.raises(ConfigError, match="roads"):
        config_with_roads(load_crossing(), ("south",) * 5)


def test_the_campaign_head_names_the_approaches(tmp_path) -> None:
    spec = CrossingCampaignSpec(egos=("ch",), humans="1,2", episodes=2, roads=("south", "north"), out=tmp_path)
    assert campaign_head(spec)["roads"] == ["south", "north"] and spec.config.n_humans == 2
    plain = CrossingCampaignSpec(egos=("ch",), humans="1,2", episodes=2, out=tmp_path)
    assert campaign_head(plain)["roads"] == ["south", "south"]


def test_the_cli_runs_the_four_way_mixes_and_refuses_bad_roads(tmp_path) -> None:
    out = tmp_path / "fw"
    result = CliRunner().invoke(main, ["crossing", "reproduce", "--roads", "south,north", "--out", str(out),
                                       "--no-gifs"])
    assert result.exit_code == 0, result.output
    assert "M = 2 humans from south-north" in result.output and "4 of 4 mixes hold" in result.output
    assert (out / "mix-1-2.png").is_file()
    bad = CliRunner().invoke(main, ["crossing", "reproduce", "--roads", "south,west", "--out", str(tmp_path / "b")])
    assert bad.exit_code == 2 and "roads" in bad.output and "Traceback" not in bad.output
    clash = CliRunner().invoke(main, ["crossing", "eval", "--egos", "ch", "--humans", "1", "--episodes", "1",
                                      "--cars", "3", "--roads", "south,north", "--out", str(tmp_path / "c")])
    assert clash.exit_code == 2 and "roads" in clash.output
