"""The CH controller in highway-env: seeded campaigns against highway-env's own IDM ego and a
constant-speed ego, and the measurements the adapter's tables rest on.

Needs the ``highway`` extra (``pip install -e '.[highway,fast]'``). Usage (from the repository root)::

    python bench/bench_highway.py --scenario merging --episodes 50          # one campaign table
    python bench/bench_highway.py --scenario all --episodes 200 --out hw.csv
    python bench/bench_highway.py --scenario intersection --density default --episodes 50
    python bench/bench_highway.py --replay intersection:ch:82               # one episode, step by step
    python bench/bench_highway.py --scenario overtaking --egos ch --lane-change-at 1.0   # the packaged instant
    python bench/bench_highway.py --lane-change                             # the marking-crossing time
    python bench/bench_highway.py --merge-end                               # the ramp obstacle's margin
    python bench/bench_highway.py --gif intersection:ch:3 --gif-every 5 --gif-scale 0.5 \
        --gif-out docs/figures/highway-env-intersection.gif             # highway-env's renderer

A campaign prints the markdown table of the README (``chmpc.adapters.highway_env.campaign``) and,
for every CH collision, the seed and what it hit; ``--out`` writes one CSV row per episode.
``--lane-change`` commands one lane change on a straight two-lane road at several speeds and
prints when the car's centre crosses the marking (interpolated between 15 Hz frames) and how far
over it is at the end of the period. ``--merge-end`` places the ego in the ramp's parallel
section at several x and speeds, commands the merge, and prints the latest x (at the command and
half a period later, the model's lane-change instant) that does not hit the obstacle at 310 m.
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from chmpc.adapters.highway_env import OVERRIDES, SCENARIOS, make_env, run_episode  # noqa: E402
from chmpc.adapters.highway_env.campaign import (  # noqa: E402
    TABLE_HEADER,
    run_campaign,
    summarize,
    table_row,
)
from chmpc.adapters.highway_env.control import CommandedVehicle  # noqa: E402
from chmpc.adapters.highway_env.envs import DENSITIES  # noqa: E402
from chmpc.adapters.highway_env.episode import MEMO_LIMIT, Safeguards, make_policy  # noqa: E402
from chmpc.gym import CHPolicy  # noqa: E402

CSV_FIELDS = ("scenario", "density", "ego", "seed", "steps", "crashed", "crash_with", "crash_kind", "completed",
              "time_to_complete", "closest_gap", "unsafe_steps", "crossing", "humans", "position_error",
              "speed_error", "lane_changes_refused", "shield_frames", "decisions", "decision_median", "decision_max", "cpu_median", "cpu_max",
              "over_period_wall", "over_period_cpu")


def policy_for(scenario: str, lane_change_at: float | None, memo_limit: int | None = MEMO_LIMIT) -> CHPolicy:
    """The CH controller on the adapter's tables (with another lane-change instant if given)."""
    if lane_change_at is None:
        return make_policy(scenario, memo_limit)
    tables = {k: dict(v) for k, v in OVERRIDES[scenario].items()}
    tables["safety"] = {**tables.get("safety", {}), "lane_change_at": lane_change_at}
    return CHPolicy(scenario, overrides=tables, memo_limit=memo_limit)


def car_brake_arg(text: str) -> float | None:
    return None if text == "none" else float(text)


def memo_limit_arg(text: str) -> int | None:
    """``--memo-limit``: a positive number of states, or "none"."""
    if text.lower() == "none":
        return None
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer or none, got {text!r}")
    return int(text)


