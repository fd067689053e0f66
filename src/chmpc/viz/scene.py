"""Paper-like snapshots of a driving episode (the paper's Figs. 1-3), drawn to scale.

The road comes from :mod:`chmpc.scenarios.road` (Intersection, Highway or MergingRoad) and the
cars from a :class:`chmpc.core.trace.Trace`, whose state rows are (x1, y1, v1, x2, y2, v2): each
car's world position [m] (taken as the centre of the car) and its speed [m/s] along its own
road's heading; car 1 is the automated ego (blue), car 2 the human driver (red). At the
intersection the ego heads east and the human north; on the highway both head east (+x).

Everything here uses :class:`matplotlib.figure.Figure` directly (no pyplot, no global state),
so it is headless and thread-agnostic. Axes always have an equal aspect ratio: one metre is
the same length along x and y, lane markings are dashed to scale (3 m dashes every 12 m).

Each car is drawn as a body (gid ``"car:ego:t<k>"`` / ``"car:human:t<k>"``) and a windshield
at its front (gid ``"windshield:..."``), so the heading can be read off the picture; every
snapshot carries a text label with its step, ``t = k``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon, Rectangle

from chmpc.scenarios.road import CAR_LENGTH, Highway, Intersection, MergingRoad
from chmpc.core.trace import Trace

Road = Intersection | Highway | MergingRoad

#: Drawn car size [m]: the paper's l_car and a typical width.
CAR_WIDTH = 2.0
#: Colours of the automated ego car and of the human-driven car (the paper's blue and red).
EGO_COLOR = "#1f4fbf"
HUMAN_COLOR = "#d62728"
ASPHALT = "#ececec"
EDGE_COLOR = "#222222"
MARKING_COLOR = "#444444"
#: The merge section's lane marking (the paper: "the grey-dashed lane marking").
MERGE_MARKING_COLOR = "#9a9a9a"
#: Lane-marking dashes to scale [m]: dash length and period (dash + gap).
DASH, DASH_PERIOD = 3.0, 12.0
MERGE_DASH, MERGE_DASH_PERIOD = 3.0, 6.0
#: Widest highway window [m] before a panel follows its cars instead of showing all steps.
MAX_SPAN = 220.0
#: Snapshots drawn by default.
DEFAULT_SNAPSHOTS = 4

_Z_ROAD, _Z_MARK, _Z_CAR, _Z_GLASS, _Z_TEXT = 0, 1, 3, 4, 6


# -- inputs --------------------------------------------------------------------------------
def road_kind(road: Road) -> str:
    """``"intersection"``, ``"highway"`` or ``"merging"``; TypeError for anything else."""
    if isinstance(road, Intersection):
        return "intersection"
    if isinstance(road, MergingRoad):
        return "merging"
    if isinstance(road, Highway):
        return "highway"
    raise TypeError(f"road must be an Intersection, Highway or MergingRoad, got {type(road).__name__}")


def _highway(road: Road) -> Highway:
    return road.highway if isinstance(road, MergingRoad) else road  # type: ignore[return-value]


def _lane_width(road: Road) -> float:
    return road.lane_width if isinstance(road, Intersection) else _highway(road).lane_width


def state_array(trace: Trace) -> np.ndarray:
    """The trace's states as a (T + 1, 6) float array; ValueError if rows are not 6 long."""
    arr = np.asarray(trace.states, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise ValueError(f"a driving state row is (x1, y1, v1, x2, y2, v2), got shape {arr.shape}")
    return arr


def headings(road: Road) -> tuple[float, float]:
    """Road headings [rad] of (ego, human): east/north at the intersection, east on highways."""
    if isinstance(road, Intersection):
        return (math.atan2(road.ego_heading[1], road.ego_heading[0]),
                math.atan2(road.human_heading[1], road.human_heading[0]))
    road_kind(road)
    return (0.0, 0.0)


def _along_axis(road: Road) -> tuple[int, int]:
    """Index (0 = x, 1 = y) of the coordinate each car's speed is measured along."""
    return (0, 1) if isinstance(road, Intersection) else (0, 0)


def poses(trace: Trace, road: Road, step: int) -> np.ndarray:
    """(2, 3) array of (x, y, heading) of the ego and the human at a decision step."""
    s = state_array(trace)
    if not 0 <= step < len(s):
        raise ValueError(f"step must be in 0..{len(s) - 1}, got {step}")
    h1, h2 = headings(road)
    row = s[step]
    return np.array([[row[0], row[1], h1], [row[3], row[4], h2]])


def default_steps(trace: Trace, n: int = DEFAULT_SNAPSHOTS) -> tuple[int, ...]:
    """n (or fewer) evenly spaced steps from 0 to T, both ends included."""
    last = len(trace.states) - 1
    if last <= 0:
        return (0,)
    return tuple(sorted({int(round(v)) for v in np.linspace(0, last, min(n, last + 1))}))


def _check_steps(trace: Trace, steps: Sequence[int] | None) -> tuple[int, ...]:
    if steps is None:
        return default_steps(trace)
    out = tuple(int(k) for k in steps)
    last = len(trace.states) - 1
    if not out:
        raise ValueError("steps must not be empty")
    for k in out:
        if not 0 <= k <= last:
            raise ValueError(f"step {k} is outside the trace's steps 0..{last}")
    return out


# -- geometry ------------------------------------------------------------------------------
def _rotate(local: np.ndarray, x: float, y: float, heading: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    return np.column_stack((x + c * local[:, 0] - s * local[:, 1], y + s * local[:, 0] + c * local[:, 1]))


def _rounded_rect(length: float, width: float, radius: float, n: int = 5) -> np.ndarray:
    """Outline of a rectangle centred at 0 with rounded corners, x along the length."""
    hl, hw = length / 2.0, width / 2.0
    r = min(radius, hl, hw)
    pts = []
    for cx, cy, a0 in ((hl - r, hw - r, 0.0), (-hl + r, hw - r, 90.0), (-hl + r, -hw + r, 180.0),
                       (hl - r, -hw + r, 270.0)):
        for a in np.radians(np.linspace(a0, a0 + 90.0, n)):
            pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
    return np.asarray(pts)


_BODY = _rounded_rect(CAR_LENGTH, CAR_WIDTH, 0.45)
#: A windshield: a trapezoid in the front half, narrower towards the front.
_GLASS = np.array([[0.35, 0.80], [1.25, 0.62], [1.25, -0.62], [0.35, -0.80]]) * [CAR_LENGTH / 5.0, CAR_WIDTH / 2.0]


def car_outline(x: float, y: float, heading: float) -> np.ndarray:
    """Corners (n, 2) of a CAR_LENGTH x CAR_WIDTH car centred at (x, y) pointing along heading."""
    return _rotate(_BODY, x, y, heading)


def car_windshield(x: float, y: float, heading: float) -> np.ndarray:
    return _rotate(_GLASS, x, y, heading)


def add_car(ax: Axes, pose: Sequence[float], who: str, step: int | str, alpha: float = 1.0,
            ) -> tuple[Polygon, Polygon]:
    """Draw one car (``who`` is ``"ego"`` or ``"human"``) at pose (x, y, heading)."""
    color = EGO_COLOR if who == "ego" else HUMAN_COLOR
    x, y, h = (float(v) for v in pose)
    body = Polygon(car_outline(x, y, h), closed=True, facecolor=color, edgecolor="black",
                   linewidth=0.6, alpha=alpha, zorder=_Z_CAR, gid=f"car:{who}:t{step}")
    glass = Polygon(car_windshield(x, y, h), closed=True, facecolor="white", edgecolor="none",
                    alpha=0.75 * alpha, zorder=_Z_GLASS, gid=f"windshield:{who}:t{step}")
    ax.add_patch(body)
    ax.add_patch(glass)
    return body, glass


def car_patches(fig_or_ax: Figure | Axes, who: str | None = None) -> list[Polygon]:
    """The car bodies drawn in a figure or axes (optionally only the ego's or the human's)."""
    axes = fig_or_ax.axes if isinstance(fig_or_ax, Figure) else [fig_or_ax]
    prefix = "car:" if who is None else f"car:{who}:"
    return [p for a in axes for p in a.patches if (p.get_gid() or "").startswith(prefix)]


# -- road ----------------------------------------------------------------------------------
def _segments_dashed(near: float, far: float, at: float, dash: float, period: float,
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


def _solid(ax: Axes, xs: Sequence[float], ys: Sequence[float], color: str = EDGE_COLOR, lw: float = 1.2) -> None:
    ax.add_line(Line2D(xs, ys, color=color, linewidth=lw, solid_capstyle="butt", zorder=_Z_MARK))


def _dashed(ax: Axes, segs: list, color: str = MARKING_COLOR, lw: float = 1.0) -> None:
    if segs:
        ax.add_collection(LineCollection(segs, colors=color, linewidths=lw, capstyle="butt", zorder=_Z_MARK))


def draw_road(ax: Axes, road: Road) -> None:
    """Draw the road to scale: asphalt, edges, lane markings (and the merge section)."""
    kind = road_kind(road)
    if kind == "intersection":
        _draw_intersection(ax, road)  # type: ignore[arg-type]
    else:
        _draw_highway(ax, road, merging=kind == "merging")


def _draw_highway(ax: Axes, road: Road, merging: bool) -> None:
    hw = _highway(road)
    w, x0, x1 = hw.lane_width, hw.x_min, hw.x_max
    if not merging:
        ax.add_patch(Rectangle((x0, 0.0), x1 - x0, 2 * w, facecolor=ASPHALT, edgecolor="none", zorder=_Z_ROAD))
        _solid(ax, [x0, x1], [0.0, 0.0])
        _solid(ax, [x0, x1], [2 * w, 2 * w])
        _dashed(ax, _segments_dashed(x0, x1, w, DASH, DASH_PERIOD))
        return
    sec = road.section  # type: ignore[union-attr]
    xs, xe = sec.x_start, sec.x_end
    ax.add_patch(Rectangle((x0, w), x1 - x0, w, facecolor=ASPHALT, edgecolor="none", zorder=_Z_ROAD))
    ax.add_patch(Rectangle((x0, 0.0), xe - x0, w, facecolor=ASPHALT, edgecolor="none", zorder=_Z_ROAD))
    _solid(ax, [x0, x1], [2 * w, 2 * w])                 # left edge
    _solid(ax, [x0, xe, xe], [0.0, 0.0, w])              # right edge, closed where the lane ends
    _solid(ax, [x0, xs], [w, w], color=MARKING_COLOR, lw=1.0)   # no lane change before the section
    _dashed(ax, _segments_dashed(xs, xe, w, MERGE_DASH, MERGE_DASH_PERIOD), color=MERGE_MARKING_COLOR, lw=1.6)
    _solid(ax, [xe, x1], [w, w])                          # the right edge once the lane has ended


def _draw_intersection(ax: Axes, road: Intersection) -> None:
    cx, cy = road.centre
    hw, a = road.road_half_width, road.approach
    for xy, wd, ht in (((cx - a, cy - hw), 2 * a, 2 * hw), ((cx - hw, cy - a), 2 * hw, 2 * a)):
        ax.add_patch(Rectangle(xy, wd, ht, facecolor=ASPHALT, edgecolor="none", zorder=_Z_ROAD))
    for near, far in ((cx - hw, cx - a), (cx + hw, cx + a)):    # east-west arms, from the box out
        for y in (cy - hw, cy + hw):
            _solid(ax, [near, far], [y, y])
        _dashed(ax, _segments_dashed(near, far, cy, DASH, DASH_PERIOD))
    for near, far in ((cy - hw, cy - a), (cy + hw, cy + a)):    # north-south arms
        for x in (cx - hw, cx + hw):
            _solid(ax, [x, x], [near, far])
        _dashed(ax, _segments_dashed(near, far, cx, DASH, DASH_PERIOD, vertical=True))
    # Stop lines across each approaching lane (right-hand traffic).
    for xs, ys in (([cx - hw, cx - hw], [cy - hw, cy]), ([cx + hw, cx + hw], [cy, cy + hw]),
                   ([cx, cx + hw], [cy - hw, cy - hw]), ([cx - hw, cx], [cy + hw, cy + hw])):
        _solid(ax, xs, ys, color=MARKING_COLOR, lw=2.0)


def road_view(road: Road, positions: np.ndarray, margin: float = 6.0,
              max_span: float = MAX_SPAN) -> tuple[tuple[float, float], tuple[float, float]]:
    """(xlim, ylim) showing the given car positions (an (n, 2) array of x, y) and their road.

    A highway view spans the cars with a margin (and the merge section on a merging road),
    clipped to the road's extent but never cutting off a car; wider than ``max_span`` metres
    it is narrowed to ``max_span`` around the cars' middle. An intersection view is a square
    around the crossing reaching the farthest car (at most ``approach``, unless a car is past it).
    """
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if not len(pos):
        raise ValueError("road_view needs at least one car position")
    reach = 0.5 * CAR_LENGTH + margin
    tight = 0.5 * CAR_LENGTH + 1.0
    if isinstance(road, Intersection):
        cx, cy = road.centre
        far = float(np.max(np.abs(pos - [cx, cy])))
        half = max(min(max(far + reach, 2 * road.road_half_width + 8.0), road.approach), far + tight)
        return (cx - half, cx + half), (cy - half, cy + half)
    hw = _highway(road)
    first, last = float(pos[:, 0].min()), float(pos[:, 0].max())
    lo, hi = first - reach, last + reach
    if isinstance(road, MergingRoad):
        lo, hi = min(lo, road.section.x_start - margin), max(hi, road.section.x_end + margin)
    lo = min(max(lo, hw.x_min - 2.0), first - tight)
    hi = max(min(hi, hw.x_max + 2.0), last + tight)
    if hi - lo > max_span:
        mid = 0.5 * (first + last)
        lo, hi = mid - 0.5 * max_span, mid + 0.5 * max_span
    pad = 1.8
    return (lo, hi), (-pad, 2 * hw.lane_width + pad)


def _setup_axes(ax: Axes, road: Road, xlim: tuple[float, float], ylim: tuple[float, float],
                xlabel: bool = True, ylabel: bool = True) -> None:
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.tick_params(labelsize=7, length=2.5, pad=1.5)
    if not isinstance(road, Intersection):
        w = _highway(road).lane_width
        ax.set_yticks([0.0, w, 2 * w])
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    if xlabel:
        ax.set_xlabel("x [m]", fontsize=7, labelpad=1)
    if ylabel:
        ax.set_ylabel("y [m]", fontsize=7, labelpad=1)


def _legend_handles(trace: Trace | None) -> list[Patch]:
    level = None if trace is None else trace.true_level
    human = "human-driven car" + (f" (level {level})" if level is not None else "")
    return [Patch(facecolor=EGO_COLOR, edgecolor="black", linewidth=0.6, label="automated ego car"),
            Patch(facecolor=HUMAN_COLOR, edgecolor="black", linewidth=0.6, label=human)]


# -- snapshots -----------------------------------------------------------------------------
def _snapshot_positions(trace: Trace, steps: Sequence[int]) -> np.ndarray:
    s = state_array(trace)[list(steps)]
    return np.concatenate([s[:, 0:2], s[:, 3:5]])


def draw_snapshot(ax: Axes, trace: Trace, road: Road, step: int, label: str | None = None,
                  label_outside: bool | None = None) -> None:
    """The road and both cars at one step, labelled ``t = step`` (or ``label``)."""
    draw_road(ax, road)
    p = poses(trace, road, step)
    add_car(ax, p[0], "ego", step)
    add_car(ax, p[1], "human", step)
    text = label if label is not None else f"t = {step}"
    outside = not isinstance(road, Intersection) if label_outside is None else label_outside
    if outside:   # right of a long, thin highway panel, like the paper's (a-k) labels
        ax.text(1.012, 0.5, text, transform=ax.transAxes, ha="left", va="center", fontsize=8, zorder=_Z_TEXT)
    else:         # in the off-road corner of an intersection panel
        ax.text(0.04, 0.96, text, transform=ax.transAxes, ha="left", va="top", fontsize=8, zorder=_Z_TEXT,
                bbox=dict(boxstyle="round,pad=0.25", facecolor="white", edgecolor="#999999", linewidth=0.5))


def _label_spot(road: Road, pose: np.ndarray) -> tuple[float, float, str, str]:
    """Where a car's step label goes: just off the road, beside the car (readable on white)."""
    x, y, h = pose
    gap = 0.5
    if isinstance(road, Intersection):
        cx, cy = road.centre
        hw = road.road_half_width
        if abs(math.cos(h)) >= abs(math.sin(h)):      # east-west car: below the road's south edge
            return x, cy - hw - gap, "center", "top"
        return cx + hw + gap, y, "left", "center"    # north-south car: right of the east edge
    w = _highway(road).lane_width
    if y < w:
        return x, -gap, "center", "top"
    return x, 2 * w + gap, "center", "bottom"


def draw_overlay(ax: Axes, trace: Trace, road: Road, steps: Sequence[int] | None = None,
                 min_alpha: float = 0.25) -> Axes:
    """All the given steps in one axes, earlier steps more transparent, each car labelled ``t=k``.

    A car that has not moved between shown steps (within half a car length) gets one label
    for all of them, ``t=2,3``, instead of overprinted ones.
    """
    steps = _check_steps(trace, steps)
    draw_road(ax, road)
    n = len(steps)
    groups: dict[str, list[tuple[list[int], np.ndarray, float]]] = {"ego": [], "human": []}
    for i, k in enumerate(steps):
        alpha = 1.0 if n == 1 else min_alpha + (1.0 - min_alpha) * i / (n - 1)
        p = poses(trace, road, k)
        for who, pose in (("ego", p[0]), ("human", p[1])):
            add_car(ax, pose, who, k, alpha=alpha)
            g = groups[who]
            if g and float(np.hypot(*(pose[:2] - g[-1][1][:2]))) < 0.5 * CAR_LENGTH:
                g[-1] = (g[-1][0] + [k], pose, alpha)
            else:
                g.append(([k], pose, alpha))
    for who, g in groups.items():
        for ks, pose, alpha in g:
            tx, ty, ha, va = _label_spot(road, pose)
            ax.text(tx, ty, "t=" + ",".join(str(k) for k in ks), ha=ha, va=va, fontsize=6.5,
                    alpha=max(alpha, 0.6), color=EGO_COLOR if who == "ego" else HUMAN_COLOR, zorder=_Z_TEXT)
    xlim, ylim = road_view(road, _snapshot_positions(trace, steps))
    if not isinstance(road, Intersection):
        ylim = (ylim[0] - 1.2, ylim[1] + 1.2)   # room for the labels beside the road
    _setup_axes(ax, road, xlim, ylim)
    return ax


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained", dpi=100)
    FigureCanvasAgg(fig)
    return fig


def draw_panels(traces: Sequence[Trace], road: Road, steps: Sequence[int] | None = None,
                titles: Sequence[str] | None = None, column_width: float | None = None) -> Figure:
    """A paper-like panel of snapshots: one column (highway) or row (intersection) per trace.

    Each snapshot is labelled with its step (``t = k``), and with ``(a-1)``, ``(a-2)``, ...,
    ``(b-1)``, ... when several traces are compared, as in the paper's Figs. 1-3. ``steps``
    applies to every trace (default: :func:`default_steps` of each trace).
    """
    if not traces:
        raise ValueError("traces must not be empty")
    kind = road_kind(road)
    step_sets = [_check_steps(tr, steps) for tr in traces]
    n_snap = max(len(s) for s in step_sets)
    n_tr = len(traces)
    letters = "abcdefghijklmnopqrstuvwxyz"
    if titles is None and n_tr > 1:
        titles = [f"({letters[j]}) " + (f"level-{tr.true_level} human" if tr.true_level is not None else "human")
                  for j, tr in enumerate(traces)]

    shown = np.concatenate([_snapshot_positions(tr, ss) for tr, ss in zip(traces, step_sets)])
    common = road_view(road, shown)        # one window for all panels: one scale, motion visible
    if kind == "intersection":
        xlim, ylim = common
        size = column_width or 2.6
        fig = _new_figure(size * n_snap + 0.3, size * n_tr + 0.7 + (0.25 if titles else 0.0))
        grid = fig.subplots(n_tr, n_snap, squeeze=False, sharex=True, sharey=True)
        for j, (tr, ss) in enumerate(zip(traces, step_sets)):
            for i in range(n_snap):
                ax = grid[j][i]
                if i >= len(ss):
                    ax.set_visible(False)
                    continue
                lab = f"t = {ss[i]}" if n_tr == 1 else f"({letters[j]}-{i + 1})  t = {ss[i]}"
                draw_snapshot(ax, tr, road, ss[i], label=lab)
                _setup_axes(ax, road, xlim, ylim, xlabel=j == n_tr - 1, ylabel=i == 0)
            if titles:
                grid[j][0].set_title(titles[j], loc="left", fontsize=8.5)
    else:
        # A window wider than MAX_SPAN is replaced by one per panel, following its cars.
        per_step = common[0][1] - common[0][0] >= MAX_SPAN - 1e-9
        width = column_width or (7.5 if n_tr == 1 else 5.0)
        (x0, x1), (y0, y1) = common
        panel_h = width * (y1 - y0) / (x1 - x0) + (0.32 if per_step else 0.12)
        fig = _new_figure(width * n_tr + 0.6 * n_tr, panel_h * n_snap + 0.75 + (0.2 if titles else 0.0))
        grid = fig.subplots(n_snap, n_tr, squeeze=False)
        for j, (tr, ss) in enumerate(zip(traces, step_sets)):
            for i in range(n_snap):
                ax = grid[i][j]
                if i >= len(ss):
                    ax.set_visible(False)
                    continue
                xlim, ylim = common
                if per_step:
                    xlim, ylim = road_view(road, _snapshot_positions(tr, [ss[i]]))
                lab = f"t = {ss[i]}" if n_tr == 1 else f"({letters[j]}-{i + 1})\nt = {ss[i]}"
                draw_snapshot(ax, tr, road, ss[i], label=lab)
                last = i == len(ss) - 1
                _setup_axes(ax, road, xlim, ylim, xlabel=last, ylabel=j == 0)
                if not (per_step or last):
                    ax.tick_params(labelbottom=False)
            if titles:
                grid[0][j].set_title(titles[j], loc="left", fontsize=8.5)
    handles = _legend_handles(traces[0] if n_tr == 1 else None)
    fig.legend(handles=handles, loc="outside upper center", ncol=2, fontsize=8, frameon=False)
    return fig


def draw_scene(trace: Trace, road: Road, steps: Sequence[int] | None = None, ax: Axes | None = None,
               layout: str = "panels") -> Figure:
    """Snapshots of one episode, drawn to scale, each labelled with its step ``t = k``.

    With ``ax`` the snapshots are overlaid in that axes (earlier steps more transparent) and
    its figure is returned; otherwise ``layout`` is ``"panels"`` (one panel per step, like the
    paper's (a-1)...(a-4)) or ``"overlay"`` (a new figure with one overlaid axes).
    """
    road_kind(road)
    if ax is not None:
        draw_overlay(ax, trace, road, steps)
        return ax.figure  # type: ignore[return-value]
    if layout == "panels":
        return draw_panels([trace], road, steps)
    if layout != "overlay":
        raise ValueError(f"layout must be 'panels' or 'overlay', got {layout!r}")
    steps = _check_steps(trace, steps)
    xlim, ylim = road_view(road, _snapshot_positions(trace, steps))
    if isinstance(road, Intersection):
        fig = _new_figure(5.0, 5.4)
    else:
        width = 8.0
        fig = _new_figure(width, width * (ylim[1] - ylim[0] + 2.4) / (xlim[1] - xlim[0]) + 0.75)
    ax = fig.add_subplot()
    draw_overlay(ax, trace, road, steps)
    fig.legend(handles=_legend_handles(trace), loc="outside upper center", ncol=2, fontsize=8, frameon=False)
    return fig
