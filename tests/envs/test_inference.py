"""The tolerant belief update: exactly Eq. Bayesian on a model transition, the stated Gaussian noise
model elsewhere (against a direct, slow evaluation of its formula), its zero-noise limit, the
log domain where the direct formula underflows, the floor, and the belief kept on 0/0."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.stats import norm
from scenario_states import MODELS, SCENARIOS, lattice_states
from strategies import beliefs, fast

from chmpc.core.errors import ConfigError, UnexplainedObservationError
from chmpc.engine.belief import level_likelihoods, update_belief
from chmpc.core.game import GameSpec
from chmpc.core.tabular import TabularGame
from chmpc.engine.levelk import LevelKModels
from chmpc.gym.inference import (ObservationNoise, is_transition, noisy_log_likelihoods, noisy_update, successors,
                                 tolerant_update)
from chmpc.scenarios import PAPER_SCENARIOS


def direct_posterior(models: LevelKModels, belief: np.ndarray, x: np.ndarray, u1: int, y: np.ndarray,
                     noise: ObservationNoise) -> np.ndarray:
    """b(k) sum_u2 pi^{2,k}(x, u2) prod_j N(y_j; T_j(x, u1, u2), s_j), normalised: the noise model
    written out over all six coordinates (the ego's included), with plain densities."""
    nxt = successors(models, x, u1)
    s = np.array([noise.position, noise.position, noise.speed] * 2)
    kernel = np.prod(norm.pdf(y[None, :], loc=nxt, scale=s[None, :]), axis=1)
    lik = np.array([models.policy(2, k, x[None])[0] @ kernel for k in models.spec.levels])
    post = belief * lik
    return post / post.sum()


@st.composite
def transitions(draw, names=PAPER_SCENARIOS):
    """(scenario name, x on the lattice, ego action, human action, belief over K)."""
    name = draw(st.sampled_from(names))
    x = lattice_states(name, draw(st.integers(0, 2**32 - 1)), draw(st.integers(0, 3)))[-1]
    n1, n2 = SCENARIOS[name].game.n_actions
    return name, x, draw(st.integers(0, n1 - 1)), draw(st.integers(0, n2 - 1)), draw(beliefs(2))


@fast(25)
@given(transitions())
def test_on_a_model_transition_it_is_eq_bayesian_bit_for_bit(case) -> None:
    name, x, u1, u2, b = case
    models = MODELS[name]
    y = SCENARIOS[name].game.step(x[None], np.array([u1]), np.array([u2]))[0]
    assert is_transition(models, x, u1, y)
    up = tolerant_update(models, b, x, u1, y)
    np.testing.assert_array_equal(up.likelihoods, level_likelihoods(models, x, u1, y))
    try:
        exact = update_belief(models, b, x, u1, y)
    except UnexplainedObservationError:  # every level with belief gives it zero: the belief is kept
        assert up.mode == "kept" and np.array_equal(up.belief, b)
        return
    assert up.mode == "exact" and up.belief.tobytes() == exact.tobytes()


@fast(25)
@given(transitions())
def test_its_gaussian_model_tends_to_eq_bayesian_as_the_noise_vanishes(case) -> None:
    name, x, u1, u2, b = case
    models = MODELS[name]
    y = SCENARIOS[name].game.step(x[None], np.array([u1]), np.array([u2]))[0]
    lik = level_likelihoods(models, x, u1, y)
    if not (b * lik).sum() > 0:
        return  # Eq. Bayesian is 0/0 there: no limit to compare with
    tiny = ObservationNoise(1e-3, 1e-3)  # lattice neighbours are >= 0.25 m / 1 m/s apart: weight exp(-3e4)
    log_lik = noisy_log_likelihoods(models, x, u1, y, tiny, models.spec.levels)
    np.testing.assert_allclose(noisy_update(b, log_lik, None).belief, update_belief(models, b, x, u1, y),
                               rtol=0, atol=1e-12)


@fast(30)
@given(transitions(), st.lists(st.floats(-1.5, 1.5, allow_nan=False), min_size=6, max_size=6),
       st.floats(0.3, 2.0), st.floats(0.3, 2.0))
def test_off_the_transitions_it_is_the_stated_gaussian_model(case, noise: list[float], sp: float, sv: float) -> None:
    name, x, u1, u2, b = case
    models = MODELS[name]
    y = SCENARIOS[name].game.step(x[None], np.array([u1]), np.array([u2]))[0] + np.array(noise)
    if is_transition(models, x, u1, y):
        return  # the noise landed on a transition (all zeros): covered above
    model = ObservationNoise(sp, sv)
    up = tolerant_update(models, b, x, u1, y, model)
    assert up.mode == "noisy"
    np.testing.assert_allclose(up.belief, direct_posterior(models, b, x, u1, y, model), rtol=1e-9, atol=1e-12)
    assert up.likelihoods.max() == 1.0 and np.all(up.likelihoods >= 0.0)  # relative to the largest


def test_far_from_every_transition_it_still_moves_the_belief() -> None:
    """Where every density underflows (the direct formula is 0/0), the log domain still picks the
    level whose predictions lie nearest."""
    models, sc = MODELS["intersection"], SCENARIOS["intersection"]
    x = sc.x0
    b = np.array([0.5, 0.5])
    far = sc.game.step(x[None], np.array([2]), np.array([4]))[0] + np.array([0, 0, 0, 0, 60.0, 0])
    model = ObservationNoise(0.5, 0.5)
    with np.errstate(invalid="ignore"):
        assert np.isnan(direct_posterior(models, b, x, 2, far, model)).all()
    up = tolerant_update(models, b, x, 2, far, model)
    assert up.mode == "noisy" and np.isclose(up.belief.sum(), 1.0) and np.all(np.isfinite(up.belief))
    # the level that puts the most mass on the farthest predicted human explains it best
    nxt = successors(models, x, 2)
    farthest = nxt[:, 4] == nxt[:, 4].max()
    mass = [models.policy(2, k, x[None])[0][farthest].sum() for k in models.spec.levels]
    assert mass[0] != mass[1]
    assert int(np.argmax(up.belief)) == int(np.argmax(mass))


def test_the_floor_bounds_each_relative_likelihood() -> None:
    models, sc = MODELS["merging"], SCENARIOS["merging"]
    x = sc.x0
    y = sc.game.step(x[None], np.array([2]), np.array([0]))[0] + np.array([0, 0, 0, 0.3, 0, 0.2])
    b = np.array([0.6, 0.4])
    plain = tolerant_update(models, b, x, 2, y)
    floored = tolerant_update(models, b, x, 2, y, likelihood_floor=0.2)
    np.testing.assert_array_equal(floored.likelihoods, np.maximum(plain.likelihoods, 0.2))
    expected = b * floored.likelihoods
    np.testing.assert_allclose(floored.belief, expected / expected.sum(), rtol=1e-12)
    with pytest.raises(ConfigError, match="likelihood_floor"):
        tolerant_update(models, b, x, 2, y, likelihood_floor=0.0)


def unlikely_moves() -> tuple[TabularGame, GameSpec]:
    """State 0: env action 0 -> state 1, 1 -> state 2, 2 -> state 0; level 0 never plays action 1,
    level 1 does (with a small probability). State 3 is no successor of state 0."""
    ns = np.zeros((4, 2, 3), dtype=np.int64)
    ns[0, :, 0], ns[0, :, 1], ns[0, :, 2] = 1, 2, 0
    r2 = np.zeros((4, 2, 3))
    r2[0, :, 0] = 5.0
    game = TabularGame(next_state=ns, reward1=np.zeros((4, 2, 3)), reward2=r2, safe=np.ones(4, bool),
                       pi1_level0=np.full((4, 2), 0.5), pi2_level0=np.tile([0.5, 0.0, 0.5], (4, 1)))
    return game, GameSpec(horizon=1, discount=1.0, epsilon=0.0, levels=(0, 1), prior=(0.5, 0.5))


def test_where_eq_bayesian_is_zero_over_zero_the_belief_is_kept() -> None:
    game, spec = unlikely_moves()
    models = LevelKModels(game, spec)
    b = np.array([1.0, 0.0])
    with pytest.raises(UnexplainedObservationError):
        update_belief(models, b, game.row(0), 0, game.row(2))
    up = tolerant_update(models, b, game.row(0), 0, game.row(2))
    assert up.mode == "kept" and up.belief.tolist() == [1.0, 0.0] and up.likelihoods[0] == 0.0
    # off a tabular game's transitions there is no noise model to fall back on: a clear error
    with pytest.raises(ConfigError, match="no transition of the model"):
        tolerant_update(models, b, game.row(0), 0, game.row(3))


@pytest.mark.parametrize("kwargs, field", [({"position": 0.0}, "noise.position"), ({"speed": -1.0}, "noise.speed"),
                                           ({"position": float("inf")}, "noise.position"),
                                           ({"speed": True}, "noise.speed")])
def test_a_bad_noise_model_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        ObservationNoise(**kwargs)
    assert err.value.field == field
