"""How each road is drawn: the :class:`RoadDrawer` protocol and the paper's three drawers.

A drawer is everything the pictures ask of a road, so :mod:`chmpc.viz.scene` and
:mod:`chmpc.viz.animate` never look at a road's type:

- ``layout``: ``"square"`` (a compact road seen whole in a square window: one row of
  snapshots per trace, step labels in the panel's corner, a fixed camera) or ``"strip"``
  (a long road along x: one column of thin panels per trace, step labels beside the road,
  a window that follows the cars when the episode is longer than the widest view);
- ``headings()``: the road headings [rad] of (ego, human);
- ``along_axes()``: per car, the index (0 = x, 1 = y) of the coordinate its speed is measured
  along, so that car i's position along its road in a state row (x1, y1, v1, x2, y2, v2) is
  ``row[3 * i + along_axes()[i]]``;
- ``draw(ax)``: the road to scale (asphalt, edges, lane markings) below the cars;
- ``view(positions, margin, max_span)``: the (xlim, ylim) showing the given car positions;
- ``label_spot(pose)``: where a car's step label goes, ``(x, y, ha, va)``;
- ``yticks()``: the y ticks of a panel (None: matplotlib's own).

A scenario names its drawer in its definition (``ScenarioDef.road_drawer``, a
``"module:attribute"`` path called with the road geometry); :func:`drawer_for` resolves it.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Protocol, get_args

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle

from chmpc.core.errors import ConfigError
from chmpc.scenarios.road import CAR_LENGTH, Highway, Intersection, MergingRoad

if TYPE_CHECKING:
    from chmpc.scenarios.registry import Scenario

Layout = Literal["square", "strip"]
LAYOUTS: tuple[str, ...] = get_args(Layout)
#: (xlim, ylim) of a view [m].
Limits = tuple[tuple[float, float], tuple[float, float]]

#: Widest strip window [m] before a panel follows its cars instead of showing all steps.
MAX_SPAN = 220.0
#: Road shown beyond the outermost car [m] (past half a car length).
VIEW_MARGIN = 6.0
ASPHALT = "#ececec"
EDGE_COLOR = "#222222"
MARKING_COLOR = "#444444"
#: The merge section's lane marking (the paper: "the grey-dashed lane marking").
MERGE_MARKING_COLOR = "#9a9a9a"
#: Lane-marking dashes to scale [m]: dash length and period (dash + gap).
DASH, DASH_PERIOD = 3.0, 12.0
MERGE_DASH, MERGE_DASH_PERIOD = 3.0, 6.0
#: Drawing order: the road, then its markings, below the cars (drawn from z = 3 up).
ROAD_ZORDER, MARKING_ZORDER = 0, 1


class RoadDrawer(Protocol):
    """What the pictures need from a road (module docstring)."""

    @property
    def layout(self) -> Layout:
        """``"square"`` or ``"strip"``: how snapshots, labels and the GIF camera are arranged."""

    def headings(self) -> tuple[float, float]:
        """Road headings [rad] of (ego, human)."""

    def along_axes(self) -> tuple[int, int]:
        """Per car, the coordinate (0 = x, 1 = y) its speed is measured along."""

    def draw(self, ax: Axes) -> None:
        """Draw the road to scale into ``ax``."""

    def view(self, positions: np.ndarray, margin: float, max_span: float) -> Limits:
        """(xlim, ylim) showing car positions ((n, 2) array of x, y, n >= 1) and their road."""

    def label_spot(self, pose: np.ndarray) -> tuple[float, float, str, str]:
        """(x, y, ha, va) of the step label of a car at pose (x, y, heading)."""

    def yticks(self) -> tuple[float, ...] | None:
        """The y ticks of a panel, or None for matplotlib's own."""


#: The members of :class:`RoadDrawer`.
DRAWER_MEMBERS = ("layout", "headings", "along_axes", "draw", "view", "label_spot", "yticks")


