"""Bulk level-k tables over the product lattice (``chmpc.engine.lattice``): build cost per scenario.

For each scenario, from ALL starts of its campaign distribution (``starts.support``, the exact
enumeration), for episodes of D steps (``--depths``): pi^{2,k} for k in K is tabulated on every
product state within t = D + N - 1 steps of the starts (the states an episode visits and the
N - 1 steps the ego predicts beyond them), on per-player lattices L = t + (N - 1) max(K) steps
deep (so that everything it rests on is inside). Each configuration runs in a fresh process
(its peak resident memory is its own). Prints per configuration:

- the lattices: starts, |E| x |H| (product states at depth L), the pi^{2,k} states (P_t) and
  how many are valid;
- the build's seconds, in total (wall and CPU: the machine may be shared) and the CPU seconds per phase
  (per-player lattices, level 0, rewards, the W recursion, softmax, the ego's step safety at
  P_t), the level-0 keys planned and the reward entries computed (R^1 at every entry of P_t
  included: with the step safety, what a decision reads there besides pi^{2,k});
- the process' peak RSS after the build, the bytes of player 2's policy tables (pi^{2,k},
  k in K, float64 rows and a validity flag per state), and what ``np.savez`` of exactly those
  tables writes (the rows of the valid states and the state rows: what a decision reads);
- the seconds to load the tables into fresh ``LevelKModels`` (the graph interns P_t), the peak
  RSS after it, and ``--decisions`` decisions from seeded starts of the distribution on the
  loaded models and on fresh (cold) models: median ms each, and how many agree exactly
  (action, value, Gamma).

A configuration whose product lattice exceeds ``--max-states`` is skipped with its sizes shown.

Usage (from the repository root)::

    python bench/bench_lattice.py                              # D = 4, 6, 8, 10, every scenario
    python bench/bench_lattice.py --scenarios intersection --depths 4
    python bench/bench_lattice.py --backend numpy              # the numpy kernels (numba hidden)
"""

from __future__ import annotations

import argparse
import json
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
if "--backend" in sys.argv and sys.argv[sys.argv.index("--backend") + 1:][:1] == ["numpy"]:
    sys.modules["numba"] = None  # hidden before chmpc is imported: every kernel runs in numpy

from chmpc import LevelKModels, decide  # noqa: E402
from chmpc.engine.backend import AVAILABLE as NUMBA  # noqa: E402
from chmpc.engine.lattice import build_lattice, default_lattice_depth, player_lattice  # noqa: E402
from chmpc.engine.lattice_load import lattice_models  # noqa: E402
from chmpc.scenarios import PAPER_SCENARIOS, load_scenario  # noqa: E402


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def saved_bytes(tab, t: int) -> int:  # noqa: ANN001
    """Bytes np.savez writes for pi^{2,k} (k in K) at the valid states of P_t and their rows."""
    ok = np.logical_and.reduce([tab.table(2, k).ok for k in tab.spec.levels])
    e, h = np.nonzero(ok)
    arrays = {f"pi2_{k}": tab.table(2, k).values[e, h] for k in tab.spec.levels}
    arrays["states"] = tab.rows(e, h)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "pi2.npz"
        np.savez(path, **arrays)
        return path.stat().st_size


def decisions(scenario, models: LevelKModels, n: int) -> tuple[list[float], list[float], int]:  # noqa: ANN001
    """ms per decision on ``models`` and on fresh models at n seeded starts; how many agree."""
    rng = np.random.default_rng(2024)
    support = scenario.definition.starts.support(scenario)
    b = np.asarray(scenario.spec.prior)
    warm, cold, same = [], [], 0
    for x in support[rng.choice(len(support), n, replace=False)]:
        t0 = time.perf_counter()
        d1 = decide(models, x, b)
        warm.append(1000.0 * (time.perf_counter() - t0))
        fresh = LevelKModels(scenario.game, scenario.spec)
        t0 = time.perf_counter()
        d2 = decide(fresh, x, b)
        cold.append(1000.0 * (time.perf_counter() - t0))
        same += d1.action == d2.action and d1.value == d2.value and np.array_equal(d1.gamma, d2.gamma)
    return warm, cold, same


