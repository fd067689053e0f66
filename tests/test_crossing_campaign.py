"""The crossing's egos beside CH (oracle, fixed level-k, level 0), its seeded campaign and the
``chmpc crossing`` commands (issue 13, part 5)."""

from __future__ import annotations

import dataclasses
import itertools
import json
import types
from pathlib import Path

import numpy as np
import pytest
from helpers import assert_input_error, assert_png, invoke, run_ok

from chmpc.core.errors import ConfigError
from chmpc.engine.baselines import MaximinAgent
from chmpc.engine.multi import PairwiseModels, decide_maximin, decide_pairwise, maximin_tables
from chmpc.eval.campaign import episode_seeds as two_player_seeds
from chmpc.eval.idm import IDMHuman
from chmpc.scenarios import intersection
from chmpc.scenarios.crossing import (CrossingStarts, config_with_cars, follow_action, idm_action, load_crossing,
                                     make)
from chmpc.scenarios.vehicle import action_sequences
from chmpc.studies.crossing import crossing_spec, run_mix
from chmpc.studies.crossing_campaign import (
    CrossingCampaignSpec,
    agreements,
    by_levels,
    episode_seeds,
    parse_mixes,
    read_records,
    record_from_dict,
    run_records,
    summarize,
    write_campaign,
)
from chmpc.studies.crossing_egos import Level0Ego, make_crossing_ego
from chmpc.viz.crossing import save_mix_figure


@pytest.fixture(scope="module")
def two():
    config = load_crossing()
    game, x0 = make(config)
    return config, game, x0, PairwiseModels(game, crossing_spec(config))


# -- the egos -------------------------------------------------------------------------------
@pytest.mark.parametrize("levels", [(1, 2), (2, 1)])
def test_the_oracle_beliefs_stay_one_hot_on_the_true_levels(two, levels) -> None:
    config, _, _, models = two
    run = run_mix(config, levels, seed=1, models=models, ego="oracle")
    expected = tuple(tuple(float(k == level) for k in (1, 2)) for level in levels)
    assert len(run.beliefs) == len(run.actions) + 1 > 2
    assert all(b == expected for b in run.beliefs)


def test_the_levelk_egos_beliefs_are_fixed_on_k_minus_1_for_every_human(two) -> None:
    config, _, _, models = two
    cache: dict = {}
    for name, k, levels in (("levelk-2", 2, (1, 2)), ("levelk-1", 1, (0, 1, 2))):
        run = run_mix(config, (2, 1), seed=0, models=models, ego=name, ego_models=cache)
        one_hot = tuple(float(v == k - 1) for v in levels)
        assert len(run.beliefs) > 2 and all(b == (one_hot, one_hot) for b in run.beliefs)
    assert list(cache) == [(0, 1, 2)]  # levelk-2 decides on the file's models, levelk-1 on K' = {0, 1, 2}


def test_a_one_hot_belief_over_the_files_k_decides_as_the_point_mass_alone(two) -> None:
    """The fixed-belief egos' premise: one-hot over K = {1, 2} is K = {k} with belief 1 (the same floats)."""
    _, game, _, models = two
    rng = np.random.default_rng(5)
    for _ in range(2):
        x = CrossingStarts().sample(rng, game)
        for k in (1, 2):
            alone = PairwiseModels(game, dataclasses.replace(models.spec, levels=(k,), priors=((1.0,), (1.0,))))
            wide = decide_pairwise(models, x, tuple(np.array([float(k == 1), float(k == 2)]) for _ in range(2)))
            point = decide_pairwise(alone, x, (np.ones(1), np.ones(1)))
            assert (wide.action, wide.value, wide.safety, wide.agent_safety) == \
                   (point.action, point.value, point.safety, point.agent_safety)


def frozen_values(game, state: np.ndarray, horizon: int, discount: float) -> np.ndarray:
    """The slow reference of the level-0 ego: every ego sequence walked in the joint game with
    every human at speed 0 and acceleration 0, summing the crossing's joint reward."""
    s = np.asarray(state, dtype=np.float64).copy()
    s[5::3] = 0.0  # the humans' speeds
    hold = int(np.flatnonzero(game.pair.cars[1].actions.accel_array == 0.0)[0])
    out = []
    for seq in action_sequences(game.pair.n_actions[0], horizon):
        x, total = s.copy(), 0.0
        for tau, u in enumerate(seq):
            joint = (int(u),) + (hold,) * game.n_agents
            total += discount**tau * game.joint_ego_reward(x, joint)
            x = game.step(x, joint)
        out.append(total)
    return np.array(out)


