"""The pictures of chmpc.viz on small hand-built traces of each road kind, drawn by each
road's drawer (the paper's three and one defined here)."""

from __future__ import annotations

import ast
import math
import subprocess
import sys
import tempfile
import types
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from PIL import Image

from helpers import assert_png

from chmpc.core.errors import ConfigError
from chmpc.core.trace import StepDecision, Trace
from chmpc.scenarios import load_scenario
from chmpc.scenarios.road import CAR_LENGTH, Highway, Intersection, MergeSection, MergingRoad
from chmpc.viz import (HighwayDrawer, IntersectionDrawer, MergingDrawer, car_patches, draw_scene, drawer_for,
                       figure_for, first_confident_step, interpolate_poses, plot_belief, save_case, save_gif)
from chmpc.viz.roads import MAX_SPAN, MERGE_MARKING_COLOR, VIEW_MARGIN
from chmpc.viz.scene import CAR_WIDTH, road_view

INTERSECTION = IntersectionDrawer(Intersection(lane_width=3.6, approach=45.0))
HIGHWAY = HighwayDrawer(Highway(lane_width=3.6, x_min=-20.0, x_max=250.0))
MERGING = MergingDrawer(MergingRoad(Highway(3.6, -20.0, 200.0), MergeSection(20.0, 100.0)))
RIGHT, LEFT = 1.8, 5.4


def make_trace(x0, plan, along=(0, 0), true_level=2, beliefs=None) -> Trace:
    """Roll the double integrator (dt = 1) through plan = [(a1, change1, a2, change2), ...]."""
    s = [float(v) for v in x0]
    states = [tuple(s)]
    for a1, c1, a2, c2 in plan:
        for car, (a, change) in enumerate(((a1, c1), (a2, c2))):
            b = 3 * car
            s[b + along[car]] += s[b + 2] + 0.5 * a
            s[b + 2] += a
            if change:
                s[b + 1] = LEFT if abs(s[b + 1] - RIGHT) < abs(s[b + 1] - LEFT) else RIGHT
        states.append(tuple(s))
    n = len(plan)
    if beliefs is None:
        q = [min(0.5 + 0.2 * t, 0.99) for t in range(n + 1)]
        beliefs = [(1 - p, p) for p in q]
    dec = StepDecision(gamma=((1.0,),), value=0.0, safety=1.0, upper_bound=None, feasible=True)
    return Trace(levels=(1, 2), true_level=true_level, seed=0, states=tuple(states),
                 ego_actions=(0,) * n, env_actions=(0,) * n, beliefs=tuple(beliefs),
                 decisions=(dec,) * n, decision_times=(0.0,) * n)


def intersection_trace() -> Trace:   # the ego yields to a human who goes first
    return make_trace((-25.0, 0.0, 8.0, 0.0, -25.0, 8.0),
                      [(-4, 0, 0, 0), (-4, 0, 0, 0), (0, 0, 0, 0), (4, 0, 0, 0), (4, 0, 0, 0)], along=(0, 1))


def overtaking_trace() -> Trace:     # the ego passes in the left lane and cuts back in
    return make_trace((-6.0, LEFT, 10.0, 0.0, RIGHT, 8.0),
                      [(2, 0, 0, 0), (2, 0, 0, 0), (0, 0, 0, 0), (0, 1, 0, 0), (0, 0, 0, 0)])


def merging_trace() -> Trace:        # the ego merges behind the human
    return make_trace((0.0, RIGHT, 8.0, 0.0, LEFT, 8.0),
                      [(-2, 0, 2, 0), (0, 0, 2, 0), (2, 1, 0, 0), (2, 0, 0, 0)])


CASES = [("intersection", intersection_trace, INTERSECTION), ("overtaking", overtaking_trace, HIGHWAY),
         ("merging", merging_trace, MERGING)]
IDS = [c[0] for c in CASES]


def step_labels(fig: Figure) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts if "t = " in t.get_text() or "t=" in t.get_text()]


def extent(patch) -> tuple[float, float]:
    xy = patch.get_xy()
    return float(np.ptp(xy[:, 0])), float(np.ptp(xy[:, 1]))


