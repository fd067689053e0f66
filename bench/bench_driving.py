"""Driving benchmark of chmpc: decision time per step in the three Section V scenarios.

For each scenario (intersection, overtaking, merging) and a level-1 and a level-2 human, from the
packaged default start with seed 0, it measures:

1. cold: fresh level-k models, the closed loop (``chmpc.run_episode``): median and max decision
   time per step, the first decision's time, and the number of states the models touched;
2. the offline tables of the level-k models for the default start (``chmpc.engine.tables``, shared by
   both human levels): build seconds, roots, states, file size on disk, reload time from disk;
3. warm: the closed loop on the tables reloaded from disk (a fresh reload for every run, so no
   run profits from another's misses): median / p90 / max decision time per step and the table
   hit rate (a decision during which the models' graph met no new state is a hit); and, with
   the same tables, the closed loop from 3-4 other starts near the default (they were not
   tabulated, so they miss);
4. growth: the intersection, cold, with |A| in {3, 5, 7} for both cars and horizon N in
   {2, 3, 4}: the first decision's time and the closed-loop median, with the fitted exponents;
5. exactness: the engine approximates nothing (no pruning), so the decisions made on the tables
   must equal the cold ones: same actions, same states, values within 1e-9. This is asserted
   (exit status 1 otherwise) and the largest differences are printed.

The goal (issue 3, item 5): a median decision under 10 ms per step in every scenario, the table
build counted separately, cached on disk, under 30 s.

Usage (from the repository root)::

    python bench/bench_driving.py --quick             # ~1.5-2.5 minutes
    python bench/bench_driving.py --out driving.md    # the full run, < 10 minutes on 2 cores
    python bench/bench_driving.py --cache-dir ~/.cache/chmpc   # keep the tables between runs
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


from blas_threads import blas_threads_summary, limit_blas_threads, usable_cpus  # noqa: E402  (before numpy)

if __name__ == "__main__":
    limit_blas_threads(sys.argv[1:])

import numpy as np

import chmpc
from chmpc.engine import tables
from chmpc.scenarios import Scenario, load_scenario

SCENARIOS = ("intersection", "overtaking", "merging")
HUMAN_LEVELS = (1, 2)
SEED = 0
GOAL_MEDIAN_S = 0.010      # the goal: median decision per step under 10 ms
GOAL_BUILD_S = 30.0        # and the offline table build under 30 s
EXACT_TOL = 1e-9           # tables vs cold: values within this

#: Other starts near each default (overrides of the ``initial`` table), in the order run;
#: --quick runs the first three. None of them is tabulated: the tables are the default start's.
NEIGHBOURS: dict[str, list[tuple[str, dict[str, Any]]]] = {
    "intersection": [
        ("human 2 m further (27 m)", {"human": {"position": -27.0}}),
        ("human 2 m closer (23 m)", {"human": {"position": -23.0}}),
        ("both 30 m out", {"ego": {"position": -30.0}, "human": {"position": -30.0}}),
        ("both at 6 m/s", {"ego": {"speed": 6}, "human": {"speed": 6}}),
    ],
    "overtaking": [
        ("gap 4 m", {"ego": {"x": -4.0}}),
        ("gap 8 m", {"ego": {"x": -8.0}}),
        ("human at 6 m/s", {"human": {"speed": 6}}),
        ("ego at 12 m/s", {"ego": {"speed": 12}}),
    ],
    "merging": [
        ("human 4 m ahead", {"human": {"x": 4.0}}),
        ("human 4 m behind", {"human": {"x": -4.0}}),
        ("human at 6 m/s", {"human": {"speed": 6}}),
        ("ego at 10 m/s", {"ego": {"speed": 10}}),
    ],
}

#: The growth grid: |A| -> the acceleration set of both cars (v_max stays 8), and the horizons.
ACCELERATIONS = {3: [-2, 0, 2], 5: [-4, -2, 0, 2, 4], 7: [-6, -4, -2, 0, 2, 4, 6]}
HORIZONS = (2, 3, 4)


# -- the closed loop, instrumented --------------------------------------------------------
class Budget(Exception):
    """A closed loop stopped because it ran past its time budget."""


class CountingAgent(chmpc.CHAgent):
    """The CH ego, recording each decision and how many new states the models met during it."""

    def __init__(self, models: chmpc.LevelKModels, budget_s: float | None = None) -> None:
        super().__init__(models)
        self.new_states: list[int] = []
        self.outside: int = 0              # new states met between decisions (should stay 0)
        self.decisions: list[chmpc.Decision] = []
        self.times: list[float] = []       # own timing, kept when the loop is stopped
        self._budget_s = budget_s
        self._began = time.perf_counter()
        self._last_n: int | None = None

    def decide(self) -> chmpc.Decision:
        if self._budget_s is not None and time.perf_counter() - self._began > self._budget_s:
            raise Budget
        graph = self.models.graph
        n0 = graph.n_states
        if self._last_n is not None:
            self.outside += n0 - self._last_n
        t0 = time.perf_counter()
        d = super().decide()
        self.times.append(time.perf_counter() - t0)
        self._last_n = graph.n_states
        self.new_states.append(graph.n_states - n0)
        self.decisions.append(d)
        return d


@dataclass
class Run:
    """One closed-loop episode."""

    times: list[float]
    new_states: list[int]
    outside: int
    decisions: list[chmpc.Decision]
    trace: Any
    states_after: int
    stopped: bool = False

    @property
    def hits(self) -> int:
        return sum(1 for n in self.new_states if n == 0)

    @property
    def hit_rate(self) -> float:
        return self.hits / len(self.new_states) if self.new_states else float("nan")


def run_loop(scenario: Scenario, models: chmpc.LevelKModels, level: int,
             budget_s: float | None = None) -> Run:
    """The CH ego against a level-``level`` human from ``scenario.x0``, seed 0."""
    agent = CountingAgent(models, budget_s)
    human = chmpc.LevelKHuman(models, level)
    try:
        trace = chmpc.run_episode(scenario.game, agent, human, scenario.x0, scenario.steps,
                                  np.random.default_rng(SEED), done=scenario.done, seed=SEED)
    except Budget:
        return Run(agent.times, agent.new_states, agent.outside, agent.decisions, None,
                   models.graph.n_states, stopped=True)
    return Run(list(trace.decision_times), agent.new_states, agent.outside, agent.decisions,
               trace, models.graph.n_states)


def cold_run(scenario: Scenario, level: int, budget_s: float | None = None) -> Run:
    return run_loop(scenario, chmpc.LevelKModels(scenario.game, scenario.spec), level, budget_s)


# -- statistics and formatting --------------------------------------------------------------
def median(xs: list[float]) -> float:
    return statistics.median(xs) if xs else float("nan")


def p90(xs: list[float]) -> float:
    return float(np.percentile(xs, 90)) if xs else float("nan")


def ms(s: float | None) -> str:
    if s is None or (isinstance(s, float) and math.isnan(s)):
        return "—"
    v = 1e3 * s
    if v < 10:
        return f"{v:.2f}"
    return f"{v:.1f}" if v < 1000 else f"{v:,.0f}"


def secs(s: float | None) -> str:
    if s is None or (isinstance(s, float) and math.isnan(s)):
        return "—"
    return f"{s:.3f}" if s < 1 else f"{s:.2f}" if s < 100 else f"{s:.0f}"


def pct(x: float) -> str:
    return "—" if math.isnan(x) else f"{100 * x:.0f}%"


def hits(run: Run) -> str:
    return f"{run.hits}/{len(run.new_states)} ({pct(run.hit_rate)})"


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def loadavg() -> str:
    try:
        return "/".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "?"


def environment() -> str:
    return (f"python {platform.python_version()} | numpy {np.__version__} | chmpc "
            f"{getattr(chmpc, '__version__', '?')} | {platform.machine()} {platform.system()} | "
            f"usable CPUs {usable_cpus()} | {blas_threads_summary()}")


# -- exactness ----------------------------------------------------------------------------
@dataclass
class Compare:
    """Tables vs cold on one case: same path and actions, largest differences."""

    label: str
    steps: int
    same_path: bool = True
    first_diff: str = ""
    d_value: float = 0.0
    d_safety: float = 0.0
    d_gamma: float = 0.0

    @property
    def ok(self) -> bool:
        return self.same_path and max(self.d_value, self.d_safety, self.d_gamma) <= EXACT_TOL


def compare(label: str, cold: Run, warm: Run) -> Compare:
    c = Compare(label, min(len(cold.decisions), len(warm.decisions)))
    tc, tw = cold.trace, warm.trace
    if len(cold.decisions) != len(warm.decisions):
        c.same_path, c.first_diff = False, f"{len(cold.decisions)} vs {len(warm.decisions)} steps"
    for i, (a, b) in enumerate(zip(cold.decisions, warm.decisions)):
        if a.action != b.action or tc.env_actions[i] != tw.env_actions[i] \
                or tc.states[i + 1] != tw.states[i + 1]:
            c.same_path = False
            c.first_diff = c.first_diff or f"step {i}"
        if a.feasible != b.feasible:
            c.same_path = False
            c.first_diff = c.first_diff or f"feasibility at step {i}"
        c.d_value = max(c.d_value, abs(a.value - b.value))
        c.d_safety = max(c.d_safety, abs(a.safety - b.safety))
        c.d_gamma = max(c.d_gamma, float(np.max(np.abs(np.asarray(a.gamma) - np.asarray(b.gamma)))))
    return c


# -- per scenario -------------------------------------------------------------------------
@dataclass
class ScenarioResult:
    name: str
    cold: dict[int, list[Run]] = field(default_factory=dict)
    build: tables.TableBuild | None = None
    build_total_s: float | None = None       # cached_models' call: tabulate + save
    build_cpu_s: float | None = None         # this process' CPU time during that call
    file_bytes: int | None = None
    reload_s: list[float] = field(default_factory=list)
    table_states: int = 0
    warm: dict[int, list[Run]] = field(default_factory=dict)
    others: list[tuple[str, int, Run, Run]] = field(default_factory=list)   # label, level, warm, cold
    compares: list[Compare] = field(default_factory=list)


def table_file(sc: Scenario, cache_dir: Path, depth: int) -> Path:
    """The file :func:`chmpc.engine.tables.cached_models` uses for the default start (same key)."""
    key = tables.fingerprint((sc.config, np.asarray(sc.x0).tolist(), depth), sc.spec)
    path = cache_dir / f"{sc.name}-{key}.npz"
    if path.is_file():
        return path
    found = sorted(cache_dir.glob(f"{sc.name}-*.npz"), key=lambda p: p.stat().st_mtime)
    return found[-1] if found else path


def bench_scenario(name: str, opts: argparse.Namespace, log) -> ScenarioResult:
    res = ScenarioResult(name)
    sc = load_scenario(name)
    cache_dir = Path(opts.cache_dir)

    def load() -> tuple[chmpc.LevelKModels, float]:
        t0 = time.perf_counter()
        models, build = tables.cached_models(sc.game, sc.spec, sc.config, cache_dir, sc.x0,
                                             opts.depth, sc.done, name)
        dt = time.perf_counter() - t0
        if build is not None:
            raise RuntimeError(f"{name}: the tables were rebuilt instead of read from {cache_dir}")
        return models, dt

    # 1. cold
    for level in HUMAN_LEVELS:
        res.cold[level] = [cold_run(sc, level) for _ in range(opts.reps)]
        r = res.cold[level]
        log(f"{name} level-{level} cold: median {ms(median([t for x in r for t in x.times]))} ms")

    # 2. the tables of the default start, built (unless cached and no --rebuild) and reloaded
    path = table_file(sc, cache_dir, opts.depth)
    if opts.rebuild and path.is_file():
        path.unlink()
    t0, c0 = time.perf_counter(), time.process_time()
    models, build = tables.cached_models(sc.game, sc.spec, sc.config, cache_dir, sc.x0,
                                         opts.depth, sc.done, name)
    if build is not None:
        res.build, res.build_total_s = build, time.perf_counter() - t0
        res.build_cpu_s = time.process_time() - c0
    del models
    path = table_file(sc, cache_dir, opts.depth)
    res.file_bytes = path.stat().st_size if path.is_file() else None
    log(f"{name} tables: {res.build.seconds if res.build else 'cached'} s, {res.file_bytes} bytes")

    # 3. warm: every run on a fresh reload of the tables
    for level in HUMAN_LEVELS:
        res.warm[level] = []
        for _ in range(opts.reps):
            models, dt = load()
            res.reload_s.append(dt)
            res.table_states = models.graph.n_states
            res.warm[level].append(run_loop(sc, models, level))
        r = res.warm[level]
        log(f"{name} level-{level} warm: median {ms(median([t for x in r for t in x.times]))} ms, "
            f"hits {r[0].hits}/{len(r[0].new_states)}")
        res.compares.append(compare(f"{name}, default start, level-{level}",
                                    res.cold[level][0], res.warm[level][0]))

    # other starts with the same tables (the default start's game, another x0)
    for label, initial in NEIGHBOURS[name][:opts.neighbours]:
        other = load_scenario(name, {"initial": initial})
        if dataclasses.replace(other.config, initial=sc.config.initial) != sc.config:
            raise RuntimeError(f"{name} {label}: the start changes more than the initial state")
        start = Scenario(name, other.config, sc.game, sc.spec, other.x0, sc.task, sc.steps)
        for level in HUMAN_LEVELS:
            models, _ = load()
            warm = run_loop(start, models, level)
            del models
            cold = cold_run(start, level)
            res.others.append((label, level, warm, cold))
            res.compares.append(compare(f"{name}, {label}, level-{level}", cold, warm))
            log(f"{name} {label} level-{level}: hits {warm.hits}/{len(warm.new_states)}, "
                f"median {ms(median(warm.times))} ms (cold {ms(median(cold.times))} ms)")
    return res


# -- growth -------------------------------------------------------------------------------
@dataclass
class GrowthCell:
    A: int
    N: int
    run: Run | None
    note: str = ""


def bench_growth(opts: argparse.Namespace, log) -> list[GrowthCell]:
    cells = []
    for a, acc in ACCELERATIONS.items():
        for n in HORIZONS:
            if opts.quick and (a, n) == (7, 4):
                cells.append(GrowthCell(a, n, None, "skipped in --quick (the full run measures it)"))
                continue
            sc = load_scenario("intersection", {"ego": {"accelerations": acc},
                                                "human": {"accelerations": acc},
                                                "solver": {"horizon": n}})
            run = cold_run(sc, 1, budget_s=opts.growth_max_s)
            note = (f"stopped after {len(run.new_states)} decisions (> {opts.growth_max_s:g} s)"
                    if run.stopped else "")
            cells.append(GrowthCell(a, n, run, note))
            log(f"growth |A|={a} N={n}: first {secs(run.times[0]) if run.times else '—'} s {note}")
    return cells


def fit_exponent(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of log y against log x."""
    return float(np.polyfit(np.log(xs), np.log(ys), 1)[0])


