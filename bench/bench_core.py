"""Core benchmark of chmpc: the fast decision engine against the paper's method and the dense formulas.

On random tabular games of growing size (S states, |U| actions for both players, horizon N,
levels K = {1, 2}, prior 0.5/0.5) it measures, in one run and per instance (a game and one
decision state):

1. the level-k model build (offline, timed separately): pi^{2,k} for k in K at every state
   the decisions can reach within N - 1 steps (which also builds the pi^{1,k-1} they need);
2. ``chmpc.engine.decision.decide`` (the fast engine), median time per decision over repeats, after
   the models are built (shared by both methods, so neither pays for them);
3. ``chmpc.engine.decision.decide_paper`` (SLSQP with finite-difference derivatives from a uniform
   start on top of the same fast forward prediction): median time per decision;
4. ``chmpc.engine.prediction.dense.dense_value`` + ``dense_safety`` (the paper's literal Kronecker formulas) at
   the fast engine's Gamma, ONE evaluation, where the block-diagonal matrix fits in memory;
5. the ratio paper / fast;
6. peak memory of each (``tracemalloc`` peak of one call, measured in a separate run so that
   tracing does not distort the timings; the process' max RSS is printed at the end);
7. the objective each method reaches (value, feasibility), how often fast >= paper - 1e-9
   among the instances where the paper's method is feasible, and max |fast - dense| on value
   and safety where dense ran.

Random games (see :func:`random_game`) are built so that the chance constraint matters: 5-15%
of the states are unsafe, every ego action has a risk (the chance that a step ends in an unsafe
state), riskier actions pay more, action 0 is nearly safe, and epsilon is drawn in [0.05, 0.2].

Usage (from the repository root)::

    python bench/bench_core.py --quick            # ~1-2 minutes, the table in the README
    python bench/bench_core.py --out bench.md     # the full grid, ~5 minutes on 2 cores (< 10)
    python bench/bench_core.py --profile          # cProfile of decide at N=3, |U|=5
"""

from __future__ import annotations

import argparse
import cProfile
import hashlib
import io
import os
import platform
import pstats
import resource
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable
from dataclasses import dataclass, field


from blas_threads import blas_threads_summary, limit_blas_threads, usable_cpus  # noqa: E402  (before numpy)

if __name__ == "__main__":
    limit_blas_threads(sys.argv[1:])

import numpy as np  # noqa: E402
import scipy  # noqa: E402

import chmpc  # noqa: E402
from chmpc.engine.prediction.dense import DenseModel, dense_safety, dense_value  # noqa: E402
from chmpc.core.game import GameSpec  # noqa: E402
from chmpc.engine.levelk import LevelKModels  # noqa: E402
from chmpc.engine.prediction.sparse import predict, sequence_tables  # noqa: E402
from chmpc.core.tabular import TabularGame  # noqa: E402

import chmpc.engine.decision as DECIDE_MOD  # noqa: E402  (functions looked up on it at call time)
import chmpc.engine.solver.search as SEARCH_MOD  # noqa: E402  (the SLSQP polish calls its minimize)

LEVELS = (1, 2)
PRIOR = (0.5, 0.5)
DISCOUNT = 0.9
OBJ_TOL = 1e-9          # fast counts as "at least as good" when value_fast >= value_paper - OBJ_TOL
GAP_TOL = 1e-9          # a gap (upper bound - value) above this counts as > 0
TARGET_RATIO = 100.0    # the "Done when": >= 100x at N = 3, |U| = 5
ROUNDING = 1e-12        # a Gamma meets DM_3's constraint when safety >= 1 - eps - ROUNDING (float sums only)


# -- the grid ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Point:
    """One grid point: S states, |U| actions for each player, horizon N; ``games`` random games
    with ``states`` decision states each."""

    S: int
    U: int
    N: int
    games: int
    states: int
    note: str = ""


def full_grid() -> list[Point]:
    """The default run: N=3, |U|=5 over S = 10..10^4, plus sweeps in |U| and N."""
    main = [Point(s, 5, 3, 4, 4, "target") for s in (10, 30, 100, 300, 1000, 3000, 10_000)]
    sweep_u = [Point(10_000, 2, 3, 2, 4, "|U| sweep"), Point(1000, 3, 3, 2, 4, "|U| sweep"),
               Point(100, 7, 3, 2, 3, "|U| sweep"), Point(10_000, 7, 3, 2, 3, "|U| sweep")]
    sweep_n = [Point(1000, 5, 2, 2, 4, "N sweep"), Point(1000, 5, 4, 2, 3, "N sweep"),
               Point(10, 2, 5, 2, 4, "N sweep"), Point(10_000, 2, 5, 2, 4, "N sweep"),
               Point(1000, 3, 5, 2, 3, "N sweep"), Point(100, 5, 5, 1, 3, "N sweep"),
               Point(10_000, 7, 2, 2, 4, "N sweep"), Point(10, 7, 5, 1, 2, "corner")]
    return main + sweep_u + sweep_n


def quick_grid() -> list[Point]:
    """The --quick run (docs): N=3, |U|=5 at four sizes and three sweep points."""
    return [Point(10, 5, 3, 2, 3, "target"), Point(100, 5, 3, 2, 3, "target"),
            Point(1000, 5, 3, 2, 3, "target"), Point(10_000, 5, 3, 2, 3, "target"),
            Point(10_000, 2, 5, 1, 3, "N sweep"), Point(1000, 7, 2, 1, 3, "|U| sweep"),
            Point(100, 3, 4, 1, 3, "N sweep")]


