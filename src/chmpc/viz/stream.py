"""A stream run in one figure (every car's x against the step, and the ego's belief per human)
and as a GIF on the merging road.

Left: the ego's x (dashed while it is in the right lane, solid once merged) and each human's x
in the left lane, one colour per car (:data:`chmpc.viz.crossing.CAR_COLORS`), the merge
section shaded. Right: the ego's belief that human j is level 2, one curve per human
(:func:`chmpc.viz.crossing.belief_panel`). :func:`save_stream_gif` animates the run, every car
in its colour, each car's x between two steps by its step's constant acceleration and its lane
switched at the game's lane-change instant.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from chmpc.viz.crossing import CAR_COLORS, belief_panel


def stream_figure(run: Any, section: tuple[float, float], lane_width: float) -> Figure:
    """The two panels of the module docstring for a :class:`chmpc.studies.crossing.MixRun` of
    the stream (its states, levels, beliefs, ego and seed are read), ``section`` the merge
    section (x_start, x_end) [m], ``lane_width`` [m] (the left lane is y > lane_width)."""
    s = np.asarray(run.states, dtype=np.float64)
    t = np.arange(len(s))
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2)
    ax.axhspan(*section, color="#eeeeee", zorder=0, label="merge section")
    merged = s[:, 1] > lane_width
    ax.plot(t, s[:, 0], color=CAR_COLORS[0], linestyle="--", marker="o", markersize=3, label=f"ego ({run.ego}), right lane")
    ax.plot(t[merged], s[merged, 0], color=CAR_COLORS[0], marker="o", markersize=4, linestyle="-", label="ego, merged")
    for j, k in enumerate(run.levels, start=1):
        ax.plot(t, s[:, 3 * j], color=CAR_COLORS[j % len(CAR_COLORS)], marker="o", markersize=3,
                label=f"human {j} (level {k})")
    ax.set(xlabel="step", ylabel="x along the road [m]", title="positions")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    belief_panel(bx, run)
    fig.suptitle(f"stream, humans' levels {'-'.join(str(k) for k in run.levels)}, seed {run.seed}")
    fig.tight_layout()
    return fig


def save_stream_figure(run: Any, section: tuple[float, float], lane_width: float, path: Path, dpi: int = 120) -> Path:
    """:func:`stream_figure` written to ``path``."""
    stream_figure(run, section, lane_width).savefig(path, dpi=dpi)
    return path


def interpolated_rows(states: np.ndarray, dt: float, frames_per_step: int, lane_change_at: float) -> np.ndarray:
    """Joint rows (x, y, v per car) at ``frames_per_step`` instants a step, the last state
    included: x by each step's constant acceleration, x + v tau + (v' - v) tau^2 / (2 dt), y in
    the old lane before the fraction ``lane_change_at`` of the step and in the new one from it
    (the game's lane-change instant), speeds linear."""
    s = np.asarray(states, dtype=np.float64)
    out = [s[:1]]
    for a, b in zip(s[:-1], s[1:]):
        for k in range(1, frames_per_step + 1):
            tau = dt * k / frames_per_step
            row = a.copy()
            v, v_next = a[2::3], b[2::3]
            row[0::3] = a[0::3] + v * tau + (v_next - v) * tau * tau / (2 * dt)
            row[1::3] = np.where(k / frames_per_step >= lane_change_at, b[1::3], a[1::3])
            row[2::3] = v + (v_next - v) * tau / dt
            out.append(row[None, :])
    return np.concatenate(out)


def save_stream_gif(run: Any, road: Any, dt: float, lane_change_at: float, path: Path,
                    frames_per_step: int = 4) -> Path:
    """The run (its states and levels) on ``road`` (the merging road) as an animated GIF in real
    time, ``frames_per_step`` frames a step of ``dt`` s, every car in its colour; returns the path."""
    from PIL import Image

    from chmpc.viz.frame import cars_frame
    from chmpc.viz.roads import MergingDrawer

    drawer = MergingDrawer(road)
    heading = drawer.headings()[0]
    who = [f"ego ({run.ego})"] + [f"human {j} (level {k})" for j, k in enumerate(run.levels, start=1)]
    colors = [CAR_COLORS[j % len(CAR_COLORS)] for j in range(len(who))]
    rows = interpolated_rows(np.asarray(run.states), dt, frames_per_step, lane_change_at)
    images = [Image.fromarray(cars_frame([(r[3 * j], r[3 * j + 1], heading) for j in range(len(who))], who, drawer,
                                         label=f"t = {n / frames_per_step:.2f} s", colors=colors))
              for n, r in enumerate(rows)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * dt / frames_per_step), loop=0)
    return path