@pytest.mark.parametrize(("name", "make", "drawer"), CASES, ids=IDS)
def test_panels_one_labelled_snapshot_per_step(tmp_path: Path, name, make, drawer) -> None:
    trace = make()
    fig = draw_scene(trace, drawer, steps=[0, 2, 4])
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 3
    assert len(car_patches(fig, "ego")) == 3 and len(car_patches(fig, "human")) == 3
    assert sorted(step_labels(fig)) == ["t = 0", "t = 2", "t = 4"]
    for ax in axes:
        assert ax.get_aspect() == 1.0          # drawn to scale
        assert len(car_patches(ax)) == 2
    out = tmp_path / f"{name}.png"
    fig.savefig(out, dpi=60)
    with Image.open(out) as im:
        assert im.format == "PNG" and min(im.size) > 50


@pytest.mark.parametrize(("name", "make", "drawer"), CASES, ids=IDS)
def test_overlay_in_given_axes(name, make, drawer) -> None:
    trace = make()
    fig = Figure()
    ax = fig.add_subplot()
    assert draw_scene(trace, drawer, steps=[0, 1, 2], ax=ax) is fig
    bodies = car_patches(ax)
    assert len(bodies) == 6
    alphas = sorted({round(p.get_alpha(), 3) for p in bodies})
    assert len(alphas) == 3 and alphas[-1] == 1.0      # earlier snapshots more transparent
    labels = step_labels(fig)                           # each car at each step labelled t=k
    covered = sorted(int(k) for lab in labels for k in lab.removeprefix("t=").split(","))
    assert covered == [0, 0, 1, 1, 2, 2] and 4 <= len(labels) <= 6
    assert ax.get_aspect() == 1.0


def test_overlay_merges_labels_of_a_car_that_waits() -> None:
    trace = make_trace((-25.0, 0.0, 0.0, 0.0, -25.0, 8.0), [(0, 0, 0, 0), (0, 0, 0, 0)], along=(0, 1))
    fig = draw_scene(trace, INTERSECTION, layout="overlay")
    labels = step_labels(fig)
    assert "t=0,1,2" in labels and len(labels) == 4


def test_cars_to_scale_and_oriented_along_their_roads() -> None:
    fig = draw_scene(intersection_trace(), INTERSECTION, steps=[0])
    (ego,), (human,) = car_patches(fig, "ego"), car_patches(fig, "human")
    assert extent(ego) == pytest.approx((CAR_LENGTH, CAR_WIDTH))      # east-bound: long in x
    assert extent(human) == pytest.approx((CAR_WIDTH, CAR_LENGTH))    # north-bound: long in y
    assert ego.get_xy()[:, 0].mean() == pytest.approx(-25.0, abs=0.5)
    assert human.get_xy()[:, 1].mean() == pytest.approx(-25.0, abs=0.5)
    fig = draw_scene(overtaking_trace(), HIGHWAY, steps=[0])
    for car in car_patches(fig):
        assert extent(car) == pytest.approx((CAR_LENGTH, CAR_WIDTH))


def test_merge_section_drawn_grey_dashed() -> None:
    fig = draw_scene(merging_trace(), MERGING, steps=[0])
    ax = fig.axes[0]
    grey = [c for c in ax.collections if isinstance(c, LineCollection)
            and np.allclose(c.get_colors()[0][:3], np.array([0x9A, 0x9A, 0x9A]) / 255)]
    assert MERGE_MARKING_COLOR == "#9a9a9a" and len(grey) == 1
    xs = np.concatenate([seg[:, 0] for seg in grey[0].get_segments()])
    ys = np.concatenate([seg[:, 1] for seg in grey[0].get_segments()])
    assert xs.min() >= 20.0 and xs.max() <= 100.0 and len(grey[0].get_segments()) > 5
    assert np.allclose(ys, 3.6)
    assert ax.get_xlim()[0] <= 20.0 and ax.get_xlim()[1] >= 100.0    # the whole section in view


def test_comparison_figure_like_the_paper(tmp_path: Path) -> None:
    a, b = merging_trace(), make_trace((0.0, RIGHT, 8.0, 0.0, LEFT, 8.0), [(2, 0, -2, 0), (2, 1, 0, 0)],
                                       true_level=1)
    fig = figure_for([a, b], MERGING, steps=[0, 1, 2])
    labels = step_labels(fig)
    assert "(a-1)\nt = 0" in labels and "(b-3)\nt = 2" in labels and len(labels) == 6
    assert len(car_patches(fig)) == 12
    xlims = {ax.get_xlim() for ax in fig.axes}
    assert len(xlims) == 1                     # one scale for every panel
    fig.savefig(tmp_path / "compare.png", dpi=50)
    assert_png(tmp_path / "compare.png")