@pytest.mark.parametrize("cars", [1, 2])
def test_the_level0_ego_equals_the_joint_game_with_every_human_frozen(cars) -> None:
    config = config_with_cars(load_crossing(), cars)
    game, _ = make(config)
    spec = crossing_spec(config)
    ego = Level0Ego(game, spec)
    rng = np.random.default_rng(11)
    for x in [game.initial_state(config.initial), *(CrossingStarts().sample(rng, game) for _ in range(3))]:
        np.testing.assert_allclose(ego.values(x), frozen_values(game, x, spec.horizon, spec.discount),
                                   rtol=0, atol=1e-9)
        if cars == 1:  # the pair game's own level-0 policy
            assert ego.decide(x, 0).action == int(np.argmax(game.pair.level0_policy(1, x[None, :])[0]))


def test_unknown_egos_and_wrong_level_counts_are_refused_naming_the_field(two) -> None:
    _, _, _, models = two
    for name in ("foo", "levelk-0", "levelk-x"):
        with pytest.raises(ConfigError, match="egos"):
            make_crossing_ego(name, models, (1, 2))
    with pytest.raises(ConfigError, match="levels"):
        make_crossing_ego("oracle", models, (1,))


# -- the maximin ego -------------------------------------------------------------------------
def joint_walk(game, x, ego_seq, human_seqs) -> tuple[float, bool]:
    """One joint open-loop sequence walked in the crossing's joint game: the ego's discounted
    joint reward (CrossingGame.joint_ego_reward, not the pair games' rewards) and whether every
    pair kept Omega along every step (the outcome's check)."""
    total, ok, x = 0.0, True, np.asarray(x, dtype=np.float64)
    for tau, u0 in enumerate(ego_seq):
        u = (int(u0), *(int(q[tau]) for q in human_seqs))
        total += crossing_spec_discount(game) ** tau * game.joint_ego_reward(x, u)
        for j in range(1, game.n_agents + 1):
            ok &= bool(game.pair.step_is_safe(game.pair_state(x, j)[None, :], u[:1], u[j:j + 1], tau)[0])
        x = game.step(x, u)
    return total, ok


def crossing_spec_discount(game) -> float:
    return crossing_spec(game.config).discount


@pytest.mark.parametrize(("state", "horizon", "picks", "feasible"), [
    ((-13, 0, 4, 0, -12, 5, 0, -20, 6), 2, (11, 14), True),  # safe against 625 and 133 of 625
    ((-10, 0, 5, 0, -8, 6, 0, -16, 6, 0, -24, 6), 1, range(5), True),  # 125, 125, 25, 0, 0 of 125
    ((-9, 0, 6, 0, -8, 4, 0, -16, 7, 0, -25, 8), 1, range(5), False),  # none robust
])
def test_the_crossing_maximin_equals_enumerating_joint_human_sequences(state, horizon, picks, feasible) -> None:
    """The pair tables' worst case and safe counts against the joint game walked along every
    joint human sequence (seconds per ego sequence with M = 2, N = 2: a few chosen ones)."""
    cars = len(state) // 3 - 1
    humans = [{"position": h.position, "speed": h.speed}
              for h in config_with_cars(load_crossing(), cars).initial.humans]
    config = load_crossing(overrides={"solver": {"horizon": horizon}, "initial": {"humans": humans}})
    game, _ = make(config)
    models = PairwiseModels(game, crossing_spec(config))
    x = np.array(state, dtype=np.float64)
    a = game.pair.n_actions[1]
    joint = list(itertools.product(*[list(itertools.product(range(a), repeat=horizon))] * cars))
    tables = maximin_tables(models, x)
    chosen = decide_maximin(models, x)
    assert chosen.feasible == feasible and tables.total == len(joint)
    seqs = action_sequences(game.pair.n_actions[0], horizon)
    counts = set()
    for i in sorted(set(picks) | {chosen.sequence}):
        walks = [joint_walk(game, x, seqs[i], hs) for hs in joint]
        assert tables.worst[i] == pytest.approx(min(w for w, _ in walks), abs=1e-9)
        assert tables.safe_count[i] == sum(ok for _, ok in walks)
        counts.add(int(tables.safe_count[i]))
    assert len(counts) >= 2  # the safety counts are not all alike: the check can fail


