"""Random games with M other agents and the slow, obviously correct references of the multi-agent engine.

Every reference reads the raw per-block tables of :class:`~chmpc.core.multitabular.MultiTabularGame`
(never its pair games or joint tables), loops over joint states, level tuples and every agent's
action in plain Python, and assumes none of the identities the engine relies on.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence

import numpy as np
from hypothesis import strategies as st
from strategies import random_distribution

from chmpc.core.multigame import MultiSpec
from chmpc.core.multitabular import MultiTabularGame

Joint = tuple[int, ...]
#: policy(j, k, x) -> agent j's action probabilities at joint state x (a tuple of block indices)
Policy = Callable[[int, int, Joint], np.ndarray]


def random_multi_game(rng: np.random.Generator, m: int, s0: int, sizes: Sequence[int], a0: int,
                      acts: Sequence[int], *, sparse: bool, integer_rewards: bool, safe_p: float,
                      cross: bool) -> MultiTabularGame:
    def rewards(shape: tuple[int, ...]) -> np.ndarray:
        if integer_rewards:
            return rng.integers(-2, 3, size=shape).astype(np.float64)
        return rng.uniform(-3.0, 3.0, size=shape)

    def policy(lead: tuple[int, ...], a: int) -> np.ndarray:
        flat = np.stack([random_distribution(rng, a, sparse) for _ in range(int(np.prod(lead)))])
        return flat.reshape(*lead, a)

    pair = [(s0, sizes[j], a0, acts[j]) for j in range(m)]
    cross_reward = {}
    if cross:
        for j, i in itertools.permutations(range(1, m + 1), 2):
            cross_reward[(j, i)] = rewards((sizes[j - 1], sizes[i - 1], acts[j - 1], acts[i - 1]))
    return MultiTabularGame(
        ego_next=rng.integers(0, s0, size=(s0, a0)), ego_reward=rewards((s0, a0)), ego_level0=policy((s0,), a0),
        agent_next=tuple(rng.integers(0, sizes[j], size=pair[j]) for j in range(m)),
        ego_pair_reward=tuple(rewards(pair[j]) for j in range(m)),
        agent_reward=tuple(rewards(pair[j]) for j in range(m)),
        agent_level0=tuple(policy((s0, sizes[j]), acts[j]) for j in range(m)),
        safe=tuple(rng.random((s0, sizes[j])) < safe_p for j in range(m)),
        cross_reward=cross_reward)


@st.composite
def multi_cases(draw, m_values=(1, 2, 3), max_states: int = 3, max_actions: int = 3, max_horizon: int = 3,
                cross: bool | None = None, min_levels: int = 1) -> tuple[MultiTabularGame, MultiSpec, np.random.Generator]:
    """A random small game with M agents, its spec, and a Generator for further draws."""
    m = draw(st.sampled_from(m_values))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    s0 = draw(st.integers(1, max_states))
    sizes = [draw(st.integers(1, max_states)) for _ in range(m)]
    a0 = draw(st.integers(1, max_actions))
    acts = [draw(st.integers(min(2, max_actions), max_actions)) for _ in range(m)]
    game = random_multi_game(rng, m, s0, sizes, a0, acts, sparse=draw(st.booleans()),
                             integer_rewards=draw(st.booleans()), safe_p=draw(st.sampled_from([0.6, 0.85, 1.0])),
                             cross=draw(st.booleans()) if cross is None else cross)
    levels = tuple(draw(st.lists(st.sampled_from([0, 1, 2]), min_size=min_levels, max_size=3, unique=True)))
    priors = tuple(tuple(random_distribution(rng, len(levels), draw(st.booleans()))) for _ in range(m))
    spec = MultiSpec(horizon=draw(st.integers(1, max_horizon)), discount=draw(st.sampled_from([1.0, 0.8])),
                     epsilon=draw(st.sampled_from([0.0, 0.1, 0.3, 1.0])), levels=levels, priors=priors,
                     temperature=draw(st.sampled_from([1.0, 0.5])))
    return game, spec, rng


def random_state(game: MultiTabularGame, rng: np.random.Generator) -> Joint:
    return tuple(int(rng.integers(s)) for s in game.n_states)


# -- the joint game, literally ------------------------------------------------------------------
def joint_step(game: MultiTabularGame, x: Joint, u: Joint) -> Joint:
    """(T^0(x^0, u^0), T^j(x^0, x^j, u^0, u^j) for each j)."""
    return (int(game.ego_next[x[0], u[0]]),
            *(int(game.agent_next[j - 1][x[0], x[j], u[0], u[j]]) for j in range(1, len(x))))


def joint_reward(game: MultiTabularGame, p: int, x: Joint, u: Joint) -> float:
    """R^p(x, u): the ego's own term plus its pair terms (p = 0), or agent p's term with the ego
    plus its cross terms with the other agents."""
    m = len(x) - 1
    if p == 0:
        return float(game.ego_reward[x[0], u[0]]) + sum(
            float(game.ego_pair_reward[j - 1][x[0], x[j], u[0], u[j]]) for j in range(1, m + 1))
    r = float(game.agent_reward[p - 1][x[0], x[p], u[0], u[p]])
    for i in range(1, m + 1):
        if i != p and (p, i) in game.cross_reward:
            r += float(game.cross_reward[(p, i)][x[p], x[i], u[p], u[i]])
    return r


def level0(game: MultiTabularGame, p: int, x: Joint) -> np.ndarray:
    return np.asarray(game.ego_level0[x[0]] if p == 0 else game.agent_level0[p - 1][x[0], x[p]])


def all_states(game: MultiTabularGame) -> list[Joint]:
    return list(itertools.product(*(range(s) for s in game.n_states)))


# -- plain enumeration of the decision's tables ------------------------------------------------
def enumerate_tables(game: MultiTabularGame, policy: Policy, levels: Sequence[int], beliefs: Sequence[np.ndarray],
                     x0: Joint, horizon: int, discount: float) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """F[s], G[s] and every G_j[s]: every level tuple, every ego sequence, every agents' joint
    action at every step, each path weighed by its probability."""
    m, a0 = game.n_agents, game.n_actions[0]
    seqs = list(itertools.product(range(a0), repeat=horizon))
    f, g, gj = np.zeros(len(seqs)), np.zeros(len(seqs)), [np.zeros(len(seqs)) for _ in range(m)]
    for tup in itertools.product(range(len(levels)), repeat=m):
        w = math.prod(float(beliefs[j][tup[j]]) for j in range(m))
        if w == 0.0:
            continue
        ks = [levels[i] for i in tup]
        for si, s in enumerate(seqs):
            def walk(x: Joint, tau: int, prob: float, ret: float, alive: list[bool]) -> None:
                if tau == horizon:
                    f[si] += w * prob * ret
                    g[si] += w * prob * all(alive)
                    for j in range(m):
                        gj[j][si] += w * prob * alive[j]
                    return
                pis = [policy(j, ks[j - 1], x) for j in range(1, m + 1)]
                for ua in itertools.product(*(range(game.n_actions[j]) for j in range(1, m + 1))):
                    pr = math.prod(float(pis[j][ua[j]]) for j in range(m))
                    if pr == 0.0:
                        continue
                    u = (s[tau], *ua)
                    y = joint_step(game, x, u)
                    ok = [alive[j] and bool(game.safe[j][y[0], y[j + 1]]) for j in range(m)]
                    walk(y, tau + 1, prob * pr, ret + discount**tau * joint_reward(game, 0, x, u), ok)
            walk(x0, 0, 1.0, 0.0, [True] * m)
    shape = (a0,) * horizon
    return f.reshape(shape), g.reshape(shape), [t.reshape(shape) for t in gj]


# -- the joint model by brute force --------------------------------------------------------------
def brute_joint_policies(game: MultiTabularGame, spec: MultiSpec, max_level: int) -> dict[tuple[int, int, Joint], np.ndarray]:
    """pi^{p,k}(x) for every player p, level k <= max_level and joint state x: for each own
    sequence the expectation over every other player's actions at level k-1, step by step,
    then the max over the continuation and the softmax."""
    m = game.n_agents
    memo: dict[tuple[int, int, Joint], np.ndarray] = {}

    def pi(p: int, k: int, x: Joint) -> np.ndarray:
        if k == 0:
            return level0(game, p, x)
        if (p, k, x) not in memo:
            a_p = game.n_actions[p]
            q = np.full(a_p, -np.inf)
            for seq in itertools.product(range(a_p), repeat=spec.horizon):
                q[seq[0]] = max(q[seq[0]], expected(p, k, x, seq))
            z = np.exp((q - q.max()) / spec.temperature)
            memo[(p, k, x)] = z / z.sum()
        return memo[(p, k, x)]

    def expected(p: int, k: int, x: Joint, seq: tuple[int, ...]) -> float:
        if not seq:
            return 0.0
        others = [q for q in range(m + 1) if q != p]
        total = 0.0
        for uo in itertools.product(*(range(game.n_actions[q]) for q in others)):
            pr = math.prod(float(pi(q, k - 1, x)[a]) for q, a in zip(others, uo))
            if pr == 0.0:
                continue
            u = [0] * (m + 1)
            u[p] = seq[0]
            for q, a in zip(others, uo):
                u[q] = a
            u = tuple(u)
            total += pr * (joint_reward(game, p, x, u)
                           + spec.discount * expected(p, k, joint_step(game, x, u), seq[1:]))
        return total

    for x in all_states(game):
        for p in range(m + 1):
            for k in range(max_level + 1):
                memo.setdefault((p, k, x), pi(p, k, x))
    return memo


def joint_bayes(game: MultiTabularGame, policy: Policy, levels: Sequence[int], beliefs: Sequence[np.ndarray],
                x: Joint, u0: int, y: Joint) -> np.ndarray:
    """The posterior over level tuples, shape (|K|,)*M, from the joint likelihood of the whole
    observation summed over every agents' joint action (no factorisation assumed)."""
    m = game.n_agents
    post = np.zeros((len(levels),) * m)
    for tup in itertools.product(range(len(levels)), repeat=m):
        prior = math.prod(float(beliefs[j][tup[j]]) for j in range(m))
        pis = [policy(j, levels[tup[j - 1]], x) for j in range(1, m + 1)]
        lik = 0.0
        for ua in itertools.product(*(range(game.n_actions[j]) for j in range(1, m + 1))):
            if joint_step(game, x, (u0, *ua)) == y:
                lik += math.prod(float(pis[j][ua[j]]) for j in range(m))
        post[tup] = prior * lik
    return post / post.sum()