def test_belief_plot() -> None:
    trace = merging_trace()
    fig = plot_belief(trace)
    ax = fig.axes[0]
    labels = [line.get_label() for line in ax.lines]
    assert "level 1" in labels and "level 2 (true)" in labels
    assert any(np.allclose(line.get_ydata(), 0.9) for line in ax.lines)          # threshold
    curve = next(line for line in ax.lines if line.get_label() == "level 2 (true)")
    assert np.allclose(curve.get_ydata(), [b[1] for b in trace.beliefs])
    assert trace.beliefs[2][1] == 0.9  # reaching the threshold is not passing it
    assert first_confident_step(trace) == 3   # 0.5, 0.7, 0.9, 0.99: first above 0.9 at t = 3
    assert any(t.get_text() == "t = 3" for t in ax.texts)


def test_belief_plot_without_true_level() -> None:
    trace = make_trace((0.0, RIGHT, 8.0, 0.0, LEFT, 8.0), [(0, 0, 0, 0)], true_level=None)
    fig = plot_belief(trace)
    assert first_confident_step(trace) is None
    assert not any("(true)" in line.get_label() for line in fig.axes[0].lines)


@pytest.mark.parametrize(("name", "make", "drawer"), CASES, ids=IDS)
def test_gif_frames(tmp_path: Path, name, make, drawer) -> None:
    trace = make()
    path = save_gif(trace, drawer, tmp_path / f"{name}.gif", frames_per_step=3, dpi=50)
    assert path.stat().st_size < 2_000_000  # small enough for a README
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 3 * trace.n_steps + 1


def test_gif_follows_a_long_episode(tmp_path: Path) -> None:
    long_road = HighwayDrawer(Highway(3.6, 0.0, 2000.0))
    trace = make_trace((0.0, RIGHT, 20.0, 0.0, LEFT, 20.0), [(0, 0, 0, 0)] * 12)   # 240 m
    path = save_gif(trace, long_road, tmp_path / "long.gif", frames_per_step=2, dpi=40)
    with Image.open(path) as im:
        assert im.n_frames == 25


def test_panels_follow_the_cars_of_a_long_episode() -> None:
    trace = make_trace((0.0, RIGHT, 25.0, 0.0, LEFT, 25.0), [(0, 0, 0, 0)] * 12)    # 300 m
    fig = draw_scene(trace, HighwayDrawer(Highway(3.6, 0.0, 2000.0)), steps=[0, 6, 12])
    lows = [ax.get_xlim()[0] for ax in fig.axes]
    assert lows[0] < lows[1] < lows[2]
    for ax, k in zip(fig.axes, (0, 6, 12)):
        lo, hi = ax.get_xlim()
        assert lo < 25.0 * k < hi


def test_a_trace_without_steps(tmp_path: Path) -> None:
    trace = make_trace((0.0, RIGHT, 8.0, 20.0, LEFT, 8.0), [])
    assert len(car_patches(draw_scene(trace, HIGHWAY))) == 2
    plot_belief(trace)
    with Image.open(save_gif(trace, HIGHWAY, tmp_path / "still.gif", dpi=40)) as im:
        assert im.n_frames == 1


def test_interpolation_follows_the_double_integrator() -> None:
    trace = merging_trace()
    times, poses = interpolate_poses(trace, MERGING, frames_per_step=4)
    s = np.asarray(trace.states)
    assert len(times) == 4 * trace.n_steps + 1 and poses.shape == (len(times), 2, 3)
    at_steps = poses[::4]
    assert np.allclose(at_steps[:, 0, :2], s[:, 0:2]) and np.allclose(at_steps[:, 1, :2], s[:, 3:5])
    # Step 0: ego from x = 0 at 8 m/s braking at -2: x(0.5) = 4 - 0.25.
    assert poses[2, 0, 0] == pytest.approx(0.0 + 8.0 * 0.5 - 0.5 * 2.0 * 0.25)
    # Step 2 changes lane: half-way across, turned to the left, straight at the ends.
    mid = poses[4 * 2 + 2, 0]
    assert mid[1] == pytest.approx(0.5 * (RIGHT + LEFT)) and 0.0 < mid[2] < math.radians(20)
    assert at_steps[:, :, 2] == pytest.approx(0.0)


