"""Helpers the test modules share: driving the command line in-process, checking a picture it
wrote, and loading an example.

Imported as ``from helpers import ...`` (the root ``conftest.py`` puts this directory on
``sys.path`` for the test modules in subdirectories too, as for ``strategies`` and ``oracles``).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

from click.testing import CliRunner, Result
from PIL import Image

from chmpc.cli import main

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def invoke(*args: object) -> Result:
    """``chmpc ARGS...`` in-process (arguments as strings); exceptions propagate."""
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


def run_ok(*args: object) -> str:
    """``chmpc ARGS...`` in-process, asserting it succeeds; returns its stdout."""
    result = invoke(*args)
    assert result.exit_code == 0, result.stderr
    return result.stdout


def assert_input_error(result: Result, field: str) -> str:
    """Exit code 2, one line ``error: <field>: ...`` on stderr, nothing on stdout, no
    traceback; returns that line."""
    assert result.exit_code == 2, (result.stdout, result.stderr)
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: {field}: "), lines[0]
    return lines[0]


def assert_usage_error(result: Result) -> None:
    """Click's usage error: exit code 2, its usage text on stderr, nothing on stdout, no traceback."""
    assert result.exit_code == 2, (result.stdout, result.stderr)
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    assert "Usage:" in result.stderr


def assert_png(path: Path, min_side: int = 100) -> tuple[int, int]:
    """``path`` is a PNG image that decodes, at least ``min_side`` pixels each way; returns its size."""
    with Image.open(path) as image:
        assert image.format == "PNG", (path, image.format)
        image.load()  # decodes the whole image: a truncated file fails here
        assert min(image.size) >= min_side, (path, image.size)
        return image.size


def load_example(name: str) -> ModuleType:
    """The module ``examples/<name>.py``, imported by path (the examples are not a package)."""
    path = EXAMPLES / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None, path
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def reachable_states(scenario: object, rng: object, n: int, max_steps: int) -> object:
    """n campaign starts of ``scenario`` (a loaded Scenario), each followed by 0..max_steps
    steps of random actions, drawn with the numpy Generator ``rng``; shape (n, state_dim)."""
    import numpy as np

    from chmpc.scenarios.starts import sample_start

    a1, a2 = scenario.game.n_actions  # type: ignore[attr-defined]
    out = []
    for _ in range(n):
        x = sample_start(scenario, rng)[None, :]  # type: ignore[arg-type]
        for _ in range(int(rng.integers(0, max_steps + 1))):  # type: ignore[attr-defined]
            x = scenario.game.step(x, rng.integers(0, a1, 1), rng.integers(0, a2, 1))  # type: ignore[attr-defined]
        out.append(x[0])
    return np.array(out)