def missing_members(drawer: Any) -> list[str]:
    """The members of :class:`RoadDrawer` that ``drawer`` lacks."""
    return [name for name in DRAWER_MEMBERS if not hasattr(drawer, name)]


def require_drawer(drawer: Any) -> RoadDrawer:
    """``drawer`` itself if it has every member of :class:`RoadDrawer` and a known layout;
    TypeError naming what is missing."""
    missing = missing_members(drawer)
    if missing:
        raise TypeError(f"a road drawer (chmpc.viz.roads.RoadDrawer) is needed, got {type(drawer).__name__} "
                        f"without {', '.join(missing)}; build one with drawer_for(scenario)")
    if drawer.layout not in LAYOUTS:
        raise ConfigError("road_drawer.layout", f"must be one of {list(LAYOUTS)}, got {drawer.layout!r}")
    return drawer


# -- resolving a scenario's drawer ---------------------------------------------------------
def resolve_drawer(path: str) -> Any:
    """The object named by a ``"module:attribute"`` path (the attribute may be dotted)."""
    module_name, sep, attribute = path.partition(":")
    if not sep or not module_name or not attribute:
        raise ConfigError("scenario.road_drawer", f"must be 'module:attribute', got {path!r}")
    try:
        target: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise ConfigError("scenario.road_drawer", f"cannot import module {module_name!r}: {err}") from None
    for part in attribute.split("."):
        if not hasattr(target, part):
            raise ConfigError("scenario.road_drawer", f"{module_name!r} has no attribute {attribute!r}")
        target = getattr(target, part)
    if not callable(target):
        raise ConfigError("scenario.road_drawer", f"{path!r} is a {type(target).__name__}, not callable")
    return target


def drawer_for(scenario: Scenario) -> RoadDrawer:
    """The drawer a scenario's definition names, built from its road geometry."""
    path = scenario.definition.road_drawer
    build = resolve_drawer(path)
    try:
        drawer = build(scenario.road)
    except TypeError as err:   # a callable that does not take one road geometry
        raise ConfigError("scenario.road_drawer",
                          f"{path!r} cannot be built from a {type(scenario.road).__name__}: {err}") from None
    missing = missing_members(drawer)
    if missing:
        raise ConfigError("scenario.road_drawer", f"{path!r} built a {type(drawer).__name__}, not a road drawer "
                                                  f"(it lacks {', '.join(missing)})")
    return require_drawer(drawer)


# -- drawing helpers -----------------------------------------------------------------------
def dashed_segments(near: float, far: float, at: float, dash: float, period: float,
                    vertical: bool = False) -> list[list[tuple[float, float]]]:
    """Dashes to scale from ``near`` towards ``far`` (either direction), starting with half a gap.

    The line runs along x at height ``at``, or along y at abscissa ``at`` if ``vertical``.
    """
    sign = 1.0 if far >= near else -1.0
    length = abs(far - near)
    segs = []
    start = 0.5 * (period - dash)
    while start < length:
        a, b = near + sign * start, near + sign * min(start + dash, length)
        segs.append([(at, a), (at, b)] if vertical else [(a, at), (b, at)])
        start += period
    return segs


def solid_line(ax: Axes, xs: Sequence[float], ys: Sequence[float], color: str = EDGE_COLOR,
               lw: float = 1.2) -> None:
    ax.add_line(Line2D(xs, ys, color=color, linewidth=lw, solid_capstyle="butt", zorder=MARKING_ZORDER))


def dashed_lines(ax: Axes, segs: list, color: str = MARKING_COLOR, lw: float = 1.0) -> None:
    if segs:
        ax.add_collection(LineCollection(segs, colors=color, linewidths=lw, capstyle="butt",
                                         zorder=MARKING_ZORDER))


def asphalt(ax: Axes, xy: tuple[float, float], width: float, height: float) -> None:
    ax.add_patch(Rectangle(xy, width, height, facecolor=ASPHALT, edgecolor="none", zorder=ROAD_ZORDER))