def two_second_merge() -> Trace:
    """The merging game at dt = 2 s, rolled by its own step: the ego brakes, then speeds up and
    changes lane; the human speeds up, then keeps its speed."""
    game = load_scenario("merging", {"episode": {"dt": 2.0}}).game
    ego, human = game.cars[0].actions, game.cars[1].actions
    plan = [((-2.0, False), 2.0), ((2.0, True), 0.0), ((0.0, False), 0.0)]
    s = np.array([[0.0, RIGHT, 8.0, 0.0, LEFT, 8.0]])
    states, u1s, u2s = [tuple(s[0])], [], []
    for (a1, change), a2 in plan:
        u1 = next(u for u in range(ego.n) if ego.accelerations[u] == a1 and ego.lane_change[u] == change)
        u2 = human.accelerations.index(a2)
        s = game.step(s, np.array([u1]), np.array([u2]))
        states.append(tuple(s[0]))
        u1s.append(u1)
        u2s.append(u2)
    n = len(plan)
    dec = StepDecision(gamma=((1.0,),), value=0.0, safety=1.0, upper_bound=None, feasible=True)
    return Trace(levels=(1, 2), true_level=2, seed=0, states=tuple(states), ego_actions=tuple(u1s),
                 env_actions=tuple(u2s), beliefs=((0.5, 0.5),) * (n + 1), decisions=(dec,) * n,
                 decision_times=(0.0,) * n, dt=game.dt)


def test_interpolation_follows_the_double_integrator_at_the_traces_dt(tmp_path: Path) -> None:
    """Each frame is the car at time tau dt of its step: s + v tau dt + a (tau dt)^2 / 2 with
    a = (v' - v) / dt (a dt = 1 reading would put the ego 0.5 m off half-way through a step)."""
    trace = two_second_merge()
    frames = 4
    times, poses = interpolate_poses(trace, MERGING, frames_per_step=frames)
    s = np.asarray(trace.states)
    assert len(times) == frames * trace.n_steps + 1
    for k in range(trace.n_steps):
        for j in range(frames):
            t = (j / frames) * trace.dt
            for car in (0, 1):
                v0, v1 = s[k, 3 * car + 2], s[k + 1, 3 * car + 2]
                a = (v1 - v0) / trace.dt
                true = s[k, 3 * car] + v0 * t + 0.5 * a * t * t
                assert poses[k * frames + j, car, 0] == pytest.approx(true, abs=1e-12)
    assert np.array_equal(poses[::frames, :, :2], s[:, [[0, 1], [3, 4]]])
    path = save_gif(trace, MERGING, tmp_path / "two-seconds.gif", frames_per_step=frames, dpi=30)
    with Image.open(path) as im:  # real time: a 2 s step over 4 frames is 500 ms a frame
        assert im.n_frames == frames * trace.n_steps + 1 and im.info["duration"] == 500


def test_a_trace_keeps_its_dt_and_an_older_one_reads_as_one_second() -> None:
    trace = two_second_merge()
    assert Trace.from_json(trace.to_json()) == trace and Trace.from_json(trace.to_json()).dt == 2.0
    older = trace.to_dict()
    del older["dt"]
    assert Trace.from_dict(older).dt == 1.0
    with pytest.raises(ValueError, match="dt"):
        replace(trace, dt=0.0)


def test_intersection_interpolation_headings() -> None:
    times, poses = interpolate_poses(intersection_trace(), INTERSECTION, frames_per_step=2)
    assert np.allclose(poses[:, 0, 2], 0.0) and np.allclose(poses[:, 1, 2], math.pi / 2)
    assert np.allclose(poses[:, 0, 1], 0.0) and np.allclose(poses[:, 1, 0], 0.0)
    assert np.all(np.diff(poses[:, 1, 1]) > 0)    # the human keeps driving north


def test_save_case_writes_everything(tmp_path: Path) -> None:
    paths = save_case(overtaking_trace(), HIGHWAY, tmp_path / "out", "overtaking-level2", dpi=50, gif_dpi=40)
    assert set(paths) == {"scene", "belief", "gif"}
    assert_png(paths["scene"])
    assert_png(paths["belief"])
    with Image.open(paths["gif"]) as im:
        assert im.format == "GIF" and im.n_frames > 1
    assert paths["gif"].name == "overtaking-level2.gif"


