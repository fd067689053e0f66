"""``--blas-threads N`` for the benchmarks: set BLAS's thread count before numpy is imported.

A decision is many tiny BLAS/LAPACK calls (SLSQP's QP subproblems): with two OpenBLAS threads
on a busy 2-core machine they were measured up to ~100x slower (spinning threads), so the
benchmarks default to one thread. The variables only take effect if they are set before
numpy/scipy load OpenBLAS, so a benchmark imports this module first.
"""

from __future__ import annotations

import os
import sys

BLAS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def blas_threads_arg(argv: list[str]) -> int:
    """The value of --blas-threads in argv (default 1)."""
    n = 1
    for j, a in enumerate(argv):
        if a == "--blas-threads" and j + 1 < len(argv):
            n = int(argv[j + 1])
        elif a.startswith("--blas-threads="):
            n = int(a.split("=", 1)[1])
    return n


def limit_blas_threads(argv: list[str]) -> None:
    """Set the BLAS thread variables from argv (0 leaves the environment as it is)."""
    n = blas_threads_arg(argv)
    if n > 0:
        if "numpy" in sys.modules:
            print("warning: numpy already imported, --blas-threads has no effect", file=sys.stderr)
        for var in BLAS_VARS:
            os.environ[var] = str(n)


def usable_cpus() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def blas_threads_summary() -> str:
    """``BLAS threads: VAR=value, ...`` for the benchmark headers."""
    return "BLAS threads: " + ", ".join(v + "=" + os.environ.get(v, "unset") for v in BLAS_VARS)
