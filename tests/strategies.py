"""Hypothesis strategies for random small tabular games and the inputs of the engine.

A drawn game is small (S 1-6, |U^1| 1-3, |U^2| 1-3, N 1-3) so that the plain-enumeration
oracles of :mod:`oracles` stay fast. The shapes and flags are drawn by hypothesis; the table
contents come from a numpy Generator seeded by a drawn integer (fast to generate, and still
reproducible from the failing example hypothesis prints).

Flags exercise the corners: integer rewards (ties in the max of Q), sparse level-0 policies
(zero-probability branches), states where a player's reward and the next state ignore the
other's action (the expectation of a constant, which needs no policy of the other), priors with zeros, all-safe / nothing-safe sets, levels in any
order (the belief is indexed like ``spec.levels``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from chmpc.core.game import Game, GameSpec
from chmpc.core.tabular import TabularGame

#: Settings shared by the property tests: small examples, no per-example deadline.
FAST = settings(max_examples=40, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def fast(n: int) -> settings:
    """FAST with ``n`` examples."""
    return settings(FAST, max_examples=n)


@dataclass(frozen=True)
class Case:
    """A random tabular game with its settings (both validated by the library on construction)."""

    game: TabularGame
    spec: GameSpec

    @property
    def S(self) -> int:
        return int(self.game.next_state.shape[0])

    @property
    def A1(self) -> int:
        return int(self.game.next_state.shape[1])

    @property
    def A2(self) -> int:
        return int(self.game.next_state.shape[2])

    def arrays(self) -> dict[str, np.ndarray]:
        """The game as the arrays of the ``.npz`` format."""
        g, s = self.game, self.spec
        return {"next_state": np.array(g.next_state), "reward1": np.array(g.reward1),
                "reward2": np.array(g.reward2), "safe": np.array(g.safe),
                "pi1_level0": np.array(g.pi1_level0), "pi2_level0": np.array(g.pi2_level0),
                "horizon": np.array(s.horizon), "discount": np.array(s.discount),
                "epsilon": np.array(s.epsilon), "temperature": np.array(s.temperature),
                "levels": np.array(s.levels, dtype=np.int64), "prior": np.array(s.prior)}


def random_distribution(rng: np.random.Generator, n: int, zeros: bool) -> np.ndarray:
    """A random distribution over n outcomes; with ``zeros`` some entries are exactly 0."""
    p = rng.random(n) + 1e-3
    if zeros and n > 1:
        drop = rng.random(n) < 0.4
        drop[rng.integers(n)] = False  # keep at least one outcome
        p[drop] = 0.0
    return p / p.sum()


def random_policy_table(rng: np.random.Generator, s: int, a: int, sparse: bool) -> np.ndarray:
    return np.stack([random_distribution(rng, a, sparse) for _ in range(s)])


def make_tables(rng: np.random.Generator, s: int, a1: int, a2: int, *, integer_rewards: bool,
                sparse: bool, safe_kind: str, apart: bool = False) -> dict[str, np.ndarray]:
    next_state = rng.integers(0, s, size=(s, a1, a2)).astype(np.int64)
    if integer_rewards:
        r1 = rng.integers(-2, 3, size=(s, a1, a2)).astype(np.float64)
        r2 = rng.integers(-2, 3, size=(s, a1, a2)).astype(np.float64)
    else:
        r1 = rng.uniform(-3.0, 3.0, size=(s, a1, a2))
        r2 = rng.uniform(-3.0, 3.0, size=(s, a1, a2))
    if apart:  # at some states a player's reward, and where it goes, ignore the other's action
        for x in np.flatnonzero(rng.random(s) < 0.5):
            r1[x] = r1[x, :, :1]
            if rng.random() < 0.5:
                next_state[x] = next_state[x, :, :1]
        for x in np.flatnonzero(rng.random(s) < 0.5):
            r2[x] = r2[x, :1, :]
            if rng.random() < 0.5:
                next_state[x] = next_state[x, :1, :]
    if safe_kind == "all":
        safe = np.ones(s, dtype=bool)
    elif safe_kind == "none":
        safe = np.zeros(s, dtype=bool)
    else:
        safe = rng.random(s) < rng.uniform(0.3, 0.95)
    return {"next_state": next_state, "reward1": r1, "reward2": r2, "safe": safe,
            "pi1_level0": random_policy_table(rng, s, a1, sparse),
            "pi2_level0": random_policy_table(rng, s, a2, sparse)}


def sizes(lo: int, hi: int) -> st.SearchStrategy[int]:
    """An integer in lo..hi, biased towards hi (hypothesis favours small draws, so we draw the
    distance from hi). Failing examples therefore shrink towards the largest size."""
    return st.integers(0, hi - lo).map(lambda d: hi - d)


@st.composite
def specs(draw, max_horizon: int = 3, levels=None) -> GameSpec:
    if levels is None:
        levels = draw(st.lists(st.sampled_from([0, 1, 2, 3]), min_size=1, max_size=4, unique=True))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    prior_kind = draw(st.sampled_from(["dense", "zeros", "onehot"]))
    if prior_kind == "onehot":
        prior = np.zeros(len(levels))
        prior[draw(st.integers(0, len(levels) - 1))] = 1.0
    else:
        prior = random_distribution(rng, len(levels), zeros=prior_kind == "zeros")
    return GameSpec(
        horizon=draw(sizes(1, max_horizon)),
        discount=draw(st.one_of(st.just(1.0), st.floats(0.05, 1.0))),
        epsilon=draw(st.one_of(st.sampled_from([0.0, 1.0]), st.floats(0.0, 1.0))),
        levels=tuple(levels),
        prior=tuple(prior.tolist()),
        temperature=draw(st.floats(0.3, 3.0)),
    )


@st.composite
def cases(draw, max_states: int = 6, max_a1: int = 3, max_a2: int = 3, max_horizon: int = 3,
          levels=None) -> Case:
    s = draw(sizes(1, max_states))
    a1 = draw(sizes(1, max_a1))
    a2 = draw(sizes(1, max_a2))
    seed = draw(st.integers(0, 2**32 - 1))
    tables = make_tables(np.random.default_rng(seed), s, a1, a2,
                         integer_rewards=draw(st.booleans()), sparse=draw(st.booleans()),
                         safe_kind=draw(st.sampled_from(["random", "random", "random", "all", "none"])),
                         apart=draw(st.booleans()))
    return Case(game=TabularGame(**tables), spec=draw(specs(max_horizon=max_horizon, levels=levels)))


@st.composite
def beliefs(draw, n: int) -> np.ndarray:
    """A distribution over n levels, sometimes with zeros, sometimes one-hot."""
    kind = draw(st.sampled_from(["dense", "zeros", "onehot"]))
    if kind == "onehot":
        b = np.zeros(n)
        b[draw(st.integers(0, n - 1))] = 1.0
        return b
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    return random_distribution(rng, n, zeros=kind == "zeros")


@st.composite
def gammas(draw, horizon: int, a1: int) -> np.ndarray:
    """A randomized open-loop rule: N rows on the simplex (some pure, some with zeros)."""
    rows = []
    for _ in range(horizon):
        kind = draw(st.sampled_from(["dense", "zeros", "pure", "uniform"]))
        if kind == "pure":
            r = np.zeros(a1)
            r[draw(st.integers(0, a1 - 1))] = 1.0
        elif kind == "uniform":
            r = np.full(a1, 1.0 / a1)
        else:
            rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
            r = random_distribution(rng, a1, zeros=kind == "zeros")
        rows.append(r)
    return np.stack(rows)


@st.composite
def scenarios(draw, **kwargs):
    """(case, start state index, belief over spec.levels, gamma)."""
    case = draw(cases(**kwargs))
    x = draw(st.integers(0, case.S - 1))
    b = draw(beliefs(len(case.spec.levels)))
    g = draw(gammas(case.spec.horizon, case.A1))
    return case, x, b, g


@st.composite
def tables_fg(draw, max_a: int = 4, max_n: int = 3, min_n: int = 1):
    """Random multilinear tables F (values) and G (safety in [0, 1]) of shape (A,)*N."""
    a = draw(st.integers(1, max_a))
    n = draw(st.integers(min_n, max_n))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    shape = (a,) * n
    f = rng.uniform(-5, 5, shape)
    kind = draw(st.sampled_from(["uniform", "binary", "ones", "coarse"]))
    if kind == "uniform":
        g = rng.random(shape)
    elif kind == "binary":
        g = (rng.random(shape) < 0.5).astype(float)
    elif kind == "ones":
        g = np.ones(shape)
    else:
        g = rng.integers(0, 5, shape) / 4.0
    return f, g


# -- small helpers shared by the test modules ------------------------------------------------
def models_of(case: Case):
    """Fresh LevelKModels of a case."""
    from chmpc.engine.levelk import LevelKModels

    return LevelKModels(case.game, case.spec)


def library_pi2(models, case: Case) -> dict[int, np.ndarray]:
    """pi^{2,k} over all states from the library, for every k in the case's levels."""
    states = case.game.all_states()
    return {k: models.policy(2, k, states) for k in case.spec.levels}


