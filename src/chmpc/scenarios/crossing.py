"""A crossing with several human cars: the ego and M = 1..4 humans from the other approaches.

The geometry is the intersection's (:mod:`chmpc.scenarios.intersection`): the ego drives east
along y = 0; each human comes from one of the crossing road's two approaches (its ``road``):
``"south"`` drives north in the lane x = c_south = 0 (the two-player intersection's human),
``"north"`` drives south in the opposite lane, x = c_north = -lane_width (right-hand traffic).
Human j crosses the ego's path at its conflict point (c_j, 0); the humans of one approach drive
one behind the other. The game of the ego with the M humans is a
:class:`chmpc.core.multigame.MultiGame` whose pair game j is the two-player
:class:`~chmpc.scenarios.intersection.IntersectionGame` of the ego and human j, unchanged (one
game object serves every pair: the pairs differ only in their states).

**The state is in road coordinates.** A joint state row is (x^0, y^0, v^0, x^1, y^1, v^1, ..,
x^M, y^M, v^M), the ego first: each human's x is its lane's c_j and its y its signed distance
past the ego's road along its own direction of travel (negative before it). For a south car
that is the world frame; a north car's world position is (c_j, -y^j), heading south
(:func:`world_poses`). The mirror y -> -y leaves the ego's row (y^0 = 0) and every distance
unchanged, so pair j's row (x^0, y^0, v^0, x^j, y^j, v^j) is the pair game's state as it
stands: the intersection game with its human in the lane x = c_j (its rewards, safe set,
level 0 and terminal set read positions, not a fixed lane; the models of a north pair equal
those of the south pair moved east by lane_width up to a constant in the ego's reward, which
no softmax or argmax reads: tested).

**The ego's reward and its decomposition** are those of every
:class:`~chmpc.scenarios.paired.PairedGame`: the progress and mask penalty once, one collision
charge C per human the step is charged with, so the decomposition the pairwise tables rely on
holds exactly (the intersection has no road constraint: each pair's charge reads the pair alone).

**The humans' own reward** is their pair game's R^2 (the other humans absent): the pairwise
model of :mod:`chmpc.engine.multi.models`. What keeps them apart in the simulated world is a
stated rule, :func:`follow_action` (keep a safe gap to the car ahead on the same approach),
applied after each human's level-k draw; a human-human violation that happens anyway is counted
in the outcome, never hidden. Humans of the two approaches keep to their own lanes
(lane_width apart, in opposite directions, both straight through) and are not checked against
each other: a circle of the separation (6 m > 3.6 m) would count every car passing the other
way as a violation.

**A human outside the model set** (:data:`IDM`): :func:`idm_action` drives human j as the
two-player intersection's IDM human (:class:`chmpc.eval.idm.IDMHuman` with the intersection's
gap-acceptance leader :func:`~chmpc.scenarios.intersection.idm_leader`, the ``idm`` preset) on
its pair state with the ego, (x^0, y^0, v^0, x^j, y^j, v^j), moved east by -c_j (so that its
conflict point is the two-player game's (0, 0), where the gap acceptance measures the ego's
distance): it reads the ego alone. The other
humans reach it through the same :func:`follow_action` as a level-k human's (applied after the
IDM's action); the IDM's own car-following law is not applied to the car ahead, so that every
human keeps apart from the others by one stated rule and the mixes differ only in how each
car answers the ego.

The scenario is one TOML file (``configs/crossing.toml``) and one
:class:`~chmpc.scenarios.paired.MultiScenarioDef` (:data:`DEFINITION`, a small multi-agent
counterpart of :class:`~chmpc.scenarios.definition.ScenarioDef`: the config class, the factory,
the file, the level mixes with the outcome the paper's logic predicts and the closed loop's
pieces). It is not in the two-player registry (the CLI's reproduce/eval/figure commands are
two-player).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.core.multigame import MAX_AGENTS, MultiSpec
from chmpc.core.validation import is_int, require
from chmpc.scenarios.paired import MultiScenarioDef, PairedGame, follow_action, shared_prior_spec
from chmpc.scenarios.config import (
    POSITION_LATTICE,
    CarConfig,
    EpisodeConfig,
    Level0Config,
    RewardConfig,
    RoadStart,
    SafetyConfig,
    SolverConfig,
    build,
    check_mask_vs_temperature,
    check_speed,
    check_time_step,
)
from chmpc.scenarios.idm import IDM_DEFAULT, IDMParams, human_idm_action
from chmpc.scenarios.intersection import (
    IntersectionConfig,
    IntersectionGame,
    IntersectionRoadConfig,
    IntersectionStart,
    idm_leader,
)
from chmpc.scenarios.registry import load_table, merge_tables
from chmpc.scenarios.road import Intersection
from chmpc.scenarios.starts import (
    StartDistribution,
    draw_position,
    draw_speed,
    position_values,
    speed_values,
)

NAME = "crossing"
CONFIG_FILE = Path(str(resources.files("chmpc.scenarios") / "configs" / f"{NAME}.toml"))


#: The approaches a human can come from (module docstring), the first the default.
ROADS = ("south", "north")


@dataclass(frozen=True)
class HumanStart:
    """A human's approach (:data:`ROADS`), position along its road (signed distance past the
    ego's road in its direction of travel, negative before it) [m] and speed [m/s]."""

    position: float
    speed: int
    road: str = ROADS[0]

    def __post_init__(self) -> None:
        require(self.road in ROADS, "road", f"must be one of {list(ROADS)}, got {self.road!r}")
        RoadStart(self.position, self.speed)  # the lattice check, by the two-player rule

    @property
    def along(self) -> RoadStart:
        return RoadStart(self.position, self.speed)


