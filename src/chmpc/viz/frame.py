"""One state of a driving episode as an RGB image: the frame of an environment's ``render()``.

The road and both cars are drawn as in the snapshots (:mod:`chmpc.viz.scene`), to scale, in a
figure of a fixed size in pixels, so every frame of an episode has the same shape (a video
needs that): :data:`FRAME_SIZES` per layout unless one is given.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from chmpc.viz.roads import RoadDrawer, require_drawer
from chmpc.viz.scene import add_car, road_view, setup_axes

#: (width, height) [px] of a frame per road layout: a square crossing, a long highway strip.
FRAME_SIZES: dict[str, tuple[int, int]] = {"square": (480, 480), "strip": (960, 240)}
#: Where the axes sit in the frame (left, bottom, width, height), room left for the tick labels.
_AXES_BOX = (0.08, 0.16, 0.9, 0.78)


def filling(xlim: tuple[float, float], ylim: tuple[float, float], aspect: float
            ) -> tuple[tuple[float, float], tuple[float, float]]:
    """The view widened about its centre along x or y until width / height = ``aspect`` (the
    axes' own, in pixels), so that at one metre per metre both ways it fills the axes."""
    (x0, x1), (y0, y1) = xlim, ylim
    w, h = x1 - x0, y1 - y0
    if w / h < aspect:
        grow = 0.5 * (aspect * h - w)
        return (x0 - grow, x1 + grow), ylim
    grow = 0.5 * (w / aspect - h)
    return xlim, (y0 - grow, y1 + grow)


def state_frame(state: Sequence[float], drawer: RoadDrawer, label: str | None = None,
                size: tuple[int, int] | None = None, dpi: int = 100) -> np.ndarray:
    """The road and both cars at the state row (x1, y1, v1, x2, y2, v2), as a uint8 array of
    shape (height, width, 3); ``label`` is written in the top-left corner (e.g. ``"t = 3"``)."""
    require_drawer(drawer)
    row = np.asarray(state, dtype=np.float64).reshape(-1)
    if row.shape != (6,):
        raise ValueError(f"a driving state row is (x1, y1, v1, x2, y2, v2), got {row.size} numbers")
    h1, h2 = drawer.headings()
    return cars_frame([(row[0], row[1], h1), (row[3], row[4], h2)], ["ego", "human"], drawer, label, size, dpi)


def cars_frame(poses: Sequence[Sequence[float]], who: Sequence[str], drawer: RoadDrawer, label: str | None = None,
               size: tuple[int, int] | None = None, dpi: int = 100,
               colors: Sequence[str | None] | None = None) -> np.ndarray:
    """The road and every car at its pose (x, y, heading), each named ``who`` (``"ego"``,
    ``"human"`` or its own name) in its colour of ``colors`` (None: the ego's or the human's):
    a uint8 array of shape (height, width, 3), as :func:`state_frame`."""
    require_drawer(drawer)
    width, height = FRAME_SIZES[drawer.layout] if size is None else size
    if not (width >= 16 and height >= 16):
        raise ValueError(f"a frame must be at least 16 x 16 pixels, got {width} x {height}")
    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes(_AXES_BOX)
    drawer.draw(ax)
    for k, (pose, name) in enumerate(zip(poses, who)):
        add_car(ax, pose, name, 0, color=None if colors is None else colors[k])
    xlim, ylim = road_view(drawer, np.array([[p[0], p[1]] for p in poses]))
    xlim, ylim = filling(xlim, ylim, _AXES_BOX[2] * width / (_AXES_BOX[3] * height))
    setup_axes(ax, drawer, xlim, ylim)
    if label is not None:
        fig.text(0.01, 0.99, label, ha="left", va="top", fontsize=8)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[:, :, :3].copy()