def test_the_crossing_maximin_with_one_human_is_the_two_player_maximin_agent() -> None:
    config = config_with_cars(load_crossing(), 1)
    game, _ = make(config)
    models = PairwiseModels(game, crossing_spec(config))
    rng = np.random.default_rng(8)
    for _ in range(4):
        x = CrossingStarts().sample(rng, game)
        agent = MaximinAgent(models.pair(1))
        agent.reset(game.pair_state(x, 1))
        two = agent.decide()
        d = decide_maximin(models, x)
        assert (d.action, d.value, d.feasible) == (two.action, two.value, two.feasible)


def test_the_maximin_ego_keeps_no_belief_and_counts_infeasible_decisions(two, tmp_path) -> None:
    config, _, _, models = two
    run = run_mix(config, (2, "idm"), seed=2, models=models, ego="maximin")
    assert all(b == () for b in run.beliefs) and len(run.decisions) == len(run.actions) > 0
    spec = CrossingCampaignSpec(egos=("maximin",), humans="1-idm", episodes=3, cars=2, seed=1, out=tmp_path)
    records = run_records(spec)
    assert [dataclasses.replace(r, decision_times_ms=()) for r in records] == \
           [dataclasses.replace(r, decision_times_ms=()) for r in run_records(spec)]
    for r in records:
        again = run_mix(config, r.levels, int(np.random.SeedSequence(r.seed).spawn(2)[1].generate_state(1)[0]),
                        models, x0=np.array(r.start), ego="maximin")
        assert r.infeasible_decisions == sum(not d.feasible for d in again.decisions)


# -- the IDM human per car -----------------------------------------------------------------
def test_the_idm_car_is_the_intersections_idm_human_on_its_pair_state(two) -> None:
    """idm_action against eval's IDMHuman (the two-player intersection's) given the pair state alone."""
    _, game, _, _ = two
    reference = IDMHuman(types.SimpleNamespace(game=game.pair, definition=intersection.DEFINITION))
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(60):
        x = CrossingStarts().sample(rng, game)
        x[2::3] = rng.integers(0, 11, size=3)  # any speeds, the IDM's yield/free branches both
        for j in (1, 2):
            u = idm_action(game, x, j)
            assert u == reference.act(game.pair_state(x, j), rng)
            seen.add(u)
    assert len(seen) >= 2


def test_an_idm_car_acts_by_the_idm_then_the_following_rule_and_ch_learns_over_k(two) -> None:
    config, game, _, models = two
    run = run_mix(config, (1, "idm"), seed=4, models=models)
    assert run.levels == (1, "idm") and len(run.actions) > 2
    for x, u in zip(run.states, run.actions):
        assert u[2] == follow_action(game, np.array(x), 2, idm_action(game, np.array(x), 2))
    assert all(len(b[1]) == 2 for b in run.beliefs) and run.beliefs[-1][1] != run.beliefs[0][1]
    again = run_mix(config, (1, "idm"), seed=4, models=models)
    assert (again.states, again.actions, again.beliefs) == (run.states, run.actions, run.beliefs)


@pytest.mark.parametrize("name", ["ch-terminal", "oracle-terminal"])
def test_the_terminal_egos_decide_with_the_terminal_set_on_every_pair(two, name) -> None:
    """ch-terminal / oracle-terminal: the same beliefs as ch / oracle, every decision that of
    decide_pairwise with SolverOptions(terminal=True); the ego keeps its full name."""
    from chmpc.engine.decision import SolverOptions

    _, game, _, models = two
    levels = (2, 1)
    ego, plain = make_crossing_ego(name, models, levels), make_crossing_ego(name.split("-")[0], models, levels)
    assert ego.name == name and all(np.array_equal(a, b) for a, b in zip(ego.beliefs, plain.beliefs))
    rng = np.random.default_rng(9)
    differs = 0
    for _ in range(6):
        x = CrossingStarts().sample(rng, game)
        got = ego.decide(x, 0)
        want = decide_pairwise(models, x, ego.beliefs, 0, SolverOptions(terminal=True))
        assert np.array_equal(got.gamma, want.gamma) and got.value == want.value
        differs += not np.array_equal(got.gamma, plain.decide(x, 0).gamma)
    assert differs > 0  # the terminal set changes some decision, so the option reached the solver