#: Points deliberately left out of every grid, with the reason (printed under the table).
SKIPPED = [
    "N=5, |U|=7 at S >= 100: 7^5 = 16807 pure sequences; before the last step the fast engine's "
    "tree holds up to |U|^4 prefixes x |K|*min(2S, |U|^4) (state, level, safe) entries "
    "(~2.4e3 x 4.8e3 = 1.2e7 at S = 10^4, and (n, 7, 7) float arrays of those: several GB); "
    "the paper's SLSQP has 35 variables and 72 forward passes per gradient. Only S = 10 is run.",
    "dense formulas at S >= 200 with |U| = 5 (and S > 100 in this grid): the block-diagonal matrix "
    "is (S|K||U|) x (S|K|)^2, i.e. ~(|U|+1) (S|K|)^3 * 8 bytes with the product: 3.1 GB at S = 200; "
    "the cap is --dense-mem-gb.",
    "full factorial S x |U| x N: not needed to show the trends; each sweep varies one factor.",
]


# -- random games ------------------------------------------------------------------------
def point_rng(seed: int, p: Point, game_index: int) -> np.random.Generator:
    """A generator for one game that depends only on (seed, S, U, N, game index)."""
    tag = hashlib.sha256(f"{p.S}-{p.U}-{p.N}-{game_index}".encode()).digest()
    return np.random.default_rng([seed, int.from_bytes(tag[:8], "little")])


def random_game(S: int, A: int, N: int, rng: np.random.Generator) -> tuple[TabularGame, GameSpec]:
    """A random tabular game where the chance constraint matters.

    - 5-15% of the states are unsafe (at least one);
    - risk[x, u1] is the chance that a step ends unsafe: ~U(0, 0.02) for action 0 (cautious),
      ~U(0, c) for the others with c ~ U(0.02, 0.4) per game (some games are benign), scaled
      by a factor in [0.5, 1.5] per environment action;
      a step that does not end unsafe goes to a uniformly drawn safe state;
    - R^1 = risk / 0.4 + 0.3 * normal noise (riskier actions pay more), R^2 standard normal;
    - level-0 policies are Dirichlet(1) rows; epsilon ~ U(0.05, 0.2), discount 0.9.
    """
    n_unsafe = max(1, int(round(rng.uniform(0.05, 0.15) * S)))
    unsafe = rng.choice(S, n_unsafe, replace=False)
    safe = np.ones(S, dtype=bool)
    safe[unsafe] = False
    safe_idx = np.flatnonzero(safe)
    if len(safe_idx) == 0:  # S == 1: keep one safe state
        safe[:] = True
        safe_idx = np.arange(S)
    risk_scale = rng.uniform(0.02, 0.4)
    risk = rng.uniform(0.0, risk_scale, (S, A))
    risk[:, 0] = rng.uniform(0.0, 0.02, S)
    p_unsafe = np.clip(risk[:, :, None] * rng.uniform(0.5, 1.5, (S, A, A)), 0.0, 1.0)
    to_unsafe = rng.random((S, A, A)) < p_unsafe
    nxt = np.where(to_unsafe, unsafe[rng.integers(0, n_unsafe, (S, A, A))],
                   safe_idx[rng.integers(0, len(safe_idx), (S, A, A))]).astype(np.int64)
    r1 = risk[:, :, None] / 0.4 + 0.3 * rng.standard_normal((S, A, A))
    r2 = rng.standard_normal((S, A, A))
    pi1 = rng.dirichlet(np.ones(A), S)
    pi2 = rng.dirichlet(np.ones(A), S)
    game = TabularGame(next_state=nxt, reward1=r1, reward2=r2, safe=safe,
                       pi1_level0=pi1, pi2_level0=pi2)
    spec = GameSpec(horizon=N, discount=DISCOUNT, epsilon=float(rng.uniform(0.05, 0.2)),
                    levels=LEVELS, prior=PRIOR)
    return game, spec


def reachable(game: TabularGame, states: np.ndarray, depth: int) -> np.ndarray:
    """The state indices reachable from ``states`` in at most ``depth`` steps (any actions)."""
    seen = np.unique(np.asarray(states, dtype=np.int64))
    frontier = seen
    for _ in range(depth):
        frontier = np.setdiff1d(np.unique(game.next_state[frontier].ravel()), seen)
        if len(frontier) == 0:
            break
        seen = np.union1d(seen, frontier)
    return seen


def dense_bytes(S: int, U: int) -> int:
    """Peak bytes of one dense evaluation: the block-diagonal matrix (|U| n^3 floats, n = S|K|)
    plus the (n, n^2) product in Eq. state_prediction (measured: within 1% of this)."""
    n = S * len(LEVELS)
    return (U + 1) * n**3 * 8


# -- measuring ---------------------------------------------------------------------------
def time_median(fn: Callable[[], object], min_reps: int, max_reps: int, budget_s: float) -> float:
    """Median wall time of fn() (perf_counter): at least min_reps runs, more up to max_reps
    while the total stays under budget_s."""
    times: list[float] = []
    start = time.perf_counter()
    while True:
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        if len(times) >= max_reps:
            break
        if len(times) >= min_reps and time.perf_counter() - start > budget_s:
            break
    return statistics.median(times)


def time_interleaved(fast: Callable[[], object], paper: Callable[[], object],
                     opts: argparse.Namespace) -> tuple[float, float]:
    """Median wall times of fast() and paper(), measured in alternation (a block of fast runs,
    then one paper run, ...) so that both see the same machine: paper_min_reps to
    paper_max_reps rounds while under the budgets."""
    fast_t: list[float] = []
    paper_t: list[float] = []
    start = time.perf_counter()
    while True:
        for _ in range(opts.fast_block):
            t0 = time.perf_counter()
            fast()
            fast_t.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        paper()
        paper_t.append(time.perf_counter() - t0)
        if len(paper_t) >= opts.paper_max_reps:
            break
        if len(paper_t) >= opts.paper_min_reps and time.perf_counter() - start > opts.paper_budget_s:
            break
    return statistics.median(fast_t), statistics.median(paper_t)