# -- the intersection ----------------------------------------------------------------------
@dataclass(frozen=True)
class IntersectionDrawer:
    """Two crossing two-lane roads: the ego heads east, the human north; a square view."""

    road: Intersection
    layout: ClassVar[Layout] = "square"

    def headings(self) -> tuple[float, float]:
        ego, human = self.road.ego_heading, self.road.human_heading
        return (math.atan2(ego[1], ego[0]), math.atan2(human[1], human[0]))

    def along_axes(self) -> tuple[int, int]:
        return (0, 1)

    def draw(self, ax: Axes) -> None:
        cx, cy = self.road.centre
        hw, a = self.road.road_half_width, self.road.approach
        asphalt(ax, (cx - a, cy - hw), 2 * a, 2 * hw)
        asphalt(ax, (cx - hw, cy - a), 2 * hw, 2 * a)
        for near, far in ((cx - hw, cx - a), (cx + hw, cx + a)):    # east-west arms, from the box out
            for y in (cy - hw, cy + hw):
                solid_line(ax, [near, far], [y, y])
            dashed_lines(ax, dashed_segments(near, far, cy, DASH, DASH_PERIOD))
        for near, far in ((cy - hw, cy - a), (cy + hw, cy + a)):    # north-south arms
            for x in (cx - hw, cx + hw):
                solid_line(ax, [x, x], [near, far])
            dashed_lines(ax, dashed_segments(near, far, cx, DASH, DASH_PERIOD, vertical=True))
        # Stop lines across each approaching lane (right-hand traffic).
        for xs, ys in (([cx - hw, cx - hw], [cy - hw, cy]), ([cx + hw, cx + hw], [cy, cy + hw]),
                       ([cx, cx + hw], [cy - hw, cy - hw]), ([cx - hw, cx], [cy + hw, cy + hw])):
            solid_line(ax, xs, ys, color=MARKING_COLOR, lw=2.0)

    def view(self, positions: np.ndarray, margin: float, max_span: float) -> Limits:
        """A square around the crossing reaching the farthest car (at most ``approach``,
        unless a car is past it); ``max_span`` does not apply."""
        cx, cy = self.road.centre
        far = float(np.max(np.abs(positions - [cx, cy])))
        reach, tight = 0.5 * CAR_LENGTH + margin, 0.5 * CAR_LENGTH + 1.0
        half = max(min(max(far + reach, 2 * self.road.road_half_width + 8.0), self.road.approach), far + tight)
        return (cx - half, cx + half), (cy - half, cy + half)

    def label_spot(self, pose: np.ndarray) -> tuple[float, float, str, str]:
        """Just off the road beside the car: below the south edge for an east-west car,
        right of the east edge for a north-south one."""
        x, y, h = pose
        cx, cy = self.road.centre
        hw, gap = self.road.road_half_width, 0.5
        if abs(math.cos(h)) >= abs(math.sin(h)):
            return x, cy - hw - gap, "center", "top"
        return cx + hw + gap, y, "left", "center"

    def yticks(self) -> tuple[float, ...] | None:
        return None


# -- highways ------------------------------------------------------------------------------
def strip_view(highway: Highway, positions: np.ndarray, margin: float, max_span: float,
               keep: tuple[float, float] | None = None) -> Limits:
    """The cars with a margin (and the x range ``keep``), clipped to the road's extent but
    never cutting off a car; wider than ``max_span`` it is narrowed to ``max_span`` around
    the cars' middle. The full road width shows, with a little room on either side."""
    reach, tight = 0.5 * CAR_LENGTH + margin, 0.5 * CAR_LENGTH + 1.0
    first, last = float(positions[:, 0].min()), float(positions[:, 0].max())
    lo, hi = first - reach, last + reach
    if keep is not None:
        lo, hi = min(lo, keep[0]), max(hi, keep[1])
    lo = min(max(lo, highway.x_min - 2.0), first - tight)
    hi = max(min(hi, highway.x_max + 2.0), last + tight)
    if hi - lo > max_span:
        mid = 0.5 * (first + last)
        lo, hi = mid - 0.5 * max_span, mid + 0.5 * max_span
    pad = 1.8
    return (lo, hi), (-pad, 2 * highway.lane_width + pad)


