"""A driving game with several humans tabulated from one start, for the joint behaviour model.

The joint level-k model (:class:`chmpc.engine.multi.JointModels`) enumerates every joint state
of a :class:`~chmpc.core.multitabular.MultiTabularGame`. :func:`tabulate` gives one for a
:class:`~chmpc.scenarios.paired.PairedGame` from a joint start: each car's block is its own
lattice, every (x, y, v) its actions reach in ``depth`` steps (a car's block moves by its own
action alone), the blocks at depth ``depth`` absorbing (they map to themselves: the tables are
the driving game wherever a computation stays shallower; a test holds the M = 1 decision to the
driving engine's). Per pair j the tables are the pair game's, read state by state:
R^1 - r^own (the ego's term with j), R^2, the human's level 0, and the pair's safe set at the
sample instants (the game must check safety at them, ``safety.check = "sample_instants"``, so
that the tabular chance constraint, on the states visited, is the driving one).

**The ego's level 0 reads every human.** The driving games' level 0 plans against the other
cars frozen, so the ego's level 0 of pair j reads (x^0, x^j) and the joint game's reads the
whole joint state (V^0 = sum_j V^0_j - (M - 1) V_own, :class:`chmpc.studies.crossing_egos.Level0Ego`),
where a :class:`~chmpc.core.multitabular.MultiTabularGame` has one table over x^0.
:class:`DrivingTabularGame` holds both and uses them: each pair game's ego level 0 per pair
state, the joint game's per joint state (one-hot on the first action of the best sequence, the
pair game's tie rule). With M = 1 the two are the pair game's pi^{1,0}.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray, IntArray
from chmpc.core.multitabular import JointTables, MultiTabularGame
from chmpc.core.tabular import TabularGame
from chmpc.scenarios.base import car_step
from chmpc.scenarios.paired import PairedGame


@dataclass(frozen=True, eq=False)
class DrivingTabularGame(MultiTabularGame):
    """A :class:`~chmpc.core.multitabular.MultiTabularGame` whose ego level 0 reads the other
    blocks (module docstring): ``ego_pair_level0[j-1]`` [S0, Sj, A0] in pair game j,
    ``ego_joint_level0`` [n joint states, A0] in the joint game; ``blocks[p]`` the (x, y, v) of
    player p's block indices."""

    ego_pair_level0: tuple[FloatArray, ...] = ()
    ego_joint_level0: FloatArray | None = None
    blocks: tuple[FloatArray, ...] = ()

    @cached_property
    def _pairs(self) -> tuple[TabularGame, ...]:
        a0 = self.ego_next.shape[1]
        out = []
        for j, plain in enumerate(super()._pairs):
            out.append(TabularGame(next_state=plain.next_state, reward1=plain.reward1, reward2=plain.reward2,
                                   safe=plain.safe, pi1_level0=self.ego_pair_level0[j].reshape(-1, a0),
                                   pi2_level0=plain.pi2_level0))
        return tuple(out)

    @cached_property
    def joint(self) -> JointTables:
        plain = super().joint
        return JointTables(shape=plain.shape, next=plain.next, reward=plain.reward,
                           level0=(self.ego_joint_level0, *plain.level0[1:]), safe=plain.safe)

    def index_of(self, state: FloatArray) -> FloatArray:
        """The joint row of block indices of a driving joint state row (each car's block found)."""
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        out = []
        for p, block in enumerate(self.blocks):
            hit = np.flatnonzero((block == s[3 * p: 3 * p + 3]).all(axis=1))
            if not len(hit):
                raise ConfigError("state", f"car {p}'s (x, y, v) = {s[3 * p: 3 * p + 3].tolist()} is not in its block")
            out.append(float(hit[0]))
        return np.array(out)


def car_lattice(car: object, start: FloatArray, depth: int) -> tuple[FloatArray, IntArray]:
    """Every (x, y, v) ``car`` reaches from ``start`` in at most ``depth`` steps (the start first,
    then by depth), and the successor index of each under each action; the rows first reached
    at depth ``depth`` map to themselves (absorbing)."""
    n_actions = car.actions.n  # type: ignore[attr-defined]
    rows = [tuple((np.asarray(start, dtype=np.float64) + 0.0).tolist())]
    index = {rows[0]: 0}
    succ_of: dict[int, list[tuple]] = {}
    frontier = [0]
    for _ in range(depth):
        grown = []
        for i in frontier:
            succ = car_step(car, np.repeat(np.array([rows[i]]), n_actions, axis=0), np.arange(n_actions)) + 0.0
            succ_of[i] = [tuple(r) for r in succ.tolist()]
            for row in succ_of[i]:
                if row not in index:
                    index[row] = len(rows)
                    rows.append(row)
                    grown.append(index[row])
        frontier = grown
    table = np.empty((len(rows), n_actions), dtype=np.int64)
    for i in range(len(rows)):
        table[i] = [index[r] for r in succ_of[i]] if i in succ_of else i
    return np.array(rows), table


