"""A crossing run with several humans in one figure, and as a GIF: one colour per car.

Left: each car's signed distance past the conflict point against the time step (the ego's x
along its road, each human's y along its approach in its direction of travel; 0 is the conflict
point, the band of +-separation around it is shaded). Right: the ego's belief that human j is level 2 (the last
level of its K), one curve per human in the human's colour, solid where the human is level 2
and dashed otherwise; an ego without beliefs (level 0) leaves the panel empty with a note.

:func:`save_mix_gif` animates the run on the intersection's road, every car in its colour,
``frames_per_step`` frames a step: each car's position between two steps is its double
integrator's, x + v tau + (v' - v) tau^2 / (2 dt) (the step's acceleration, constant over it).
The rows are the crossing's road coordinates (:mod:`chmpc.scenarios.crossing`): a human of the
``"north"`` approach is drawn at (x, -y), heading south.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from PIL import Image

#: The ego's colour, then one per human front to back in the file's order.
CAR_COLORS = ("#222222", "#2a9d8f", "#e76f51", "#6a4c93", "#e9c46a")


def _roads(roads: tuple[str, ...] | None, m: int) -> tuple[str, ...]:
    return ("south",) * m if roads is None else tuple(roads)


def mix_figure(run: Any, separation: float, roads: tuple[str, ...] | None = None) -> Figure:
    """The two panels of the module docstring for a :class:`chmpc.studies.crossing.MixRun`
    (its states, levels, beliefs, ego and seed are read: a record, no game), ``separation``
    the safe distance [m], ``roads`` each human's approach (None: all from the south)."""
    s = np.asarray(run.states, dtype=np.float64)
    t = np.arange(len(s))
    fig = Figure(figsize=(10, 4))
    FigureCanvasAgg(fig)
    ax, bx = fig.subplots(1, 2)
    ax.axhspan(-separation, separation, color="#dddddd", zorder=0)
    ax.plot(t, s[:, 0], color=CAR_COLORS[0], marker="o", markersize=3, label=f"ego ({run.ego})")
    for j, (k, road) in enumerate(zip(run.levels, _roads(roads, len(run.levels))), start=1):
        ax.plot(t, s[:, 3 * j + 1], color=CAR_COLORS[j % len(CAR_COLORS)], marker="o", markersize=3,
                label=f"human {j} (level {k})" if roads is None else f"human {j} (from the {road}, level {k})")
    ax.set(xlabel="step", ylabel="distance past the conflict point [m]", title="positions along the roads")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(fontsize=8)
    belief_panel(bx, run)
    mix = "-".join(str(k) for k in run.levels)
    fig.suptitle(f"crossing, humans' levels {mix}, seed {run.seed}")
    fig.tight_layout()
    return fig


def belief_panel(bx: Any, run: Any) -> None:
    """The right panel of the module docstring on axes ``bx``: one belief curve per human."""
    if run.beliefs and run.beliefs[0]:
        b = np.asarray(run.beliefs, dtype=np.float64)  # (T + 1, M, |K|)
        for j, k in enumerate(run.levels, start=1):
            bx.plot(np.arange(len(b)), b[:, j - 1, -1], color=CAR_COLORS[j % len(CAR_COLORS)], marker="o",
                    markersize=3, linestyle="-" if k == 2 else "--", label=f"human {j} (true level {k})")
        bx.set_ylim(-0.03, 1.03)
        bx.legend(fontsize=8)
    else:
        bx.text(0.5, 0.5, f"the {run.ego} ego keeps no belief", ha="center", va="center", transform=bx.transAxes)
    bx.set(xlabel="step", ylabel="belief in the last level of K", title="the ego's belief per human")
    bx.xaxis.set_major_locator(MaxNLocator(integer=True))


def save_mix_figure(run: Any, separation: float, path: Path, dpi: int = 120,
                    roads: tuple[str, ...] | None = None) -> Path:
    """:func:`mix_figure` written to ``path``."""
    mix_figure(run, separation, roads).savefig(path, dpi=dpi)
    return path


def interpolated_states(states: np.ndarray, dt: float, frames_per_step: int) -> np.ndarray:
    """Joint rows (x, y, v per car) at ``frames_per_step`` instants a step, the last state
    included: positions by each step's constant acceleration (module docstring), speeds linear."""
    s = np.asarray(states, dtype=np.float64)
    out = [s[:1]]
    for a, b in zip(s[:-1], s[1:]):
        for k in range(1, frames_per_step + 1):
            tau = dt * k / frames_per_step
            row = a.copy()
            v, v_next = a[2::3], b[2::3]
            moved = v * tau + (v_next - v) * tau * tau / (2 * dt)
            row[0::3] += np.where(b[0::3] != a[0::3], moved, 0.0)  # each car moves along x or y only
            row[1::3] += np.where(b[1::3] != a[1::3], moved, 0.0)
            row[2::3] = v + (v_next - v) * tau / dt
            out.append(row[None, :])
    return np.concatenate(out)


def crossing_frame(state: np.ndarray, drawer: Any, who: list[str], label: str | None = None,
                   roads: tuple[str, ...] | None = None) -> np.ndarray:
    """One joint state (x, y, v per car, the ego first, road coordinates) on the intersection's
    ``drawer``: every car at its world position with its heading, named ``who``, in its colour
    of :data:`CAR_COLORS` (:func:`chmpc.viz.frame.cars_frame`); ``roads``: each human's approach
    (None: all from the south)."""
    from chmpc.viz.frame import cars_frame

    s = np.asarray(state, dtype=np.float64).reshape(-1)
    h_ego, h_human = drawer.headings()
    m = len(s) // 3 - 1
    poses = [(s[0], s[1], h_ego)]
    for j, road in enumerate(_roads(roads, m), start=1):
        x, y = s[3 * j], s[3 * j + 1]
        poses.append((x, y, h_human) if road == "south" else (x, -y, h_human + np.pi))
    colors = [CAR_COLORS[j % len(CAR_COLORS)] for j in range(m + 1)]
    return cars_frame(poses, who, drawer, label=label, colors=colors)


def save_mix_gif(run: Any, road: Any, dt: float, path: Path, frames_per_step: int = 4,
                 roads: tuple[str, ...] | None = None) -> Path:
    """The run (its states and levels) on ``road`` (the intersection's geometry) as an animated
    GIF in real time, ``frames_per_step`` frames a step of ``dt`` s, ``roads`` each human's
    approach (None: all from the south); returns the path."""
    from chmpc.viz.roads import IntersectionDrawer

    drawer = IntersectionDrawer(road)
    who = [f"ego ({run.ego})"] + [f"human {j} (level {k})" for j, k in enumerate(run.levels, start=1)]
    rows = interpolated_states(np.asarray(run.states), dt, frames_per_step)
    images = [Image.fromarray(crossing_frame(s, drawer, who, label=f"t = {n / frames_per_step:.2f} s", roads=roads))
              for n, s in enumerate(rows)]
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 * dt / frames_per_step),
                   loop=0)
    return path
