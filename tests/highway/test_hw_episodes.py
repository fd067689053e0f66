"""Episodes in highway-env: a short seeded episode of each scenario runs end to end with the CH
ego, the three egos start from the same draw, and the policy takes a few hundred real
highway-env observations without raising, reporting its projection error."""

from __future__ import annotations

import gymnasium
import numpy as np
import pytest

pytest.importorskip("highway_env")

from chmpc.adapters.highway_env import ENV_IDS, OVERRIDES, make_policy, run_episode  # noqa: E402
from chmpc.adapters.highway_env.campaign import run_campaign, summarize, table_row  # noqa: E402
from chmpc.adapters.highway_env.episode import Safeguards, adapter_scenario  # noqa: E402
from chmpc.core.errors import ConfigError  # noqa: E402
from chmpc.gym import CHPolicy  # noqa: E402
from chmpc.gym.inference import MODES  # noqa: E402

SCENARIOS = ("intersection", "overtaking", "merging")


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_a_seeded_ch_episode_runs_end_to_end(scenario):
    ep = run_episode(scenario, "ch", seed=0)
    assert not ep.crashed and ep.completed and ep.time_to_complete == ep.steps
    assert ep.unsafe_steps == 0  # every decision instant's mapped state inside chmpc's Omega
    assert ep.lane_changes_refused == 0  # the game's road (the merge section) is highway-env's
    assert len(ep.rows) == ep.steps + 1 and len(ep.decision_times) == len(ep.actions) == ep.steps
    assert all(np.isfinite(ep.rows).ravel()) and ep.closest_gap > 0.0
    game = adapter_scenario(scenario).game
    accels = set(game.cars[0].actions.accelerations)
    assert all(a in accels and change in (0.0, 1.0) for a, change in ep.actions)  # CHPolicy.command's rows


def test_in_traffic_the_ch_ego_decides_clear_of_the_cars_outside_the_game():
    """The traffic guard: each decision in dense traffic gets the other cars' rows, the human's
    last while it is ahead of the ego, and the shield's safe distance (and says which sequences
    kept clear of them); without the guard it gets none."""
    for guard in (True, False):
        policy = make_policy("overtaking")
        seen = []
        act = policy.act

        def watch(obs, rng=None, traffic=None, keep=None, crossing=None, conflicts=None):  # noqa: ANN001, ANN202
            seen.append((obs, traffic, keep))
            assert conflicts is None  # lanes, not paths of their own
            return act(obs, rng, traffic, keep, crossing, conflicts)
        policy.act = watch
        safeguards = Safeguards() if guard else Safeguards(traffic_guard=False, guard_human=False)
        ep = run_episode("overtaking", "ch", seed=0, density="traffic", policy=policy, safeguards=safeguards)
        assert len(seen) == ep.steps >= 2
        if guard:
            assert all(t is not None and t.shape[1] == 4 for _, t, _ in seen) and any(len(t) > 1 for _, t, _ in seen)
            human_last = [len(t) > 0 and np.array_equal(t[-1, :3], np.maximum(obs[3:6], [-np.inf, -np.inf, 0.0]))
                          for obs, t, _ in seen]
            assert human_last == [bool(obs[3] >= obs[0]) for obs, _, _ in seen]  # the human while it is ahead
            assert any(human_last)
            assert all(k == Safeguards().shield for _, _, k in seen)
            assert policy.last.clear is not None and policy.last.as_info()["clear_sequences"] >= 1
        else:
            assert all(t is None and k is None for _, t, k in seen) and policy.last.clear is None


def test_every_ego_starts_from_the_same_seeded_draw_and_the_baselines_differ():
    eps = run_campaign("merging", [1], egos=("idm", "constant"))
    assert eps[0].rows[0] == eps[1].rows[0]
    constant = eps[1]
    assert constant.crashed and constant.crash_with == "obstacle"  # it keeps to the ramp, which ends
    assert all(a == (0.0, 0.0) for a in constant.actions)
    row = table_row(summarize(eps, "constant"))
    assert row.startswith("| constant | 1 | 1 (0 / 0 / 1) |")


def real_observations() -> dict[str, list[tuple]]:
    """Mapped rows of whole highway-env episodes per scenario, driven by highway-env's IDM ego
    and the constant-speed ego, in the one-car and the dense traffic presets (crashes too)."""
    dense = {"intersection": "default", "overtaking": "traffic", "merging": "traffic"}
    out = {}
    for scenario in SCENARIOS:
        out[scenario] = [run_episode(scenario, ego, seed, density=density).rows for ego in ("idm", "constant")
                         for seed, density in ((0, "one"), (1, "one"), (0, dense[scenario]))]
    return out


def test_the_policy_never_raises_on_hundreds_of_real_highway_env_observations():
    """Horizon N = 1 keeps each decision at a few ms so that several hundred fit in the suite;
    the projection and the tolerant update, what is tested here, do not depend on N (the
    episodes above run the adapter's N = 3)."""
    total = 0
    for scenario, episodes in real_observations().items():
        overrides = {**OVERRIDES[scenario], "solver": {"horizon": 1}}
        policy = CHPolicy(scenario, overrides=overrides)
        errors = []
        for rows in episodes:
            policy.reset(rows[0])
            for row in rows:
                action = policy.act(row)
                step = policy.last
                assert 0 <= action < policy.scenario.game.n_actions[0]
                assert step.update is None or step.update.mode in MODES
                assert np.isclose(step.belief.sum(), 1.0) and np.all(step.belief >= 0.0)
                info = step.as_info()
                errors.append((info["position_error"], info["speed_error"]))
                assert np.allclose(step.projection.error, np.abs(np.asarray(row) - step.projection.state))
                total += 1
        errors = np.array(errors)
        assert np.all(np.isfinite(errors)) and errors.max() > 0.0  # real states are off the lattice, and it says so
        print(f"{scenario}: {len(errors)} observations, projection error max {errors[:, 0].max():.2f} m, "
              f"{errors[:, 1].max():.2f} m/s")
    assert total >= 300


