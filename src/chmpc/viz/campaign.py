"""Pictures of an evaluation campaign (:mod:`chmpc.eval.campaign`).

- :func:`plot_success_vs_collision`: per (ego, human) cell, the success rate against the
  collision rate with their 95% Wilson intervals as error bars; one colour per ego, one marker
  per human. Up and to the left is better.
- :func:`plot_identification`: one panel per human; per ego, the fraction of the cell's
  episodes in which the ego's belief in the human's true level had exceeded 0.9 by step t
  (an empirical distribution function of the identify step, over all episodes of the cell, so
  it ends at the fraction identified). Cells where no episode was identified (a human outside
  the ego's model set, or an ego without a belief) are listed in the panel instead.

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

from chmpc.eval.summary import CampaignSummary, CellSummary

#: Colours per ego and markers per human, in the campaign's order.
EGO_COLORS = ("#264653", "#e76f51", "#2a9d8f", "#e9c46a", "#6a4c93", "#8ab17d", "#d62828", "#457b9d")
HUMAN_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")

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


def draw_success_vs_collision(ax: Axes, cells: Sequence[CellSummary]) -> Axes:
    """Success rate against collision rate, per cell, with 95% Wilson error bars (percent)."""
    egos, humans = _order([c.ego for c in cells]), _order([c.human for c in cells])
    for c in cells:
        col, suc = c.collision_rate, c.success_rate
        if not (col.defined and suc.defined):
            continue
        ax.errorbar(100 * col.value, 100 * suc.value, xerr=_errors(col.value, col.low, col.high),
                    yerr=_errors(suc.value, suc.low, suc.high), color=EGO_COLORS[egos[c.ego] % len(EGO_COLORS)],
                    marker=HUMAN_MARKERS[humans[c.human] % len(HUMAN_MARKERS)], markersize=7, capsize=3,
                    linewidth=1.0, linestyle="none", alpha=0.9)
    ax.set_xlim(-3, 103)
    ax.set_ylim(-3, 103)
    ax.set_xlabel("collision rate [%]")
    ax.set_ylabel("success rate [%]")
    ax.grid(True, color="#dddddd", linewidth=0.6)
    handles = [Line2D([], [], color=EGO_COLORS[i % len(EGO_COLORS)], linewidth=3, label=f"ego {e}")
               for e, i in egos.items()]
    handles += [Line2D([], [], color="#555555", marker=HUMAN_MARKERS[i % len(HUMAN_MARKERS)], linestyle="none",
                       label=f"human {h}") for h, i in humans.items()]
    ax.legend(handles=handles, fontsize=8, loc="center right", framealpha=0.9)
    return ax


def plot_success_vs_collision(summary: CampaignSummary) -> Figure:
    """The figure of :func:`draw_success_vs_collision` for a campaign."""
    fig = _figure(6.4, 5.0)
    ax = fig.add_subplot(1, 1, 1)
    draw_success_vs_collision(ax, summary.cells)
    ax.set_title(f"{summary.scenario}: success vs collision, {summary.episodes} episodes per cell (95% CI)",
                 fontsize=10)
    fig.tight_layout()
    return fig


def identified_by_step(identify_steps: Sequence[int | None], last_step: int) -> np.ndarray:
    """For t = 0..last_step, the fraction of episodes identified at a step <= t."""
    n = len(identify_steps)
    hits = np.array([s for s in identify_steps if s is not None], dtype=np.int64)
    counts = np.bincount(np.clip(hits, 0, last_step), minlength=last_step + 1) if hits.size else np.zeros(last_step + 1)
    return np.cumsum(counts) / max(n, 1)


def draw_identification(ax: Axes, human: str, egos: Sequence[str], records: Sequence[Any], last_step: int) -> Axes:
    """One human's panel: per ego, the fraction identified by step t; unidentified egos listed."""
    colors = _order(egos)
    never = []
    t = np.arange(last_step + 1)
    for ego in egos:
        steps = [r.identify_step for r in records if r.ego == ego and r.human == human]
        if not any(s is not None for s in steps):
            never.append(ego)
            continue
        ax.step(t, 100 * identified_by_step(steps, last_step), where="post", linewidth=1.8,
                color=EGO_COLORS[colors[ego] % len(EGO_COLORS)], label=f"ego {ego}")
    if never:
        ax.text(0.98, 0.04, "never identified:\n" + ", ".join(never), transform=ax.transAxes, ha="right",
                va="bottom", fontsize=8, color="#555555")
    ax.set_xlim(0, max(last_step, 1))
    ax.set_ylim(-2, 102)
    ax.set_title(f"human {human}", fontsize=10)
    ax.set_xlabel("step t")
    ax.grid(True, color="#dddddd", linewidth=0.6)
    if len(never) < len(egos):
        ax.legend(fontsize=8, loc="upper left")
    return ax


def plot_identification(summary: CampaignSummary, records: Sequence[Any]) -> Figure:
    """Per human, the fraction of episodes identified (belief > 0.9 in the true level) by step t."""
    egos = list(dict.fromkeys(c.ego for c in summary.cells))
    humans = list(dict.fromkeys(c.human for c in summary.cells))
    last_step = max((int(r.steps) for r in records), default=1)
    fig = _figure(3.4 * len(humans) + 0.6, 3.6)
    axes = [fig.add_subplot(1, len(humans), j + 1) for j in range(len(humans))]
    for ax, human in zip(axes, humans):
        draw_identification(ax, human, egos, records, last_step)
    axes[0].set_ylabel("episodes identified by step t [%]")
    fig.suptitle(f"{summary.scenario}: belief > 0.9 in the human's true level", fontsize=10)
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