def test_views_keep_cars_in_sight() -> None:
    (lo, hi), _ = road_view(HIGHWAY, np.array([[260.0, RIGHT], [240.0, LEFT]]))   # past x_max
    assert lo < 240.0 - CAR_LENGTH / 2 and hi > 260.0 + CAR_LENGTH / 2
    (lo, hi), (ylo, yhi) = road_view(INTERSECTION, np.array([[-60.0, 0.0], [0.0, 3.0]]))
    assert lo < -60.0 - CAR_LENGTH / 2 and hi - lo == pytest.approx(yhi - ylo)


def test_bad_inputs() -> None:
    trace = merging_trace()
    with pytest.raises(TypeError):
        draw_scene(trace, object())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="drawer_for"):   # a road's geometry is not its drawer
        draw_scene(trace, MERGING.road)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="view"):
        save_gif(trace, object(), Path("never.gif"))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="layout"):
        draw_scene(trace, OneLaneDrawer(layout="diagonal"))  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        draw_scene(trace, MERGING, steps=[0, 99])
    with pytest.raises(ValueError):
        draw_scene(trace, MERGING, layout="mosaic")
    short = Trace(levels=(1, 2), true_level=1, seed=None, states=((0.0, 1.0), (1.0, 2.0)), ego_actions=(0,),
                  env_actions=(0,), beliefs=((0.5, 0.5), (0.6, 0.4)), decisions=trace.decisions[:1],
                  decision_times=(0.0,))
    with pytest.raises(ValueError):
        draw_scene(short, MERGING)


# -- a drawer that is not one of the paper's ----------------------------------------------
@dataclass(frozen=True)
class OneLaneDrawer:
    """A straight one-lane road from 0 to ``length`` along x (``along`` = 0, east-bound) or
    along y (``along`` = 1, north-bound), centred on the other axis; both cars drive on it.
    It implements chmpc.viz.roads.RoadDrawer without importing anything from chmpc."""

    length: float = 120.0
    width: float = 3.0
    along: int = 0
    layout: str = "strip"
    color: str = "#3cb371"

    def headings(self) -> tuple[float, float]:
        h = 0.0 if self.along == 0 else math.pi / 2
        return (h, h)

    def along_axes(self) -> tuple[int, int]:
        return (self.along, self.along)

    def draw(self, ax) -> None:
        lo, size = (0.0, -0.5 * self.width), (self.length, self.width)
        xy, (w, h) = (lo, size) if self.along == 0 else (lo[::-1], size[::-1])
        ax.add_patch(Rectangle(xy, w, h, facecolor=self.color, edgecolor="none", zorder=0, gid="road:one-lane"))

    def view(self, positions: np.ndarray, margin: float, max_span: float):
        s = positions[:, self.along]
        lon = (float(s.min()) - margin - 0.5 * CAR_LENGTH, float(s.max()) + margin + 0.5 * CAR_LENGTH)
        lat = (-self.width, self.width)
        return (lon, lat) if self.along == 0 else (lat, lon)

    def label_spot(self, pose: np.ndarray) -> tuple[float, float, str, str]:
        if self.along == 0:
            return float(pose[0]), 0.5 * self.width + 0.3, "center", "bottom"
        return 0.5 * self.width + 0.3, float(pose[1]), "left", "center"

    def yticks(self) -> tuple[float, ...] | None:
        return (-0.5 * self.width, 0.5 * self.width) if self.along == 0 else None


def one_lane_from_highway(road: Highway) -> OneLaneDrawer:
    """A factory a scenario's definition can name: one lane as long as the highway."""
    return OneLaneDrawer(length=road.x_max - road.x_min, width=road.lane_width)


ONE_LANE = [OneLaneDrawer(along=0, layout="strip"), OneLaneDrawer(along=1, layout="square")]
ONE_LANE_IDS = ["east-strip", "north-square"]


def one_lane_trace(along: int) -> Trace:
    """The ego follows the human down the lane, braking then speeding up."""
    x0 = [0.0, 0.0, 8.0, 0.0, 0.0, 6.0]
    x0[along], x0[3 + along] = 10.0, 30.0
    return make_trace(x0, [(-2, 0, 0, 0), (0, 0, 1, 0), (2, 0, 0, 0), (0, 0, 0, 0)], along=(along, along))


def centre(patch) -> np.ndarray:
    xy = patch.get_xy()
    return 0.5 * (xy.min(axis=0) + xy.max(axis=0))