def test_the_oracle_is_refused_against_an_idm_car(two, tmp_path) -> None:
    _, _, _, models = two
    with pytest.raises(ConfigError) as err:
        make_crossing_ego("oracle", models, (1, "idm"))
    assert err.value.field == "egos"
    for humans in ("1-idm", "1,idm", "idm", "2-2,idm-1"):
        with pytest.raises(ConfigError) as err:
            CrossingCampaignSpec(egos=("ch", "oracle"), humans=humans, episodes=1, cars=2, out=tmp_path)
        assert err.value.field == "egos" and "oracle" in err.value.problem
    with pytest.raises(ConfigError, match="oracle"):
        CrossingCampaignSpec(egos=("oracle-terminal",), humans="1-idm", episodes=1, cars=2, out=tmp_path)
    for name in ("ch", "levelk-2", "level0"):  # the others do not read the levels
        make_crossing_ego(name, models, (1, "idm"))


def test_mixes_with_idm_cars_parse_per_car() -> None:
    mixes = parse_mixes("1-2-idm,idm", 3, (1, 2))
    assert [(m.name, m.choices, m.levels) for m in mixes] == [("idm", ("idm",), ()), ("1-2-idm", (), (1, 2, "idm"))]
    assert [m.may_hold_idm for m in parse_mixes("1,2,1-1,idm-2", 2, (1, 2))] == [False, False, True]
    assert parse_mixes("1,idm", 2, (1, 2))[0].choices == (1, "idm")
    for text in ("1-idmx", "IDM", "idm,idm", "1-2-idm", "idm-"):
        with pytest.raises(ConfigError, match="humans"):
            parse_mixes(text, 2, (1, 2))


def test_a_campaign_with_idm_cars_names_them_and_predicts_nothing_for_them(tmp_path) -> None:
    spec = CrossingCampaignSpec(egos=("ch", "levelk-2"), humans="1,idm,2-idm,1-2", episodes=3, cars=2,
                                seed=5, out=tmp_path)
    records = run_records(spec)
    assert [dataclasses.replace(r, decision_times_ms=()) for r in records] == \
           [dataclasses.replace(r, decision_times_ms=()) for r in run_records(spec)]
    assert {r.humans for r in records} == {"1,idm", "2-idm", "1-2"}
    assert all(r.levels == (2, "idm") for r in records if r.humans == "2-idm")
    for r in records:
        assert set(r.levels) <= {1, "idm"} or r.humans != "1,idm"
        assert (r.predicted is None) == ("idm" in r.levels) and (r.order_held is None) == (r.predicted is None)
    cells = {(c.ego, c.humans): c for c in summarize(spec, records)}
    assert cells[("ch", "2-idm")].predicted == 0 and not cells[("ch", "2-idm")].order_held_rate.defined
    assert cells[("ch", "1-2")].predicted == 3
    drawn = {r.levels for r in records if r.humans == "1,idm" and r.ego == "ch"}
    split = [c.humans for c in by_levels(spec, records) if c.ego == "ch"]
    assert split == [f"1,idm: {'-'.join(map(str, lv))}" for lv in sorted(drawn, key=lambda t: tuple(map(str, t)))]
    files = write_campaign(spec, records)
    assert read_records(files["episodes"]) == records
    assert "| ch | 2-idm | 3 |" in files["summary_md"].read_text()


# -- the campaign ------------------------------------------------------------------------------
def test_mixes_parse_into_one_random_cell_and_explicit_cells() -> None:
    mixes = parse_mixes("1,2,1-2,2-2", 2, (1, 2))
    assert [(m.name, m.choices, m.levels) for m in mixes] == [("1,2", (1, 2), ()), ("1-2", (), (1, 2)),
                                                              ("2-2", (), (2, 2))]
    for text in ("3", "1-2-1", "1,1", "1-2,1-2", "", "1,,2", "x"):
        with pytest.raises(ConfigError, match="humans"):
            parse_mixes(text, 2, (1, 2))


def test_the_episode_seeds_are_the_two_player_campaigns() -> None:
    assert episode_seeds(7, 5) == two_player_seeds(7, 5)


