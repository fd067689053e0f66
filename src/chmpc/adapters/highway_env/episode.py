"""One highway-env episode with a chosen ego, and what happened in it.

Egos (:data:`EGOS`): ``"ch"``, the paper's controller (:class:`CHDriver`: the mapping, then
:class:`chmpc.gym.CHPolicy` on the adapter's tables :data:`~chmpc.adapters.highway_env.configs.OVERRIDES`,
then :meth:`~chmpc.gym.CHPolicy.command` to the commanded vehicle); ``"idm"``, highway-env's
own IDM/MOBIL driver as the ego; ``"constant"``, the commanded vehicle at a = 0 that never
changes lane. All three follow the same route on the same seeded start.

Collision checking, both ways, every episode: highway-env's own crash flag (its 5 x 2 m
rectangles, ``vehicle.crashed``), with the car or obstacle hit and how (the ego's front into
the other's back, the other's front into the ego's back, or side / crossing; other cars may
crash into each other or into a stopped ego, highway-env issue #76); and chmpc's safe set
Omega (``game.is_safe``) on the mapped state of every decision instant, projected onto the
lattice (the state the controller decides at). A frame hook on the episode's road records
the closest gap between the ego's rectangle and any other car's at every simulation frame
(15 Hz), not only at decision instants.

Completion: intersection, highway-env's own ``has_arrived`` (25 m into the exit lane);
overtaking, the chmpc task on the mapped state (back in the overtaken car's lane, ahead of
it); merge, the mapped ego in the main road's lane. An episode ends at a crash, at completion,
or when highway-env terminates or truncates it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from chmpc.adapters.highway_env.configs import OVERRIDES
from chmpc.adapters.highway_env.envs import make_env
from chmpc.adapters.highway_env.geometry import rectangles_gap
from chmpc.adapters.highway_env.mapping import MAPPINGS, MappedState, Mapping
from chmpc.adapters.highway_env.shield import is_obstacle
from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray
from chmpc.gym import CHPolicy, project_state
from chmpc.gym.loading import load
from chmpc.scenarios import Scenario
from chmpc.scenarios.conflicts import PathConflict
from chmpc.scenarios.rss import SafeDistance

#: The egos an episode can run.
EGOS: tuple[str, ...] = ("ch", "idm", "constant")
#: Cars farther than this [m] (centre to centre) are not measured for the closest gap.
GAP_RANGE = 20.0


#: The most states the adapter's CH controller keeps in its level-k memo (``CHPolicy(memo_limit=)``):
#: highway-env's continuous states project onto new lattice states nearly every decision, so a
#: memo kept across a campaign only grows (50-70 thousand states an episode at the merge) and
#: its bookkeeping slows every decision; ``bench/bench_highway.py --memo-limit`` measures it.
MEMO_LIMIT = 100_000


def make_policy(scenario: str, memo_limit: int | None = MEMO_LIMIT) -> CHPolicy:
    """The CH controller on the adapter's tables for ``scenario`` (its own level-k memo, started
    afresh past ``memo_limit`` states)."""
    return CHPolicy(adapter_scenario(scenario), memo_limit=memo_limit)


#: The hardest braking [m/s^2] of highway-env's cars (``IDMVehicle.ACC_MAX``).
CAR_BRAKE = 6.0
#: The gap [m] the CH ego's safe distance keeps on top of RSS's (``SafeDistance.standstill``):
#: IDM's minimum gap s0 (Treiber et al. 2000); highway-env's IDM cars at a stop creep back and
#: forth (their speed dips below 0), which RSS's distance, ending at 0, leaves no room for.
STANDSTILL = 2.0


@dataclass(frozen=True)
class Safeguards:
    """What the CH ego runs with besides the game. ``traffic_guard``: the cars the game does not
    model are kept clear of as predicted (:func:`chmpc.scenarios.traffic.clear_of_traffic`; at
    the intersection the cars crossing the ego's path by
    :func:`~chmpc.scenarios.traffic.clear_of_crossing` and every car whose route comes near the
    ego's by its conflict set, :func:`~chmpc.scenarios.conflicts.clear_of_conflicts`), at
    ``shield``'s safe distance behind every car ahead; ``guard_human``: the human too, predicted
    at constant acceleration, a conservative check on top of the game's own prediction of it
    (at the intersection, and in the ego's lanes while it is ahead: :meth:`CHDriver.guarded`);
    ``shield``: RSS's safe distance that the braking shield keeps at every frame below the plan
    (:mod:`chmpc.adapters.highway_env.shield`; None: the plan alone, the separation only);
    ``car_brake`` [m/s^2]: the hardest braking assumed of a car on a path of its own (the
    intersection's conflict sets: its acceleration from -``car_brake``, or from its current
    one if lower, up to holding its speed or its current acceleration if higher; IDM cars brake
    hard for each other inside the intersection and stop in the ego's way); None: its
    acceleration between 0 and its current one."""

    traffic_guard: bool = True
    shield: SafeDistance | None = SafeDistance(standstill=STANDSTILL)
    guard_human: bool = True
    car_brake: float | None = CAR_BRAKE

    def __post_init__(self) -> None:
        for name in ("traffic_guard", "guard_human"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, f"must be True or False, got {getattr(self, name)!r}")
        brake = self.car_brake
        if brake is not None and (isinstance(brake, bool) or not isinstance(brake, (int, float))
                                  or not (np.isfinite(brake) and brake >= 0)):
            raise ConfigError("car_brake", f"must be None or a finite number >= 0, got {brake!r}")
        if self.shield is not None and not isinstance(self.shield, SafeDistance):
            raise ConfigError("shield", f"must be a SafeDistance or None, got {type(self.shield).__name__}")
        if self.guard_human and not self.traffic_guard:
            raise ConfigError("guard_human", "needs traffic_guard (the human is guarded as traffic)")


#: Without any: the plan against the game's one car only.
NO_SAFEGUARDS = Safeguards(traffic_guard=False, shield=None, guard_human=False)


class CHDriver:
    """The CH controller behind the mapping: a mapped state in, a command row out, with
    ``safeguards`` (:class:`Safeguards`)."""

    def __init__(self, policy: CHPolicy, safeguards: Safeguards = Safeguards()) -> None:
        self.policy = policy
        self.safeguards = safeguards
        self.shield = safeguards.shield

    def start(self, mapped: MappedState) -> None:
        self.policy.reset(mapped.row)

    def act(self, mapped: MappedState) -> FloatArray:
        if mapped.new_human:  # another driver: a fresh belief
            self.policy.reset(mapped.row)
        if self.safeguards.traffic_guard:
            traffic, crossing, conflicts = self.guarded(mapped)
            action = self.policy.act(mapped.row, traffic=traffic, keep=self.shield, crossing=crossing,
                                     conflicts=conflicts or None)
        else:
            action = self.policy.act(mapped.row)
        a, change = self.policy.command(action)
        return np.array([a, 1.0 if change else 0.0])

    def guarded(self, mapped: MappedState) -> tuple[FloatArray, FloatArray, list[PathConflict]]:
        """The guard's traffic and crossing rows and path conflicts, with ``guard_human`` the
        human's added: at the intersection as a crossing car and by its path's conflict set; in
        the ego's lanes while it is ahead of the ego (the distance to keep behind it; a human
        behind is left to the game, which predicts how it reacts to a cut-in, where the guard
        would hold it to its acceleration)."""
        traffic, crossing, human = mapped.traffic, mapped.crossing, mapped.human_row
        conflicts = list(mapped.conflicts)
        if self.safeguards.guard_human and human is not None:
            if mapped.human_crosses:
                crossing = np.vstack([crossing, human[None, :]])
                conflicts += [] if mapped.human_conflict is None else [mapped.human_conflict]
            elif human[0] >= mapped.row[0]:
                traffic = np.vstack([traffic, human[None, :]])
        brake = self.safeguards.car_brake
        if brake is not None:
            conflicts = [replace(c, acceleration_low=min(c.acceleration_low, -float(brake))) for c in conflicts]
        return traffic, crossing, conflicts


class ConstantDriver:
    """a = 0, no lane change (no shield: the baseline as it is)."""

    shield = None

    def start(self, mapped: MappedState) -> None:
        return None

    def act(self, mapped: MappedState) -> FloatArray:
        return np.array([0.0, 0.0])


class IDMDriver:
    """highway-env's IDM ego decides by itself; the action is ignored."""

    shield = None

    def start(self, mapped: MappedState) -> None:
        return None

    def act(self, mapped: MappedState) -> int:
        return 0


@dataclass
class FrameWatch:
    """Per simulation frame: the closest gap from the ego to another car, the first crash (its
    partner and kind), and with ``render`` an image. Installed on one episode's road
    (``road.step`` of that instance)."""

    ego: Any
    render: Callable[[], Any] | None = None  # called after every frame, its image kept in ``frames``
    frames: list = field(default_factory=list)
    closest_gap: float = np.inf
    crash_with: str | None = None
    crash_kind: str | None = None
    crash_partner: Any = None

    def install(self, road: Any) -> None:
        inner = road.step

        def step(dt: float) -> None:
            inner(dt)
            self.observe(road)
        road.step = step

    def observe(self, road: Any) -> None:
        ego = self.ego
        poly = ego.polygon()[:4]
        for v in road.vehicles:
            if v is ego or np.linalg.norm(v.position - ego.position) > GAP_RANGE:
                continue
            self.closest_gap = min(self.closest_gap, rectangles_gap(poly, v.polygon()[:4]))
        if ego.crashed and self.crash_kind is None:
            self.crash_partner, self.crash_kind = crash_partner(ego, road)
        if self.render is not None:
            self.frames.append(self.render())


def crash_partner(ego: Any, road: Any) -> tuple[Any, str]:
    """The car or obstacle the ego hit (the nearest crashed or touching one) and how."""
    candidates = [o for o in list(road.vehicles) + list(road.objects) if o is not ego]
    if not candidates:
        return None, "unknown"
    poly = ego.polygon()[:4]
    other = min(candidates, key=lambda o: (not getattr(o, "crashed", False) and not getattr(o, "hit", False),
                                           rectangles_gap(poly, o.polygon()[:4])))
    rel = other.position - ego.position
    ahead = float(rel @ ego.direction)
    aligned = abs(float(np.cos(other.heading - ego.heading))) > np.cos(np.radians(30.0))
    if is_obstacle(other):
        return other, "into an obstacle"
    if aligned and ahead > 0 and other.speed < 0.0 and ego.speed <= -other.speed:
        return other, "the other reversing into the ego"  # highway-env's IDM rolls back at a stop
    if aligned and ahead > 0:
        return other, "ego into the other's back"
    if aligned and ahead < 0:
        return other, "the other into the ego's back"
    return other, "side or crossing"


@dataclass(frozen=True)
class HighwayEpisode:
    """What happened in one episode (module docstring).

    ``crashed``: highway-env's flag on the ego; ``crash_with``: "human" (the car mapped as the
    game's human), "other car" or "obstacle"; ``crash_kind``: see :func:`crash_partner`;
    ``unsafe_steps``: decision instants whose mapped state is outside chmpc's Omega;
    ``closest_gap`` [m]: least gap between the ego's and another car's rectangles over every
    frame; ``crossing``: a crossing car was mapped as the human at some instant (intersection;
    always True elsewhere); ``decision_times`` [s]: per decision of the ego, the mapping and
    the policy, wall clock (``time.perf_counter``), and ``decision_cpu_times`` the process's
    CPU time over the same calls (``time.process_time``: on a machine shared with other
    work, what the decision itself cost); ``position_error`` / ``speed_error``: the largest
    projection errors; ``lane_changes_refused``: lane changes the ego was commanded where
    highway-env has no reachable neighbouring lane (the ramp before its section);
    ``shield_frames``: simulation frames the braking shield braked instead of the plan;
    ``rows``: the mapped rows at the decision instants (and the last state).
    """

    scenario: str
    ego: str
    density: str
    seed: int
    steps: int
    crashed: bool
    crash_with: str | None
    crash_kind: str | None
    completed: bool
    time_to_complete: float | None
    closest_gap: float
    unsafe_steps: int
    crossing: bool
    humans: int
    decision_times: tuple[float, ...]
    decision_cpu_times: tuple[float, ...]
    position_error: float
    speed_error: float
    lane_changes_refused: int
    shield_frames: int
    rows: tuple[tuple[float, ...], ...] = field(repr=False)
    actions: tuple[tuple[float, ...], ...] = field(repr=False)


def completed(scenario: str, env: Any, projected: FloatArray, game: Any) -> bool:
    """The task done (module docstring) at the current state."""
    if scenario == "intersection":
        return bool(env.has_arrived(env.vehicle))
    if scenario == "overtaking":
        return bool(game.in_lane(projected[1], "right") and projected[0] > projected[3])
    return bool(game.in_lane(projected[1], "left"))


def adapter_scenario(scenario: str) -> Scenario:
    """The packaged scenario with the adapter's tables (:data:`OVERRIDES`), loaded once per process."""
    if scenario not in OVERRIDES:
        raise ConfigError("scenario", f"must be one of {sorted(OVERRIDES)}, got {scenario!r}")
    if scenario not in _SCENARIOS:
        _SCENARIOS[scenario] = load(scenario, OVERRIDES[scenario])
    return _SCENARIOS[scenario]


_SCENARIOS: dict[str, Scenario] = {}


def run_episode(scenario: str, ego: str, seed: int, density: str = "one", policy: CHPolicy | None = None,
                render_mode: str | None = None, frames: list | None = None,
                safeguards: Safeguards = Safeguards()) -> HighwayEpisode:
    """One seeded episode of ``scenario`` with ``ego`` (:data:`EGOS`) at ``density``
    (:data:`~chmpc.adapters.highway_env.envs.DENSITIES`). ``policy``: the CH controller to
    reuse (its memo carries over between episodes; :func:`make_policy` by default);
    ``frames``: a list to append an ``env.render()`` image to at the start and after every
    simulation frame (with ``render_mode="rgb_array"``: highway-env's own renderer);
    ``safeguards``: the CH ego's (:class:`Safeguards`; the baselines run without)."""
    if ego not in EGOS:
        raise ConfigError("ego", f"must be one of {list(EGOS)}, got {ego!r}")
    drivers = {"ch": lambda: CHDriver(policy or make_policy(scenario), safeguards), "idm": IDMDriver,
               "constant": ConstantDriver}
    driver = drivers[ego]()
    sc = driver.policy.scenario if ego == "ch" else adapter_scenario(scenario)
    env = make_env(scenario, ego="idm" if ego == "idm" else "commanded", density=density, render_mode=render_mode)
    try:
        return drive(env, sc, ego, density, seed, driver, frames)
    finally:
        env.close()


def drive(env: Any, sc: Scenario, ego: str, density: str, seed: int, driver: Any,
          frames: list | None = None) -> HighwayEpisode:
    """Run ``driver`` in ``env`` from ``reset(seed=seed)`` to the episode's end (module docstring)."""
    scenario = sc.name
    env.reset(seed=seed)
    if driver.shield is not None:
        env.vehicle.shield = driver.shield
    mapping: Mapping = MAPPINGS[scenario](sc)
    watch = FrameWatch(env.vehicle, render=env.render if frames is not None else None,
                       frames=frames if frames is not None else [])
    watch.install(env.road)
    mapped = mapping.reset(env)
    driver.start(mapped)
    game = sc.game
    rows, actions, times, cpu, humans = [], [], [], [], {}  # humans: id -> car, held so no id is reused
    unsafe, pos_err, speed_err, done_at, ended, t = 0, 0.0, 0.0, None, False, 0
    if frames is not None:
        frames.append(env.render())
    while True:
        projection = project_state(sc, mapped.row)
        pos_err, speed_err = max(pos_err, projection.position_error), max(speed_err, projection.speed_error)
        unsafe += int(not game.is_safe(projection.state.reshape(1, -1), t)[0])
        rows.append(tuple(float(x) for x in mapped.row))
        if mapped.human is not None:
            humans[id(mapped.human)] = mapped.human
        if completed(scenario, env, projection.state, game):
            done_at = float(env.time)
        if env.vehicle.crashed or done_at is not None or ended:
            break
        t0, c0 = time.perf_counter(), time.process_time()
        action = driver.act(mapped)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
        actions.append(tuple(np.atleast_1d(np.asarray(action, dtype=np.float64)).tolist()))
        _, _, terminated, truncated, _ = env.step(action)
        ended = bool(terminated or truncated)
        t += 1
        mapped = mapping.map(env)
    crash_with = None
    if env.vehicle.crashed:
        crash_with = ("obstacle" if watch.crash_kind == "into an obstacle"
                      else "human" if watch.crash_partner is mapping.human else "other car")
    return HighwayEpisode(scenario, ego, density, seed, t, bool(env.vehicle.crashed), crash_with, watch.crash_kind,
                          done_at is not None and not env.vehicle.crashed, done_at, float(watch.closest_gap),
                          unsafe, bool(humans) if scenario == "intersection" else True, len(humans),
                          tuple(times), tuple(cpu), pos_err, speed_err,
                          int(getattr(env.vehicle, "lane_change_refused", 0)),
                          int(getattr(env.vehicle, "shield_frames", 0)), tuple(rows), tuple(actions))