@pytest.mark.parametrize("drawer", ONE_LANE, ids=ONE_LANE_IDS)
def test_a_drawer_of_ones_own_draws_the_panels(drawer: OneLaneDrawer) -> None:
    trace = one_lane_trace(drawer.along)
    steps = [0, 2, 4]
    fig = draw_scene(trace, drawer, steps=steps)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    s = np.asarray(trace.states)
    xlim, ylim = drawer.view(np.concatenate([s[steps, 0:2], s[steps, 3:5]]), VIEW_MARGIN, MAX_SPAN)
    assert len(axes) == 3 and sorted(step_labels(fig)) == ["t = 0", "t = 2", "t = 4"]
    for ax, k in zip(axes, steps):
        assert [p.get_gid() for p in ax.patches].count("road:one-lane") == 1     # its own road
        assert ax.get_xlim() == pytest.approx(xlim) and ax.get_ylim() == pytest.approx(ylim)   # its own view
        (ego,), (human,) = car_patches(ax, "ego"), car_patches(ax, "human")
        assert centre(ego) == pytest.approx(s[k, 0:2]) and centre(human) == pytest.approx(s[k, 3:5])
        for car in (ego, human):                                                  # along its own axis
            assert extent(car)[drawer.along] == pytest.approx(CAR_LENGTH)
            assert extent(car)[1 - drawer.along] == pytest.approx(CAR_WIDTH)
        if drawer.yticks() is not None:
            assert tuple(ax.get_yticks()) == pytest.approx(drawer.yticks())


@pytest.mark.parametrize("drawer", ONE_LANE, ids=ONE_LANE_IDS)
def test_a_drawer_of_ones_own_places_the_labels(drawer: OneLaneDrawer) -> None:
    trace = one_lane_trace(drawer.along)
    fig = Figure()
    ax = fig.add_subplot()
    draw_scene(trace, drawer, steps=[0, 1, 2], ax=ax)
    s = np.asarray(trace.states)
    h = drawer.headings()[0]
    spots = {drawer.label_spot(np.array([s[k, b], s[k, b + 1], h]))[:2] for k in (0, 1, 2) for b in (0, 3)}
    labels = {tuple(float(v) for v in t.get_position()) for t in ax.texts if t.get_text().startswith("t=")}
    assert labels == spots                         # every car moved: one label per car and step


@pytest.mark.parametrize("drawer", ONE_LANE, ids=ONE_LANE_IDS)
def test_a_drawer_of_ones_own_animates(tmp_path: Path, drawer: OneLaneDrawer) -> None:
    trace = one_lane_trace(drawer.along)
    times, poses = interpolate_poses(trace, drawer, frames_per_step=4)
    s = np.asarray(trace.states)
    along = drawer.along
    assert np.allclose(poses[::4, 0, :2], s[:, 0:2]) and np.allclose(poses[::4, 1, :2], s[:, 3:5])
    assert np.allclose(poses[:, :, 2], drawer.headings()[0])          # no lane change: never turned
    assert np.allclose(poses[:, :, 1 - along], 0.0)                   # on the lane's centre line
    # Step 0: the ego from 10 m at 8 m/s braking at -2: 10 + 8 * 0.25 - 0.5 * 2 * 0.25^2 a quarter in.
    assert poses[1, 0, along] == pytest.approx(10.0 + 8.0 * 0.25 - 0.5 * 2.0 * 0.25**2)
    path = save_gif(trace, drawer, tmp_path / "one-lane.gif", frames_per_step=3, dpi=50)
    with Image.open(path) as im:
        assert im.n_frames == 3 * trace.n_steps + 1
        first = np.asarray(im.convert("RGB")).reshape(-1, 3).astype(int)
    road_rgb = np.array([0x3C, 0xB3, 0x71])
    assert np.sum(np.all(np.abs(first - road_rgb) <= 6, axis=1)) > 100   # its road is in the picture


def test_drawer_for_builds_each_paper_scenarios_drawer() -> None:
    for name, cls in (("intersection", IntersectionDrawer), ("overtaking", HighwayDrawer), ("merging", MergingDrawer)):
        sc = load_scenario(name)
        drawer = drawer_for(sc)
        assert type(drawer) is cls and drawer.road == sc.road
        assert sc.definition.road_drawer == f"chmpc.viz.roads:{cls.__name__}"