def test_the_environments_are_registered_with_gymnasium():
    env = gymnasium.make(ENV_IDS["merging"], config={"ego": "commanded"})
    obs, info = env.reset(seed=0)
    assert env.action_space.shape == (2,) and "crashed" in info
    env.close()


def test_bad_arguments_name_the_field():
    with pytest.raises(ConfigError, match="ego"):
        run_episode("merging", "mpc", 0)
    with pytest.raises(ConfigError, match="scenario"):
        make_policy("parking")
    with pytest.raises(ConfigError, match="egos"):
        run_campaign("merging", [0], egos=("ch", "mdp"))


def test_the_readme_highway_example_runs():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    section = text[text.index("### highway-env"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)  # noqa: S102  (the README's own code)
    ep = scope["ep"]
    assert not ep.crashed and ep.completed and ep.decision_cpu_times


def test_crash_kinds_say_who_ran_into_whom():
    """The kind of a crash from the two cars' poses and speeds: a car ahead that rolls back
    into a slower or stopped ego (highway-env's IDM lets a stopped car's speed go below 0) is
    not the ego running into its back."""
    from types import SimpleNamespace

    from chmpc.adapters.highway_env.episode import crash_partner

    def car(x, y, heading, speed, crashed=True):  # noqa: ANN001, ANN202
        c, s = np.cos(heading), np.sin(heading)
        corners = np.array([[2.5, 1.0], [2.5, -1.0], [-2.5, -1.0], [-2.5, 1.0]]) @ np.array([[c, s], [-s, c]])
        pos = np.array([x, y], dtype=float)
        return SimpleNamespace(position=pos, heading=heading, speed=speed, crashed=crashed, route=[],
                               direction=np.array([c, s]), polygon=lambda: np.vstack([corners + pos, corners[:1] + pos]))

    ego = car(0.0, 0.0, 0.0, 3.0)
    road = SimpleNamespace(objects=[])
    for other, kind in [(car(5.0, 0.0, 0.0, 1.0), "ego into the other's back"),
                        (car(-5.0, 0.0, 0.0, 6.0), "the other into the ego's back"),
                        (car(5.0, 0.0, 0.0, -4.0), "the other reversing into the ego"),
                        (car(5.0, 0.0, 0.0, -1.0), "ego into the other's back"),  # the ego closes faster
                        (car(2.0, 3.0, np.pi / 2, 8.0), "side or crossing")]:
        road.vehicles = [ego, other]
        assert crash_partner(ego, road) == (other, kind)


def test_the_guard_takes_the_cars_on_their_own_paths_as_braking_up_to_car_brake():
    """The mapping gives each conflict's acceleration between 0 and the car's current one; the
    CH driver widens it down to -car_brake (None: as mapped), the human's conflict only at the
    intersection's crossing and with guard_human."""
    from chmpc.adapters.highway_env.episode import CHDriver, Safeguards
    from chmpc.adapters.highway_env.mapping import MappedState
    from chmpc.scenarios.conflicts import PathConflict

    def conflict(a):  # noqa: ANN001, ANN202
        return PathConflict(0.0, 0.0, 0.5, np.zeros((2, 2), dtype=bool), 5.0, min(a, 0.0), max(a, 0.0))

    mapped = MappedState(np.zeros(6), None, False, conflicts=(conflict(1.5), conflict(-8.0)),
                         human_row=np.array([0.0, -10.0, 5.0, 0.0]), human_crosses=True, human_conflict=conflict(-1.0))
    policy = object.__new__(CHPolicy)  # guarded reads the safeguards only
    got = [(c.acceleration_low, c.acceleration_high) for c in CHDriver(policy, Safeguards()).guarded(mapped)[2]]
    assert got == [(-6.0, 1.5), (-8.0, 0.0), (-6.0, 0.0)]
    got = [(c.acceleration_low, c.acceleration_high) for c in CHDriver(policy, Safeguards(car_brake=None)).guarded(mapped)[2]]
    assert got == [(0.0, 1.5), (-8.0, 0.0), (-1.0, 0.0)]
    assert len(CHDriver(policy, Safeguards(guard_human=False)).guarded(mapped)[2]) == 2


@pytest.mark.filterwarnings("ignore:.*symmetric and normalized space:UserWarning")
@pytest.mark.filterwarnings("ignore:.*observation space m(ini|axi)mum value is:UserWarning")
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_the_registered_highway_env_environments_pass_gymnasiums_checker(scenario):
    """The adapter's environments (highway-env's own spaces: a Box of (a, change lane), its
    kinematics observation) pass check_env; highway-env's unbounded observation box and its
    unnormalised action box are the checker's recommendations only."""
    import gymnasium
    from gymnasium.utils.env_checker import check_env

    from chmpc.adapters.highway_env import ENV_IDS

    env = gymnasium.make(ENV_IDS[scenario])
    check_env(env.unwrapped, skip_render_check=True)
    env.close()