def dense_of(case: Case, pi2: dict[int, np.ndarray], safe=None):
    """The paper's literal dense model of a case (safe: t -> (S,) bool, default the game's)."""
    from chmpc.engine.prediction.dense import DenseModel

    table = np.asarray(case.game.safe, bool)
    return DenseModel(next_state=np.asarray(case.game.next_state), reward1=np.asarray(case.game.reward1),
                      pi2=pi2, levels=tuple(case.spec.levels), discount=case.spec.discount,
                      horizon=case.spec.horizon, safe=safe if safe is not None else (lambda t: table))


class TimeVaryingTable(Game):
    """A tabular game whose safe set X_t depends on t (time_invariant_safety = False)."""

    time_invariant_safety = False

    def __init__(self, base: TabularGame, safe_by_t: np.ndarray) -> None:
        self.base = base
        self.safe_by_t = safe_by_t       # (T_max, S): row t is X_t

    @property
    def n_actions(self):
        return self.base.n_actions

    @property
    def state_dim(self):
        return 1

    def step(self, states, u1, u2):
        return self.base.step(states, u1, u2)

    def reward(self, player, states, u1, u2):
        return self.base.reward(player, states, u1, u2)

    def level0_policy(self, player, states):
        return self.base.level0_policy(player, states)

    def is_safe(self, states, t):
        return self.safe_by_t[t][self.base.index(states)]