def with_drawer(name: str, path: str):
    sc = load_scenario(name)
    return replace(sc, definition=replace(sc.definition, road_drawer=path))


def test_drawer_for_resolves_a_drawer_from_any_module(monkeypatch) -> None:
    module = types.ModuleType("one_lane_roads")
    module.one_lane = one_lane_from_highway   # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "one_lane_roads", module)
    sc = with_drawer("overtaking", "one_lane_roads:one_lane")
    drawer = drawer_for(sc)
    assert drawer == OneLaneDrawer(length=sc.road.x_max - sc.road.x_min, width=sc.road.lane_width)
    fig = draw_scene(one_lane_trace(0), drawer, steps=[0, 4])
    assert len(car_patches(fig)) == 4
    assert [p.get_gid() for ax in fig.axes for p in ax.patches].count("road:one-lane") == 2


@pytest.mark.parametrize(("path", "problem"), [
    ("chmpc_no_such_module:Drawer", "cannot import module"),
    ("chmpc.viz.roads:NoSuchDrawer", "has no attribute"),
    ("chmpc.viz.roads:MAX_SPAN", "not callable"),
    ("chmpc.viz.roads:strip_view", "cannot be built from a Highway"),
    ("builtins:str", "built a str, not a road drawer"),
    ("chmpc.viz.roads:", "must be 'module:attribute'"),
])
def test_drawer_for_names_the_field_and_the_problem(path: str, problem: str) -> None:
    with pytest.raises(ConfigError, match=problem) as err:
        drawer_for(with_drawer("overtaking", path))
    assert err.value.field == "scenario.road_drawer"


VIZ = Path(__import__("chmpc.viz").viz.__file__).parent
ROAD_CLASSES = {"Intersection", "Highway", "MergingRoad", "MergeSection"}