@dataclass(frozen=True)
class CrossingStart:
    """The ego's and each human's start; the humans in any order (human j is the j-th listed;
    the packaged file lists them front to back)."""

    ego: RoadStart
    humans: tuple[HumanStart, ...]

    def __post_init__(self) -> None:
        require(1 <= len(self.humans) <= MAX_AGENTS, "humans",
                f"must list 1..{MAX_AGENTS} human cars, got {len(self.humans)}")

    @property
    def roads(self) -> tuple[str, ...]:
        return tuple(h.road for h in self.humans)


@dataclass(frozen=True)
class CrossingConfig:
    """The crossing scenario's file: the intersection's sections with one start per human.
    Every human shares the ``[human]`` car and the solver's prior (one prior per agent, equal)."""

    NAME: ClassVar[str] = NAME

    scenario: str
    solver: SolverConfig
    ego: CarConfig
    human: CarConfig
    safety: SafetyConfig
    reward: RewardConfig
    level0: Level0Config
    road: IntersectionRoadConfig
    initial: CrossingStart
    episode: EpisodeConfig

    def __post_init__(self) -> None:
        require(self.scenario == NAME, "scenario", f"must be {NAME!r} for this file, got {self.scenario!r}")
        check_speed(self.initial.ego.speed, self.ego, "initial.ego.speed")
        for j, h in enumerate(self.initial.humans, start=1):
            check_speed(h.speed, self.human, f"initial.humans[{j}].speed")
        for road in ROADS:
            positions = sorted(h.position for h in self.initial.humans if h.road == road)
            for a, b in itertools.pairwise(positions):
                require(b - a >= self.safety.separation, "initial.humans",
                        f"humans on one road must start at least the separation {self.safety.separation:g} m "
                        f"apart, got positions {positions} on the {road} approach")
        check_mask_vs_temperature(self.reward, self.solver)
        check_time_step(self.episode, self.ego, self.human)
        for j in range(1, len(self.initial.humans) + 1):
            self.pair_config(j)  # the intersection's own checks (road, positions on it)

    @property
    def n_humans(self) -> int:
        return len(self.initial.humans)

    def pair_config(self, j: int) -> IntersectionConfig:
        """The two-player intersection of the ego and human j (its start included)."""
        try:
            return IntersectionConfig(scenario="intersection", solver=self.solver, ego=self.ego, human=self.human,
                                      safety=self.safety, reward=self.reward, level0=self.level0,
                                      initial=IntersectionStart(self.initial.ego, self.initial.humans[j - 1].along),
                                      episode=self.episode, road=self.road)
        except ConfigError as err:
            field = err.field.replace("initial.human", f"initial.humans[{j}]")
            raise ConfigError(field, err.problem) from None