def traced_peak(fn: Callable[[], object]) -> tuple[float, object]:
    """(peak bytes allocated above the starting level during fn(), fn's result), by tracemalloc."""
    tracemalloc.start()
    try:
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        out = fn()
        peak = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    return float(peak), out


class CountingPredict:
    """Wraps chmpc.engine.decision.predict to count the paper method's forward passes and distinct points."""

    def __init__(self) -> None:
        self.calls = 0
        self.points: set[bytes] = set()

    def __enter__(self) -> CountingPredict:
        self._orig = DECIDE_MOD.predict

        def counted(models, state, belief, gamma, *args, **kwargs):
            self.calls += 1
            self.points.add(np.asarray(gamma, dtype=np.float64).tobytes())
            return self._orig(models, state, belief, gamma, *args, **kwargs)

        DECIDE_MOD.predict = counted
        return self

    def __exit__(self, *exc: object) -> None:
        DECIDE_MOD.predict = self._orig


@dataclass
class Instance:
    """The measurements on one (game, decision state)."""

    point: Point
    game_index: int
    state: int
    epsilon: float
    active: bool            # the unconstrained best pure sequence violates the chance constraint
    fast_s: float
    fast_value: float
    fast_safety: float
    fast_feasible: bool
    gap: float | None
    paper_s: float
    paper_value: float
    paper_safety: float
    paper_feasible: bool
    dense_s: float | None = None
    dense_dv: float | None = None      # |fast value - dense value| at the fast Gamma
    dense_ds: float | None = None      # |fast safety - dense safety|
    fast_mem: float | None = None      # tracemalloc peak bytes of one call
    paper_mem: float | None = None
    dense_mem: float | None = None
    pred_dv: float | None = None       # |fast value - predict(fast Gamma).value| (all instances)
    pred_ds: float | None = None
    paper_calls: int | None = None     # forward passes in one paper decision
    paper_points: int | None = None    # distinct Gammas among them
    tables_s: float | None = None      # the fast engine's two parts: sequence_tables ...
    solve_s: float | None = None       # ... and solve_tables on them
    pass_s: float | None = None        # one forward pass (predict) at the uniform Gamma
    fast_at_paper_safety: tuple[float, float] | None = None  # (value, safety) of fast at level = paper's safety

    @property
    def ratio(self) -> float:
        return self.paper_s / self.fast_s

    @property
    def fast_ok(self) -> bool | None:
        """fast >= paper - tol where the paper's method is feasible (None where it is not)."""
        if not self.paper_feasible:
            return None
        return self.fast_feasible and self.fast_value >= self.paper_value - OBJ_TOL

    @property
    def paper_meets_constraint(self) -> bool:
        """The paper's Gamma has safety >= 1 - eps, to rounding only (not to SLSQP's tolerance)."""
        return self.paper_safety >= 1.0 - self.epsilon - ROUNDING

    @property
    def fast_ok_at_paper_safety(self) -> bool | None:
        """Where the paper's Gamma ends below 1 - eps: fast, asked for the safety the paper's Gamma
        reached, reaches it (to rounding) with value >= paper - tol."""
        if self.paper_meets_constraint or self.fast_at_paper_safety is None:
            return None
        value, safety = self.fast_at_paper_safety
        return safety >= self.paper_safety - ROUNDING and value >= self.paper_value - OBJ_TOL

    @property
    def fast_ok_strict(self) -> bool | None:
        """Where the paper's Gamma meets the constraint: fast meets it too, with value >= paper - tol."""
        if not self.paper_meets_constraint:
            return None
        return (self.fast_safety >= 1.0 - self.epsilon - ROUNDING
                and self.fast_value >= self.paper_value - OBJ_TOL)


@dataclass
class GameRun:
    point: Point
    game_index: int
    build_s: float
    build_mem: float | None
    model_states: int
    instances: list[Instance] = field(default_factory=list)
    dense_skipped: str | None = None


