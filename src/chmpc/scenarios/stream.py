"""The merge into a stream: the ego merges among M = 1..4 human cars in the target lane.

The road is Section V-C's (:mod:`chmpc.scenarios.merging`): the ego starts in the right lane,
which ends, and must merge into the left lane within the section x_start < x <= x_end; the M
humans drive in the left lane one behind the other. The game of the ego with them is a
:class:`~chmpc.scenarios.paired.PairedGame` whose pair game j is the two-player
:class:`~chmpc.scenarios.merging.MergingGame` of the ego and human j, unchanged: its reward
R^i = s^{i,x} + 10 s^{i,y}, its safe set Eq. safety_merge (the pairwise gap and the ego's road
bracket). The ego's joint reward charges C once per pair the step is charged with, the road
bracket included in every pair's Omega (the ego's road violation is charged once per human),
so the decomposition is exact (:mod:`chmpc.scenarios.paired`), and the joint safe set folds
the road bracket into every pair's, exactly (a 0/1 factor of the ego's sequence).

**The humans.** Each is a level-k pairwise human of its own pair game (the other humans
absent), or the two-player merge's IDM human on its pair state (:func:`idm_action`, outside the
model set); in the simulated world they keep apart from each other by the stated rule of
:func:`chmpc.scenarios.paired.follow_action` behind the car directly ahead in the lane
(:func:`chmpc.scenarios.paired.leader`), checked by the pairwise gap of Eq. safety_overtake
along the step; a human-human violation that happens anyway is counted, never hidden.

**The outcome and the paper's logic per human.** The ego merges at the first step it is in
the left lane; it is then ahead of human j or behind it (x^0 > x^j). The paper's two-player
logic (Section V-C) has the ego merge ahead of a level-1 human, which yields, and behind a
level-2 human, which does not. In a stream the ego picks one gap: among the humans it starts
alongside it goes behind the level-2 cars at the front up to the first level-1 car, and ahead
of that car and of every car behind it; a human that starts the safe gap ahead or behind keeps
its place (:func:`predicted_ahead`).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.core.multigame import MAX_AGENTS, MultiSpec
from chmpc.core.validation import is_int
from chmpc.scenarios.config import (
    CarConfig,
    EpisodeConfig,
    LaneStart,
    Level0Config,
    RewardConfig,
    SafetyConfig,
    SolverConfig,
    build,
    check_mask_vs_temperature,
    check_speed,
    check_time_step,
)
from chmpc.scenarios.crossing import IDM, HumanKind, check_kinds, predicted_ego_first
from chmpc.scenarios.highway import HighwayRoadConfig, HighwayStart, idm_leader
from chmpc.scenarios.idm import IDM_DEFAULT, IDMParams, human_idm_action
from chmpc.scenarios.merging import MergeSectionConfig, MergingConfig, MergingGame
from chmpc.scenarios.paired import MultiScenarioDef, PairedGame, follow_action, shared_prior_spec
from chmpc.scenarios.registry import load_table, merge_tables
from chmpc.scenarios.starts import StartDistribution, draw_position, draw_speed, position_values, speed_values
from chmpc.scenarios.terminal import stopping_distances
from chmpc.scenarios.vehicle import displacement

NAME = "stream"
CONFIG_FILE = Path(str(resources.files("chmpc.scenarios") / "configs" / f"{NAME}.toml"))


@dataclass(frozen=True)
class StreamStart:
    """The ego's start (right lane) and each human's (left lane), the humans in any order
    (human j is the j-th listed; the packaged file lists them front to back)."""

    ego: LaneStart
    humans: tuple[LaneStart, ...]

    def __post_init__(self) -> None:
        if not 1 <= len(self.humans) <= MAX_AGENTS:
            raise ConfigError("humans", f"must list 1..{MAX_AGENTS} human cars, got {len(self.humans)}")


@dataclass(frozen=True)
class StreamConfig:
    """The stream's file: the merging scenario's sections with one start per human. Every human
    shares the ``[human]`` car and the solver's prior (one prior per agent, equal)."""

    NAME: ClassVar[str] = NAME

    scenario: str
    solver: SolverConfig
    ego: CarConfig
    human: CarConfig
    safety: SafetyConfig
    reward: RewardConfig
    level0: Level0Config
    road: HighwayRoadConfig
    merge: MergeSectionConfig
    initial: StreamStart
    episode: EpisodeConfig

    def __post_init__(self) -> None:
        if self.scenario != NAME:
            raise ConfigError("scenario", f"must be {NAME!r} for this file, got {self.scenario!r}")
        check_speed(self.initial.ego.speed, self.ego, "initial.ego.speed")
        for j, h in enumerate(self.initial.humans, start=1):
            check_speed(h.speed, self.human, f"initial.humans[{j}].speed")
            if h.lane != "left":
                raise ConfigError(f"initial.humans[{j}].lane", f"must be 'left': the stream drives in the lane "
                                                               f"the ego merges into, got {h.lane!r}")
        xs = sorted(h.x for h in self.initial.humans)
        if any(b - a < self.safety.separation for a, b in itertools.pairwise(xs)):
            raise ConfigError("initial.humans", f"humans in one lane must start at least the separation "
                                                f"{self.safety.separation:g} m apart, got x = {xs}")
        check_mask_vs_temperature(self.reward, self.solver)
        check_time_step(self.episode, self.ego, self.human)
        for j in range(1, self.n_humans + 1):
            self.pair_config(j)  # the merging scenario's own checks (lanes, section, road)

    @property
    def n_humans(self) -> int:
        return len(self.initial.humans)

    def pair_config(self, j: int) -> MergingConfig:
        """The two-player merging scenario of the ego and human j (its start included)."""
        try:
            return MergingConfig(scenario="merging", solver=self.solver, ego=self.ego, human=self.human,
                                 safety=self.safety, reward=self.reward, level0=self.level0,
                                 initial=HighwayStart(self.initial.ego, self.initial.humans[j - 1]),
                                 episode=self.episode, road=self.road, merge=self.merge)
        except ConfigError as err:
            raise ConfigError(err.field.replace("initial.human", f"initial.humans[{j}]"), err.problem) from None