class CrossingGame(PairedGame):
    """The ego and M humans at the crossing (module docstring): pair game j is ``self.pair``,
    the intersection game (:class:`~chmpc.scenarios.paired.PairedGame`)."""

    def __init__(self, config: CrossingConfig) -> None:
        super().__init__(IntersectionGame(config.pair_config(1)), config.n_humans)
        self.config = config
        self.roads = config.initial.roads
        self.lanes = tuple(lane_x(self.pair.road, r) for r in self.roads)

    def pair_game(self, j: int) -> IntersectionGame:
        self.check_agent(j)
        return self.pair

    def initial_state(self, start: CrossingStart) -> FloatArray:
        """The joint row of ``start`` (road coordinates, module docstring); its humans must come
        from the game's approaches, in order."""
        if start.roads != self.roads:
            raise ConfigError("initial.humans", f"must come from the game's approaches {list(self.roads)}, "
                                                f"got {list(start.roads)}")
        rows = [start.ego.position, self.pair.road.ego_lane_y, float(start.ego.speed)]
        for h, c in zip(start.humans, self.lanes):
            rows += [c, h.position, float(h.speed)]
        return np.array(rows)

    def same_road(self, i: int, j: int) -> bool:
        """Whether humans i and j come from the same approach (one lane, one behind the other)."""
        return self.roads[i - 1] == self.roads[j - 1]

    def same_queue(self, i: int, j: int) -> bool:
        """One queue per approach: humans of different approaches keep to their lanes (module
        docstring) and are neither followed nor checked against each other."""
        return self.same_road(i, j)


def lane_x(road: Intersection, approach: str) -> float:
    """c of the lane a human of ``approach`` drives in (module docstring)."""
    if approach not in ROADS:
        raise ConfigError("road", f"must be one of {list(ROADS)}, got {approach!r}")
    return float(road.human_lane_x) if approach == "south" else float(road.human_lane_x - road.lane_width)


def lane_lead(c: float) -> float:
    """How much nearer the ego is to the conflict point (c, 0) than to (0, 0), on the position
    lattice (step l) and not more: ceil(c / l) l (0 for the south lane, -3.5 for the north lane
    of a 3.6 m road). A human of lane c as far before its conflict point as the ego is before its own
    starts that much nearer than a south car would (the symmetric conflict of the two-player start)."""
    return math.ceil(c / POSITION_LATTICE) * POSITION_LATTICE + 0.0


def world_poses(game: CrossingGame, state: FloatArray) -> FloatArray:
    """(M + 1, 3): every car's world (x, y, heading) [m, m, rad], the ego first (a north car
    at (c_j, -y^j), heading south)."""
    s = game._row(state)
    road = game.pair.road
    east, north = (math.atan2(h[1], h[0]) for h in (road.ego_heading, road.human_heading))
    out = [(s[0], s[1], east)]
    for j, approach in enumerate(game.roads, start=1):
        x, y = s[3 * j], s[3 * j + 1]
        out.append((x, y, north) if approach == "south" else (x, 0.0 - y, north + math.pi))
    return np.array(out, dtype=np.float64)


# -- how the humans keep apart: one queue per approach (:func:`chmpc.scenarios.paired.follow_action`,
# :func:`~chmpc.scenarios.paired.leader` with CrossingGame.same_queue)


#: The crossing's human outside the model set, by name, beside the levels of K in a mix.
IDM = "idm"
#: What drives one human car: a level k of K (the pairwise level-k human) or :data:`IDM`.
HumanKind = int | str


