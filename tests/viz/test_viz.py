"""The pictures of chmpc.viz on small hand-built traces of each road kind."""

from __future__ import annotations

import ast
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from PIL import Image

from chmpc.scenarios.road import CAR_LENGTH, Highway, Intersection, MergeSection, MergingRoad
from chmpc.core.trace import StepDecision, Trace
from chmpc.viz import (car_patches, draw_scene, figure_for, first_confident_step, interpolate_poses,
                       plot_belief, save_case, save_gif)
from chmpc.viz.scene import CAR_WIDTH, MERGE_MARKING_COLOR, road_view

INTERSECTION = Intersection(lane_width=3.6, approach=45.0)
HIGHWAY = Highway(lane_width=3.6, x_min=-20.0, x_max=250.0)
MERGING = MergingRoad(Highway(3.6, -20.0, 200.0), MergeSection(20.0, 100.0))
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


@pytest.mark.parametrize(("name", "make", "road"), CASES, ids=IDS)
def test_panels_one_labelled_snapshot_per_step(tmp_path: Path, name, make, road) -> None:
    trace = make()
    fig = draw_scene(trace, road, steps=[0, 2, 4])
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert len(axes) == 3
    assert len(car_patches(fig, "ego")) == 3 and len(car_patches(fig, "human")) == 3
    assert sorted(step_labels(fig)) == ["t = 0", "t = 2", "t = 4"]
    for ax in axes:
        assert ax.get_aspect() == 1.0          # drawn to scale
        assert len(car_patches(ax)) == 2
    out = tmp_path / f"{name}.png"
    fig.savefig(out, dpi=60)
    assert out.stat().st_size > 1000
    with Image.open(out) as im:
        assert im.format == "PNG" and min(im.size) > 50


@pytest.mark.parametrize(("name", "make", "road"), CASES, ids=IDS)
def test_overlay_in_given_axes(name, make, road) -> None:
    trace = make()
    fig = Figure()
    ax = fig.add_subplot()
    assert draw_scene(trace, road, steps=[0, 1, 2], ax=ax) is fig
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
    assert (tmp_path / "compare.png").stat().st_size > 1000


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


@pytest.mark.parametrize(("name", "make", "road"), CASES, ids=IDS)
def test_gif_frames(tmp_path: Path, name, make, road) -> None:
    trace = make()
    path = save_gif(trace, road, tmp_path / f"{name}.gif", frames_per_step=3, dpi=50)
    assert path.stat().st_size > 1000 and path.stat().st_size < 2_000_000
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 3 * trace.n_steps + 1


def test_gif_follows_a_long_episode(tmp_path: Path) -> None:
    long_road = Highway(3.6, 0.0, 2000.0)
    trace = make_trace((0.0, RIGHT, 20.0, 0.0, LEFT, 20.0), [(0, 0, 0, 0)] * 12)   # 240 m
    path = save_gif(trace, long_road, tmp_path / "long.gif", frames_per_step=2, dpi=40)
    with Image.open(path) as im:
        assert im.n_frames == 25


def test_panels_follow_the_cars_of_a_long_episode() -> None:
    trace = make_trace((0.0, RIGHT, 25.0, 0.0, LEFT, 25.0), [(0, 0, 0, 0)] * 12)    # 300 m
    fig = draw_scene(trace, Highway(3.6, 0.0, 2000.0), steps=[0, 6, 12])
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


def test_intersection_interpolation_headings() -> None:
    times, poses = interpolate_poses(intersection_trace(), INTERSECTION, frames_per_step=2)
    assert np.allclose(poses[:, 0, 2], 0.0) and np.allclose(poses[:, 1, 2], math.pi / 2)
    assert np.allclose(poses[:, 0, 1], 0.0) and np.allclose(poses[:, 1, 0], 0.0)
    assert np.all(np.diff(poses[:, 1, 1]) > 0)    # the human keeps driving north


def test_save_case_writes_everything(tmp_path: Path) -> None:
    paths = save_case(overtaking_trace(), HIGHWAY, tmp_path / "out", "overtaking-level2", dpi=50, gif_dpi=40)
    assert set(paths) == {"scene", "belief", "gif"}
    for p in paths.values():
        assert p.exists() and p.stat().st_size > 500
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
    with pytest.raises(ValueError):
        draw_scene(trace, MERGING, steps=[0, 99])
    with pytest.raises(ValueError):
        draw_scene(trace, MERGING, layout="mosaic")
    short = Trace(levels=(1, 2), true_level=1, seed=None, states=((0.0, 1.0), (1.0, 2.0)), ego_actions=(0,),
                  env_actions=(0,), beliefs=((0.5, 0.5), (0.6, 0.4)), decisions=trace.decisions[:1],
                  decision_times=(0.0,))
    with pytest.raises(ValueError):
        draw_scene(short, MERGING)


def test_viz_imports_only_records_and_geometry() -> None:
    """The pictures read traces, road geometry, case results and campaign summaries; never the math."""
    viz = Path(__import__("chmpc.viz").viz.__file__).parent
    allowed = {"chmpc.core.trace", "chmpc.scenarios.road", "chmpc.eval.summary", "chmpc.studies.reproduce"}
    for src in viz.glob("*.py"):
        for node in ast.walk(ast.parse(src.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("chmpc"):
                assert node.module in allowed or node.module.startswith("chmpc.viz"), (src.name, node.module)
            if isinstance(node, ast.Import):
                for alias in node.names:
                    assert not alias.name.startswith("chmpc") or alias.name in allowed, (src.name, alias.name)
                    assert alias.name != "matplotlib.pyplot"


def test_headless_and_no_pyplot() -> None:
    code = ("import sys; import chmpc.viz as v; from chmpc.scenarios.road import Highway; "
            "from chmpc.core.trace import Trace, StepDecision; "
            "d = StepDecision(((1.0,),), 0.0, 1.0, None, True); "
            "t = Trace((1, 2), 1, 0, ((0., 1.8, 8., 10., 5.4, 8.), (8., 1.8, 8., 18., 5.4, 8.)), (0,), (0,), "
            "((.5, .5), (.6, .4)), (d,), (0.,)); "
            "v.draw_scene(t, Highway(3.6, 0., 100.)).savefig(sys.argv[1]); "
            "assert 'matplotlib.pyplot' not in sys.modules")
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "x.png"
        res = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True, text=True,
                             env={"PATH": "/usr/bin:/bin", "MPLBACKEND": ""})
        assert res.returncode == 0, res.stderr
        assert out.stat().st_size > 500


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
