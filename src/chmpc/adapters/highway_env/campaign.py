"""Seeded highway-env campaigns: every ego on the same seeds, and the table of what happened.

Seed i is ``env.reset(seed=i)`` for each ego, so the CH, IDM and constant-speed egos start from
the same highway-env draw (start positions, speeds, traffic); the traffic then reacts to each
ego as highway-env's IDM/MOBIL cars do. The CH controller of a campaign is one
:class:`chmpc.gym.CHPolicy` whose level-k memo carries over from episode to episode, as a
deployed controller's would, and starts afresh past its ``memo_limit``
(:data:`~chmpc.adapters.highway_env.episode.MEMO_LIMIT` states by default).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from chmpc.adapters.highway_env.episode import EGOS, HighwayEpisode, Safeguards, make_policy, run_episode
from chmpc.core.errors import ConfigError
from chmpc.gym import CHPolicy

#: The policy period [s] (highway-env's policy_frequency = 1 Hz).
PERIOD = 1.0


def run_campaign(scenario: str, seeds: Iterable[int], egos: tuple[str, ...] = EGOS, density: str = "one",
                 progress: Callable[[HighwayEpisode], None] | None = None,
                 policy: CHPolicy | None = None, safeguards: Safeguards = Safeguards()) -> list[HighwayEpisode]:
    """Every ego of ``egos`` on every seed (seed-major), ``progress`` called after each episode;
    ``policy``: the CH controller (:func:`make_policy` by default; another to try other tables);
    ``safeguards``: the CH ego's (:class:`~chmpc.adapters.highway_env.episode.Safeguards`)."""
    unknown = [e for e in egos if e not in EGOS]
    if unknown:
        raise ConfigError("egos", f"must be among {list(EGOS)}, got {unknown}")
    if policy is None and "ch" in egos:
        policy = make_policy(scenario)
    episodes = []
    for seed in seeds:
        for ego in egos:
            ep = run_episode(scenario, ego, int(seed), density=density, policy=policy if ego == "ch" else None,
                             safeguards=safeguards)
            episodes.append(ep)
            if progress is not None:
                progress(ep)
    return episodes


@dataclass(frozen=True)
class EgoSummary:
    """One ego's campaign: counts over episodes, times over completed episodes, gaps over
    all, decision times over every decision (seconds; wall clock and CPU, and how many took
    longer than the 1 s policy period on the wall clock); ``shielded``: episodes in which the
    braking shield braked at some frame, ``shield_frames`` those frames in all."""

    ego: str
    episodes: int
    crossing: int
    collisions: int
    with_human: int
    with_other: int
    with_obstacle: int
    outside_omega: int
    completed: int
    time_to_complete: float | None
    closest_gap_min: float
    closest_gap_median: float
    decision_median: float
    decision_p99: float
    decision_max: float
    cpu_median: float
    cpu_p99: float
    cpu_max: float
    over_period: int
    cpu_over_period: int
    decisions: int
    shielded: int
    shield_frames: int


def summarize(episodes: list[HighwayEpisode], ego: str) -> EgoSummary:
    """The summary of ``ego``'s episodes."""
    mine = [e for e in episodes if e.ego == ego]
    if not mine:
        raise ConfigError("ego", f"no episode of {ego!r}")
    times = np.array([t for e in mine for t in e.decision_times] or [0.0])
    cpu = np.array([t for e in mine for t in e.decision_cpu_times] or [0.0])
    done = [e.time_to_complete for e in mine if e.completed]
    gaps = np.array([e.closest_gap for e in mine])
    crash = [e for e in mine if e.crashed]
    return EgoSummary(ego, len(mine), sum(e.crossing for e in mine), len(crash),
                      sum(e.crash_with == "human" for e in crash), sum(e.crash_with == "other car" for e in crash),
                      sum(e.crash_with == "obstacle" for e in crash), sum(e.unsafe_steps > 0 for e in mine),
                      len(done), float(np.median(done)) if done else None, float(gaps.min()), float(np.median(gaps)),
                      float(np.median(times)), float(np.percentile(times, 99)), float(times.max()),
                      float(np.median(cpu)), float(np.percentile(cpu, 99)), float(cpu.max()),
                      int(np.sum(times > PERIOD)), int(np.sum(cpu > PERIOD)), sum(len(e.decision_times) for e in mine),
                      sum(e.shield_frames > 0 for e in mine), sum(e.shield_frames for e in mine))


TABLE_HEADER = ("| ego | episodes | collisions (human / other car / obstacle) | outside chmpc's Omega | completed | "
                "time to complete, median [s] | closest gap min / median [m] | decision wall median / p99 / max [ms] "
                "| decision CPU median / p99 / max [ms] | decisions over 1 s (wall / CPU) | shield braked: episodes (frames) |\n"
                "|---|---|---|---|---|---|---|---|---|---|---|")


def table_row(s: EgoSummary) -> str:
    """A markdown row of :data:`TABLE_HEADER`."""
    ttc = "-" if s.time_to_complete is None else f"{s.time_to_complete:.0f}"
    ch = s.ego == "ch"  # the baselines' decisions are highway-env's own or a constant: not timed here
    wall = f"{1000 * s.decision_median:.0f} / {1000 * s.decision_p99:.0f} / {1000 * s.decision_max:.0f}" if ch else "-"
    cpu = f"{1000 * s.cpu_median:.0f} / {1000 * s.cpu_p99:.0f} / {1000 * s.cpu_max:.0f}" if ch else "-"
    over = f"{s.over_period} / {s.cpu_over_period} of {s.decisions}" if ch else "-"
    return (f"| {s.ego} | {s.episodes} | {s.collisions} ({s.with_human} / {s.with_other} / {s.with_obstacle}) | "
            f"{s.outside_omega} | {s.completed} | {ttc} | {s.closest_gap_min:.2f} / {s.closest_gap_median:.2f} | "
            f"{wall} | {cpu} | {over} | {s.shielded} ({s.shield_frames}) |")