def check_kinds(kinds: tuple[HumanKind, ...], m: int) -> tuple[HumanKind, ...]:
    """One :data:`HumanKind` per human (an int level >= 0 or :data:`IDM`), as ints and names;
    ConfigError naming ``levels`` otherwise."""
    if len(kinds) != m:
        raise ConfigError("levels", f"must hold one level (or {IDM!r}) per human ({m}), got {kinds!r}")
    out: list[HumanKind] = []
    for k in kinds:
        if k == IDM:
            out.append(IDM)
        elif isinstance(k, (int, np.integer)) and not isinstance(k, bool) and k >= 0:
            out.append(int(k))
        else:
            raise ConfigError("levels", f"a human is a level >= 0 or {IDM!r}, got {k!r} in {kinds!r}")
    return tuple(out)


def idm_action(game: CrossingGame, state: FloatArray, j: int, params: IDMParams = IDM_DEFAULT) -> int:
    """Human j's action as the intersection's IDM human (module docstring): the IDM acceleration
    (:func:`chmpc.scenarios.idm.idm_acceleration`, desired speed v0 = the car's v_max unless
    ``params`` sets one) under the gap-acceptance leader
    :func:`~chmpc.scenarios.intersection.idm_leader` read on the pair state (x^0, y^0, v^0, x^j,
    y^j, v^j), snapped to the nearest admissible action (:func:`chmpc.scenarios.idm.snap_action`).
    Deterministic; the other humans are not read (:func:`follow_action` keeps it apart from them)."""
    row = game.pair_state(state, j)
    row[[0, 3]] -= game.lanes[j - 1]  # the conflict point at (0, 0), as the gap acceptance reads it
    return human_idm_action(game.pair, row, params, idm_leader)[1]


def human_actions(game: CrossingGame, kinds: tuple[HumanKind, ...], state: FloatArray,
                  policy: Callable[[int, int, FloatArray], FloatArray], rng: np.random.Generator
                  ) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Every human's action at ``state``, j = 1..M in order: drawn from its level-k policy
    ``policy(j, k, state)`` with ``rng`` (a level), or :func:`idm_action` (:data:`IDM`, no draw),
    then limited by :func:`follow_action`; returns (drawn, applied)."""
    drawn, applied = [], []
    for j, kind in enumerate(kinds, start=1):
        if kind == IDM:
            u = idm_action(game, state, j)
        else:
            p = policy(j, int(kind), state)
            u = int(rng.choice(len(p), p=p / p.sum()))
        drawn.append(u)
        applied.append(follow_action(game, state, j, u))
    return tuple(drawn), tuple(applied)


def step_checks(game: CrossingGame, state: FloatArray, actions: tuple[int, ...]
                ) -> tuple[tuple[int, ...], tuple[tuple[int, int], ...]]:
    """Along one step of joint ``actions`` (u^0, u^1..u^M) from ``state``: the humans j the ego
    is unsafe with (the pair's configured step check), and the pairs (i, j), i < j, of humans
    closer than the separation (:meth:`CrossingGame.human_step_apart`)."""
    u = tuple(int(a) for a in actions)
    unsafe = tuple(j for j in range(1, game.m + 1)
                   if not bool(game.pair.step_is_safe(game.pair_state(state, j)[None, :], np.array(u[:1]),
                                                      np.array(u[j:j + 1]), 0)[0]))
    apart = tuple((i, j) for j in range(1, game.m + 1) for i in range(1, j) if not game.human_step_apart(state, u, i, j))
    return unsafe, apart


# -- what happened ------------------------------------------------------------------------------
@dataclass(frozen=True)
class CrossingOutcome:
    """A closed-loop run at the crossing.

    ego_cross_step: the first step index with the ego past every human's conflict point (c_j, 0);
    human_cross_steps[j-1]: with human j past the ego's road (None: never); ego_first[j-1]: the
    ego passed human j's conflict point before human j (on the same step: the car further past
    the point; None: neither passed); safe: the ego kept Omega with every human
    on every step taken (closed form along each step, the configured check); human_collisions:
    the (step, i, j) at which humans i < j came closer than the separation during the step;
    rule_applied: the steps x humans at which the following rule changed a human's drawn action."""

    ego_cross_step: int | None
    human_cross_steps: tuple[int | None, ...]
    ego_first: tuple[bool | None, ...]
    safe: bool
    human_collisions: tuple[tuple[int, int, int], ...]
    rule_applied: int

    @property
    def n_human_collisions(self) -> int:
        return len(self.human_collisions)