def fit_factor(xs: list[float], ys: list[float]) -> float:
    """exp of the least-squares slope of log y against x (growth factor per unit of x)."""
    return float(np.exp(np.polyfit(xs, np.log(ys), 1)[0]))


# -- report -------------------------------------------------------------------------------
def report(results: list[ScenarioResult], growth: list[GrowthCell], opts: argparse.Namespace,
           began_load: str, wall_s: float, cpu_s: float) -> tuple[str, bool]:
    out: list[str] = []
    add = out.append
    add(f"# Driving benchmark ({'--quick' if opts.quick else 'full run'})\n")
    add(f"{environment()}  ")
    add(f"table depth {opts.depth} steps | {opts.reps} repetition(s) per default-start case "
        f"(times pooled over them) | seed {SEED} | load average (1/5/15 min) at start {began_load}, "
        f"at end {loadavg()} | this process' CPU time / wall time {cpu_s / wall_s:.2f} "
        f"(about 1 when it had a core to itself)\n")

    rows = []
    for r in results:
        for level in HUMAN_LEVELS:
            runs = r.cold[level]
            times = [t for x in runs for t in x.times]
            rows.append([r.name, str(level), str(len(runs[0].times)), ms(median([x.times[0] for x in runs])),
                         ms(median(times)), ms(max(times)), f"{runs[0].states_after:,}"])
    add("## Cold: fresh models, closed loop from the default start\n")
    add(table(["scenario", "human", "steps", "first decision ms", "median ms", "max ms",
               "states touched"], rows))
    add("\nEvery level-k model the decisions need is computed on the spot and memoized across "
        "steps; the first decision pays for most of it.\n")

    rows = []
    for r in results:
        b = r.build
        rows.append([r.name, str(opts.depth), f"{b.roots:,}" if b else "cached",
                     f"{(b.states if b else r.table_states):,}",
                     secs(b.seconds) if b else "cached", secs(r.build_total_s) if b else "cached",
                     secs(r.build_cpu_s) if b else "cached",
                     f"{r.file_bytes / 1e6:,.0f}" if r.file_bytes else "?",
                     secs(median(r.reload_s)), secs(max(r.reload_s))])
    add("\n## Offline tables for the default start (shared by both human levels)\n")
    add(table(["scenario", "depth", "roots", "states", "build s", "build + save s",
               "CPU s (build + save)", "file MB",
               "reload s (median)", "reload s (max)"], rows))
    add("\nroots: the states every episode of at most `depth` steps from the default start can visit, "
        "plus N - 1 predicted steps beyond; states: all the graph holds (their successors too). "
        "CPU s: this process' CPU time over the same call (well below the wall time: it waited for "
        "the CPU; even at equal, a busy second core slows it through shared caches and memory). Reload: `cached_models` reading the .npz (the file is in the "
        "OS page cache by then).\n")

    rows = []
    for r in results:
        for level in HUMAN_LEVELS:
            runs = r.warm[level]
            times = [t for x in runs for t in x.times]
            ok = median(times) < GOAL_MEDIAN_S
            rows.append([r.name, str(level), str(len(times)), ms(median(times)), ms(p90(times)),
                         ms(max(times)), hits(runs[0]), "yes" if ok else "**no**"])
    add("\n## Warm: tables reloaded from disk, closed loop from the default start\n")
    add(table(["scenario", "human", "decisions", "median ms", "p90 ms", "max ms", "table hits",
               f"median < {GOAL_MEDIAN_S * 1e3:g} ms"], rows))
    add("\nA hit: the decision met no state outside the tables (the models' graph did not grow); "
        "p90 and max are over few decisions (the episodes are short).\n")

    rows = []
    for r in results:
        for label, level, warm, cold in r.others:
            rows.append([r.name, label, str(level), str(len(warm.times)),
                         hits(warm),
                         ms(median(warm.times)), ms(max(warm.times)), ms(median(cold.times))])
    if rows:
        add("\n## Other starts, the same tables (not tabulated for them)\n")
        add(table(["scenario", "start", "human", "decisions", "table hits", "median ms (tables)",
                   "max ms (tables)", "median ms (cold)"], rows))
        add("\nA decision misses wherever its prediction tree (and the nested models' trees) leaves "
            "the default start's tabulated set; it then computes those states on the spot, as cold "
            "does. A start that rejoins the tabulated set after a step or two hits from there on; "
            "one whose positions or speeds stay off it misses at every step.\n")

    add("\n## Growth with |A| and N (intersection, cold, level-1 human)\n")
    rows = []
    for c in growth:
        r = c.run
        if r is None or r.stopped:
            first = ms(r.times[0]) if r is not None and r.times else "—"
            rows.append([str(c.A), str(c.N), first, "—", "—", "—", c.note])
            continue
        rows.append([str(c.A), str(c.N), ms(r.times[0]), ms(median(r.times)), str(len(r.times)),
                     f"{r.states_after:,}", c.note])
    add(table(["|A|", "N", "first decision ms", "closed-loop median ms", "steps", "states touched",
               "note"], rows))
    by = {(c.A, c.N): c.run for c in growth if c.run is not None and not c.run.stopped}
    lines = []
    a_pts = [a for a in ACCELERATIONS if (a, 3) in by]
    if len(a_pts) >= 2:
        for what, f in (("first decision", lambda r: r.times[0]), ("closed-loop median", lambda r: median(r.times))):
            lines.append(f"- {what} at N = 3: time ~ |A|^{fit_exponent(a_pts, [f(by[(a, 3)]) for a in a_pts]):.1f}")
    n_pts = [n for n in HORIZONS if (5, n) in by]
    if len(n_pts) >= 2:
        for what, f in (("first decision", lambda r: r.times[0]), ("closed-loop median", lambda r: median(r.times))):
            ys = [f(by[(5, n)]) for n in n_pts]
            lines.append(f"- {what} at |A| = 5: time ~ N^{fit_exponent(n_pts, ys):.1f}, i.e. x{fit_factor(n_pts, ys):.1f} "
                         f"per extra step of horizon")
    add("\nFitted exponents (least squares on log time):\n")
    add("\n".join(lines) if lines else "- (not enough points)")
    add("\n|A| sets both cars' accelerations ({-2,0,2}, {-4,...,4}, {-6,...,6}; v_max 8 stays); "
        "every cell is one cold closed loop, fresh models.\n")

    compares = [c for r in results for c in r.compares]
    all_ok = all(c.ok for c in compares)
    rows = [[c.label, str(c.steps), "yes" if c.same_path else f"**no** ({c.first_diff})",
             f"{c.d_value:.1e}", f"{c.d_safety:.1e}", f"{c.d_gamma:.1e}"] for c in compares]
    add("\n## Exactness: decisions on the tables against cold decisions\n")
    add(table(["case", "steps", "same actions and states", "max |d value|", "max |d safety|",
               "max |d gamma|"], rows))
    worst = max((max(c.d_value, c.d_safety, c.d_gamma) for c in compares), default=0.0)
    add(f"\nThe engine prunes nothing and the tables are its exact memo: {len(compares)} cases, "
        f"largest difference {worst:.1e} (tolerance {EXACT_TOL:g}): "
        + ("**identical decisions**." if all_ok else "**MISMATCH** (see the table).") + "\n")

    add("\n## Verdict\n")
    meds = {r.name: median([t for lv in HUMAN_LEVELS for x in r.warm[lv] for t in x.times]) for r in results}
    for r in results:
        b = r.build
        b_s = f"build {secs(b.seconds)} s ({'under' if b.seconds < GOAL_BUILD_S else '**over**'} "\
              f"{GOAL_BUILD_S:g} s)" if b else "tables read from the cache (build not measured)"
        add(f"- {r.name}: median decision with tables {ms(meds[r.name])} ms "
            f"({'under' if meds[r.name] < GOAL_MEDIAN_S else '**over**'} {GOAL_MEDIAN_S * 1e3:g} ms); "
            f"{b_s}; cold median {ms(median([t for lv in HUMAN_LEVELS for x in r.cold[lv] for t in x.times]))} ms")
    outside = sum(x.outside for r in results for runs in list(r.cold.values()) + list(r.warm.values())
                  for x in runs)
    if outside:
        add(f"- note: {outside} new states were met between decisions (not counted as misses)")
    add(f"\nTotal wall time {wall_s:.0f} s. Timings on a shared machine are noisy: compare the "
        "load average above; the exactness and hit rates are not timing-dependent.")
    return "\n".join(out) + "\n", all_ok


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true",
                    help="two repetitions, 3 other starts, no 7 x 4 growth corner (~1.5-2.5 minutes)")
    ap.add_argument("--depth", type=int, default=6,
                    help="steps of episode the tables cover from the default start (default 6)")
    ap.add_argument("--cache-dir", metavar="DIR",
                    help="where the tables are saved and reloaded (default: a temporary directory, "
                         "removed at the end); tables already there are reused (see --rebuild)")
    ap.add_argument("--rebuild", action="store_true",
                    help="rebuild the tables even if --cache-dir has them (so the build is measured)")
    ap.add_argument("--out", metavar="FILE.md", help="also write the report here")
    ap.add_argument("--reps", type=int, help="repetitions of each default-start case (default 3, --quick 2)")
    ap.add_argument("--neighbours", type=int, help="other starts per scenario (default 4, --quick 3)")
    ap.add_argument("--growth-max-s", type=float, default=60.0,
                    help="stop a growth cell's closed loop after this many seconds (default 60)")
    ap.add_argument("--scenarios", nargs="+", choices=SCENARIOS, default=list(SCENARIOS))
    ap.add_argument("--no-growth", action="store_true", help="skip the |A| x N growth table")
    ap.add_argument("--blas-threads", type=int, default=1,
                    help="BLAS/OpenMP threads, set before numpy loads (default 1; 0 leaves the "
                         "environment as it is)")
    ap.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    opts = ap.parse_args(argv)
    if opts.reps is None:
        opts.reps = 2 if opts.quick else 3
    if opts.neighbours is None:
        opts.neighbours = 3 if opts.quick else 4
    if opts.reps < 1 or opts.depth < 0:
        ap.error("--reps must be >= 1 and --depth >= 0")

    began, began_cpu = time.perf_counter(), time.process_time()
    began_load = loadavg()

    def log(msg: str) -> None:
        if not opts.quiet:
            print(f"[{time.perf_counter() - began:6.1f} s] {msg}", file=sys.stderr, flush=True)

    tmp = None
    if opts.cache_dir is None:
        tmp = tempfile.mkdtemp(prefix="chmpc-bench-tables-")
        opts.cache_dir = tmp
    Path(opts.cache_dir).mkdir(parents=True, exist_ok=True)
    try:
        results = [bench_scenario(name, opts, log) for name in opts.scenarios]
        growth = [] if opts.no_growth else bench_growth(opts, log)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    text, ok = report(results, growth, opts, began_load, time.perf_counter() - began,
                      time.process_time() - began_cpu)
    print(text)
    if opts.out:
        Path(opts.out).write_text(text)
    if not ok:
        print("error: decisions on the tables differ from the cold decisions", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
