"""A finite game of the ego with M other agents, given as per-block tables (validated on construction).

Blocks: the ego on states 0..S0-1 with actions 0..A0-1; agent j on states 0..Sj-1 with actions
0..Aj-1. The tables (j = 1..M, see :mod:`chmpc.core.multigame` for the dynamics and rewards):

==================  =================  ================================================
field               shape              meaning
==================  =================  ================================================
ego_next            int [S0,A0]        T^0(x^0, u^0)
ego_reward          float [S0,A0]      r^own(x^0, u^0)
ego_level0          float [S0,A0]      pi^{ego,0}(x^0, .)
agent_next[j-1]     int [S0,Sj,A0,Aj]  T^j(x^0, x^j, u^0, u^j)
ego_pair_reward     float [S0,Sj,A0,Aj] r^{ego,j}: the ego's term with agent j
agent_reward        float [S0,Sj,A0,Aj] r^{j,ego}: agent j's reward with the ego (its own motion too)
agent_level0        float [S0,Sj,Aj]   pi^{j,0}(x^0, x^j, .)
safe                bool [S0,Sj]       X^j: the pair (x^0, x^j) is safe
cross_reward[(j,i)] float [Sj,Si,Aj,Ai] agent j's term with agent i != j (optional, 0 if absent)
==================  =================  ================================================

Agent j's reward in the joint game is r^{j,ego} + sum_{i != j} cross_reward[(j, i)]; the
pairwise model ignores the cross terms (the other agents are absent from the pair game), the
joint model weighs them. A joint state is the row [x^0, x^1, .., x^M] of block indices.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray, IntArray
from chmpc.core.multigame import MAX_AGENTS, MultiGame
from chmpc.core.tabular import TabularGame
from chmpc.core.validation import bool_array, float_array, numeric_array

ROW_ATOL = 1e-9


@dataclass(frozen=True)
class JointTables:
    """The joint game enumerated over all joint states (index: x^0 most significant, then x^1..x^M).

    next: [n, A0, A1..AM] the joint successor index; reward[p]: [n, A0, A1..AM] the reward of
    player p (0 the ego, j agent j); level0[p]: [n, A_p]; safe: [M, n] the pair safe sets."""

    shape: tuple[int, ...]
    next: IntArray
    reward: tuple[FloatArray, ...]
    level0: tuple[FloatArray, ...]
    safe: BoolArray

    @property
    def n_states(self) -> int:
        return int(np.prod(self.shape))

    def index(self, state: FloatArray) -> int:
        """The joint index of a joint state row."""
        return int(np.ravel_multi_index(tuple(int(v) for v in np.ravel(state)), self.shape))


@dataclass(frozen=True, eq=False)
class MultiTabularGame(MultiGame):
    """The ego and M = 1..4 other agents on finite blocks, from the tables of the module docstring."""

    ego_next: IntArray
    ego_reward: FloatArray
    ego_level0: FloatArray
    agent_next: tuple[IntArray, ...]
    ego_pair_reward: tuple[FloatArray, ...]
    agent_reward: tuple[FloatArray, ...]
    agent_level0: tuple[FloatArray, ...]
    safe: tuple[BoolArray, ...]
    cross_reward: Mapping[tuple[int, int], FloatArray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        en = _int_table("ego_next", self.ego_next, ndim=2)
        s0, a0 = en.shape
        _in_range("ego_next", en, s0)
        per_agent = ("agent_next", "ego_pair_reward", "agent_reward", "agent_level0", "safe")
        m = _agent_count(self, per_agent)
        sizes: list[tuple[int, int]] = []
        nexts, epr, ar, al0, safe = [], [], [], [], []
        for j in range(1, m + 1):
            nx = _int_table(f"agent_next[{j}]", self.agent_next[j - 1], ndim=4)
            if nx.shape[0] != s0 or nx.shape[2] != a0:
                raise ConfigError(f"agent_next[{j}]", f"must have shape (S0={s0}, Sj, A0={a0}, Aj), got {nx.shape}")
            sj, aj = nx.shape[1], nx.shape[3]
            _in_range(f"agent_next[{j}]", nx, sj)
            sizes.append((sj, aj))
            nexts.append(nx)
            epr.append(float_array(f"ego_pair_reward[{j}]", self.ego_pair_reward[j - 1], nx.shape))
            ar.append(float_array(f"agent_reward[{j}]", self.agent_reward[j - 1], nx.shape))
            al0.append(_policy(f"agent_level0[{j}]", self.agent_level0[j - 1], (s0, sj, aj)))
            safe.append(bool_array(f"safe[{j}]", self.safe[j - 1], (s0, sj)))
        cross = {}
        for key, table in dict(self.cross_reward).items():
            if not (isinstance(key, tuple) and len(key) == 2 and all(isinstance(v, int) for v in key)
                    and key[0] != key[1] and all(1 <= v <= m for v in key)):
                raise ConfigError("cross_reward", f"keys must be pairs (j, i) of distinct agents in 1..{m}, got {key!r}")
            (sj, aj), (si, ai) = sizes[key[0] - 1], sizes[key[1] - 1]
            cross[key] = float_array(f"cross_reward[{key}]", table, (sj, si, aj, ai))
        values = {"ego_next": en, "ego_reward": float_array("ego_reward", self.ego_reward, (s0, a0)),
                  "ego_level0": _policy("ego_level0", self.ego_level0, (s0, a0)),
                  "agent_next": tuple(nexts), "ego_pair_reward": tuple(epr), "agent_reward": tuple(ar),
                  "agent_level0": tuple(al0), "safe": tuple(safe)}
        for name, value in values.items():
            for arr in (value if isinstance(value, tuple) else (value,)):
                arr.setflags(write=False)
            object.__setattr__(self, name, value)
        for arr in cross.values():
            arr.setflags(write=False)
        object.__setattr__(self, "cross_reward", MappingProxyType(cross))

    # -- sizes -----------------------------------------------------------------------------
    @property
    def n_agents(self) -> int:
        return len(self.agent_next)

    @property
    def n_states(self) -> tuple[int, ...]:
        """(S0, S1..SM)."""
        return (self.ego_next.shape[0], *(int(t.shape[1]) for t in self.agent_next))

    @property
    def n_actions(self) -> tuple[int, ...]:
        """(A0, A1..AM)."""
        return (self.ego_next.shape[1], *(int(t.shape[3]) for t in self.agent_next))

    # -- the MultiGame interface ------------------------------------------------------------
    def pair_game(self, j: int) -> TabularGame:
        return self._pairs[self.check_agent(j) - 1]

    def pair_state(self, state: FloatArray, j: int) -> FloatArray:
        j = self.check_agent(j)
        row = self.check_state("state", state)
        return TabularGame.row(row[0] * self.n_states[j] + row[j])

    def own_return(self, state: FloatArray, horizon: int, discount: float) -> FloatArray:
        a0 = self.n_actions[0]
        seqs = np.indices((a0,) * horizon).reshape(horizon, -1)  # C order: u_0 most significant
        x = np.full(seqs.shape[1], self.check_state("state", state)[0], dtype=np.int64)
        total = np.zeros(seqs.shape[1])
        for tau in range(horizon):
            total += discount**tau * self.ego_reward[x, seqs[tau]]
            x = self.ego_next[x, seqs[tau]]
        return total.reshape((a0,) * horizon)

    def joint_ego_reward(self, state: FloatArray, actions: tuple[int, ...]) -> float:
        """r^own(x^0, u^0) + sum_j r^{ego,j}(x^0, x^j, u^0, u^j), from the tables."""
        x = self.check_state("state", state)
        u = tuple(int(a) for a in actions)
        total = float(self.ego_reward[x[0], u[0]])
        for j in range(1, self.n_agents + 1):
            total += float(self.ego_pair_reward[j - 1][x[0], x[j], u[0], u[j]])
        return total

    # -- states -----------------------------------------------------------------------------
    def check_state(self, field_name: str, state: object) -> tuple[int, ...]:
        """A joint state row as block indices, or a ConfigError naming ``field_name``."""
        row = np.ravel(np.asarray(state, dtype=np.float64))
        if row.shape != (self.n_agents + 1,):
            raise ConfigError(field_name, f"must hold {self.n_agents + 1} block indices [x0, x1..xM], got {row.tolist()}")
        if not np.all(row == np.round(row)) or np.any(row < 0) or np.any(row >= np.array(self.n_states)):
            raise ConfigError(field_name, f"block indices {row.tolist()} out of range of {list(self.n_states)}")
        return tuple(int(v) for v in row)

    @staticmethod
    def row(*blocks: int) -> FloatArray:
        """The joint state row [x^0, x^1, .., x^M]."""
        return np.array([float(b) for b in blocks])

    # -- the two-player pair games and the enumerated joint game ------------------------------
    @cached_property
    def _pairs(self) -> tuple[TabularGame, ...]:
        s0, a0 = self.ego_next.shape
        out = []
        for j in range(self.n_agents):
            sj = self.agent_next[j].shape[1]
            nxt = self.ego_next[:, None, :, None] * sj + self.agent_next[j]  # [S0, Sj, A0, Aj]
            r1 = self.ego_reward[:, None, :, None] + self.ego_pair_reward[j]
            out.append(TabularGame(
                next_state=nxt.reshape(s0 * sj, a0, -1), reward1=r1.reshape(s0 * sj, a0, -1),
                reward2=self.agent_reward[j].reshape(s0 * sj, a0, -1), safe=self.safe[j].reshape(-1),
                pi1_level0=np.repeat(self.ego_level0, sj, axis=0),
                pi2_level0=self.agent_level0[j].reshape(s0 * sj, -1)))
        return tuple(out)

    @cached_property
    def joint(self) -> JointTables:
        """The joint game on every joint state (memory: prod S x prod A per table)."""
        m, shape, acts = self.n_agents, self.n_states, self.n_actions
        nd = 2 * (m + 1)

        def grid(axis: int, size: int) -> IntArray:
            return np.arange(size).reshape([size if a == axis else 1 for a in range(nd)])

        x = [grid(p, shape[p]) for p in range(m + 1)]
        u = [grid(m + 1 + p, acts[p]) for p in range(m + 1)]
        strides = [int(np.prod(shape[p + 1:])) for p in range(m + 1)]
        full = (*shape, *acts)
        nxt = self.ego_next[x[0], u[0]] * strides[0]
        ego = self.ego_reward[x[0], u[0]] + 0.0
        agents = []
        for j in range(1, m + 1):
            nxt = nxt + self.agent_next[j - 1][x[0], x[j], u[0], u[j]] * strides[j]
            ego = ego + self.ego_pair_reward[j - 1][x[0], x[j], u[0], u[j]]
            r = self.agent_reward[j - 1][x[0], x[j], u[0], u[j]]
            for (jj, i), table in self.cross_reward.items():
                if jj == j:
                    r = r + table[x[j], x[i], u[j], u[i]]
            agents.append(r)
        n = int(np.prod(shape))

        def flat(a: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(np.broadcast_to(a, full)).reshape(n, *acts)

        states = np.indices(shape).reshape(m + 1, -1)  # block indices of each joint index
        level0 = (self.ego_level0[states[0]],
                  *(self.agent_level0[j - 1][states[0], states[j]] for j in range(1, m + 1)))
        safe = np.stack([self.safe[j - 1][states[0], states[j]] for j in range(1, m + 1)])
        return JointTables(shape=shape, next=flat(nxt), reward=(flat(ego), *(flat(r) for r in agents)),
                           level0=level0, safe=safe)


def _agent_count(game: MultiTabularGame, names: tuple[str, ...]) -> int:
    counts = set()
    for name in names:
        value = getattr(game, name)
        if not isinstance(value, (tuple, list)):
            raise ConfigError(name, f"must be a tuple with one table per agent, got {type(value).__name__}")
        counts.add(len(value))
    if len(counts) != 1:
        raise ConfigError(names[0], f"the per-agent fields {list(names)} must have the same length, got "
                                    f"{[len(getattr(game, n)) for n in names]}")
    m = counts.pop()
    if not 1 <= m <= MAX_AGENTS:
        raise ConfigError(names[0], f"must name 1..{MAX_AGENTS} agents, got {m}")
    return m


def _int_table(name: str, value: object, ndim: int) -> IntArray:
    arr = numeric_array(name, value)
    if arr.dtype.kind not in "iu":
        raise ConfigError(name, f"must have an integer dtype, got {arr.dtype}")
    if arr.ndim != ndim or min(arr.shape) < 1:
        raise ConfigError(name, f"must have {ndim} non-empty dimensions, got shape {arr.shape}")
    return arr.astype(np.int64)


def _in_range(name: str, arr: IntArray, size: int) -> None:
    if arr.min() < 0 or arr.max() >= size:
        bad = int(arr[(arr < 0) | (arr >= size)][0])
        raise ConfigError(name, f"state index {bad} is out of range 0..{size - 1}")


def _policy(name: str, value: object, shape: tuple[int, ...]) -> FloatArray:
    arr = float_array(name, value, shape)
    if (arr < 0).any():
        raise ConfigError(name, f"entry {tuple(int(v) for v in np.argwhere(arr < 0)[0])} is a negative probability")
    sums = arr.sum(axis=-1)
    bad = np.argwhere(np.abs(sums - 1.0) > ROW_ATOL)
    if len(bad):
        at = tuple(int(v) for v in bad[0])
        raise ConfigError(name, f"row {at} sums to {float(sums[at])!r}, not 1")
    return arr
