"""A stream run in one figure: every car's x against the step, and the ego's belief per human.

Left: the ego's x (dashed while it is in the right lane, solid once merged) and each human's x
in the left lane, one colour per car (:data:`chmpc.viz.crossing.CAR_COLORS`), the merge
section shaded. Right: the ego's belief that human j is level 2, one curve per human
(:func:`chmpc.viz.crossing.belief_panel`).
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
