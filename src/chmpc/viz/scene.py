"""Paper-like snapshots of a driving episode (the paper's Figs. 1-3), drawn to scale.

The road is drawn by a :class:`chmpc.viz.roads.RoadDrawer` (built for a scenario with
:func:`chmpc.viz.roads.drawer_for`), the cars come from a :class:`chmpc.core.trace.Trace`,
whose state rows are (x1, y1, v1, x2, y2, v2): each car's world position [m] (taken as the
centre of the car) and its speed [m/s] along its own road's heading; car 1 is the automated
ego (blue), car 2 the human driver (red). Nothing here depends on which road it is: the
drawer gives the headings, the view, where labels go and the layout of the panels.

Everything here uses :class:`matplotlib.figure.Figure` directly (no pyplot, no global state),
so it is headless and thread-agnostic. Axes always have an equal aspect ratio: one metre is
the same length along x and y.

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
from matplotlib.figure import Figure
from matplotlib.patches import Patch, Polygon

from chmpc.core.trace import Trace
from chmpc.scenarios.road import CAR_LENGTH
from chmpc.viz.roads import MAX_SPAN, VIEW_MARGIN, Limits, RoadDrawer, require_drawer

#: Drawn car size [m]: the paper's l_car and a typical width.
CAR_WIDTH = 2.0
#: Colours of the automated ego car and of the human-driven car (the paper's blue and red).
EGO_COLOR = "#1f4fbf"
HUMAN_COLOR = "#d62728"
#: Snapshots drawn by default.
DEFAULT_SNAPSHOTS = 4
#: Extra height [m] above and below a strip overlay for the step labels beside the road.
LABEL_ROOM = 1.2

_Z_CAR, _Z_GLASS, _Z_TEXT = 3, 4, 6


# -- inputs --------------------------------------------------------------------------------
def state_array(trace: Trace) -> np.ndarray:
    """The trace's states as a (T + 1, 6) float array; ValueError if rows are not 6 long."""
    arr = np.asarray(trace.states, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise ValueError(f"a driving state row is (x1, y1, v1, x2, y2, v2), got shape {arr.shape}")
    return arr


def poses(trace: Trace, drawer: RoadDrawer, step: int) -> np.ndarray:
    """(2, 3) array of (x, y, heading) of the ego and the human at a decision step."""
    s = state_array(trace)
    if not 0 <= step < len(s):
        raise ValueError(f"step must be in 0..{len(s) - 1}, got {step}")
    h1, h2 = drawer.headings()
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
            color: str | None = None) -> tuple[Polygon, Polygon]:
    """Draw one car (``who`` is ``"ego"`` or ``"human"``, or a name of its own, in ``color``; by
    default the ego's or the human's colour) at pose (x, y, heading)."""
    color = color or (EGO_COLOR if who == "ego" else HUMAN_COLOR)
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
def road_view(drawer: RoadDrawer, positions: np.ndarray, margin: float = VIEW_MARGIN,
              max_span: float = MAX_SPAN) -> Limits:
    """(xlim, ylim) the drawer shows for the given car positions (an (n, 2) array of x, y)."""
    pos = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
    if not len(pos):
        raise ValueError("road_view needs at least one car position")
    return drawer.view(pos, margin, max_span)


def setup_axes(ax: Axes, drawer: RoadDrawer, xlim: tuple[float, float], ylim: tuple[float, float],
               xlabel: bool = True, ylabel: bool = True) -> None:
    """Limits, equal aspect (one metre is as long along x as along y), small ticks, labels."""
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_aspect("equal", adjustable="box")
    ax.tick_params(labelsize=7, length=2.5, pad=1.5)
    yticks = drawer.yticks()
    if yticks is not None:
        ax.set_yticks(list(yticks))
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    if xlabel:
        ax.set_xlabel("x [m]", fontsize=7, labelpad=1)
    if ylabel:
        ax.set_ylabel("y [m]", fontsize=7, labelpad=1)


def legend_handles(trace: Trace | None) -> list[Patch]:
    """The legend's two entries: the ego car, the human-driven car (with its level if known)."""
    level = None if trace is None else trace.true_level
    human = "human-driven car" + (f" (level {level})" if level is not None else "")
    return [Patch(facecolor=EGO_COLOR, edgecolor="black", linewidth=0.6, label="automated ego car"),
            Patch(facecolor=HUMAN_COLOR, edgecolor="black", linewidth=0.6, label=human)]


