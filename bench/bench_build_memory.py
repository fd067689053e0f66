"""Resident memory of a region-table build, phase by phase.

Builds one scenario's region tables in this process (``chmpc.engine.lattice.build_lattice``
from every start of its campaign distribution, D = ``--depth`` episode steps, the ego's step
data included, as ``chmpc tables`` does) and saves them to a temporary directory, while a thread
samples the process's resident set (``/proc/self/statm``) every 50 ms and books it to the
builder's phase running at that instant. Prints the build's wall time, the peak resident set of
each phase and of the save, and the store's size on disk. Linux only (``/proc``).

Usage (from the repository root)::

    python bench/bench_build_memory.py --scenario merging --depth 9
    python bench/bench_build_memory.py --scenario merging --depth 6 --set solver.horizon=4
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import chmpc.engine.lattice as lattice  # noqa: E402
from chmpc.cli.common import parse_settings  # noqa: E402
from chmpc.engine.lattice_store import save_store  # noqa: E402
from chmpc.scenarios import load_scenario  # noqa: E402

#: The builder's methods whose time (and memory) is booked to a phase of their name.
PHASES = ("prepare", "level0_table", "ensure_rewards", "w_step", "policy_of", "step_safety")
PAGE = os.sysconf("SC_PAGE_SIZE")


def resident_gb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE / 1e9


class PhaseSampler:
    """Peak resident GB per phase, sampled every ``period`` s on a daemon thread."""

    def __init__(self, period: float = 0.05) -> None:
        self.phase, self.peaks, self.period = "start", {}, period
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self) -> None:
        while True:
            self.peaks[self.phase] = max(self.peaks.get(self.phase, 0.0), resident_gb())
            time.sleep(self.period)

    def booked(self, name: str, method):  # noqa: ANN001, ANN201
        @functools.wraps(method)
        def run(builder, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
            outer, self.phase = self.phase, name + (f" {args[0]}" if args and isinstance(args[0], int) else "")
            try:
                return method(builder, *args, **kwargs)
            finally:
                self.phase = outer
        return run


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="merging")
    ap.add_argument("--depth", type=int, default=None, help="episode steps D (default: the scenario's)")
    ap.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    sc = load_scenario(args.scenario, parse_settings(args.settings))
    depth = sc.definition.region_depth if args.depth is None else args.depth
    starts = sc.definition.starts.support(sc)
    sampler = PhaseSampler()
    for name in PHASES:
        setattr(lattice._Builder, name, sampler.booked(name, getattr(lattice._Builder, name)))
    began = time.perf_counter()
    tables = lattice.build_lattice(sc.game, sc.spec, starts, depth + sc.spec.horizon - 1, ego_steps=True)
    seconds = time.perf_counter() - began
    sampler.phase = "save"
    with tempfile.TemporaryDirectory() as tmp:
        info = save_store(tables, Path(tmp) / "store", "bench")
        time.sleep(2 * sampler.period)
    print(f"{args.scenario} D = {depth} {' '.join(args.settings)}: {len(starts)} starts, build {seconds:.1f} s wall "
          f"({sum(tables.cpu_seconds.values()):.1f} CPU s in the builder's phases), store {info.nbytes / 1e6:.0f} MB")
    print("| phase | peak resident GB |\n|---|---:|")
    for phase, peak in sampler.peaks.items():
        print(f"| {phase} | {peak:.2f} |")


if __name__ == "__main__":
    main()
