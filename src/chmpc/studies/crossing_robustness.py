"""The level mixes over a grid of starts around the file's: does each predicted order hold?

At the crossing (:class:`CrossingGrid`, below) and in the stream (:class:`StreamGrid`: the
first human offset from the ego, the others spaced behind, all cars at one speed; a run holds
there when the gap is the predicted one, the ego safe, the merge inside the section).

The two-player robustness grid (:mod:`chmpc.studies.robustness`) for the crossing with M human
cars. A :class:`CrossingGrid` places the ego ``ego_distances`` m before the conflict point, the
first human of each approach ``offsets`` m nearer (+) or farther (-) to its conflict point than
the ego is (on the lattice, :func:`~chmpc.scenarios.crossing.lane_lead`), each further
human of an approach ``spacing`` m behind the one before, every car at each of ``speeds`` (all cars the same); the
file's start is one of the grid's points with the defaults. Every mix of levels 1 and 2 runs
from every start (:func:`chmpc.studies.crossing.run_mix`, the CH ego, one seed), and is checked
for the paper's logic per human (:func:`chmpc.scenarios.crossing.predicted_ego_first`: the ego
goes before a level-1 car and yields to a level-2 car, a car behind one it goes before passed
too), the ego safe throughout, and the humans kept apart. The models are built once and shared
by every start (only the start changes).

Where a claim applies (as :mod:`chmpc.studies.claims` asks it of the two-player scenarios): the
claim about human j applies at a start and mix when the ego that knows every level (the
oracle ego of :mod:`chmpc.studies.crossing_egos`, same seed) goes before or after j differently
once j alone is the other level: j's level then decides the order with j, which is what the
paper's logic predicts from. Elsewhere the order follows from the start and the other cars.

    >>> rows = run_crossing_grid(load_crossing(), CrossingGrid())
    >>> print(grid_markdown(rows))
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.engine.multi import PairwiseModels
from chmpc.scenarios.crossing import (
    CrossingConfig,
    CrossingGame,
    CrossingStart,
    CrossingStarts,
    HumanStart,
    lane_lead,
)
from chmpc.scenarios.config import RoadStart
from chmpc.scenarios.stream import NAME as STREAM
from chmpc.scenarios.stream import StreamConfig, StreamGame, StreamStarts
from chmpc.studies.crossing import definition_of, run_mix


@dataclass(frozen=True)
class CrossingGrid:
    """The starts of the module docstring: every combination of ``ego_distances`` [m] x
    ``offsets`` [m] x ``speeds`` [m/s], humans ``spacing`` [m] apart."""

    ego_distances: tuple[float, ...] = (20.0, 25.0, 30.0)
    offsets: tuple[float, ...] = (-2.0, 0.0, 2.0)
    speeds: tuple[int, ...] = (6, 8)
    spacing: float = 12.0

    def __post_init__(self) -> None:
        for name in ("ego_distances", "offsets", "speeds"):
            values = getattr(self, name)
            if not (isinstance(values, tuple) and values and all(np.isfinite(v) for v in values)):
                raise ConfigError(name, f"must be a non-empty tuple of finite numbers, got {values!r}")
        if any(d <= 0 for d in self.ego_distances):
            raise ConfigError("ego_distances", f"must be > 0 (before the crossing), got {self.ego_distances!r}")
        if not (np.isfinite(self.spacing) and self.spacing > 0):
            raise ConfigError("spacing", f"must be a finite number > 0, got {self.spacing!r}")

    @property
    def n_starts(self) -> int:
        """How many starts :meth:`starts` gives."""
        return len(self.ego_distances) * len(self.offsets) * len(self.speeds)

    def starts(self, game: CrossingGame) -> list[FloatArray]:
        """The joint start rows, each checked on the roads and in the safe set
        (:meth:`~chmpc.scenarios.crossing.CrossingStarts.check_on_road`; ConfigError naming ``start``)."""
        rows = []
        for d, off, v in itertools.product(self.ego_distances, self.offsets, self.speeds):
            queue = [game.roads[:j].count(r) for j, r in enumerate(game.roads)]  # cars ahead on its approach
            humans = tuple(HumanStart(-(d - off) - lane_lead(c) - q * self.spacing, v, r)
                           for q, r, c in zip(queue, game.roads, game.lanes))
            state = game.initial_state(CrossingStart(RoadStart(-d, v), humans))
            CrossingStarts().check_on_road(game, state)
            rows.append(state)
        return rows


@dataclass(frozen=True)
class StreamGrid:
    """The stream's grid of starts: the ego at x = 0 in the right lane, the first human
    ``offsets`` m ahead (+) or behind (-) it in the left lane, each further human ``spacing`` m
    behind the one before, every car at each of ``speeds`` (all cars the same); the file's start
    is one of the grid's points with the defaults."""

    offsets: tuple[float, ...] = (-4.0, 0.0, 4.0)
    speeds: tuple[int, ...] = (6, 8, 10)
    spacing: float = 12.0

    def __post_init__(self) -> None:
        if not (isinstance(self.offsets, tuple) and self.offsets and all(np.isfinite(v) for v in self.offsets)):
            raise ConfigError("offsets", f"must be a non-empty tuple of finite numbers, got {self.offsets!r}")
        if not (isinstance(self.speeds, tuple) and self.speeds):
            raise ConfigError("speeds", f"must be a non-empty tuple of speeds, got {self.speeds!r}")
        if not (np.isfinite(self.spacing) and self.spacing > 0):
            raise ConfigError("spacing", f"must be a finite number > 0, got {self.spacing!r}")

    @property
    def n_starts(self) -> int:
        return len(self.offsets) * len(self.speeds)

    def starts(self, game: StreamGame) -> list[FloatArray]:
        """The joint start rows, each checked on the road and in the safe set
        (:meth:`~chmpc.scenarios.stream.StreamStarts.check_on_road`; ConfigError naming ``start``)."""
        rows = []
        hw = game.pair.highway
        for off, v in itertools.product(self.offsets, self.speeds):
            row = [0.0, hw.right_lane_y, float(v)]
            for j in range(game.n_agents):
                row += [off - j * self.spacing, hw.left_lane_y, float(v)]
            state = np.array(row)
            StreamStarts().check_on_road(game, state)
            rows.append(state)
        return rows