def imports_of(src: Path) -> list[tuple[str, str]]:
    """(module, name) of every ``from chmpc... import name`` and (module, "") of ``import chmpc...``."""
    out = []
    for node in ast.walk(ast.parse(src.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("chmpc"):
            out += [(node.module, alias.name) for alias in node.names]
        if isinstance(node, ast.Import):
            out += [(alias.name, "") for alias in node.names if alias.name.startswith("chmpc")]
    return out


def test_pictures_never_dispatch_on_a_roads_type() -> None:
    """Only the drawers know the road geometry classes; no module tests a road's type, and no
    module imports another's private names."""
    for src in VIZ.glob("*.py"):
        tree = ast.parse(src.read_text())
        names = {n.id for n in ast.walk(tree) if isinstance(n, ast.Name)} | {
            n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
        assert "road_kind" not in names, src.name
        for call in (n for n in ast.walk(tree) if isinstance(n, ast.Call)):
            if isinstance(call.func, ast.Name) and call.func.id in ("isinstance", "issubclass"):
                tested = {n.id for n in ast.walk(call.args[1]) if isinstance(n, ast.Name)}
                assert not tested & ROAD_CLASSES, (src.name, ast.unparse(call))
        if src.name != "roads.py":
            assert not names & ROAD_CLASSES, (src.name, names & ROAD_CLASSES)
        for module, name in imports_of(src):
            assert not name.startswith("_"), (src.name, module, name)


def test_viz_imports_only_records_and_geometry() -> None:
    """The pictures read traces, road geometry, scenario definitions, case results and campaign
    summaries; never the engine or a scenario's game."""
    allowed = {"chmpc.scenarios.road", "chmpc.scenarios.definition", "chmpc.scenarios.registry",
               "chmpc.eval.summary", "chmpc.studies.reproduce"}
    for src in VIZ.glob("*.py"):
        for module, _ in imports_of(src):
            ok = module in allowed or module.startswith(("chmpc.core.", "chmpc.viz"))
            assert ok, (src.name, module)
        for node in ast.walk(ast.parse(src.read_text())):
            if isinstance(node, ast.Import):
                assert all(alias.name != "matplotlib.pyplot" for alias in node.names), src.name
            if isinstance(node, ast.ImportFrom):
                assert node.module != "matplotlib" or all(a.name != "pyplot" for a in node.names), src.name


def test_headless_and_no_pyplot() -> None:
    code = ("import sys; import chmpc.viz as v; from chmpc.scenarios.road import Highway; "
            "from chmpc.core.trace import Trace, StepDecision; "
            "d = StepDecision(((1.0,),), 0.0, 1.0, None, True); "
            "t = Trace((1, 2), 1, 0, ((0., 1.8, 8., 10., 5.4, 8.), (8., 1.8, 8., 18., 5.4, 8.)), (0,), (0,), "
            "((.5, .5), (.6, .4)), (d,), (0.,)); "
            "road = v.HighwayDrawer(Highway(3.6, 0., 100.)); "
            "v.draw_scene(t, road).savefig(sys.argv[1]); v.save_gif(t, road, sys.argv[2], dpi=30); "
            "assert 'matplotlib.pyplot' not in sys.modules")
    src = str(VIZ.parents[1])   # the same chmpc as this test imports
    with tempfile.TemporaryDirectory() as tmp:
        out, gif = Path(tmp) / "x.png", Path(tmp) / "x.gif"
        res = subprocess.run([sys.executable, "-c", code, str(out), str(gif)], capture_output=True, text=True,
                             env={"PATH": "/usr/bin:/bin", "MPLBACKEND": "", "PYTHONPATH": src})
        assert res.returncode == 0, res.stderr
        assert_png(out)
        with Image.open(gif) as im:
            assert im.format == "GIF" and im.n_frames > 1


def test_success_vs_collision_markers_sit_at_the_exact_rates() -> None:
    """Each ego's marker is drawn at (100 x collision rate, 100 x success rate), also where two
    egos share a point (nested markers, no sideways offset)."""
    from chmpc.eval.summary import CellSummary, Estimate
    from chmpc.viz.campaign import draw_success_vs_collision

    def cell(ego: str, collision: float, success: float) -> CellSummary:
        def rate(v: float) -> Estimate:
            return Estimate(v, max(0.0, v - 0.02), min(1.0, v + 0.02))
        undefined = Estimate.undefined()
        return CellSummary(ego=ego, human="2", n=100, collisions=int(100 * collision), collision_rate=rate(collision),
                           violation_step_rate=rate(0.0), successes=int(100 * success), success_rate=rate(success),
                           completed=0, time_to_complete=undefined, cumulative_reward=undefined,
                           identifiable=False, identified=0, identified_fraction=undefined,
                           identify_step=undefined, decisions=0, decision_ms_median=0.0, decision_ms_p99=0.0)

    cells = [cell("ch", 0.068, 0.856), cell("oracle", 0.027, 0.964), cell("levelk-1", 0.027, 0.964)]
    ax = Figure().add_subplot()
    draw_success_vs_collision(ax, cells, ["ch", "oracle", "levelk-1"])
    markers = [line for line in ax.lines if line.get_marker() not in (None, "None", "", "|", "_")]
    points = sorted((round(float(line.get_xdata()[0]), 9), round(float(line.get_ydata()[0]), 9))
                    for line in markers)
    assert points == sorted([(6.8, 85.6), (2.7, 96.4), (2.7, 96.4)])
    sizes = [line.get_markersize() for line in markers]
    assert len(set(sizes)) == 3  # coincident egos nest instead of hiding each other


def test_a_state_frame_has_the_size_asked_and_fills_it_with_the_view() -> None:
    from chmpc.viz import state_frame
    from chmpc.viz.frame import filling

    frame = state_frame([-20.0, 0.0, 8.0, 0.0, -18.0, 8.0], INTERSECTION, label="t = 0", size=(320, 200))
    assert frame.shape == (200, 320, 3) and frame.dtype == np.uint8
    assert state_frame([0.0, RIGHT, 8.0, 10.0, RIGHT, 6.0], HIGHWAY).shape == (240, 960, 3)
    (x0, x1), (y0, y1) = filling((0.0, 10.0), (0.0, 10.0), 2.0)
    assert (x0, x1, y0, y1) == (-5.0, 15.0, 0.0, 10.0)  # widened about its centre to width / height = 2
    (x0, x1), (y0, y1) = filling((0.0, 40.0), (0.0, 10.0), 2.0)
    assert (x0, x1, y0, y1) == (0.0, 40.0, -5.0, 15.0)
    with pytest.raises(ValueError, match="state row"):
        state_frame([0.0, 1.0], HIGHWAY)
    with pytest.raises(ValueError, match="16 x 16"):
        state_frame([0.0, RIGHT, 8.0, 10.0, RIGHT, 6.0], HIGHWAY, size=(8, 100))