class StreamGame(PairedGame):
    """The ego and M humans of the stream (module docstring): pair game j is ``self.pair``."""

    def __init__(self, config: StreamConfig) -> None:
        super().__init__(MergingGame(config.pair_config(1)), config.n_humans)
        self.config = config

    def pair_game(self, j: int) -> MergingGame:
        self.check_agent(j)
        return self.pair

    def initial_state(self, start: StreamStart) -> FloatArray:
        hw = self.pair.highway
        rows = [start.ego.x, hw.right_lane_y if start.ego.lane == "right" else hw.left_lane_y, float(start.ego.speed)]
        for h in start.humans:
            rows += [h.x, hw.left_lane_y, float(h.speed)]
        return np.array(rows)


def idm_action(game: StreamGame, state: FloatArray, j: int, params: IDMParams = IDM_DEFAULT) -> int:
    """Human j's action as the two-player merge's IDM human (:class:`chmpc.eval.idm.IDMHuman`
    with the highway's leader rule :func:`~chmpc.scenarios.highway.idm_leader`: the ego is its
    leader once in its lane and ahead, the ``idm`` preset) on its pair state with the ego, snapped
    to the nearest admissible action. Deterministic; the other humans are not read
    (:func:`follow_action` keeps it apart from them, as it does a level-k human)."""
    return human_idm_action(game.pair, game.pair_state(state, j), params, idm_leader)[1]