def run_game(p: Point, gi: int, seed: int, opts: argparse.Namespace) -> GameRun:
    rng = point_rng(seed, p, gi)
    game, spec = random_game(p.S, p.U, p.N, rng)
    safe_states = np.flatnonzero(game.safe)
    states = rng.choice(safe_states, size=min(p.states, len(safe_states)), replace=False)
    need = reachable(game, states, p.N - 1)
    need_rows = need.astype(np.float64)[:, None]
    belief = np.asarray(PRIOR, dtype=np.float64)

    def build() -> LevelKModels:
        m = LevelKModels(game, spec)
        for k in spec.levels:
            m.policy(2, k, need_rows)
        return m

    t0 = time.perf_counter()
    models = build()
    build_s = time.perf_counter() - t0
    build_mem = traced_peak(build)[0] if build_s < opts.trace_build_max_s else None
    run = GameRun(p, gi, build_s, build_mem, len(need))

    dense_model = None
    if dense_bytes(p.S, p.U) <= opts.dense_mem_gb * 1e9 and p.S <= opts.dense_max_s:
        all_rows = game.all_states()
        pi2 = {k: models.policy(2, k, all_rows) for k in spec.levels}  # untimed: more model
        dense_model = DenseModel(next_state=game.next_state, reward1=game.reward1, pi2=pi2,
                                 levels=spec.levels, discount=spec.discount, horizon=spec.horizon,
                                 safe=lambda t: game.safe)
    else:
        run.dense_skipped = (f"needs ~{dense_bytes(p.S, p.U) / 1e9:.2g} GB"
                             if dense_bytes(p.S, p.U) > opts.dense_mem_gb * 1e9
                             else f"S > --dense-max-s {opts.dense_max_s}")

    for j, x in enumerate(states.tolist()):
        row = game.row(x)
        options = DECIDE_MOD.SolverOptions(backend=opts.backend)
        fast = DECIDE_MOD.decide(models, row, belief, options=options)  # warm-up: graph caches, not timed
        paper_holder: list = []
        fast_s, paper_s = time_interleaved(
            lambda: DECIDE_MOD.decide(models, row, belief, options=options),
            lambda: paper_holder.append(DECIDE_MOD.decide_paper(models, row, belief, backend=opts.backend)), opts)
        paper = paper_holder[-1]
        # diagnostics (untimed): is the chance constraint active here?
        tables = sequence_tables(models, row, belief)
        fv, gv = tables.value.ravel(), tables.safety.ravel()
        best = int(np.argmax(fv))
        active = bool(gv[best] < 1.0 - spec.epsilon - 1e-9)
        inst = Instance(point=p, game_index=gi, state=int(x), epsilon=spec.epsilon, active=active,
                        fast_s=fast_s, fast_value=fast.value, fast_safety=fast.safety,
                        fast_feasible=bool(fast.feasible), gap=fast.gap,
                        paper_s=paper_s, paper_value=paper.value, paper_safety=paper.safety,
                        paper_feasible=bool(paper.feasible))
        # where the time goes (untimed above): the two parts of fast, and one pass of the paper's method
        inst.tables_s = time_median(lambda: sequence_tables(models, row, belief, backend=opts.backend), 3, 15, 0.1)
        inst.solve_s = time_median(lambda: DECIDE_MOD.solve_tables(tables.value, tables.safety, spec.epsilon,
                                                                   options), 3, 15, 0.1)
        uniform = np.full((p.N, p.U), 1.0 / p.U)
        inst.pass_s = time_median(lambda: predict(models, row, belief, uniform, backend=opts.backend), 3, 15, 0.1)
        if not inst.paper_meets_constraint and paper.safety <= float(tables.safety.max()):
            # the paper's Gamma ends below 1 - eps: the fast engine asked for the safety it reached
            at = DECIDE_MOD.solve_tables(tables.value, tables.safety, 1.0 - paper.safety, options)
            inst.fast_at_paper_safety = (at.value, at.safety)
        check = predict(models, row, belief, fast.gamma)
        inst.pred_dv = abs(check.value - fast.value)
        inst.pred_ds = abs(check.safety - fast.safety)
        if dense_model is not None and j < opts.dense_states:
            out: dict = {}

            def dense_eval() -> None:
                out["v"] = dense_value(dense_model, x, belief, fast.gamma)
                out["s"] = dense_safety(dense_model, x, belief, fast.gamma)

            inst.dense_s = time_median(dense_eval, 1, 3, opts.dense_budget_s)
            inst.dense_dv = abs(out["v"] - fast.value)
            inst.dense_ds = abs(out["s"] - fast.safety)
            if j < opts.mem_states:
                inst.dense_mem = traced_peak(dense_eval)[0]
        if j < opts.mem_states:
            inst.fast_mem = traced_peak(lambda: DECIDE_MOD.decide(models, row, belief, options=options))[0]
            with CountingPredict() as counter:
                inst.paper_mem = traced_peak(lambda: DECIDE_MOD.decide_paper(models, row, belief, backend=opts.backend))[0]
            inst.paper_calls, inst.paper_points = counter.calls, len(counter.points)
        run.instances.append(inst)
    return run


# -- reporting ---------------------------------------------------------------------------
def fmt_ms(s: float | None) -> str:
    if s is None:
        return "—"
    ms = 1e3 * s
    return f"{ms:.3g}" if ms < 1000 else f"{ms:,.0f}"


def fmt_mb(b: float | None) -> str:
    return "—" if b is None else (f"{b / 1e6:.2g}" if b < 1e8 else f"{b / 1e6:,.0f}")


def fmt_x(r: float) -> str:
    return f"{r:.0f}x" if r >= 10 else f"{r:.1f}x"


def med(xs: list[float]) -> float | None:
    return statistics.median(xs) if xs else None


def maxo(xs: list[float | None]) -> float | None:
    xs = [x for x in xs if x is not None]
    return max(xs) if xs else None