def crossing_outcome(game: CrossingGame, states: FloatArray, actions: FloatArray, rule_applied: int) -> CrossingOutcome:
    """The outcome of a run: states (T + 1 rows), actions (T rows of (u^0, u^1..u^M))."""
    s = np.asarray(states, dtype=np.float64).reshape(-1, game.state_dim)
    u = np.asarray(actions, dtype=np.int64).reshape(-1, game.m + 1)
    hum_k = tuple(_first(s[:, 3 * j + 1] > 0.0) for j in range(1, game.m + 1))
    first = []
    for j, hk in enumerate(hum_k, start=1):
        c = game.lanes[j - 1]
        ego_k = _first(s[:, 0] > c)
        if ego_k is None and hk is None:
            first.append(None)
        elif hk is None or (ego_k is not None and ego_k < hk):
            first.append(True)
        elif ego_k is None or hk < ego_k:
            first.append(False)
        else:
            first.append(bool(s[ego_k, 0] - c >= s[hk, 3 * j + 1]))
    safe = True
    collisions = []
    for t in range(len(u)):
        unsafe, apart = step_checks(game, s[t], tuple(u[t]))
        safe &= not unsafe
        collisions += [(t, i, j) for i, j in apart]
    ego_k = _first(s[:, 0] > max(game.lanes))
    return CrossingOutcome(ego_k, hum_k, tuple(first), bool(safe), tuple(collisions), int(rule_applied))


def crossing_done(game: CrossingGame, state: FloatArray) -> bool:
    """Every car past its conflict points by the separation (the ego past every human's), or a
    car off the modelled road."""
    s = game._row(state)
    along = np.concatenate([[s[0] - max(game.lanes)], s[4::3]])
    return bool(np.all(along >= game.separation) or s[0] > game.pair.road.approach
                or np.any(s[4::3] > game.pair.road.approach))


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else None


