"""An animated GIF of a driving episode (matplotlib FuncAnimation + PillowWriter, no ffmpeg).

Between two decision steps each car moves along its exact double-integrator path: with the
trace's sampling period dt, speed v_k at step k and v_{k+1} at k + 1, the acceleration is
a = (v_{k+1} - v_k) / dt and the position along the car's road at the fraction tau of the step is

    s(tau) = s_k + v_k dt tau + a dt^2 tau^2 / 2   (+ tau * residual, so that s(1) = s_{k+1} exactly),

the residual being zero for states produced by the model (the road's drawer says which
coordinate is along each car's road, and its heading). A lane change (an instantaneous
sideways jump in the model) is drawn as a smooth sideways move over the step, the car turned
along its path. ``frames_per_step`` frames are drawn per step of dt seconds (plus the final
state), so a trace of T steps gives ``T * frames_per_step + 1`` frames; by default the GIF plays
in real time (fps = frames_per_step / dt) and its clock shows the time t = step * dt.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from chmpc.core.trace import Trace
from chmpc.viz.roads import RoadDrawer, require_drawer
from chmpc.viz.scene import (add_car, car_outline, car_windshield, legend_handles, road_view, setup_axes,
                             state_array)

#: Frames drawn per decision step.
FRAMES_PER_STEP = 6
#: Widest window of a strip road's GIF [m]; a longer episode is followed by a moving camera.
GIF_SPAN = 150.0
#: Narrowest window of a strip road's GIF [m] (a short episode is shown with some road around it).
GIF_MIN_SPAN = 80.0
#: How long the GIF shows the final state before it loops [ms].
END_HOLD_MS = 1500
#: Largest turn of a car drawn during a lane change [rad].
_MAX_YAW = 0.25


class _OfflineCanvas(FigureCanvasAgg):
    """An Agg canvas whose idle redraws are no-ops: an offline animation draws each frame once,
    when the writer grabs it (FuncAnimation otherwise also redraws after every frame)."""

    def draw_idle(self, *args, **kwargs) -> None:
        pass


class _FastPillowWriter(PillowWriter):
    """A PillowWriter that grabs frames by blitting and maps them onto one shared palette.

    The static picture (road, axes, legend) is rendered once; each frame restores it and
    draws only the animated artists (the cars and the two texts), unless the camera moves,
    when the background is redrawn too. Every frame is mapped, without dithering, onto the
    palette of the first one: the flat colours of the picture need far fewer than 256
    entries, the GIF gets one global palette, and no per-frame quantization is paid.
    """

    def __init__(self, *args, animated: list, moving_camera: bool, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._animated = animated
        self._moving = moving_camera
        self._background = None
        self._palette: Image.Image | None = None

    def grab_frame(self, **savefig_kwargs) -> None:
        canvas = self.fig.canvas
        if self._background is None or self._moving:
            for artist in self._animated:  # (while saving, a full draw includes animated artists)
                artist.set_visible(False)
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
            for artist in self._animated:
                artist.set_visible(True)
        else:
            canvas.restore_region(self._background)
        for artist in self._animated:
            self.fig.draw_artist(artist)
        w, h = canvas.get_width_height(physical=True)
        rgb = Image.frombuffer("RGBA", (w, h), bytes(canvas.buffer_rgba()), "raw", "RGBA", 0, 1).convert("RGB")
        if self._palette is None:
            self._palette = rgb.quantize(colors=255, method=Image.Quantize.FASTOCTREE)
            self._frames.append(self._palette)
        else:
            self._frames.append(rgb.quantize(palette=self._palette, dither=Image.Dither.NONE))

    def finish(self) -> None:
        """Save, holding the last frame for END_HOLD_MS before the GIF loops."""
        frame_ms = int(round(1000.0 / self.fps))
        durations = [frame_ms] * len(self._frames)
        durations[-1] = max(frame_ms, END_HOLD_MS)
        self._frames[0].save(self.outfile, save_all=True, append_images=self._frames[1:],
                             duration=durations, loop=0)


def interpolate_poses(trace: Trace, drawer: RoadDrawer, frames_per_step: int = FRAMES_PER_STEP,
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(times, poses): times (F,) in steps (seconds / trace.dt), poses (F, 2, 3) of (x, y, heading) per car.

    F = T * frames_per_step + 1; the poses at integer times are the trace's states exactly.
    """
    if frames_per_step < 1:
        raise ValueError(f"frames_per_step must be at least 1, got {frames_per_step}")
    require_drawer(drawer)
    s = state_array(trace)
    n_steps = len(s) - 1
    base = drawer.headings()
    along = drawer.along_axes()
    taus = np.arange(frames_per_step) / frames_per_step
    dt = trace.dt
    times, out = [], []
    for k in range(n_steps + 1):
        last = k == n_steps
        tt = np.array([0.0]) if last else taus
        frame = np.empty((len(tt), 2, 3))
        for car in (0, 1):
            off = 3 * car
            i_lon = along[car]
            i_lat = 1 - i_lon
            p0 = s[k, off:off + 2]
            v0 = s[k, off + 2]
            if last:
                lon, lat = np.full(1, p0[i_lon]), np.full(1, p0[i_lat])
                dlon, dlat = np.ones(1), np.zeros(1)
            else:
                p1, v1 = s[k + 1, off:off + 2], s[k + 1, off + 2]
                # in step units (per fraction of the step): speed v0 dt, acceleration a dt^2 = (v1 - v0) dt
                v_step, a_step = v0 * dt, (v1 - v0) * dt
                resid = p1[i_lon] - (p0[i_lon] + v_step + 0.5 * a_step)
                lon = p0[i_lon] + v_step * tt + 0.5 * a_step * tt**2 + resid * tt
                dlon = v_step + a_step * tt + resid
                jump = p1[i_lat] - p0[i_lat]
                lat = p0[i_lat] + jump * (3 * tt**2 - 2 * tt**3)
                dlat = jump * 6 * tt * (1 - tt)
            yaw = np.clip(np.arctan2(dlat, np.maximum(np.abs(dlon), 2.0)), -_MAX_YAW, _MAX_YAW)
            xy = np.empty((len(tt), 2))
            xy[:, i_lon], xy[:, i_lat] = lon, lat
            # Turning towards +lat is a left turn when (lon, lat) = (x, y), a right turn when it is (y, x).
            turn = yaw if i_lon == 0 else -yaw
            frame[:, car, 0:2] = xy
            frame[:, car, 2] = base[car] + turn
        times.append(k + tt)
        out.append(frame)
    return np.concatenate(times), np.concatenate(out)


