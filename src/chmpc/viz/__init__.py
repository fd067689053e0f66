"""Pictures of a driving episode: paper-like snapshots, the belief over levels, an animated GIF.

Inputs are a :class:`chmpc.core.trace.Trace` (state rows (x1, y1, v1, x2, y2, v2)) and a road
drawer (:class:`chmpc.viz.roads.RoadDrawer`): the scenario's definition names it and
:func:`drawer_for` builds it from the scenario's road geometry (``drawer_for(load_scenario(name))``);
the paper's roads have :class:`IntersectionDrawer`, :class:`HighwayDrawer` and
:class:`MergingDrawer`, and a new scenario may bring its own. Everything is headless: figures
are :class:`matplotlib.figure.Figure` objects with an Agg canvas, no pyplot.

- :func:`draw_scene` -- snapshots of one episode (panels, or overlaid in one axes);
- :func:`figure_for` -- the paper's comparison figure: columns (a), (b), ... of several traces;
- :func:`plot_belief` -- belief in each level against the time step;
- :func:`save_gif` -- an animated GIF, interpolated along the double-integrator path;
- :func:`save_case` -- all three pictures of one case written to a directory;
- :func:`state_frame` -- one state row as a fixed-size RGB array (an environment's frame).

The math modules never import this package. It imports only records and geometry:
chmpc.core (trace, errors), chmpc.scenarios (road geometry, definitions), chmpc.eval.summary
and chmpc.studies.reproduce results; never the engine or chmpc.gym (which draws its
environments' frames with :func:`chmpc.viz.frame.state_frame`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure

from chmpc.core.trace import Trace
from chmpc.viz.animate import animate, interpolate_poses, save_gif
from chmpc.viz.belief import first_confident_step, plot_belief
from chmpc.viz.frame import state_frame
from chmpc.viz.roads import HighwayDrawer, IntersectionDrawer, MergingDrawer, RoadDrawer, drawer_for
from chmpc.viz.scene import car_patches, default_steps, draw_overlay, draw_panels, draw_scene

__all__ = ["HighwayDrawer", "IntersectionDrawer", "MergingDrawer", "RoadDrawer", "animate", "car_patches",
           "default_steps", "draw_overlay", "draw_panels", "draw_scene", "drawer_for", "figure_for",
           "first_confident_step", "interpolate_poses", "plot_belief", "save_case", "save_gif", "state_frame"]


def figure_for(traces: Trace | Sequence[Trace], drawer: RoadDrawer, steps: Sequence[int] | None = None,
               titles: Sequence[str] | None = None) -> Figure:
    """The paper-style figure of a scenario: one trace, or several side by side.

    With several traces (say against a level-1 and a level-2 human) the snapshots are
    labelled (a-1), (a-2), ..., (b-1), ... plus their step, like the paper's Figs. 1-3.
    """
    if isinstance(traces, Trace):
        traces = [traces]
    return draw_panels(list(traces), drawer, steps, titles=titles)


def save_case(trace: Trace, drawer: RoadDrawer, out_dir: str | Path, stem: str, *,
              steps: Sequence[int] | None = None, gif: bool = True, dpi: int = 150,
              gif_dpi: int = 80, fps: float | None = None) -> dict[str, Path]:
    """Write ``<stem>-scene.png``, ``<stem>-belief.png`` and ``<stem>.gif`` into ``out_dir``.

    Returns {"scene": path, "belief": path, "gif": path} (no "gif" when ``gif`` is False).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"scene": out / f"{stem}-scene.png", "belief": out / f"{stem}-belief.png"}
    draw_scene(trace, drawer, steps).savefig(paths["scene"], dpi=dpi)
    plot_belief(trace).savefig(paths["belief"], dpi=dpi)
    if gif:
        paths["gif"] = save_gif(trace, drawer, out / f"{stem}.gif", fps=fps, dpi=gif_dpi)
    return paths