# -- snapshots -----------------------------------------------------------------------------
def _snapshot_positions(trace: Trace, steps: Sequence[int]) -> np.ndarray:
    s = state_array(trace)[list(steps)]
    return np.concatenate([s[:, 0:2], s[:, 3:5]])


def draw_snapshot(ax: Axes, trace: Trace, drawer: RoadDrawer, step: int, label: str | None = None,
                  label_outside: bool | None = None) -> None:
    """The road and both cars at one step, labelled ``t = step`` (or ``label``)."""
    drawer.draw(ax)
    p = poses(trace, drawer, step)
    add_car(ax, p[0], "ego", step)
    add_car(ax, p[1], "human", step)
    text = label if label is not None else f"t = {step}"
    outside = drawer.layout == "strip" if label_outside is None else label_outside
    if outside:   # right of a long, thin panel, like the paper's (a-k) labels
        ax.text(1.012, 0.5, text, transform=ax.transAxes, ha="left", va="center", fontsize=8, zorder=_Z_TEXT)
    else:         # in the panel's top-left corner
        ax.text(0.04, 0.96, text, transform=ax.transAxes, ha="left", va="top", fontsize=8, zorder=_Z_TEXT,
                bbox=dict(boxstyle="round,pad=0.25", facecolor="white", edgecolor="#999999", linewidth=0.5))


def draw_overlay(ax: Axes, trace: Trace, drawer: RoadDrawer, steps: Sequence[int] | None = None,
                 min_alpha: float = 0.25) -> Axes:
    """All the given steps in one axes, earlier steps more transparent, each car labelled ``t=k``.

    A car that has not moved between shown steps (within half a car length) gets one label
    for all of them, ``t=2,3``, instead of overprinted ones.
    """
    require_drawer(drawer)
    steps = _check_steps(trace, steps)
    drawer.draw(ax)
    n = len(steps)
    groups: dict[str, list[tuple[list[int], np.ndarray, float]]] = {"ego": [], "human": []}
    for i, k in enumerate(steps):
        alpha = 1.0 if n == 1 else min_alpha + (1.0 - min_alpha) * i / (n - 1)
        p = poses(trace, drawer, k)
        for who, pose in (("ego", p[0]), ("human", p[1])):
            add_car(ax, pose, who, k, alpha=alpha)
            g = groups[who]
            if g and float(np.hypot(*(pose[:2] - g[-1][1][:2]))) < 0.5 * CAR_LENGTH:
                g[-1] = (g[-1][0] + [k], pose, alpha)
            else:
                g.append(([k], pose, alpha))
    for who, g in groups.items():
        for ks, pose, alpha in g:
            tx, ty, ha, va = drawer.label_spot(pose)
            ax.text(tx, ty, "t=" + ",".join(str(k) for k in ks), ha=ha, va=va, fontsize=6.5,
                    alpha=max(alpha, 0.6), color=EGO_COLOR if who == "ego" else HUMAN_COLOR, zorder=_Z_TEXT)
    xlim, ylim = road_view(drawer, _snapshot_positions(trace, steps))
    if drawer.layout == "strip":
        ylim = (ylim[0] - LABEL_ROOM, ylim[1] + LABEL_ROOM)
    setup_axes(ax, drawer, xlim, ylim)
    return ax


def _new_figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained", dpi=100)
    FigureCanvasAgg(fig)
    return fig


_LETTERS = "abcdefghijklmnopqrstuvwxyz"


