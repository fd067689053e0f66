"""The README's Gymnasium example runs as written."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[2] / "README.md"


def gymnasium_example() -> str:
    """The first python block after the "### Gymnasium" heading."""
    text = README.read_text()
    section = text[text.index("### Gymnasium"):]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match is not None
    return match.group(1)


def test_the_readme_example_runs_an_episode() -> None:
    code = gymnasium_example()
    assert len(code.strip().splitlines()) <= 12
    out = io.StringIO()
    scope: dict = {}
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(README), "exec"), scope)  # noqa: S102  (the README's own code)
    assert scope["done"] and scope["policy"].last is not None
    task_done, collision = out.getvalue().split()[:2]
    assert task_done in ("True", "False") and collision in ("True", "False")