def test_the_campaign_is_deterministic_and_its_counts_are_consistent(tmp_path) -> None:
    spec = CrossingCampaignSpec(egos=("ch", "oracle", "level0"), humans="1,2,2-1", episodes=2, cars=2,
                                seed=3, out=tmp_path)
    first, second = run_records(spec), run_records(spec)
    untimed = [dataclasses.replace(r, decision_times_ms=()) for r in first]
    assert untimed == [dataclasses.replace(r, decision_times_ms=()) for r in second]
    assert len(first) == 2 * 3 * 2
    for i in range(2):  # every cell of an episode: the same start; every ego: the same levels per mix
        same = [r for r in first if r.episode == i]
        assert len({r.start for r in same}) == 1
        for mix in ("1,2", "2-1"):
            assert len({r.levels for r in same if r.humans == mix}) == 1
    assert all(r.levels == (2, 1) for r in first if r.humans == "2-1")
    assert all(set(r.levels) <= {1, 2} for r in first)
    for r in first:
        assert r.success == (not r.ego_collision and r.ego_cross_step is not None)
        assert r.order_held == (r.ego_first == r.predicted)
        assert len(r.decision_times_ms) == r.steps
    for cell in summarize(spec, first):
        rs = [r for r in first if (r.ego, r.humans) == (cell.ego, cell.humans)]
        assert cell.n == len(rs) == 2
        assert cell.ego_collisions == sum(r.ego_collision for r in rs)
        assert cell.successes == sum(r.success for r in rs)
        assert cell.order_held == sum(r.order_held for r in rs)
        assert cell.human_collisions == sum(r.human_collisions for r in rs)
        assert cell.decisions == sum(r.steps for r in rs)
        assert cell.success_rate.value == cell.successes / cell.n
    split = by_levels(spec, first)  # the random mix by the levels drawn: every episode once
    for ego in spec.egos:
        parts = [c for c in split if c.ego == ego]
        assert all(c.humans.startswith("1,2: ") for c in parts) and sum(c.n for c in parts) == 2
        assert sum(c.successes for c in parts) == summarize(spec, first)[spec.egos.index(ego) * 2].successes
    agree = agreements(spec, first)  # against the oracle: per ego, the mixes then the random one split
    assert [(a.ego, a.humans) for a in agree][:2] == [("ch", "1,2"), ("ch", "2-1")]
    oracle = {(r.humans, r.episode): r.ego_first for r in first if r.ego == "oracle"}
    for a in agree[:2]:
        assert a.same == sum(r.ego_first == oracle[(r.humans, r.episode)] for r in first
                             if (r.ego, r.humans) == (a.ego, a.humans)) and a.n == 2
    files = write_campaign(spec, first)
    assert read_records(files["episodes"]) == first


# -- the command line --------------------------------------------------------------------------
def test_crossing_eval_runs_maximin_against_idm_cars(tmp_path) -> None:
    out = run_ok("crossing", "eval", "--egos", "ch,maximin", "--humans", "idm", "--episodes", 1, "--cars", 1,
                 "--no-tables", "--out", tmp_path)
    assert "| ch | idm | 1 |" in out and "| maximin | idm | 1 |" in out
    records = json.loads((tmp_path / "episodes.json").read_text())["records"]
    assert [(r["ego"], r["levels"], r["predicted"]) for r in records] == [("ch", ["idm"], None),
                                                                         ("maximin", ["idm"], None)]


def test_crossing_eval_writes_the_summary_and_records(tmp_path) -> None:
    out = run_ok("crossing", "eval", "--egos", "ch,levelk-2", "--humans", "1,2", "--episodes", 2, "--cars", 1,
                 "--no-tables", "--out", tmp_path)
    assert "| ch | 1,2 | 2 |" in out and "| levelk-2 | 1,2 | 2 |" in out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [(c["ego"], c["humans"], c["n"]) for c in summary["cells"]] == [("ch", "1,2", 2), ("levelk-2", "1,2", 2)]
    records = json.loads((tmp_path / "episodes.json").read_text())["records"]
    assert len(records) == 4 and (tmp_path / "summary.md").read_text().startswith("## crossing, M = 1")


def _without_times(records: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k != "decision_times_ms"} for r in records]


