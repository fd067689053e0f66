"""The ego and M humans whose pair games are one two-player driving game.

A joint state row is (x^0, y^0, v^0, x^1, y^1, v^1, .., x^M, y^M, v^M): each car's (x, y, v),
the ego first. Pair j's state is (x^0, y^0, v^0, x^j, y^j, v^j), and its game is ``pair``, one
:class:`~chmpc.scenarios.base.DrivingGame` object for every pair (the pairs differ only in
their states): the crossing (:mod:`chmpc.scenarios.crossing`, the intersection game) and the
merge into a stream (:mod:`chmpc.scenarios.stream`, the merging game).

**The ego's reward and its decomposition.** The pair game's R^1_model
(:mod:`chmpc.scenarios.base`) is the ego's progress R^1(x^0') minus the mask penalty
P 1[u^0 masked] minus the collision charge C 1[the step is charged for the pair], the charge
read on the pair's whole Omega (the pairwise set and, where the game has one, the ego's road
constraint). In the joint game the ego's reward is defined as

    R^ego(x, u) = R^1(x^0') - P 1[u^0 masked] - C sum_j 1[the step is charged for the pair (ego, j)],

so r^own = R^1(x^0') - P 1[masked] and r^{ego,j} = -C 1[charged with j], and the
decomposition the pairwise tables rely on holds exactly (:meth:`PairedGame.joint_ego_reward`,
checked by :func:`chmpc.core.multigame.reward_decomposition_error`). A road violation of the
ego is charged once per pair: a charge "C once if the step is unsafe with any human" would read
several cars at once (it differs from the above when one step is unsafe with two humans) and
is not used. The joint safe set folds the ego's road constraint into every pair's
(:mod:`chmpc.core.multigame`: exact, a 0/1 factor of the ego's sequence).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray, IntArray
from chmpc.core.multigame import MultiGame, MultiSpec
from chmpc.scenarios.base import DrivingGame, Motion, car_step
from chmpc.scenarios.exact import StepPath
from chmpc.scenarios.terminal import stopping_distances
from chmpc.scenarios.vehicle import action_sequences, effective_acceleration


class PairedGame(MultiGame):
    """The ego and ``m`` humans, every pair the two-player game ``pair`` (module docstring)."""

    def __init__(self, pair: DrivingGame, m: int) -> None:
        self.pair = pair
        self.m = int(m)
        self.separation = float(pair.separation)

    # -- the MultiGame interface ------------------------------------------------------------
    @property
    def n_agents(self) -> int:
        return self.m

    @property
    def state_dim(self) -> int:
        return 3 * (self.m + 1)

    def pair_game(self, j: int) -> DrivingGame:
        self.check_agent(j)
        return self.pair

    def pair_state(self, state: FloatArray, j: int) -> FloatArray:
        """(x^0, y^0, v^0, x^j, y^j, v^j)."""
        j = self.check_agent(j)
        s = self._row(state)
        return np.concatenate([s[:3], s[3 * j: 3 * j + 3]])

    def own_return(self, state: FloatArray, horizon: int, discount: float) -> FloatArray:
        """sum_tau lambda^tau (R^1(x^0_{tau+1}) - P 1[s_tau masked]) along every ego sequence s."""
        a0 = self.pair.n_actions[0]
        seqs = action_sequences(a0, horizon)  # (|U|^N, N), u_0 most significant
        ego = np.repeat(self._row(state)[None, :3], len(seqs), axis=0)
        total = np.zeros(len(seqs))
        for tau in range(horizon):
            total += discount**tau * self._own_reward(ego, seqs[:, tau])
            ego = car_step(self.pair.cars[0], ego, seqs[:, tau])
        return total.reshape((a0,) * horizon)

    def joint_ego_reward(self, state: FloatArray, actions: tuple[int, ...]) -> float:
        """R^ego of the module docstring, from the ego's motion and each pair's Omega
        (:meth:`~chmpc.scenarios.base.DrivingGame.is_safe` at both ends of the step,
        :meth:`~chmpc.scenarios.base.DrivingGame.step_is_safe` along it), not from the pair
        games' rewards. The charge rule is the pair game's (base module docstring): with the
        exact check a step is charged iff its end is unsafe, or its start is safe and some
        instant of it is not; with sampled checks iff some check instant is unsafe."""
        if len(actions) != self.m + 1:
            raise ValueError(f"actions must hold the ego's and {self.m} humans' actions, got {actions!r}")
        s = self._row(state)
        u0 = np.array([int(actions[0])])
        total = float(self._own_reward(s[None, :3], u0)[0])
        for j in range(1, self.m + 1):
            row = self.pair_state(s, j)[None, :]
            uj = np.array([int(actions[j])])
            nxt = self.pair.step(row, u0, uj)
            step_ok = bool(self.pair.step_is_safe(row, u0, uj, 0)[0])
            if self.pair.exact:
                start_ok, end_ok = bool(self.pair.is_safe(row, 0)[0]), bool(self.pair.is_safe(nxt, 0)[0])
                charged = not (end_ok and (step_ok or not start_ok))
            else:
                charged = not step_ok
            total -= self.pair.collision_penalty * float(charged)
        return total

    # -- the joint motion -------------------------------------------------------------------
    def step(self, state: FloatArray, actions: tuple[int, ...]) -> FloatArray:
        """Every car's own double-integrator step (the pair game's code, car by car)."""
        s = self._row(state)
        out = np.empty_like(s)
        out[:3] = car_step(self.pair.cars[0], s[None, :3], np.array([int(actions[0])]))[0]
        for j in range(1, self.m + 1):
            out[3 * j: 3 * j + 3] = car_step(self.pair.cars[1], s[None, 3 * j: 3 * j + 3],
                                             np.array([int(actions[j])]))[0]
        return out

    def ego_safe(self, state: FloatArray) -> tuple[bool, ...]:
        """Whether the ego is in Omega with respect to each human at a sampling instant."""
        return tuple(bool(self.pair.is_safe(self.pair_state(state, j)[None, :], 0)[0]) for j in range(1, self.m + 1))

    def same_queue(self, i: int, j: int) -> bool:
        """Whether humans i and j drive in one lane, one behind the other (every human, unless a
        scenario has several lanes of humans: the crossing's approaches)."""
        return True

    def human_step_apart(self, state: FloatArray, actions: tuple[int, ...], i: int, j: int) -> bool:
        """Whether humans i and j keep the separation at every instant of the step (closed form);
        humans of different queues keep to their lanes and are not checked: True."""
        if not self.same_queue(i, j):
            return True
        return self.humans_apart(self.car_path(state, i, int(actions[i])), self.car_path(state, j, int(actions[j])))

    def humans_apart(self, a: StepPath, b: StepPath) -> bool:
        """Whether two humans on these paths keep the separation at every instant of the step
        (closed form): the pair game's own pairwise check, car against car."""
        return bool(self.pair.exact_pair_safe(a, b)[0])

    def car_path(self, state: FloatArray, j: int, u: int) -> StepPath:
        """Car j's exact path over the step under action u (j = 0: the ego)."""
        s = self._row(state)
        car = self.pair.cars[0 if j == 0 else 1]
        x, y, v = s[3 * j: 3 * j + 3]
        m = Motion.of(car, np.array([y]), np.array([v]), np.array([u]))
        return StepPath.of_motion(np.array([x]), np.array([y]), np.array([v]), m.a, m.y_new, car.heading, car.dt)

    def _own_reward(self, ego: FloatArray, u0: IntArray) -> FloatArray:
        """r^own = R^1(x^0') - P 1[u^0 masked] on ego rows (x, y, v)."""
        car = self.pair.cars[0]
        m = Motion.of(car, ego[:, 1], ego[:, 2], np.asarray(u0, dtype=np.int64))
        nxt = car_step(car, ego, u0)
        return self.pair.progress(1, nxt[:, 0], nxt[:, 1]) - self.pair.mask_penalty * (~m.available)

    def _row(self, state: FloatArray) -> FloatArray:
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        if s.shape != (self.state_dim,):
            raise ConfigError("state", f"must hold {self.state_dim} numbers (x, y, v of the ego and "
                                       f"{self.m} humans), got {s.shape[0]}")
        return s


# -- how the humans keep apart ----------------------------------------------------------------
def along_column(game: PairedGame) -> int:
    """The state column (within a car's (x, y, v)) the humans drive along: x on the highway, y on
    the crossing road."""
    return 1 if game.pair.cars[1].heading[1] else 0


def leader(game: PairedGame, state: FloatArray, j: int) -> int | None:
    """The human directly ahead of human j in its queue (the least position along the road above
    its own, :meth:`PairedGame.same_queue`), or None."""
    s = game._row(state)
    along = s[3 + along_column(game)::3]
    ahead = [i for i in range(1, game.m + 1) if i != j and game.same_queue(i, j) and along[i - 1] > along[j - 1]]
    return min(ahead, key=lambda i: along[i - 1]) if ahead else None


def follow_action(game: PairedGame, state: FloatArray, j: int, drawn: int) -> int:
    """The stated rule the simulated humans keep to each other: human j applies the largest
    acceleration no larger than the one its level-k policy drew (``drawn``) and available at
    its speed such that, against the car ahead of it in its queue (:func:`leader`) braking as
    hard as it can from now,
    (i) the two stay ``separation`` apart at every instant of the step (closed form,
    :meth:`PairedGame.humans_apart`) and (ii) after the step j can still stop ``separation``
    behind where the car ahead would stop (least stopping distances along the road,
    :func:`chmpc.scenarios.terminal.stopping_distances`). With no car ahead (None) it applies
    ``drawn``; when no action passes, its hardest available braking. The ego's predictions do
    not know this rule (the pairwise model), and a human-human violation it does not prevent is
    counted in the scenario's outcome."""
    ahead = leader(game, state, j)
    if ahead is None:
        return int(drawn)
    s = game._row(state)
    car = game.pair.cars[1]
    along = along_column(game)
    acc = car.actions.accel_array
    stop = stopping_distances(car)
    xl, yl, vl = s[3 * ahead: 3 * ahead + 3]
    hardest = int(np.argmin(acc))
    a_l = float(effective_acceleration(np.array(vl), acc[hardest], car.v_min, car.v_max, car.dt))
    lead_stop = s[3 * ahead + along] + stop.get(float(vl), np.inf)
    lead_path = StepPath.of_motion(np.array([xl]), np.array([yl]), np.array([vl]), np.array([a_l]),
                                   np.array([yl]), car.heading, car.dt)
    v = s[3 * j + 2]
    available = [u for u in range(car.actions.n) if car.v_min <= v + acc[u] * car.dt <= car.v_max]
    for u in sorted((u for u in available if acc[u] <= acc[drawn]), key=lambda u: -acc[u]):
        nxt = car_step(car, s[None, 3 * j: 3 * j + 3], np.array([u]))[0]
        apart = game.humans_apart(game.car_path(s, j, u), lead_path)
        if apart and nxt[along] + stop.get(float(nxt[2]), np.inf) <= lead_stop - game.separation:
            return u
    return min(available, key=lambda u: acc[u])


def shared_prior_spec(solver: Any, n_humans: int) -> MultiSpec:
    """The solver's settings (a :class:`~chmpc.scenarios.config.SolverConfig`) with its prior for
    every one of ``n_humans`` humans (the levels independent a priori)."""
    return MultiSpec(horizon=solver.horizon, discount=solver.discount, epsilon=solver.epsilon,
                     levels=tuple(solver.levels), priors=(tuple(solver.prior),) * n_humans,
                     temperature=solver.temperature)


@dataclass(frozen=True, eq=False)
class MultiScenarioDef:
    """A scenario with several humans, as the closed loop (:func:`chmpc.studies.crossing.run_mix`)
    reads it: the config class and packaged file, the factory ``make(config) -> (game, x0)``, the
    solver's settings ``spec(config)``, the level mixes with their predicted outcome
    ``mixes(config)``, the humans' kinds checked ``check_kinds(kinds, M)``, the task's end
    ``done(game, x)``, the humans' actions ``human_actions(game, kinds, x, policy, rng) -> (drawn,
    applied)`` and the run's outcome ``outcome(game, states, actions, rule_applied)``; for the
    campaigns, the start distribution ``starts``, the order the paper's logic predicts from a
    start ``predicted(game, levels, x0)`` (None: no prediction), an outcome's order with every
    human ``order(outcome)`` and its completion step ``completed(outcome)`` (None: the task was
    not done), what a claim needs of a run beyond its order and the ego's safety
    ``claim_done(outcome)``, the config with ``cars`` humans ``with_cars(cars)``, and whether a car may be
    the IDM human (``allows_idm``)."""

    name: str
    config_class: type
    config_file: Path
    make: Callable[[Any], tuple[PairedGame, FloatArray]]
    spec: Callable[[Any], Any]
    mixes: Callable[[Any], tuple[Any, ...]]
    check_kinds: Callable[[tuple, int], tuple]
    done: Callable[[Any, FloatArray], bool]
    human_actions: Callable[..., tuple[tuple[int, ...], tuple[int, ...]]]
    outcome: Callable[..., Any]
    starts: Any
    predicted: Callable[[Any, tuple, FloatArray], tuple[bool, ...] | None]
    order: Callable[[Any], tuple[bool | None, ...]]
    completed: Callable[[Any], int | None]
    claim_done: Callable[[Any], bool]
    with_cars: Callable[[int | None], Any]
    allows_idm: bool