# -- the maximin ego by brute force over joint sequences -----------------------------------------
def brute_maximin(game: MultiTabularGame, x0: Joint, horizon: int, discount: float
                  ) -> tuple[np.ndarray, np.ndarray, int]:
    """For every ego sequence s: the minimum over every joint open-loop sequence of the agents
    (s_1..s_M) of sum_tau lambda^tau R^ego, and how many of those joint sequences keep every pair
    safe at every step 1..N; and the number of joint sequences. Walks each joint sequence in the
    joint game (no separability assumed)."""
    m, a0 = game.n_agents, game.n_actions[0]
    agent_seqs = [list(itertools.product(range(game.n_actions[j]), repeat=horizon)) for j in range(1, m + 1)]
    joint_seqs = list(itertools.product(*agent_seqs))
    ego_seqs = list(itertools.product(range(a0), repeat=horizon))
    worst, count = np.full(len(ego_seqs), np.inf), np.zeros(len(ego_seqs), dtype=np.int64)
    for si, s in enumerate(ego_seqs):
        for seqs in joint_seqs:
            x, total, ok = x0, 0.0, True
            for tau in range(horizon):
                u = (s[tau], *(q[tau] for q in seqs))
                total += discount**tau * joint_reward(game, 0, x, u)
                x = joint_step(game, x, u)
                ok = ok and all(bool(game.safe[j][x[0], x[j + 1]]) for j in range(m))
            worst[si] = min(worst[si], total)
            count[si] += ok
    return worst, count, len(joint_seqs)