def human_actions(game: StreamGame, kinds: tuple[HumanKind, ...], state: FloatArray,
                  policy: Callable[[int, int, FloatArray], FloatArray], rng: np.random.Generator
                  ) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Every human's action at ``state``, j = 1..M in order: drawn from its level-k policy
    ``policy(j, k, state)`` with ``rng`` (a level), or :func:`idm_action` (:data:`IDM`, no draw),
    then limited by :func:`follow_action`; (drawn, applied)."""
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


# -- what happened ------------------------------------------------------------------------------
@dataclass(frozen=True)
class StreamOutcome:
    """A closed-loop run of the stream.

    merge_step: the first step index with the ego in the left lane (None: never); x_change: the
    ego's x at the lane-change instant (``lane_change_at`` into that step); ahead[j-1]: the ego
    ahead of human j at the merge step (None: never merged); inside_section: x_start < x_change
    <= x_end; safe: the ego kept Omega (every pair's gap and the road bracket) on every step
    taken (closed form along each step); human_collisions: the (step, i, j) at which humans
    i < j broke the in-lane gap during the step; rule_applied: the steps x humans at which the
    following rule changed a human's drawn action."""

    merge_step: int | None
    x_change: float | None
    ahead: tuple[bool | None, ...]
    inside_section: bool
    safe: bool
    human_collisions: tuple[tuple[int, int, int], ...]
    rule_applied: int

    @property
    def merged_inside(self) -> bool:
        return self.merge_step is not None and self.inside_section

    @property
    def n_human_collisions(self) -> int:
        return len(self.human_collisions)


def stream_outcome(game: StreamGame, states: FloatArray, actions: FloatArray, rule_applied: int) -> StreamOutcome:
    """The outcome of a run: states (T + 1 rows), actions (T rows of (u^0, u^1..u^M))."""
    s = np.asarray(states, dtype=np.float64).reshape(-1, game.state_dim)
    u = np.asarray(actions, dtype=np.int64).reshape(-1, game.m + 1)
    pair = game.pair
    left = np.flatnonzero(pair.in_lane(s[:, 1], "left"))
    k = int(left[0]) if len(left) and left[0] > 0 else None
    x_change = None
    if k is not None:
        a = (s[k, 2] - s[k - 1, 2]) / pair.dt  # the effective acceleration taken
        x_change = float(s[k - 1, 0] + displacement(s[k - 1, 2], a, pair.lane_change_at, pair.dt))
    ahead = tuple(None if k is None else bool(s[k, 0] > s[k, 3 * j]) for j in range(1, game.m + 1))
    safe, collisions = True, []
    for t in range(len(u)):
        for j in range(1, game.m + 1):
            row = game.pair_state(s[t], j)[None, :]
            safe &= bool(pair.step_is_safe(row, u[t, :1], u[t, j:j + 1], 0)[0])
        collisions += [(t, i, j) for j in range(1, game.m + 1) for i in range(1, j)
                       if not game.human_step_apart(s[t], tuple(u[t]), i, j)]
    inside = x_change is not None and pair.road.section.contains(x_change)
    return StreamOutcome(k, x_change, ahead, bool(inside), bool(safe), tuple(collisions), int(rule_applied))


def stream_done(game: StreamGame, state: FloatArray) -> bool:
    """The ego merged (in the left lane), or off the modelled road."""
    s = game._row(state)
    return bool(game.pair.in_lane(s[1], "left") or s[0] > game.pair.highway.x_max)


def predicted_ahead(levels: tuple[int, ...], positions: tuple[float, ...], ego_x: float,
                    separation: float) -> tuple[bool, ...]:
    """The paper's logic in a stream (module docstring), per human: whether the ego merges
    ahead of it. ``positions``: the humans' x at the start (larger: ahead). The level decides
    only with the humans the ego starts alongside (|x^j - x^0| < separation: it cannot merge
    ahead of one without the human yielding, nor behind without it going on), read as one queue
    (:func:`chmpc.scenarios.crossing.predicted_ego_first`: behind the level-2 cars at its front
    up to the first level-1 car, ahead of that car and every car behind it); a human that starts
    the safe gap ahead of the ego or behind it keeps its place."""
    alongside = [j for j, x in enumerate(positions) if abs(x - ego_x) < separation]
    queue = predicted_ego_first(tuple(levels[j] for j in alongside), tuple(positions[j] for j in alongside))
    out = [x < ego_x for x in positions]
    for j, ahead in zip(alongside, queue or ()):
        out[j] = ahead
    return tuple(out)


@dataclass(frozen=True)
class StreamClaim:
    """The humans' levels (one per human, in the file's order) and the predicted ``ahead``."""

    levels: tuple[int, ...]
    ahead: tuple[bool, ...]

    def holds(self, outcome: StreamOutcome) -> bool:
        """The predicted gap, merged inside the section, the ego safe."""
        return bool(outcome.safe and outcome.merged_inside and tuple(outcome.ahead) == self.ahead)


def mix_claims(config: StreamConfig) -> tuple[StreamClaim, ...]:
    """Every assignment of levels 1 and 2 to the humans, with :func:`predicted_ahead`."""
    positions = tuple(h.x for h in config.initial.humans)
    ego_x, separation = config.initial.ego.x, config.safety.separation
    return tuple(StreamClaim(levels, predicted_ahead(levels, positions, ego_x, separation))
                 for levels in itertools.product((1, 2), repeat=config.n_humans))


# -- seeded starts (the campaigns') ----------------------------------------------------------------
@dataclass(frozen=True)
class StreamStarts(StartDistribution):
    """The merging scenario's start distribution
    (:class:`~chmpc.scenarios.merging.MergingStarts`) for the ego (right lane) and the first
    human (left lane, ``human_offset`` from the ego), each further human ``spacing`` m behind the
    one before (at least the safe gap, so the humans start apart): positions on the 0.5 m grid,
    speeds those the car can brake to 0 from, drawn in this order (the ego's x and speed, then
    per human its offset or spacing and its speed). A further human's (spacing, speed) is drawn
    again until it can stop the safe gap behind where the human ahead of it could stop (least
    stopping distances): the premise of the humans' following rule
    (:func:`chmpc.scenarios.paired.follow_action`), so that a start does not already doom two
    humans to close in (any spacing at the lowest speed passes, so the redraws end). The last human
    of M starts ego_x + human_offset - (M - 1) spacing (lower ends), which must lie on the
    modelled road (M <= 4 with the defaults and the file's x_min = -60 m); a game with more is
    refused before any draw (:meth:`check_room`)."""

    scenario: ClassVar[str] = NAME
    ego_x: tuple[float, float] = (-4.0, 4.0)
    human_offset: tuple[float, float] = (-6.0, 6.0)
    spacing: tuple[float, float] = (10.0, 14.0)
    ego_speed: tuple[int, int] = (6, 10)
    human_speed: tuple[int, int] = (6, 10)

    def sample(self, rng: np.random.Generator, scenario: Any) -> FloatArray:
        """A joint start row of ``scenario`` (a :class:`StreamGame`) drawn with ``rng``."""
        game: StreamGame = scenario
        self.check_room(game)
        ego, human = game.pair.cars
        right, left = game.pair.highway.lane_centres
        x0 = draw_position(rng, *self.ego_x)
        row = [x0, right, draw_speed(rng, *self.ego_speed, ego)]
        stop = stopping_distances(human)
        x = v = 0.0
        for j in range(game.n_agents):
            if j == 0:
                x, v = x0 + draw_position(rng, *self.human_offset), draw_speed(rng, *self.human_speed, human)
            else:
                x, v = self._follower(rng, human, stop, x, v, game.separation)
            row += [x, left, v]
        state = np.array(row)
        self.check_on_road(game, state)
        return state

    def _follower(self, rng: np.random.Generator, human: Any, stop: dict[float, float], x_ahead: float,
                  v_ahead: float, separation: float) -> tuple[float, float]:
        """A further human's (x, v): spacing and speed drawn until it can stop ``separation``
        behind where the human ahead (at x_ahead, v_ahead) could stop (class docstring)."""
        for _ in range(10_000):
            x = x_ahead - draw_position(rng, *self.spacing)
            v = draw_speed(rng, *self.human_speed, human)
            if x + stop.get(float(v), np.inf) <= x_ahead + stop.get(float(v_ahead), np.inf) - separation:
                return x, v
        raise ConfigError("starts.stream.spacing", "no spacing and speed lets a human stop the safe gap behind "
                                                   "the one ahead: widen the spacing or lower the speeds")

    def max_humans(self, scenario: Any) -> int:
        """The most humans a start can place on the modelled road: the largest M <= MAX_AGENTS
        with ego_x + human_offset - (M - 1) spacing (lower ends and the widest spacing) >= x_min."""
        game: StreamGame = scenario
        room = self.ego_x[0] + self.human_offset[0] - game.pair.highway.x_min
        return max(0, min(MAX_AGENTS, 1 + int(room // self.spacing[1]))) if room >= 0 else 0

    def check_room(self, scenario: Any) -> None:
        """ConfigError naming ``starts.stream.spacing`` when ``scenario`` has more humans than
        :meth:`max_humans` places."""
        game: StreamGame = scenario
        if game.n_agents > self.max_humans(game):
            last = self.ego_x[0] + self.human_offset[0] - (game.n_agents - 1) * self.spacing[1]
            raise ConfigError("starts.stream.spacing", f"with {game.n_agents} humans the last may start at x = "
                                                       f"{last:g} m, behind the road's x_min "
                                                       f"{game.pair.highway.x_min:g} m")

    def pair_support(self, scenario: Any, j: int) -> FloatArray:
        """Every pair row (x^0, y^0, v^0, x^j, y^j, v^j) :meth:`sample` can draw for human j (with
        any number of humans >= j), each once: human j at x^0 + offset - s, s a sum of j - 1
        spacing draws (the 0.5 m grid of [(j - 1) lo, (j - 1) hi]); speeds as drawn. A superset
        of the draws: the rows the redraws of :meth:`sample` exclude are kept."""
        game: StreamGame = scenario
        if not (is_int(j) and 1 <= j <= MAX_AGENTS):
            raise ConfigError("j", f"must be a human 1..{MAX_AGENTS}, got {j!r}")
        ego, human = game.pair.cars
        right, left = game.pair.highway.lane_centres
        back = [0.0] if j == 1 else position_values((j - 1) * self.spacing[0], (j - 1) * self.spacing[1])
        rows = {(x0, right, v0, x0 + off - b, left, vj)
                for x0, off, b, v0, vj in itertools.product(
                    position_values(*self.ego_x), position_values(*self.human_offset), back,
                    speed_values(*self.ego_speed, ego), speed_values(*self.human_speed, human))}
        return np.array(sorted(rows))

    def positions_along(self, state: FloatArray) -> tuple[float, ...]:
        s = np.asarray(state, dtype=np.float64).reshape(-1)
        return tuple(float(x) for x in s[0::3])

    def check_on_road(self, scenario: Any, state: FloatArray) -> None:
        """The ego in the right lane, every human in the left lane, all within the modelled road,
        the ego in Omega with every human, the humans the safe gap apart (ConfigError otherwise)."""
        game: StreamGame = scenario
        s = game._row(state)
        hw = game.pair.highway
        xs = s[0::3]
        if not (s[1] == hw.right_lane_y and np.all(s[4::3] == hw.left_lane_y)
                and np.all((hw.x_min <= xs) & (xs <= hw.x_max))):
            raise ConfigError("start", f"{s.tolist()} is not on the road (the ego in the right lane, the humans in "
                                       f"the left lane, x within [{hw.x_min:g}, {hw.x_max:g}])")
        humans = np.sort(s[3::3])
        if not all(game.ego_safe(s)) or np.any(np.diff(humans) < game.separation):
            raise ConfigError("start", f"{s.tolist()} is outside the safe set (a car within {game.separation:g} m)")


def stream_spec(config: StreamConfig) -> MultiSpec:
    """The solver's settings with the file's prior for every human (levels independent a priori)."""
    return shared_prior_spec(config.solver, config.n_humans)


def make(config: StreamConfig) -> tuple[StreamGame, FloatArray]:
    game = StreamGame(config)
    return game, game.initial_state(config.initial)


def load_stream(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> StreamConfig:
    """The stream config from ``path`` (the packaged file by default), ``overrides`` merged over
    its tables, validated (ConfigError naming the dotted key)."""
    table = load_table(CONFIG_FILE if path is None else Path(path))
    if overrides:
        table = merge_tables(table, overrides)
    return build(StreamConfig, table, "")


#: The spacing [m] of the humans :func:`config_with_cars` adds behind the file's last one.
ADDED_SPACING = 12.0


def config_with_cars(config: StreamConfig, cars: int | None) -> StreamConfig:
    """``config`` with ``cars`` humans: the file's first ``cars``, any further ones
    :data:`ADDED_SPACING` behind the last (None: the file's); ConfigError naming ``cars``."""
    if cars is None or cars == config.n_humans:
        return config
    if not is_int(cars) or cars < 1:
        raise ConfigError("cars", f"must be an integer >= 1, got {cars!r}")
    humans = [{"x": h.x, "lane": h.lane, "speed": h.speed} for h in config.initial.humans[:cars]]
    while len(humans) < cars:
        humans.append({"x": humans[-1]["x"] - ADDED_SPACING, "lane": "left", "speed": humans[-1]["speed"]})
    try:
        return load_stream(overrides={"initial": {"humans": humans}})
    except ConfigError as err:
        raise ConfigError("cars", f"{cars} cars: {err.field}: {err.problem}") from None


def predicted_at_start(game: StreamGame, levels: tuple[HumanKind, ...], x0: FloatArray) -> tuple[bool, ...] | None:
    """:func:`predicted_ahead` of a joint start row; None when a car is :data:`IDM` (the paper's
    logic predicts nothing for a car outside the model set)."""
    if IDM in levels:
        return None
    s = np.asarray(x0, dtype=np.float64).reshape(-1)
    return predicted_ahead(tuple(levels), tuple(float(x) for x in s[3::3]), float(s[0]), game.separation)


DEFINITION = MultiScenarioDef(
    name=NAME, config_class=StreamConfig, config_file=CONFIG_FILE, make=make, spec=stream_spec,
    mixes=mix_claims, check_kinds=check_kinds, done=stream_done, human_actions=human_actions,
    outcome=stream_outcome, starts=StreamStarts(), predicted=predicted_at_start,
    order=lambda o: tuple(o.ahead), completed=lambda o: o.merge_step if o.merged_inside else None,
    claim_done=lambda o: o.merged_inside,  # the paper's merging claims: inside the section
    with_cars=lambda cars: config_with_cars(load_stream(), cars), allows_idm=True)

