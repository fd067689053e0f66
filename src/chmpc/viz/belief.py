"""The ego's belief over the human's level against the time step.

One line per level k in ``trace.levels``: b_t(k) for t = 0..T. The true level (when the trace
knows it) is drawn solid and marked "(true)" in the legend, the others dashed; the 0.9
threshold is a dotted horizontal line, and the first step at which the belief in the true
level reaches it is marked with a vertical line labelled ``t = k``.
"""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from chmpc.core.trace import IDENTIFY_THRESHOLD, Trace, identification_step

THRESHOLD = IDENTIFY_THRESHOLD
#: Colours per level, in the order of ``trace.levels`` (level-1 and level-2 first).
LEVEL_COLORS = ("#2a9d8f", "#e76f51", "#6a4c93", "#8ab17d", "#264653")


def first_confident_step(trace: Trace, threshold: float = THRESHOLD) -> int | None:
    """The first step t with b_t(true level) > threshold (None if never, or no true level)."""
    return identification_step(trace, trace.true_level, threshold)


def draw_belief(ax: Axes, trace: Trace, threshold: float = THRESHOLD) -> Axes:
    """Draw the belief curves into ``ax``."""
    b = np.asarray(trace.beliefs, dtype=np.float64).reshape(len(trace.beliefs), len(trace.levels))
    t = np.arange(len(b))
    for j, level in enumerate(trace.levels):
        true = level == trace.true_level
        ax.plot(t, b[:, j], color=LEVEL_COLORS[j % len(LEVEL_COLORS)], linestyle="-" if true else "--",
                linewidth=2.0 if true else 1.3, marker="o", markersize=4 if true else 3,
                label=f"level {level}" + (" (true)" if true else ""), zorder=3 if true else 2, clip_on=False)
    ax.axhline(threshold, color="#777777", linestyle=":", linewidth=1.0, label=f"{threshold:g} threshold", zorder=1)
    hit = first_confident_step(trace, threshold)
    if hit is not None:
        ax.axvline(hit, color="#bbbbbb", linewidth=0.8, zorder=0)
        ax.annotate(f"t = {hit}", xy=(hit, threshold), xytext=(4, -12), textcoords="offset points",
                    fontsize=8, color="#444444")
    ax.set_xlim(0, max(len(b) - 1, 1))
    ax.set_ylim(0.0, 1.0)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("time step t", fontsize=9)
    ax.set_ylabel("belief  $b_t(k)$", fontsize=9)
    ax.tick_params(labelsize=8)
    ax.grid(True, color="#eeeeee", linewidth=0.6, zorder=0)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.legend(fontsize=8, frameon=False, loc="best")
    return ax


def plot_belief(trace: Trace, ax: Axes | None = None, threshold: float = THRESHOLD,
                title: str | None = None) -> Figure:
    """Belief in each level against the time step (into ``ax``, or a new figure)."""
    if ax is None:
        fig = Figure(figsize=(5.0, 3.0), layout="constrained", dpi=100)
        FigureCanvasAgg(fig)
        ax = fig.add_subplot()
    draw_belief(ax, trace, threshold)
    if title is None:
        title = "Ego's belief in the human's level" + (
            f" (true level {trace.true_level})" if trace.true_level is not None else "")
    if title:
        ax.set_title(title, fontsize=9.5)
    return ax.figure  # type: ignore[return-value]