# -- seeded starts (the benchmark's) ------------------------------------------------------------
@dataclass(frozen=True)
class CrossingStarts(StartDistribution):
    """The intersection's start distribution (:class:`~chmpc.scenarios.intersection.IntersectionStarts`)
    for the ego and the first human of each approach (the offset from the ego's distance to the
    human's conflict point, :func:`lane_lead`), each further human of an approach
    ``spacing`` m behind the one before it (at least the separation, so the humans start apart):
    positions on the 0.5 m grid, speeds those the car can brake to 0 from, every coordinate drawn
    independently in the humans' order (the ego's distance and speed first, then per human its
    offset or spacing and its speed). The farthest human of an approach with n humans can start
    ego_distance + human_offset + (n - 1) spacing (upper ends) before the crossing, which must lie
    on the modelled road (n <= 3 per approach with the defaults and a 60 m approach); a game with
    more is refused before any draw (:meth:`check_room`)."""

    scenario: ClassVar[str] = NAME
    ego_distance: tuple[float, float] = (18.0, 32.0)
    human_offset: tuple[float, float] = (-4.0, 4.0)
    spacing: tuple[float, float] = (8.0, 12.0)
    ego_speed: tuple[int, int] = (5, 8)
    human_speed: tuple[int, int] = (5, 8)

    def sample(self, rng: np.random.Generator, scenario: Any) -> FloatArray:
        """A joint start row of ``scenario`` (a :class:`CrossingGame`) drawn with ``rng``."""
        game: CrossingGame = scenario
        self.check_room(game)
        ego, human = game.pair.cars
        d = draw_position(rng, *self.ego_distance)
        row = [-d, 0.0, draw_speed(rng, *self.ego_speed, ego)]
        last: dict[str, float] = {}  # the along-road distance of each approach's last human
        for c, road in zip(game.lanes, game.roads):
            along = last[road] + draw_position(rng, *self.spacing) if road in last \
                else d + lane_lead(c) + draw_position(rng, *self.human_offset)
            last[road] = along
            row += [c, -along, draw_speed(rng, *self.human_speed, human)]
        state = np.array(row)
        self.check_on_road(game, state)
        return state

    def max_humans(self, scenario: Any) -> int:
        """The most humans a start can place on one approach of the modelled road: the largest
        n <= MAX_AGENTS with ego_distance + human_offset + (n - 1) spacing (upper ends) <= the
        approach."""
        game: CrossingGame = scenario
        room = game.pair.road.approach - self.ego_distance[1] - self.human_offset[1]
        return max(0, min(MAX_AGENTS, 1 + int(room // self.spacing[1]))) if room >= 0 else 0

    def check_room(self, scenario: Any) -> None:
        """ConfigError naming ``starts.crossing.spacing`` when an approach of ``scenario`` has more
        humans than :meth:`max_humans` places."""
        game: CrossingGame = scenario
        most = max(game.roads.count(r) for r in set(game.roads))
        if most > self.max_humans(game):
            farthest = self.ego_distance[1] + self.human_offset[1] + (most - 1) * self.spacing[1]
            raise ConfigError("starts.crossing.spacing", f"with {most} humans on one approach the farthest start "
                                                         f"is {farthest:g} m before the crossing, past the road's "
                                                         f"{game.pair.road.approach:g} m")

    def pair_support(self, scenario: Any, j: int) -> FloatArray:
        """Every pair row (x^0, y^0, v^0, x^i, y^i, v^i) that :meth:`sample` can draw for a human i
        j-th on its approach, on every lane ``scenario``'s humans use, each once (with any number
        of humans, from any approaches): the ego d before the crossing, the human d + offset + s
        before it (d + lane_lead(c) + offset + s in lane c) with s a sum of j - 1 spacing draws, so s runs over the 0.5 m grid of
        [(j - 1) lo, (j - 1) hi]; speeds as drawn. A superset of the draws: rows
        :meth:`check_on_road` would refuse are kept (none with the defaults). A game whose humans
        all come from the south has the rows of the one-road crossing."""
        game: CrossingGame = scenario
        require(1 <= j <= MAX_AGENTS, "j", f"must be a human 1..{MAX_AGENTS}, got {j!r}")
        ego, human = game.pair.cars
        spacing = [0.0] if j == 1 else position_values((j - 1) * self.spacing[0], (j - 1) * self.spacing[1])
        rows = {(-d, 0.0, v0, c, -(d + lane_lead(c) + off + sp), vj)
                for c, d, off, sp, v0, vj in itertools.product(
                    sorted(set(game.lanes)), position_values(*self.ego_distance), position_values(*self.human_offset),
                    spacing, speed_values(*self.ego_speed, ego), speed_values(*self.human_speed, human))}
        return np.array(sorted(rows))

    def positions_along(self, state: FloatArray) -> tuple[float, ...]:
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        return (float(s[0]), *(float(y) for y in s[4::3]))

    def check_on_road(self, scenario: Any, state: FloatArray) -> None:
        """On the roads within the approach, each human in its approach's lane, the ego in Omega
        with every human, the humans of one approach the separation apart (ConfigError otherwise)."""
        game: CrossingGame = scenario
        s = game._row(state)
        along = self.positions_along(s)
        if not (s[1] == 0.0 and np.array_equal(s[3::3], game.lanes)
                and max(abs(a) for a in along) <= game.pair.road.approach):
            raise ConfigError("start", f"{s.tolist()} is not on the roads (each human in its approach's lane, "
                                       f"within +-{game.pair.road.approach} m)")
        queues = [sorted(y for y, r in zip(along[1:], game.roads) if r == road) for road in ROADS]
        if not all(game.ego_safe(s)) or any(b - a < game.separation for q in queues for a, b in itertools.pairwise(q)):
            raise ConfigError("start", f"{s.tolist()} is outside the safe set (a car within {game.separation:g} m)")


# -- the level mixes and their predicted outcomes --------------------------------------------
def predicted_ego_first(levels: tuple[HumanKind, ...], positions: tuple[float, ...],
                        roads: tuple[str, ...] | None = None) -> tuple[bool, ...] | None:
    """The paper's logic per human: the ego goes before a level-1 car (which yields to it) and
    yields to a level-2 car (which does not), except that a car behind one the ego goes before
    is passed too (the humans of one approach share one lane and cannot overtake). ``positions``:
    the humans' starts along their roads (larger: nearer the crossing, ahead); ``roads``: each
    human's approach (None: all one). Each approach's queue is read on its own. None when a car is
    :data:`IDM`: the paper's logic predicts nothing for a car outside the model set."""
    if any(k == IDM for k in levels):
        return None
    roads = (ROADS[0],) * len(levels) if roads is None else tuple(roads)
    out = [False] * len(levels)
    for road in set(roads):
        queue = sorted((j for j in range(len(levels)) if roads[j] == road), key=lambda j: -positions[j])
        before = False
        for j in queue:  # front to back
            before = before or levels[j] == 1
            out[j] = before
    return tuple(out)


@dataclass(frozen=True)
class MixClaim:
    """The humans' levels (one per human, in the file's order) and the predicted ego_first."""

    levels: tuple[int, ...]
    ego_first: tuple[bool, ...]

    def holds(self, outcome: CrossingOutcome) -> bool:
        """The predicted order with every human, and the ego safe."""
        return bool(outcome.safe) and tuple(outcome.ego_first) == self.ego_first


def mix_claims(config: CrossingConfig) -> tuple[MixClaim, ...]:
    """Every assignment of levels 1 and 2 to the humans, with :func:`predicted_ego_first`."""
    positions = tuple(h.position for h in config.initial.humans)
    return tuple(MixClaim(levels, predicted_ego_first(levels, positions, config.initial.roads))
                 for levels in itertools.product((1, 2), repeat=config.n_humans))


def crossing_spec(config: CrossingConfig) -> MultiSpec:
    """The solver's settings with the file's prior for every human (levels independent a priori)."""
    return shared_prior_spec(config.solver, config.n_humans)


def make(config: CrossingConfig) -> tuple[CrossingGame, FloatArray]:
    game = CrossingGame(config)
    return game, game.initial_state(config.initial)





def load_crossing(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> CrossingConfig:
    """The crossing config from ``path`` (the packaged file by default), ``overrides`` merged
    over its tables (e.g. ``{"initial": {"humans": [...]}}``), validated (ConfigError naming
    the dotted key)."""
    table = load_table(CONFIG_FILE if path is None else Path(path))
    if overrides:
        table = merge_tables(table, overrides)
    return build(CrossingConfig, table, "")


#: The spacing [m] of the humans :func:`config_with_cars` adds behind the file's last one (the
#: file's 12 m; a campaign's episodes start from CrossingStarts, where only their number matters).
ADDED_SPACING = 12.0


def config_with_cars(config: CrossingConfig, cars: int | None, path: str | Path | None = None,
                     overrides: Mapping[str, Any] | None = None) -> CrossingConfig:
    """``config`` (loaded from ``path`` with ``overrides``, the packaged file by default) with
    ``cars`` humans: the file's first ``cars``, any further ones :data:`ADDED_SPACING` behind
    the last, on its approach (None: the file's); ConfigError naming ``cars``."""
    if cars is None or cars == config.n_humans:
        return config
    if not is_int(cars) or cars < 1:
        raise ConfigError("cars", f"must be an integer >= 1, got {cars!r}")
    humans = [{"position": h.position, "speed": h.speed, "road": h.road} for h in config.initial.humans[:cars]]
    while len(humans) < cars:
        last = humans[-1]
        humans.append({"position": last["position"] - ADDED_SPACING, "speed": last["speed"], "road": last["road"]})
    try:
        return load_crossing(path, merge_tables(dict(overrides or {}), {"initial": {"humans": humans}}))
    except ConfigError as err:
        raise ConfigError("cars", f"{cars} cars: {err.field}: {err.problem}") from None


def config_with_roads(config: CrossingConfig, roads: tuple[str, ...] | None, path: str | Path | None = None,
                      overrides: Mapping[str, Any] | None = None) -> CrossingConfig:
    """``config`` with one human per entry of ``roads`` (None: unchanged), human j from approach
    ``roads[j-1]`` (:data:`ROADS`): each approach's queue starts where the file's first human
    does relative to the ego's distance to its conflict point (``lane_lead(c)`` nearer than the
    file's position: a north queue 3.5 m nearer), each further human of it :data:`ADDED_SPACING`
    behind the one before, at the speed of
    the file's human j (its last one's for humans beyond the file's); ConfigError naming ``roads``."""
    if roads is None:
        return config
    roads = tuple(roads)
    if not 1 <= len(roads) <= MAX_AGENTS or any(r not in ROADS for r in roads):
        raise ConfigError("roads", f"must name 1..{MAX_AGENTS} approaches among {list(ROADS)}, got {list(roads)}")
    first = config.initial.humans[0].position
    speeds = [h.speed for h in config.initial.humans]
    road = Intersection(config.road.lane_width, config.road.approach)
    lead = {r: lane_lead(lane_x(road, r)) for r in ROADS}
    humans = [{"position": first - lead[r] - ADDED_SPACING * roads[:j].count(r),
               "speed": speeds[min(j, len(speeds) - 1)], "road": r} for j, r in enumerate(roads)]
    try:
        return load_crossing(path, merge_tables(dict(overrides or {}), {"initial": {"humans": humans}}))
    except ConfigError as err:
        raise ConfigError("roads", f"{list(roads)}: {err.field}: {err.problem}") from None


def describe_roads(roads: tuple[str, ...]) -> str:
    """A heading's words for the humans' approaches (empty when all come from the south)."""
    return "" if set(roads) == {ROADS[0]} else f" from {'-'.join(roads)}"


def parse_roads(text: str | None) -> tuple[str, ...] | None:
    """``--roads`` text (comma-separated approaches, one per human car: ``south,north``) as a
    tuple (None: none given); ConfigError naming ``roads``."""
    if text is None:
        return None
    roads = tuple(r.strip() for r in text.split(","))
    if any(r not in ROADS for r in roads):
        raise ConfigError("roads", f"each car's approach must be one of {list(ROADS)}, got {text!r}")
    return roads


def crossing_config(cars: int | None = None, roads: tuple[str, ...] | None = None) -> CrossingConfig:
    """The packaged file with ``cars`` humans (:func:`config_with_cars`) or one per approach of
    ``roads`` (:func:`config_with_roads`); ConfigError naming ``roads`` when both disagree."""
    if roads is not None:
        if cars is not None and cars != len(roads):
            raise ConfigError("roads", f"names {len(roads)} approaches for {cars} cars (--cars); give one per car")
        return config_with_roads(load_crossing(), roads)
    return config_with_cars(load_crossing(), cars)


def predicted_at_start(game: CrossingGame, levels: tuple[HumanKind, ...], x0: FloatArray) -> tuple[bool, ...] | None:
    """:func:`predicted_ego_first` of a joint start row (each approach's queue by its humans' y)."""
    return predicted_ego_first(levels, tuple(float(y) for y in np.asarray(x0).reshape(-1)[4::3]), game.roads)


DEFINITION = MultiScenarioDef(
    name=NAME, config_class=CrossingConfig, config_file=CONFIG_FILE, make=make, spec=crossing_spec,
    mixes=mix_claims, check_kinds=check_kinds, done=crossing_done, human_actions=human_actions,
    outcome=crossing_outcome, starts=CrossingStarts(), predicted=predicted_at_start,
    order=lambda o: tuple(o.ego_first), completed=lambda o: o.ego_cross_step,
    claim_done=lambda o: True,  # the order with every human already says who crossed
    with_cars=lambda cars: config_with_cars(load_crossing(), cars), allows_idm=True)