def beside_highway(highway: Highway, pose: np.ndarray) -> tuple[float, float, str, str]:
    """Below the road for a car in the right lane, above it for one in the left lane."""
    x, y, _ = pose
    w, gap = highway.lane_width, 0.5
    if y < w:
        return x, -gap, "center", "top"
    return x, 2 * w + gap, "center", "bottom"


@dataclass(frozen=True)
class HighwayDrawer:
    """A straight two-lane highway along x, both cars heading east; a strip view."""

    road: Highway
    layout: ClassVar[Layout] = "strip"

    def headings(self) -> tuple[float, float]:
        return (0.0, 0.0)

    def along_axes(self) -> tuple[int, int]:
        return (0, 0)

    def draw(self, ax: Axes) -> None:
        w, x0, x1 = self.road.lane_width, self.road.x_min, self.road.x_max
        asphalt(ax, (x0, 0.0), x1 - x0, 2 * w)
        solid_line(ax, [x0, x1], [0.0, 0.0])
        solid_line(ax, [x0, x1], [2 * w, 2 * w])
        dashed_lines(ax, dashed_segments(x0, x1, w, DASH, DASH_PERIOD))

    def view(self, positions: np.ndarray, margin: float, max_span: float) -> Limits:
        return strip_view(self.road, positions, margin, max_span)

    def label_spot(self, pose: np.ndarray) -> tuple[float, float, str, str]:
        return beside_highway(self.road, pose)

    def yticks(self) -> tuple[float, ...] | None:
        w = self.road.lane_width
        return (0.0, w, 2 * w)


@dataclass(frozen=True)
class MergingDrawer:
    """The highway whose right lane ends at the merge section (drawn grey-dashed, as in the
    paper's Fig. 3); the view always holds the whole section."""

    road: MergingRoad
    layout: ClassVar[Layout] = "strip"

    @property
    def highway(self) -> HighwayDrawer:
        return HighwayDrawer(self.road.highway)

    def headings(self) -> tuple[float, float]:
        return self.highway.headings()

    def along_axes(self) -> tuple[int, int]:
        return self.highway.along_axes()

    def draw(self, ax: Axes) -> None:
        hw, sec = self.road.highway, self.road.section
        w, x0, x1 = hw.lane_width, hw.x_min, hw.x_max
        xs, xe = sec.x_start, sec.x_end
        asphalt(ax, (x0, w), x1 - x0, w)
        asphalt(ax, (x0, 0.0), xe - x0, w)
        solid_line(ax, [x0, x1], [2 * w, 2 * w])                      # left edge
        solid_line(ax, [x0, xe, xe], [0.0, 0.0, w])                   # right edge, closed where the lane ends
        solid_line(ax, [x0, xs], [w, w], color=MARKING_COLOR, lw=1.0)  # no lane change before the section
        dashed_lines(ax, dashed_segments(xs, xe, w, MERGE_DASH, MERGE_DASH_PERIOD), color=MERGE_MARKING_COLOR,
                     lw=1.6)
        solid_line(ax, [xe, x1], [w, w])                              # the right edge once the lane has ended

    def view(self, positions: np.ndarray, margin: float, max_span: float) -> Limits:
        sec = self.road.section
        return strip_view(self.road.highway, positions, margin, max_span,
                          keep=(sec.x_start - margin, sec.x_end + margin))

    def label_spot(self, pose: np.ndarray) -> tuple[float, float, str, str]:
        return self.highway.label_spot(pose)

    def yticks(self) -> tuple[float, ...] | None:
        return self.highway.yticks()