def _belief_text(trace: Trace, step: int) -> str:
    b = trace.beliefs[min(step, len(trace.beliefs) - 1)]
    return "belief:  " + "   ".join(f"level {k}: {p:.2f}" for k, p in zip(trace.levels, b))


def animate(trace: Trace, drawer: RoadDrawer, frames_per_step: int = FRAMES_PER_STEP, dpi: int = 80,
            ) -> tuple[Figure, FuncAnimation]:
    """The figure and its FuncAnimation (not saved); see :func:`save_gif`."""
    fig, anim, _, _ = _build(trace, drawer, frames_per_step, dpi)
    return fig, anim


def _build(trace: Trace, drawer: RoadDrawer, frames_per_step: int, dpi: int,
           ) -> tuple[Figure, FuncAnimation, list, bool]:
    """The figure, its animation, the animated artists and whether the camera moves."""
    times, poses = interpolate_poses(trace, drawer, frames_per_step)
    positions = poses[:, :, :2].reshape(-1, 2)
    strip = drawer.layout == "strip"
    (x_lo, x_hi), ylim = road_view(drawer, positions, max_span=math.inf)
    if strip and x_hi - x_lo < GIF_MIN_SPAN:     # a short episode: keep the scale readable
        pad = 0.5 * (GIF_MIN_SPAN - (x_hi - x_lo))
        x_lo, x_hi = x_lo - pad, x_hi + pad
    span = x_hi - x_lo
    follow = strip and span > GIF_SPAN
    if follow:
        span = GIF_SPAN
    if not strip:
        fig = Figure(figsize=(5.0, 5.6), dpi=dpi, layout="constrained")
    else:
        width = 10.0
        fig = Figure(figsize=(width, width * (ylim[1] - ylim[0]) / span + 0.9), dpi=dpi, layout="constrained")
    _OfflineCanvas(fig)
    ax = fig.add_subplot()
    drawer.draw(ax)
    setup_axes(ax, drawer, (x_lo, x_lo + span) if follow else (x_lo, x_hi), ylim)
    fig.legend(handles=legend_handles(trace), loc="outside upper center", ncol=2, fontsize=9, frameon=False)
    cars = [add_car(ax, poses[0, 0], "ego", "anim"), add_car(ax, poses[0, 1], "human", "anim")]
    clock = ax.text(0.01, 1.02, "", transform=ax.transAxes, ha="left", va="bottom", fontsize=9,
                    family="monospace")
    belief = ax.text(0.99, 1.02, "", transform=ax.transAxes, ha="right", va="bottom", fontsize=9)

    def update(i: int):
        for car, (body, glass) in enumerate(cars):
            x, y, h = poses[i, car]
            body.set_xy(car_outline(x, y, h))
            glass.set_xy(car_windshield(x, y, h))
        t = times[i]
        step = int(math.floor(t + 1e-9))
        clock.set_text(f"t = {t * trace.dt:4.1f} s  (step {step})")
        belief.set_text(_belief_text(trace, step))
        if follow:
            mid = 0.5 * (poses[i, 0, 0] + poses[i, 1, 0])
            lo = min(max(mid - 0.5 * span, x_lo), x_hi - span)
            ax.set_xlim(lo, lo + span)
        return animated

    animated = [*[p for c in cars for p in c], clock, belief]

    # Lay the figure out once (texts at their widest), then freeze it: the frames only move cars.
    update(len(times) - 1)
    fig.canvas.draw()
    fig.set_layout_engine(None)   # None, not "none": a placeholder engine still costs a draw per frame
    update(0)
    anim = FuncAnimation(fig, update, frames=len(times), interval=1000.0 * trace.dt / frames_per_step,
                         blit=False, repeat=False, cache_frame_data=False)
    return fig, anim, animated, follow


def save_gif(trace: Trace, drawer: RoadDrawer, path: str | Path, fps: float | None = None,
             frames_per_step: int = FRAMES_PER_STEP, dpi: int = 80) -> Path:
    """Write the episode as an animated GIF; returns the path.

    ``fps`` defaults to ``frames_per_step / trace.dt`` (real time: one decision step per dt seconds).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, anim, animated, follow = _build(trace, drawer, frames_per_step, dpi)
    writer = _FastPillowWriter(fps=fps or frames_per_step / trace.dt, animated=animated, moving_camera=follow)
    anim.save(str(path), writer=writer, dpi=dpi)
    return path
