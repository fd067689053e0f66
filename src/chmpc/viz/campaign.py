"""Pictures of an evaluation campaign (:mod:`chmpc.eval.campaign`).

- :func:`plot_success_vs_collision`: one panel per human; per ego, the success rate against
  the collision rate with their 95% Wilson intervals as error bars, each at its exact value
  (one colour and hollow marker per ego, the later egos' markers smaller, so that equal points
  nest instead of hiding each other). Up and to the left is better.
- :func:`plot_identification`: one panel per human; per ego, the fraction of the cell's
  episodes in which the ego's belief in the human's true level had exceeded 0.9 by step t
  (an empirical distribution function of the identify step, over all episodes of the cell, so
  it ends at the fraction identified). Only where that is defined (an ego that infers the
  level, a human whose level is in its K); the other egos are listed in the panel.

Headless like the rest of :mod:`chmpc.viz`: Agg-canvas figures, no pyplot.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from chmpc.eval.summary import CampaignSummary, CellSummary
from chmpc.core.trace import IDENTIFY_THRESHOLD

#: Colours and markers per ego, in the campaign's order.
EGO_COLORS = ("#264653", "#e76f51", "#2a9d8f", "#e9c46a", "#6a4c93", "#8ab17d", "#d62828", "#457b9d")
EGO_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")

#: File names of the two figures in a campaign directory.
SUCCESS_PNG = "success_vs_collision.png"
IDENTIFICATION_PNG = "identification.png"


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def _order(names: Sequence[str]) -> dict[str, int]:
    return {n: i for i, n in enumerate(dict.fromkeys(names))}


def _errors(value: float, low: float, high: float) -> list[list[float]]:
    return [[100 * (value - low)], [100 * (high - value)]]


def collision_axis_limit(cells: Sequence[CellSummary]) -> float:
    """The right end of the collision axis [%]: past every interval, at least 10%, at most 103%."""
    highs = [100 * c.collision_rate.high for c in cells if c.collision_rate.defined]
    return min(103.0, max([10.0, *[1.1 * h + 2.0 for h in highs]]))


def draw_success_vs_collision(ax: Axes, cells: Sequence[CellSummary], egos: Sequence[str],
                              x_max: float = 103.0) -> Axes:
    """One human's panel: per ego, success rate against collision rate [%] with 95% Wilson
    error bars, at the exact values; hollow markers shrinking with the ego's index, so that
    egos at the same point show as nested markers."""
    order = _order(egos)
    for c in cells:
        col, suc = c.collision_rate, c.success_rate
        if not (col.defined and suc.defined):
            continue
        i = order[c.ego]
        ax.errorbar(100 * col.value, 100 * suc.value, xerr=_errors(col.value, col.low, col.high),
                    yerr=_errors(suc.value, suc.low, suc.high), color=EGO_COLORS[i % len(EGO_COLORS)],
                    marker=EGO_MARKERS[i % len(EGO_MARKERS)], markersize=max(4.0, 13.0 - 1.5 * i),
                    markerfacecolor="none", markeredgewidth=1.8, capsize=3, linewidth=1.0,
                    linestyle="none", label=f"ego {c.ego}")
    ax.set_xlim(-3, x_max)
    ax.set_ylim(-3, 103)
    ax.set_xlabel("collision rate [%]")
    ax.grid(True, color="#dddddd", linewidth=0.6)
    return ax


def plot_success_vs_collision(summary: CampaignSummary) -> Figure:
    """Success against collision rate per (ego, human), one panel per human, 95% intervals."""
    egos, humans = _egos_humans(summary)
    fig = _figure(3.4 * len(humans) + 1.6, 3.8)
    axes = [fig.add_subplot(1, len(humans), j + 1) for j in range(len(humans))]
    x_max = collision_axis_limit(summary.cells)
    for ax, human in zip(axes, humans):
        draw_success_vs_collision(ax, [c for c in summary.cells if c.human == human], egos, x_max)
        ax.set_title(f"human {human}", fontsize=10)
    axes[0].set_ylabel("success rate [%]")
    handles = [Line2D([], [], color=EGO_COLORS[i % len(EGO_COLORS)], marker=EGO_MARKERS[i % len(EGO_MARKERS)],
                      markerfacecolor="none", markeredgewidth=1.8, linestyle="none", label=f"ego {e}")
               for i, e in enumerate(egos)]
    fig.legend(handles=handles, loc="center right", fontsize=8, frameon=False)
    fig.suptitle(f"{summary.scenario}: success vs collision, {summary.episodes} episodes per cell "
                 "(95% Wilson intervals)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1 - 1.3 / fig.get_figwidth(), 1))
    return fig


def _egos_humans(summary: CampaignSummary) -> tuple[list[str], list[str]]:
    pairs = [*((c.ego, c.human) for c in summary.cells), *summary.undefined]
    return list(dict.fromkeys(e for e, _ in pairs)), list(dict.fromkeys(h for _, h in pairs))


def identified_by_step(identify_steps: Sequence[int | None], last_step: int) -> np.ndarray:
    """For t = 0..last_step, the fraction of episodes identified at a step <= t."""
    n = len(identify_steps)
    hits = np.array([s for s in identify_steps if s is not None], dtype=np.int64)
    counts = np.bincount(np.clip(hits, 0, last_step), minlength=last_step + 1) if hits.size else np.zeros(last_step + 1)
    return np.cumsum(counts) / max(n, 1)


def draw_identification(ax: Axes, human: str, cells: Sequence[CellSummary], records: Sequence[Any],
                        last_step: int) -> Axes:
    """One human's panel: per cell where it is defined, the fraction identified by step t;
    the egos for which it is undefined are listed."""
    t = np.arange(last_step + 1)
    shown = 0
    for i, c in enumerate(cells):
        if not c.identifiable:
            continue
        steps = [r.identify_step for r in records if (r.ego, r.human) == (c.ego, human)]
        ax.step(t, 100 * identified_by_step(steps, last_step), where="post", linewidth=1.8,
                color=EGO_COLORS[i % len(EGO_COLORS)], label=f"ego {c.ego} (n = {c.n})")
        shown += 1
    undefined = [c.ego for c in cells if not c.identifiable]
    if undefined:
        ax.text(0.98, 0.04, "undefined for:\n" + ", ".join(undefined), transform=ax.transAxes, ha="right",
                va="bottom", fontsize=8, color="#555555")
    ax.set_xlim(0, max(last_step, 1))
    ax.set_ylim(-2, 102)
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title(f"human {human}", fontsize=10)
    ax.set_xlabel("step t")
    ax.grid(True, color="#dddddd", linewidth=0.6)
    if shown:
        ax.legend(fontsize=8, loc="upper left")
    return ax


def plot_identification(summary: CampaignSummary, records: Sequence[Any]) -> Figure:
    """Per human, the fraction of episodes identified (belief > 0.9 in the true level) by step t."""
    egos, humans = _egos_humans(summary)
    last_step = max((int(r.steps) for r in records), default=1)
    fig = _figure(3.4 * len(humans) + 0.6, 3.6)
    axes = [fig.add_subplot(1, len(humans), j + 1) for j in range(len(humans))]
    for ax, human in zip(axes, humans):
        cells = sorted((c for c in summary.cells if c.human == human), key=lambda c: egos.index(c.ego))
        draw_identification(ax, human, cells, records, last_step)
    axes[0].set_ylabel("episodes identified by step t [%]")
    fig.suptitle(f"{summary.scenario}: belief > {IDENTIFY_THRESHOLD:g} in the human's true level "
                 "(where defined: an ego that infers it, a level in K)", fontsize=10)
    fig.tight_layout()
    return fig


def save_campaign_plots(summary: CampaignSummary, records: Sequence[Any], out_dir: str | Path,
                        dpi: int = 150) -> dict[str, Path]:
    """Write both figures into ``out_dir``; returns {"success_vs_collision": path, "identification": path}."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"success_vs_collision": out / SUCCESS_PNG, "identification": out / IDENTIFICATION_PNG}
    plot_success_vs_collision(summary).savefig(paths["success_vs_collision"], dpi=dpi)
    plot_identification(summary, records).savefig(paths["identification"], dpi=dpi)
    return paths