@dataclass(frozen=True)
class GridRun:
    """One mix from one start: the levels, the start, the predicted order and what happened;
    ``applies[j]``: whether the claim about human j applies at this start (module docstring;
    () when not asked)."""

    levels: tuple[int, ...]
    start: tuple[float, ...]
    predicted: tuple[bool, ...]
    ego_first: tuple[bool | None, ...]
    safe: bool
    human_collisions: int
    applies: tuple[bool, ...] = ()
    done: bool = True

    @property
    def order_holds(self) -> bool:
        return tuple(self.ego_first) == self.predicted

    @property
    def holds(self) -> bool:
        """The predicted order, the ego safe, and (the stream) the merge inside the section."""
        return self.order_holds and self.safe and self.done


def run_crossing_grid(config: CrossingConfig | StreamConfig, grid: CrossingGrid | StreamGrid | None = None,
                      seed: int = 0, models: PairwiseModels | None = None,
                      progress: Callable[[GridRun], None] | None = None, applies: bool = False) -> list[GridRun]:
    """Every mix of levels 1 and 2 from every start of ``grid`` (module docstring; the
    scenario's grid by default: :class:`CrossingGrid` or :class:`StreamGrid`); with ``applies``,
    also the oracle ego on every mix, for where each claim applies."""
    scenario = definition_of(config)
    grid = grid or (StreamGrid() if scenario.name == STREAM else CrossingGrid())
    game, _ = scenario.make(config)
    models = models or PairwiseModels(game, scenario.spec(config))
    out = []
    for x0 in grid.starts(game):
        mixes = list(itertools.product((1, 2), repeat=game.n_agents))
        oracle = {mix: scenario.order(run_mix(config, mix, seed, models, x0=x0, ego="oracle").outcome)
                  for mix in mixes} if applies else {}
        for levels in mixes:
            run = run_mix(config, levels, seed, models, x0=x0)
            where = claim_applies(oracle, levels) if applies else ()
            result = GridRun(levels, tuple(float(v) for v in x0), scenario.predicted(game, levels, x0),
                             scenario.order(run.outcome), bool(run.outcome.safe), run.outcome.n_human_collisions,
                             where, bool(scenario.claim_done(run.outcome)))
            out.append(result)
            if progress is not None:
                progress(result)
    return out


def claim_applies(oracle: dict[tuple[int, ...], tuple[bool | None, ...]], levels: tuple[int, ...]) -> tuple[bool, ...]:
    """Per human j: the ego that knows every level (the oracle) goes before or after j
    differently when j alone is the other level, so j's level decides the order with j."""
    out = []
    for j in range(len(levels)):
        flipped = tuple(3 - k if i == j else k for i, k in enumerate(levels))
        out.append(oracle[levels][j] != oracle[flipped][j])
    return tuple(out)


def grid_markdown(runs: list[GridRun]) -> str:
    """Per mix: the starts, and of them where the predicted order held, the ego stayed safe,
    both held, the human-human violations counted; with the claims' applicability, of the
    (start, human) pairs where the claim about the human applies, those where the ego's order
    with that human was the predicted one."""
    asked = any(r.applies for r in runs)
    head = "| mix | starts | predicted order | no collision | both | human-human violations |"
    lines = [head + (" order where it applies (start x human) |" if asked else ""),
             "|---|---|---|---|---|---|" + ("---|" if asked else "")]
    for levels in dict.fromkeys(r.levels for r in runs):
        rs = [r for r in runs if r.levels == levels]
        n = len(rs)
        line = (f"| {'-'.join(map(str, levels))} | {n} | {sum(r.order_holds for r in rs)}/{n} | "
                f"{sum(r.safe for r in rs)}/{n} | {sum(r.holds for r in rs)}/{n} | "
                f"{sum(r.human_collisions for r in rs)} |")
        if asked:
            pairs = [(r, j) for r in rs for j, a in enumerate(r.applies) if a]
            held = sum(r.ego_first[j] == r.predicted[j] for r, j in pairs)
            line += f" {held}/{len(pairs)} |"
        lines.append(line)
    return "\n".join(lines)


__all__ = ("CrossingGrid", "GridRun", "claim_applies", "grid_markdown", "run_crossing_grid")