def summary_rows(runs: list[GameRun]) -> list[dict]:
    by_point: dict[Point, list[GameRun]] = {}
    for r in runs:
        by_point.setdefault(r.point, []).append(r)
    rows = []
    for p, rs in by_point.items():
        inst = [i for r in rs for i in r.instances]
        paper_feas = [i for i in inst if i.paper_feasible]
        both = [i for i in paper_feas if i.fast_feasible]
        dense = [i for i in inst if i.dense_s is not None]
        ratios = [i.ratio for i in inst]
        fast_med = med([i.fast_s for i in inst])
        paper_med = med([i.paper_s for i in inst])
        calls = [i.paper_calls for i in inst if i.paper_calls is not None]
        pts = [i.paper_points for i in inst if i.paper_points is not None]
        rows.append({
            "point": p, "n": len(inst),
            "active": sum(i.active for i in inst),
            "gap": sum(1 for i in inst if i.gap is not None and i.gap > GAP_TOL),
            "infeasible": sum(not i.fast_feasible for i in inst),
            "build_s": med([r.build_s for r in rs]), "build_mem": maxo([r.build_mem for r in rs]),
            "model_states": int(med([r.model_states for r in rs])),
            "fast_med": fast_med, "fast_max": max(i.fast_s for i in inst),
            "paper_med": paper_med,
            "ratio_of_medians": paper_med / fast_med, "ratio_med": med(ratios), "ratio_min": min(ratios),
            "dense_med": med([i.dense_s for i in dense]), "dense_n": len(dense),
            "dense_skipped": rs[0].dense_skipped,
            "fast_mem": maxo([i.fast_mem for i in inst]), "paper_mem": maxo([i.paper_mem for i in inst]),
            "dense_mem": maxo([i.dense_mem for i in inst]),
            "fast_feasible": sum(i.fast_feasible for i in inst),
            "paper_feasible": len(paper_feas),
            "fast_ok": sum(1 for i in paper_feas if i.fast_ok),
            "mean_diff": (statistics.fmean(i.fast_value - i.paper_value for i in both) if both else None),
            "worst_diff": (min(i.fast_value - i.paper_value for i in both) if both else None),
            "fast_value": statistics.fmean(i.fast_value for i in inst),
            "paper_value": statistics.fmean(i.paper_value for i in inst),
            "dense_dv": maxo([i.dense_dv for i in dense]), "dense_ds": maxo([i.dense_ds for i in dense]),
            "calls": med(calls), "points": med(pts),
            "tables_med": med([i.tables_s for i in inst]), "solve_med": med([i.solve_s for i in inst]),
            "pass_med": med([i.pass_s for i in inst]),
        })
    return rows


def summary_table(rows: list[dict]) -> str:
    head = ("| S | \\|U\\| | N | inst | active / gap>0 / infeas. | model build s (states) "
            "| fast ms med (max) | paper ms med | paper/fast med (min) | dense 1 eval ms "
            "| peak MB fast / paper / dense | value fast / paper (mean) | feasible fast / paper "
            "| fast >= paper | paper fwd passes (distinct) | tables / solve / 1 pass ms med "
            "| max \\|fast-dense\\| value / safety |")
    sep = "|" + "---|" * head.count(" | ") + "---|"
    lines = [head, sep]
    for r in rows:
        p = r["point"]
        dense = fmt_ms(r["dense_med"]) if r["dense_n"] else f"skipped ({r['dense_skipped']})"
        agree = (f"{r['dense_dv']:.1e} / {r['dense_ds']:.1e}" if r["dense_n"] else "—")
        calls = "—" if r["calls"] is None else f"{r['calls']:.0f} ({r['points']:.0f})"
        lines.append(
            f"| {p.S:,} | {p.U} | {p.N} | {r['n']} | {r['active']} / {r['gap']} / {r['infeasible']} "
            f"| {r['build_s']:.3g} ({r['model_states']:,}) "
            f"| {fmt_ms(r['fast_med'])} ({fmt_ms(r['fast_max'])}) | {fmt_ms(r['paper_med'])} "
            f"| {fmt_x(r['ratio_med'])} ({fmt_x(r['ratio_min'])}) | {dense} "
            f"| {fmt_mb(r['fast_mem'])} / {fmt_mb(r['paper_mem'])} / {fmt_mb(r['dense_mem'])} "
            f"| {r['fast_value']:.4f} / {r['paper_value']:.4f} "
            f"| {r['fast_feasible']}/{r['n']} / {r['paper_feasible']}/{r['n']} "
            f"| {r['fast_ok']}/{r['paper_feasible']} | {calls} "
            f"| {fmt_ms(r['tables_med'])} / {fmt_ms(r['solve_med'])} / {fmt_ms(r['pass_med'])} | {agree} |")
    return "\n".join(lines)