def campaign(scenario: str, density: str, episodes: int, seed0: int, writer: csv.DictWriter | None,
             egos: tuple[str, ...], lane_change_at: float | None, memo_limit: int | None = MEMO_LIMIT,
             safeguards: Safeguards = Safeguards()) -> None:
    started = time.perf_counter()
    policy = policy_for(scenario, lane_change_at, memo_limit) if "ch" in egos else None
    eps = run_campaign(scenario, range(seed0, seed0 + episodes), egos=egos, density=density, policy=policy,
                       safeguards=safeguards,
                       progress=lambda e: print(f"  {e.ego:8s} seed {e.seed:4d}: {'CRASH ' + str(e.crash_with) if e.crashed else 'ok'}",
                                                file=sys.stderr) if e.crashed and e.ego == "ch" else None)
    wall = time.perf_counter() - started
    extra = "" if lane_change_at is None else f", lane_change_at = {lane_change_at}"
    extra += "" if memo_limit == MEMO_LIMIT else f", memo_limit = {memo_limit}"
    extra += "" if safeguards == Safeguards() else f", {safeguards}"
    print(f"\n### {scenario}, density {density}{extra}: seeds {seed0}..{seed0 + episodes - 1} ({wall:.0f} s)\n")
    print(TABLE_HEADER)
    for ego in egos:
        print(table_row(summarize(eps, ego)))
    s = summarize(eps, egos[0])
    if scenario == "intersection":
        print(f"\nEpisodes with a crossing car mapped as the human: {s.crossing} of {s.episodes}.")
    print(f"Load average (1, 5, 15 min) at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())} "
          f"on {os.cpu_count()} cores.")
    for e in eps:
        if e.ego == "ch" and e.crashed:
            print(f"CH collision: seed {e.seed}, with the {e.crash_with} ({e.crash_kind}) after {e.steps} steps; "
                  f"replay: python bench/bench_highway.py --replay {scenario}:ch:{e.seed} --density {density}"
                  + ("" if lane_change_at is None else f" --lane-change-at {lane_change_at}"))
    if writer is not None:
        for e in eps:
            times, cpu = np.array(e.decision_times or [0.0]), np.array(e.decision_cpu_times or [0.0])
            writer.writerow({**{k: getattr(e, k) for k in CSV_FIELDS if hasattr(e, k)},
                             "decision_median": float(np.median(times)), "decision_max": float(times.max()),
                             "cpu_median": float(np.median(cpu)), "cpu_max": float(cpu.max()),
                             "decisions": len(e.decision_times), "over_period_wall": int(np.sum(times > 1.0)),
                             "over_period_cpu": int(np.sum(cpu > 1.0))})


def replay(spec: str, density: str, lane_change_at: float | None, safeguards: Safeguards = Safeguards()) -> None:
    scenario, ego, seed = spec.split(":")
    ep = run_episode(scenario, ego, int(seed), density=density, policy=policy_for(scenario, lane_change_at),
                     safeguards=safeguards)
    print("step | mapped row (x1, y1, v1, x2, y2, v2) | action (a, change lane)")
    for i, row in enumerate(ep.rows):
        act = ep.actions[i] if i < len(ep.actions) else ""
        print(f"{i:4d} | {np.array2string(np.round(row, 2), max_line_width=200)} | {act}")
    print(ep)


def lane_change(frequency: int = 15) -> None:
    from highway_env.road.road import Road, RoadNetwork
    print("| speed [m/s] | centre crosses the marking [s] | lateral move at the period's end [m] (of 4) |\n|---|---|---|")
    for speed in (4.0, 6.0, 8.0, 10.0, 12.0, 20.0, 25.0, 30.0):
        road = Road(RoadNetwork.straight_road_network(2, speed_limit=30), np_random=np.random.RandomState(0))
        lane = road.network.get_lane(("0", "1", 0))
        car = CommandedVehicle(road, lane.position(100.0, 0.0), lane.heading_at(100.0), speed)
        road.vehicles.append(car)
        car.command(0.0, True, frequency, 1.0 / frequency)
        ys = [car.position[1]]
        for _ in range(frequency):
            road.act()
            road.step(1.0 / frequency)
            ys.append(car.position[1])
        y = np.array(ys)
        k = int(np.argmax(y >= 2.0))
        crossing = (k - 1 + (2.0 - y[k - 1]) / (y[k] - y[k - 1])) / frequency
        print(f"| {speed:g} | {crossing:.3f} | {y[-1]:.2f} |")


def merge_end() -> None:
    env = make_env("merging")
    print("| speed [m/s] | latest command x [m] | x half a period later [m] |\n|---|---|---|")
    for speed in (4.0, 6.0, 8.0, 10.0, 12.0):
        latest = None
        for x in np.arange(290.0, 312.0, 0.5):
            env.reset(seed=0)
            ego = env.vehicle
            index = ("b", "c", 2)
            lane = env.road.network.get_lane(index)
            ego.position = lane.position(x - 230.0, 0.0).astype(float)
            ego.heading, ego.speed = lane.heading_at(0.0), speed
            ego.lane_index, ego.lane, ego.target_lane_index, ego.route = index, lane, index, None
            env.road.vehicles = [ego]
            env.step(np.array([0.0, 1.0]))
            for _ in range(2):
                env.step(np.array([0.0, 0.0]))
            if ego.crashed:
                break
            latest = float(x)
        print(f"| {speed:g} | {latest} | {latest + 0.5 * speed} |")