def test_crossing_eval_on_the_tables_and_two_workers_gives_the_serial_records(tmp_path) -> None:
    """The pair region tables (an exact memo) and the process pool (batches finishing in any
    order) change the decision times only: every record equals the serial run's without tables,
    in its order."""
    args = ("crossing", "eval", "--egos", "ch,maximin", "--humans", "1,2,2-1", "--episodes", 3, "--cars", 2)
    run_ok(*args, "--no-tables", "--out", tmp_path / "serial")
    out = run_ok(*args, "--workers", 2, "--batch-size", 2, "--tables-dir", tmp_path / "cache", "--table-depth", 1,
                 "--out", tmp_path / "pool")
    assert "2 workers, process, tables D = 1" in out
    assert list((tmp_path / "cache").glob("crossing-pair-region-*/meta.json"))
    serial, pool = (json.loads((tmp_path / d / "episodes.json").read_text())["records"] for d in ("serial", "pool"))
    assert len(serial) == 3 * 2 * 2 and _without_times(pool) == _without_times(serial)


def test_a_crossing_campaign_resumes_and_extends_with_the_records_of_a_fresh_run(tmp_path) -> None:
    """An interrupted campaign (records of some batches in the partial file) and a finished one
    extended to more episodes run only the episodes they lack; the records equal a fresh run's."""
    from chmpc.studies.crossing_campaign import PARTIAL_FILE, append_records

    base = ("crossing", "eval", "--egos", "ch,level0", "--humans", "1,2", "--cars", 2, "--no-tables")
    run_ok(*base, "--episodes", 3, "--out", tmp_path / "fresh")
    fresh = json.loads((tmp_path / "fresh" / "episodes.json").read_text())["records"]
    # interrupted after two of the six episodes: only the partial file is there
    spec = CrossingCampaignSpec(egos=("ch", "level0"), humans="1,2", episodes=3, cars=2, out=tmp_path / "cut")
    (tmp_path / "cut").mkdir()
    append_records(spec, [record_from_dict(r) for r in fresh[:2]])
    out = run_ok(*base, "--episodes", 3, "--out", tmp_path / "cut")
    assert "4 episodes run in" in out and "2 already in" in out
    cut = json.loads((tmp_path / "cut" / "episodes.json").read_text())["records"]
    assert _without_times(cut) == _without_times(fresh) and not (tmp_path / "cut" / PARTIAL_FILE).exists()
    # finished with 2 episodes, then extended to 3: episode i's seed does not depend on the count
    run_ok(*base, "--episodes", 2, "--out", tmp_path / "grow")
    out = run_ok(*base, "--episodes", 3, "--out", tmp_path / "grow")
    assert "2 episodes run in" in out and "4 already in" in out
    grown = json.loads((tmp_path / "grow" / "episodes.json").read_text())["records"]
    assert _without_times(grown) == _without_times(fresh)
    again = run_ok(*base, "--episodes", 3, "--out", tmp_path / "grow")
    assert "0 episodes run in" in again and "6 already in" in again


def test_a_crossing_campaign_refuses_a_directory_of_another_campaign(tmp_path) -> None:
    run_ok("crossing", "eval", "--egos", "level0", "--humans", "1,2", "--cars", 1, "--episodes", 1, "--no-tables",
           "--out", tmp_path)
    before = (tmp_path / "episodes.json").read_text()
    line = assert_input_error(invoke("crossing", "eval", "--egos", "level0", "--humans", "1,2", "--cars", 2,
                                     "--episodes", 1, "--no-tables", "--out", tmp_path), "out")
    assert "another campaign" in line and (tmp_path / "episodes.json").read_text() == before


def test_a_crossing_worker_reads_its_models_from_the_pair_region_tables(tmp_path) -> None:
    from chmpc.cli.crossing_runs import CrossingWorker, campaign_tasks

    spec = CrossingCampaignSpec(egos=("ch",), humans="1,2", episodes=2, cars=2, seed=0, out=tmp_path)
    worker = CrossingWorker(spec, tmp_path / "cache", 1)
    assert all(pair._store is not None for pair in worker.models.pairs)
    plain = CrossingWorker(spec, None, 1)
    assert all(pair._store is None for pair in plain.models.pairs)
    tasks = campaign_tasks(spec)
    assert [(t.ego, t.human, t.episode) for t in tasks] == [("ch", "1,2", 0), ("ch", "1,2", 1)]
    got = [worker.record(t.ego, t.human, t.episode, t.seed) for t in tasks]
    expect = [dataclasses.replace(r, decision_times_ms=()) for r in run_records(spec)]
    assert [dataclasses.replace(r, decision_times_ms=()) for r in got] == expect