def tabulate(game: PairedGame, start: FloatArray, depth: int) -> DrivingTabularGame:
    """The tabular game of ``game`` from the joint row ``start`` (module docstring)."""
    pair = game.pair
    if pair.safety.check != "sample_instants":
        raise ConfigError("safety.check", "tabulating needs the safe set checked at the sample instants "
                                          "(\"sample_instants\"): the tabular chance constraint reads states")
    s = np.asarray(start, dtype=np.float64).reshape(-1)
    m = game.n_agents
    ego_rows, ego_next = car_lattice(pair.cars[0], s[:3], depth)
    human = [car_lattice(pair.cars[1], s[3 * j: 3 * j + 3], depth) for j in range(1, m + 1)]
    a0, a1 = pair.n_actions
    own = np.stack([game._own_reward(ego_rows, np.full(len(ego_rows), u)) for u in range(a0)], axis=1)
    agent_next, pair_reward, agent_reward, agent_level0, safe, ego_pair_level0 = [], [], [], [], [], []
    pair_values = []
    for rows_j, next_j in human:
        s0, sj = len(ego_rows), len(rows_j)
        rows = np.hstack([np.repeat(ego_rows, sj, axis=0), np.tile(rows_j, (s0, 1))])
        r1 = np.empty((s0 * sj, a0, a1))
        r2 = np.empty((s0 * sj, a0, a1))
        for u, w in np.ndindex(a0, a1):
            r1[:, u, w], r2[:, u, w] = pair.rewards(rows, np.full(len(rows), u), np.full(len(rows), w))
        agent_next.append(np.broadcast_to(next_j[None, :, None, :], (s0, sj, a0, a1)).copy())
        pair_reward.append(r1.reshape(s0, sj, a0, a1) - own[:, None, :, None])
        agent_reward.append(r2.reshape(s0, sj, a0, a1))
        agent_level0.append(pair.level0_policy(2, rows).reshape(s0, sj, a1))
        ego_pair_level0.append(pair.level0_policy(1, rows).reshape(s0, sj, a0))
        safe.append(pair.is_safe(rows, 0).reshape(s0, sj))
        pair_values.append(pair.level0_sequence_values(1, rows).reshape(s0, sj, -1))
    joint_level0 = _joint_ego_level0(game, ego_rows, pair_values)
    ego_level0 = np.full((len(ego_rows), a0), 1.0 / a0)  # not read: both level-0 uses are overridden
    return DrivingTabularGame(ego_next=ego_next, ego_reward=own, ego_level0=ego_level0,
                              agent_next=tuple(agent_next), ego_pair_reward=tuple(pair_reward),
                              agent_reward=tuple(agent_reward), agent_level0=tuple(agent_level0),
                              safe=tuple(safe), ego_pair_level0=tuple(ego_pair_level0),
                              ego_joint_level0=joint_level0, blocks=(ego_rows, *(r for r, _ in human)))


def _joint_ego_level0(game: PairedGame, ego_rows: FloatArray, pair_values: list[FloatArray]) -> FloatArray:
    """pi^{ego,0} on every joint state: one-hot on the first action of the best sequence of
    V^0 = sum_j V^0_j - (M - 1) V_own (the pair game's tie rule)."""
    pair, spec = game.pair, game.pair.spec
    m = len(pair_values)
    v_own = np.stack([game.own_return(np.concatenate([r, np.zeros(3 * m)]), spec.horizon, spec.discount).reshape(-1)
                      for r in ego_rows])  # [S0, |U0|^N]
    shape = (len(ego_rows), *(v.shape[1] for v in pair_values))
    total = -(m - 1) * v_own.reshape(len(ego_rows), *([1] * m), -1)
    for j, v in enumerate(pair_values):
        idx = [slice(None)] + [slice(None) if i == j else None for i in range(m)] + [slice(None)]
        total = total + v[tuple(idx)]
    flat = np.broadcast_to(total, (*shape, total.shape[-1])).reshape(-1, total.shape[-1])
    best = pair.level0_pick(1, flat)
    out = np.zeros((len(flat), pair.n_actions[0]))
    out[np.arange(len(flat)), pair.first_actions(1, best)] = 1.0
    return out