def draw_panels(traces: Sequence[Trace], drawer: RoadDrawer, steps: Sequence[int] | None = None,
                titles: Sequence[str] | None = None, column_width: float | None = None) -> Figure:
    """A paper-like panel of snapshots: one row (square layout) or column (strip layout) per trace.

    Each snapshot is labelled with its step (``t = k``), and with ``(a-1)``, ``(a-2)``, ...,
    ``(b-1)``, ... when several traces are compared, as in the paper's Figs. 1-3. ``steps``
    applies to every trace (default: :func:`default_steps` of each trace). All panels share
    one window (one scale, the motion visible), except on a strip wider than ``MAX_SPAN``
    metres, where each panel follows its cars.
    """
    if not traces:
        raise ValueError("traces must not be empty")
    require_drawer(drawer)
    step_sets = [_check_steps(tr, steps) for tr in traces]
    if titles is None and len(traces) > 1:
        titles = [f"({_LETTERS[j]}) " + (f"level-{tr.true_level} human" if tr.true_level is not None else "human")
                  for j, tr in enumerate(traces)]
    shown = np.concatenate([_snapshot_positions(tr, ss) for tr, ss in zip(traces, step_sets)])
    common = road_view(drawer, shown)
    if drawer.layout == "square":
        fig = _square_panels(traces, drawer, step_sets, titles, common, column_width)
    else:
        fig = _strip_panels(traces, drawer, step_sets, titles, common, column_width)
    handles = legend_handles(traces[0] if len(traces) == 1 else None)
    fig.legend(handles=handles, loc="outside upper center", ncol=2, fontsize=8, frameon=False)
    return fig



def _square_panels(traces: Sequence[Trace], drawer: RoadDrawer, step_sets: list[tuple[int, ...]],
                   titles: Sequence[str] | None, common: Limits, column_width: float | None) -> Figure:
    """One row of square panels per trace, one column per step, all in the window ``common``."""
    n_snap, n_tr = max(len(s) for s in step_sets), len(traces)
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
            lab = f"t = {ss[i]}" if n_tr == 1 else f"({_LETTERS[j]}-{i + 1})  t = {ss[i]}"
            draw_snapshot(ax, tr, drawer, ss[i], label=lab)
            setup_axes(ax, drawer, xlim, ylim, xlabel=j == n_tr - 1, ylabel=i == 0)
        if titles:
            grid[j][0].set_title(titles[j], loc="left", fontsize=8.5)
    return fig


def _strip_panels(traces: Sequence[Trace], drawer: RoadDrawer, step_sets: list[tuple[int, ...]],
                  titles: Sequence[str] | None, common: Limits, column_width: float | None) -> Figure:
    """One column of thin panels per trace, one row per step, as high as the road is wide."""
    n_snap, n_tr = max(len(s) for s in step_sets), len(traces)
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
                xlim, ylim = road_view(drawer, _snapshot_positions(tr, [ss[i]]))
            lab = f"t = {ss[i]}" if n_tr == 1 else f"({_LETTERS[j]}-{i + 1})\nt = {ss[i]}"
            draw_snapshot(ax, tr, drawer, ss[i], label=lab)
            last = i == len(ss) - 1
            setup_axes(ax, drawer, xlim, ylim, xlabel=last, ylabel=j == 0)
            if not (per_step or last):
                ax.tick_params(labelbottom=False)
        if titles:
            grid[0][j].set_title(titles[j], loc="left", fontsize=8.5)
    return fig


def draw_scene(trace: Trace, drawer: RoadDrawer, steps: Sequence[int] | None = None, ax: Axes | None = None,
               layout: str = "panels") -> Figure:
    """Snapshots of one episode, drawn to scale, each labelled with its step ``t = k``.

    With ``ax`` the snapshots are overlaid in that axes (earlier steps more transparent) and
    its figure is returned; otherwise ``layout`` is ``"panels"`` (one panel per step, like the
    paper's (a-1)...(a-4)) or ``"overlay"`` (a new figure with one overlaid axes).
    """
    require_drawer(drawer)
    if ax is not None:
        draw_overlay(ax, trace, drawer, steps)
        return ax.figure  # type: ignore[return-value]
    if layout == "panels":
        return draw_panels([trace], drawer, steps)
    if layout != "overlay":
        raise ValueError(f"layout must be 'panels' or 'overlay', got {layout!r}")
    steps = _check_steps(trace, steps)
    xlim, ylim = road_view(drawer, _snapshot_positions(trace, steps))
    if drawer.layout == "square":
        fig = _new_figure(5.0, 5.4)
    else:
        width = 8.0
        fig = _new_figure(width, width * (ylim[1] - ylim[0] + 2 * LABEL_ROOM) / (xlim[1] - xlim[0]) + 0.75)
    ax = fig.add_subplot()
    draw_overlay(ax, trace, drawer, steps)
    fig.legend(handles=legend_handles(trace), loc="outside upper center", ncol=2, fontsize=8, frameon=False)
    return fig