def one(name: str, episode: int, max_states: int, n_decisions: int) -> dict:
    """One configuration, measured in this process."""
    sc = load_scenario(name)
    starts = sc.definition.starts.support(sc)
    spec = sc.spec
    t = episode + spec.horizon - 1
    depth = default_lattice_depth(spec, t)
    sizes = [player_lattice(sc.game, p, starts, depth).size(depth) for p in (1, 2)]
    row = {"scenario": name, "D": episode, "t": t, "L": depth, "starts": len(starts), "E": sizes[0], "H": sizes[1]}
    if sizes[0] * sizes[1] > max_states:
        return row | {"skipped": True}
    t0, c0 = time.perf_counter(), time.process_time()
    tab = build_lattice(sc.game, spec, starts, t, ego_steps=True)
    row |= {"build_s": time.perf_counter() - t0, "build_cpu_s": time.process_time() - c0,
            "phases": tab.cpu_seconds, "entries": tab.entries,
            "pi2_states": tab.table(2, spec.levels[0]).ok.size,
            "pi2_valid": int(np.logical_and.reduce([tab.table(2, k).ok for k in spec.levels]).sum()),
            "rss_build_mb": rss_mb(), "pi2_mb": tab.nbytes(2) / 1e6, "npz_mb": saved_bytes(tab, t) / 1e6}
    t0 = time.perf_counter()
    models = lattice_models(tab)
    row |= {"load_s": time.perf_counter() - t0}
    del tab
    warm, cold, same = decisions(sc, models, n_decisions)
    return row | {"rss_load_mb": rss_mb(), "warm_ms": float(np.median(warm)), "cold_ms": float(np.median(cold)),
                  "same": same, "decisions": n_decisions}


def table(rows: list[dict]) -> str:
    head = ("| scenario | D | t / L | starts | E x H | pi2 states (valid) | build s (CPU) | lattice / level0 / rewards "
            "/ recursion / softmax / safety CPU s | level-0 keys | reward entries | RSS MB build / loaded | pi2 MB "
            "| npz MB | load s | decision ms loaded / cold (same) |")
    lines = [head, "|" + "---|" * head.count(" | ") + "---|"]
    for r in rows:
        base = f"| {r['scenario']} | {r['D']} | {r['t']} / {r['L']} | {r['starts']} | {r['E']} x {r['H']} = {r['E'] * r['H']:,} "
        if r.get("skipped"):
            lines.append(base + "| skipped (product lattice above --max-states) |" + " |" * 10)
            continue
        ph = r["phases"]
        phases = " / ".join(f"{ph.get(k, 0.0):.1f}" for k in ("lattice", "level0", "rewards", "recursion", "softmax",
                                                               "safety"))
        rewards = r["entries"]["reward1"] + r["entries"]["reward2"]
        lines.append(base + f"| {r['pi2_states']:,} ({r['pi2_valid']:,}) | {r['build_s']:.1f} ({r['build_cpu_s']:.1f}) | {phases} "
                     f"| {r['entries']['level0']:,} | {rewards:,} | {r['rss_build_mb']:.0f} / {r['rss_load_mb']:.0f} "
                     f"| {r['pi2_mb']:.1f} | {r['npz_mb']:.1f} | {r['load_s']:.1f} "
                     f"| {r['warm_ms']:.1f} / {r['cold_ms']:.1f} ({r['same']}/{r['decisions']}) |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", default=",".join(PAPER_SCENARIOS))
    ap.add_argument("--depths", default="4,6,8,10", help="episode steps D (comma-separated)")
    ap.add_argument("--max-states", type=int, default=6_000_000, help="skip larger product lattices")
    ap.add_argument("--decisions", type=int, default=10)
    ap.add_argument("--backend", choices=("auto", "numpy"), default="auto",
                    help="numpy: hide numba (run the numpy kernels)")
    ap.add_argument("--one", nargs=2, metavar=("SCENARIO", "D"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(args.one[0], int(args.one[1]), args.max_states, args.decisions)))
        return
    print(f"python {platform.python_version()}, numba {'on' if NUMBA else 'off'}, backend {args.backend}")
    rows = []
    for name in args.scenarios.split(","):
        for d in (int(v) for v in args.depths.split(",")):
            cmd = [sys.executable, __file__, "--one", name, str(d), "--max-states", str(args.max_states),
                   "--decisions", str(args.decisions), "--backend", args.backend]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            rows.append(json.loads(out.strip().splitlines()[-1]))
            print(table(rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(table(rows))


if __name__ == "__main__":
    main()
