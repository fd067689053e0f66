"""Optional compilation of the engine's inner loops by numba (``pip install 'chmpc[fast]'``).

Without numba the decorated functions stay plain Python and the callers use their numpy paths.
"""

from __future__ import annotations

try:
    import numba
except ImportError:  # the numpy paths are used instead
    numba = None

#: Whether the compiled kernels can be used (numba is importable).
AVAILABLE = numba is not None


def jit(fn):
    """numba.njit (cached on disk, no GIL) when numba is installed, else ``fn`` itself."""
    return numba.njit(cache=True, nogil=True)(fn) if AVAILABLE else fn


def interpreted(kernel):
    """The kernel's own Python function (the same loops, run by the interpreter)."""
    return getattr(kernel, "py_func", kernel)


def use_compiled(backend: str) -> bool:
    """Whether ``backend`` ("auto", "numba" or "numpy") selects the compiled kernels."""
    if backend not in ("auto", "numpy", "numba"):
        raise ValueError(f"backend must be 'auto', 'numpy' or 'numba', got {backend!r}")
    if backend == "numba" and not AVAILABLE:
        raise ValueError("backend 'numba' needs numba: pip install 'chmpc[fast]'")
    return backend == "numba" or (backend == "auto" and AVAILABLE)