def instance_table(runs: list[GameRun]) -> str:
    head = ("| S | \\|U\\| | N | game | state | eps | active | gap | fast ms | paper ms | ratio "
            "| value fast | value paper | safety fast | safety paper | feas. fast / paper | dense ms |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for r in runs:
        for i in r.instances:
            p = i.point
            gap = "—" if i.gap is None else f"{i.gap:.2g}"
            lines.append(
                f"| {p.S:,} | {p.U} | {p.N} | {i.game_index} | {i.state} | {i.epsilon:.3f} | {int(i.active)} "
                f"| {gap} | {fmt_ms(i.fast_s)} | {fmt_ms(i.paper_s)} | {fmt_x(i.ratio)} "
                f"| {i.fast_value:.6f} | {i.paper_value:.6f} | {i.fast_safety:.4f} | {i.paper_safety:.4f} "
                f"| {int(i.fast_feasible)} / {int(i.paper_feasible)} | {fmt_ms(i.dense_s)} |")
    return "\n".join(lines)


def _worse_line(i: Instance) -> str:
    level = 1.0 - i.epsilon
    return (f"  - worse: S={i.point.S:,} |U|={i.point.U} N={i.point.N} game {i.game_index} state "
            f"{i.state}: fast {i.fast_value:.12f} (feasible {i.fast_feasible}) < paper "
            f"{i.paper_value:.12f}, by {i.paper_value - i.fast_value:.2g}; (1 - eps) - safety: fast "
            f"{level - i.fast_safety:.2g}, paper {level - i.paper_safety:.2g} (a Gamma counts as "
            f"feasible up to the library's feasibility_tol = 1e-9)")


def _split_by_gap(inst: list[Instance]) -> str | None:
    by_gap = [i for i in inst if i.gap is not None and i.gap > GAP_TOL]
    exact = [i for i in inst if not (i.gap is not None and i.gap > GAP_TOL)]
    parts = []
    for label, group in (("LP bound attained (gap 0)", exact),
                         ("gap > 0 (local search)", by_gap)):
        if group:
            parts.append(f"{label}, {len(group)} inst.: median ratio "
                         f"{fmt_x(statistics.median(i.ratio for i in group))} (min "
                         f"{fmt_x(min(i.ratio for i in group))}), fast median "
                         f"{fmt_ms(statistics.median(i.fast_s for i in group))} ms")
    return "- by case: " + "; ".join(parts) if parts else None


def verdict(rows: list[dict], runs: list[GameRun]) -> str:
    everything = [i for run in runs for i in run.instances]
    target = [r for r in rows if r["point"].N == 3 and r["point"].U == 5]
    lines = []
    if target:
        inst = [i for i in everything if i.point.N == 3 and i.point.U == 5]
        rom = [r["ratio_of_medians"] for r in target]
        per = [i.ratio for i in inst]
        meets = [i for i in inst if i.paper_meets_constraint]
        ok = sum(1 for i in meets if i.fast_ok_strict)
        met_speed = min(per) >= TARGET_RATIO
        lines += [
            f"Target (N=3, |U|=5, {len(inst)} instances over S = "
            f"{', '.join(format(r['point'].S, ',') for r in target)}):",
            f"- speed: median per-instance paper/fast ratio per S: "
            f"{', '.join(fmt_x(r['ratio_med']) for r in target)}; over all instances: min "
            f"{fmt_x(min(per))}, median {fmt_x(statistics.median(per))}, "
            f"{sum(x >= TARGET_RATIO for x in per)}/{len(per)} instances >= {TARGET_RATIO:.0f}x; "
            f"ratio of median times per S: {', '.join(fmt_x(x) for x in rom)} "
            f"-> {'MET' if met_speed else 'NOT MET'} (>= {TARGET_RATIO:.0f}x on every instance)",
            f"- objective: on the {len(meets)} instances where the paper's Gamma meets the chance "
            f"constraint (safety >= 1 - eps, to rounding {ROUNDING:g}), the fast Gamma meets it too with "
            f"value >= paper - {OBJ_TOL:g} on {ok}/{len(meets)} -> {'MET' if ok == len(meets) else 'NOT MET'}",
        ]
        lines += [_worse_line(i) for i in meets if not i.fast_ok_strict]
        misses = [i for i in inst if not i.paper_meets_constraint]
        if misses:
            viol = [(1.0 - i.epsilon) - i.paper_safety for i in misses]
            same = sum(1 for i in misses if i.fast_ok_at_paper_safety)
            lines.append(f"  - on the other {len(misses)}, SLSQP ends below 1 - eps by {min(viol):.2g} to "
                         f"{max(viol):.2g} (its own tolerance); asked for the safety the paper's Gamma "
                         f"reached, the fast engine reaches it with value >= paper - {OBJ_TOL:g} on "
                         f"{same}/{len(misses)} -> {'MET' if same == len(misses) else 'NOT MET'}")
        feas = [i for i in inst if i.paper_feasible]
        lines.append(f"  - counting a Gamma as feasible to the library's feasibility_tol = 1e-9 instead: "
                     f"fast >= paper - {OBJ_TOL:g} on {sum(1 for i in feas if i.fast_ok)}/{len(feas)}")
        lines += [_worse_line(i) for i in feas if not i.fast_ok]
        split = _split_by_gap(inst)
        if split:
            lines.append(split)
    else:
        lines.append("Target (N=3, |U|=5): not in this grid.")
    feas = [i for i in everything if i.paper_feasible]
    lines += ["", f"Whole grid ({len(everything)} instances): active constraint on "
              f"{sum(i.active for i in everything)}, gap > 0 on "
              f"{sum(1 for i in everything if i.gap is not None and i.gap > GAP_TOL)}, nothing feasible on "
              f"{sum(not i.fast_feasible for i in everything)}; the paper's method feasible on {len(feas)}; "
              f"fast >= paper - {OBJ_TOL:g} on {sum(1 for i in feas if i.fast_ok)}/{len(feas)}; fast "
              f"strictly better (by > 1e-6) on {sum(1 for i in feas if i.fast_value > i.paper_value + 1e-6)}; "
              f"paper/fast median {fmt_x(statistics.median(i.ratio for i in everything))}, "
              f"min {fmt_x(min(i.ratio for i in everything))}"]
    lines += [_worse_line(i) for i in feas if not i.fast_ok and not (i.point.N == 3 and i.point.U == 5)]
    lines.append(f"- the fast engine's value / safety against predict() (the forward pass) at its Gamma, "
                 f"all instances: max difference {max(i.pred_dv for i in everything):.1e} / "
                 f"{max(i.pred_ds for i in everything):.1e}")
    counted = [i for i in everything if i.paper_calls]
    if counted:
        share = statistics.median(i.paper_points / i.paper_calls for i in counted)
        lines.append(
            f"- the paper's method: median {statistics.median(i.paper_calls for i in counted):.0f} forward "
            f"passes per decision, of which {100 * share:.0f}% at distinct Gammas (its cache serves "
            "the repeats, so value and safety share one pass per point)")
    infeasible = [i for i in everything if not i.paper_feasible]
    if infeasible:
        viol = [(1.0 - i.epsilon) - i.paper_safety for i in infeasible]
        lines.append(f"- the paper's method ends infeasible on {len(infeasible)} instances (where fast is "
                     f"feasible on {sum(i.fast_feasible for i in infeasible)}): its (1 - eps) - safety "
                     f"there is median {statistics.median(viol):.2g}, max {max(viol):.2g} (SLSQP's own "
                     f"tolerance); fast >= paper - {OBJ_TOL:g} on "
                     f"{sum(i.fast_value >= i.paper_value - OBJ_TOL for i in infeasible)} of them even so")
    split = _split_by_gap(everything)
    if split:
        lines.append(split)
    return "\n".join(lines)


def environment() -> str:
    try:
        cfg = np.show_config(mode="dicts")
        blas = cfg.get("Build Dependencies", {}).get("blas", {})
        blas_s = f"{blas.get('name', '?')} {blas.get('version', '')}".strip()
    except Exception:  # noqa: BLE001 - informational only
        blas_s = "?"
    return (f"python {platform.python_version()} | numpy {np.__version__} (BLAS: {blas_s}) | "
            f"scipy {scipy.__version__} | chmpc {getattr(chmpc, '__version__', '?')} | "
            f"{platform.machine()} {platform.system()} | os.cpu_count() = {os.cpu_count()}, "
            f"usable CPUs = {usable_cpus()} | {blas_threads_summary()} | solver kernels: "
            f"{'numba ' + _numba_version() if chmpc.engine.backend.AVAILABLE else 'numpy only'}")


def _numba_version() -> str:
    import numba

    return numba.__version__


def legend(opts: argparse.Namespace) -> str:
    return "\n".join([
        "Columns: *inst* = (game, decision state) pairs; *active* = the unconstrained best pure sequence "
        "violates P(safe) >= 1 - eps; *gap>0* = the fast engine's LP upper bound is above its value "
        f"(> {GAP_TOL:g}); *infeas.* = no Gamma is feasible (fast returns the safest rule); *model build* = "
        "median over games of the offline level-k build (pi^{2,k}, k in K, at every state reachable in "
        "N-1 steps from the decision states: their count in brackets); *fast*, *paper* = median over "
        "instances of each instance's median wall time per decision (perf_counter; models built and shared); "
        "*paper/fast* = median (min) over instances of the per-instance ratio (fast and paper timed "
        "in alternation, a block of fast runs then one paper run, so that both see the same machine); "
        "*dense 1 eval* = "
        "dense_value + dense_safety at the fast Gamma, one evaluation (block-diagonal matrix built inside); "
        f"*peak MB* = tracemalloc peak of one call (max over the first {opts.mem_states} state(s) per game), "
        "traced in a separate run (numba's own allocations are outside tracemalloc: with the compiled "
        "kernels it counts only the Python-side arrays; --backend numpy shows the walk's arrays); "
        "*fast >= paper* = instances with value_fast >= value_paper - "
        f"{OBJ_TOL:g} (and fast feasible) / instances where the paper's method is feasible; *paper fwd "
        "passes (distinct)* = forward predictions in one paper decision (distinct Gammas among them); "
        "*tables / solve / 1 pass* = the fast engine's two parts timed apart (sequence_tables, "
        "solve_tables) and one forward pass of the paper's method (predict at the uniform Gamma), "
        "medians over instances; *max |fast-dense|* = the fast engine's value/safety against the dense formulas at its Gamma.",
    ])


def profile_decide(seed: int, sizes: list[int], n_games: int, n_states: int) -> str:
    """Where decide spends its time on N=3, |U|=5 instances (models prebuilt): wall time by case
    (LP bound attained or not), the cProfile share of the main phases, and the SLSQP polish runs."""
    cases: list[tuple[Callable[[], object], bool, float]] = []
    for s in sizes:
        p = Point(s, 5, 3, n_games, n_states)
        for gi in range(n_games):
            rng = point_rng(seed, p, gi)
            game, spec = random_game(p.S, p.U, p.N, rng)
            states = rng.choice(np.flatnonzero(game.safe), size=n_states, replace=False)
            models = LevelKModels(game, spec)
            for k in spec.levels:
                models.policy(2, k, reachable(game, states, p.N - 1).astype(np.float64)[:, None])
            belief = np.asarray(PRIOR)
            for x in states.tolist():
                def call(models=models, row=game.row(x), belief=belief):
                    return DECIDE_MOD.decide(models, row, belief)
                d = call()  # warm-up
                gap = d.gap is not None and d.gap > GAP_TOL
                cases.append((call, gap, time_median(call, 3, 15, 0.3)))
    out = [f"decide at N=3, |U|=5, S in {sizes}: {len(cases)} instances (models prebuilt), median "
           f"wall time per decision without the profiler:"]
    for label, flag in (("LP bound attained (gap 0)", False), ("gap > 0", True)):
        ts = [t for _c, g, t in cases if g == flag]
        if ts:
            out.append(f"- {label}: {len(ts)} instances, median {fmt_ms(statistics.median(ts))} ms, "
                       f"max {fmt_ms(max(ts))} ms")
    prof = cProfile.Profile()
    n_calls = 0
    for call, _gap, _t in cases:
        prof.enable()
        for _ in range(5):
            call()
        prof.disable()
        n_calls += 5
    st = pstats.Stats(prof)
    total = max(st.total_tt, 1e-12)
    rows = []
    for (file, line, fn), (_cc, nc, _tt, cum, _callers) in st.stats.items():
        norm = file.replace(os.sep, "/")
        if "/chmpc/" in norm and fn not in ("decide", "<lambda>", "<listcomp>", "<genexpr>"):
            rows.append((cum, nc, f"chmpc.{norm.rsplit('/chmpc/', 1)[1][:-3].replace('/', '.')}.{fn}"))
        elif (fn == "minimize" and "scipy" in norm) or "_slsqplib.slsqp" in fn:
            rows.append((cum, nc, "scipy.optimize.minimize (all)" if fn == "minimize"
                         else "SLSQP compiled core (_slsqplib.slsqp)"))
    rows.sort(reverse=True)
    out += ["", f"cProfile over {n_calls} calls: functions by cumulative time (they nest, so shares "
            "overlap; share of the total profiled time):", "", "| function | calls | cumulative s | share |",
            "|---|---|---|---|"]
    out += [f"| {name} | {nc} | {cum:.3f} | {100 * cum / total:.0f}% |" for cum, nc, name in rows[:16]]
    # the polish runs: iterations and iteration-limit hits (one untimed pass)
    runs: list[tuple[int, int, float]] = []
    orig = SEARCH_MOD.minimize

    def recorded(*args, **kwargs):
        t0 = time.perf_counter()
        res = orig(*args, **kwargs)
        runs.append((int(res.nit), int(res.status), time.perf_counter() - t0))
        return res

    SEARCH_MOD.minimize = recorded
    try:
        for call, _gap, _t in cases:
            call()
    finally:
        SEARCH_MOD.minimize = orig
    if runs:
        limit = [r for r in runs if r[1] == 9]
        t_all = sum(r[2] for r in runs)
        out += ["", f"SLSQP polish runs (one pass over the instances): {len(runs)} runs, iterations median "
                f"{statistics.median(r[0] for r in runs):.0f}, max {max(r[0] for r in runs)}; "
                f"{len(limit)} hit the iteration limit (status 9) and took "
                f"{100 * sum(r[2] for r in limit) / max(t_all, 1e-12):.0f}% of the polish time "
                f"({1e3 * t_all / len(cases):.3g} ms of polish per decision)"]
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(12)
    out += ["", "Top functions by own time:", "```", buf.getvalue().strip(), "```"]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the small grid (~1-2 minutes)")
    ap.add_argument("--seed", type=int, default=0, help="random seed of the games (default 0)")
    ap.add_argument("--out", metavar="FILE.md", help="also write the tables (and per-instance rows) here")
    ap.add_argument("--verbose", action="store_true", help="print the per-instance table too")
    ap.add_argument("--profile", action="store_true",
                    help="only profile decide (cProfile) at N=3, |U|=5 and print where the time goes")
    ap.add_argument("--dense-mem-gb", type=float, default=2.0,
                    help="skip the dense formulas where they would need more (default 2)")
    ap.add_argument("--dense-max-s", type=int, default=100, help="largest S for the dense formulas")
    ap.add_argument("--backend", choices=("auto", "numba", "numpy"), default="auto",
                    help="the backend of both methods: SolverOptions.backend and the prediction walk (default auto: numba if installed)")
    ap.add_argument("--blas-threads", type=int, default=1,
                    help="OpenBLAS/OpenMP threads (default 1; 0 = leave the environment as it is)")
    opts = ap.parse_args(argv)
    # measurement settings (not options: keep runs comparable)
    opts.fast_block = 5
    opts.paper_min_reps = 2
    opts.paper_max_reps = 4
    opts.paper_budget_s = 0.6 if opts.quick else 1.0
    opts.dense_budget_s = 0.5
    opts.dense_states = 3 if opts.quick else 2
    opts.mem_states = 1
    opts.trace_build_max_s = 5.0

    print(f"# chmpc core benchmark{' (--quick)' if opts.quick else ''}, seed {opts.seed}\n")
    env = environment()
    print(f"Environment: {env}\n", flush=True)
    if opts.profile:
        text = profile_decide(opts.seed, [100, 1000, 10_000] if not opts.quick else [1000], 2, 4)
        print(text)
        if opts.out:
            with open(opts.out, "w") as fh:
                fh.write(f"Environment: {env}\n\n{text}\n")
        return 0

    grid = quick_grid() if opts.quick else full_grid()
    runs: list[GameRun] = []
    t_start = time.perf_counter()
    load0 = os.getloadavg()[0]
    for p in grid:
        t0 = time.perf_counter()
        for gi in range(p.games):
            runs.append(run_game(p, gi, opts.seed, opts))
        inst = [i for r in runs if r.point == p for i in r.instances]
        print(f"  S={p.S:>6} |U|={p.U} N={p.N}: {len(inst)} instances, fast median "
              f"{fmt_ms(statistics.median(i.fast_s for i in inst))} ms, paper median "
              f"{fmt_ms(statistics.median(i.paper_s for i in inst))} ms "
              f"[{time.perf_counter() - t0:.1f} s]", file=sys.stderr, flush=True)
    wall = time.perf_counter() - t_start
    rows = summary_rows(runs)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    parts = [
        summary_table(rows), "", verdict(rows, runs), "", legend(opts), "",
        "Games (random_game): 5-15% of the states unsafe; each ego action has a risk (chance a step "
        "ends unsafe): action 0 ~U(0, 0.02), the others ~U(0, c) with c ~ U(0.02, 0.4) per game, times "
        "U(0.5, 1.5) per environment action; other steps go to a uniform safe state; R^1 = risk/0.4 + "
        "0.3 N(0,1) (risk pays), R^2 ~ N(0,1); level-0 policies Dirichlet(1); eps ~ U(0.05, 0.2).",
        f"K = {set(LEVELS)}, prior {PRIOR}, discount {DISCOUNT}, temperature 1; decision states drawn "
        "among the safe states; belief = the prior.",
        "", "Not run:", *[f"- {s}" for s in SKIPPED], "",
        f"Total wall time {wall:.0f} s; process max RSS {rss:,.0f} MB; load average (1 min) at "
        f"start {load0:.2f}, at end {os.getloadavg()[0]:.2f} (other processes share the machine).",
    ]
    text = "\n".join(parts)
    print(text)
    if opts.verbose:
        print("\n## Per instance\n\n" + instance_table(runs))
    if opts.out:
        with open(opts.out, "w") as fh:
            fh.write(f"# chmpc core benchmark{' (--quick)' if opts.quick else ''}, seed {opts.seed}\n\n"
                     f"Environment: {env}\n\n{text}\n\n## Per instance\n\n{instance_table(runs)}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