def test_crossing_reproduce_says_whether_each_mix_holds_and_draws_each(tmp_path) -> None:
    out = run_ok("crossing", "reproduce", "--cars", 1, "--out", tmp_path)
    assert out.count("mix ") == 2 and "of 2 mixes hold" in out
    rows = json.loads((tmp_path / "summary.json").read_text())["mixes"]
    assert [r["levels"] for r in rows] == [[1], [2]]
    for row in rows:
        assert_png(Path(row["figure"]))
        from PIL import Image

        with Image.open(row["gif"]) as gif:
            assert gif.n_frames == 4 * row["steps"] + 1  # four frames a step, the start included


def test_the_gifs_in_between_positions_end_each_step_where_the_game_puts_every_car(two) -> None:
    """Each car between two steps moves by the step's constant acceleration: the interpolation
    ends every step exactly at the game's next state, and halfway it is the double integrator's."""
    from chmpc.viz.crossing import interpolated_states

    config, game, _, models = two
    run = run_mix(config, (1, 2), seed=0, models=models)
    states, dt = np.asarray(run.states), game.pair.dt
    rows = interpolated_states(states, dt, 4)
    assert len(rows) == 4 * (len(states) - 1) + 1
    np.testing.assert_allclose(rows[::4], states, rtol=0, atol=1e-9)
    a, b = states[0], states[1]
    half = rows[2]
    accel = (b[2] - a[2]) / dt
    assert half[0] == pytest.approx(a[0] + a[2] * dt / 2 + accel * dt * dt / 8)  # the ego along x
    assert half[2] == pytest.approx((a[2] + b[2]) / 2) and half[1] == a[1]


def test_the_mix_figure_draws_a_level0_run_without_beliefs(two, tmp_path) -> None:
    config, game, _, models = two
    run = run_mix(config, (1, 2), seed=0, models=models, ego="level0")
    assert run.beliefs[0] == ()
    assert_png(save_mix_figure(run, game.separation, tmp_path / "level0.png"))


@pytest.mark.parametrize(("args", "field"), [
    (("--egos", "ch,foo", "--humans", "1,2", "--episodes", 2), "egos"),
    (("--egos", "ch", "--humans", "1,3", "--episodes", 2), "humans"),
    (("--egos", "ch", "--humans", "1-2-1", "--episodes", 2), "humans"),
    (("--egos", "ch", "--humans", "1-gap", "--episodes", 2), "humans"),
    (("--egos", "ch,oracle", "--humans", "1-idm", "--episodes", 2), "egos"),
    (("--egos", "ch", "--humans", "1,2", "--episodes", 0), "episodes"),
    (("--egos", "ch", "--humans", "1,2", "--episodes", 2, "--cars", 0), "cars"),
    (("--egos", "ch", "--humans", "1,2", "--episodes", 2, "--cars", 9), "cars"),
    (("--egos", "ch", "--humans", "1,2", "--episodes", 2, "--workers", 0), "workers"),
    (("--egos", "ch", "--humans", "1,2", "--episodes", 2, "--table-depth", -1), "table-depth"),
    (("--egos", "ch", "--humans", "1,2", "--episodes", 2, "--batch-size", 0), "batch-size"),
])
def test_crossing_eval_bad_input_exits_2_naming_the_option(tmp_path, args, field) -> None:
    assert_input_error(invoke("crossing", "eval", *args, "--out", tmp_path / "x"), field)
    assert not (tmp_path / "x").exists()


def test_crossing_egos_are_parsed_as_campaign_names() -> None:
    """Empty, repeated and unknown crossing egos are refused by name (field ``egos``)."""
    from chmpc.studies.crossing_campaign import parse_egos

    assert parse_egos(" ch, oracle,levelk-3 ") == ("ch", "oracle", "levelk-3")
    for bad in ("ch,,oracle", "ch,ch", "ch,robot", "levelk-0"):
        with pytest.raises(ConfigError) as err:
            parse_egos(bad)
        assert err.value.field == "egos", bad