def gif(spec: str, density: str, out: str, every: int, scale: float) -> None:
    from PIL import Image
    scenario, ego, seed = spec.split(":")
    frames: list = []
    ep = run_episode(scenario, ego, int(seed), density=density, render_mode="rgb_array", frames=frames)
    images = [Image.fromarray(f) for f in frames[::every] if f is not None]
    if scale != 1.0:
        images = [im.resize((round(im.width * scale), round(im.height * scale))) for im in images]
    # a few flat colours: the drawing has no gradients, and an adaptive palette keeps the file small
    images = [im.convert("P", palette=Image.Palette.ADAPTIVE, colors=32, dither=Image.Dither.NONE) for im in images]
    # every ``every``-th simulation frame (15 Hz), shown in real time
    images[0].save(out, save_all=True, append_images=images[1:], duration=round(1000 * every / 15), loop=0,
                   optimize=True)
    print(f"{out}: {len(images)} frames; crashed {ep.crashed}, completed {ep.completed}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="all", help="intersection, overtaking, merging or all")
    ap.add_argument("--density", default="one", help="a traffic preset of chmpc.adapters.highway_env.DENSITIES")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--out", help="CSV file, one row per episode")
    ap.add_argument("--egos", default="ch,idm,constant", help="comma-separated, of ch, idm, constant")
    ap.add_argument("--lane-change-at", type=float, help="the CH tables' safety.lane_change_at (default the adapter's 0.5)")
    ap.add_argument("--memo-limit", type=memo_limit_arg, default=MEMO_LIMIT,
                    help=f"states the CH controller's memo keeps before it starts afresh, or none (default {MEMO_LIMIT})")
    ap.add_argument("--no-traffic-guard", action="store_true",
                    help="the CH ego ignores the cars the game does not model (as before the guard)")
    ap.add_argument("--no-shield", action="store_true",
                    help="the CH ego without the braking shield under its plan and without its distance in the guard")
    ap.add_argument("--no-guard-human", action="store_true",
                    help="the traffic guard leaves the human to the game's prediction alone")
    ap.add_argument("--car-brake", type=car_brake_arg, default=Safeguards().car_brake,
                    help="the hardest braking [m/s^2] the guard assumes of the intersection's cars on their own paths, "
                         "or none: between 0 and their current acceleration (default %(default)s)")
    ap.add_argument("--replay", help="SCENARIO:EGO:SEED, one episode printed step by step")
    ap.add_argument("--lane-change", action="store_true")
    ap.add_argument("--merge-end", action="store_true")
    ap.add_argument("--gif", help="SCENARIO:EGO:SEED drawn by highway-env's renderer")
    ap.add_argument("--gif-out", default="highway.gif")
    ap.add_argument("--gif-every", type=int, default=1, help="keep every n-th simulation frame")
    ap.add_argument("--gif-scale", type=float, default=1.0)
    args = ap.parse_args()
    guard = not args.no_traffic_guard
    safeguards = Safeguards(traffic_guard=guard, shield=None if args.no_shield else Safeguards().shield,
                            guard_human=guard and not args.no_guard_human, car_brake=args.car_brake)
    print(f"python {platform.python_version()} on {platform.machine()}, {platform.node()}", file=sys.stderr)
    if args.lane_change:
        return lane_change()
    if args.merge_end:
        return merge_end()
    if args.replay:
        return replay(args.replay, args.density, args.lane_change_at, safeguards)
    if args.gif:
        return gif(args.gif, args.density, args.gif_out, args.gif_every, args.gif_scale)
    scenarios = SCENARIOS if args.scenario == "all" else (args.scenario,)
    handle = open(args.out, "w", newline="") if args.out else None
    writer = csv.DictWriter(handle, fieldnames=CSV_FIELDS) if handle else None
    if writer:
        writer.writeheader()
    try:
        for sc in scenarios:
            if args.density not in DENSITIES[sc]:
                raise SystemExit(f"--density must be one of {sorted(DENSITIES[sc])} for {sc}")
            campaign(sc, args.density, args.episodes, args.seed0, writer, tuple(args.egos.split(",")), args.lane_change_at,
                     args.memo_limit, safeguards)
    finally:
        if handle:
            handle.close()


if __name__ == "__main__":
    main()
