"""Files from results: what ``chmpc reproduce`` and ``chmpc run`` write for each case.

The studies return :class:`chmpc.studies.reproduce.CaseResult` objects and draw nothing; this
module turns them into files: the trace (JSON), a snapshot figure, the belief plot and a GIF
per case, and per scenario the paper-style comparison figure (Figs. 1-3).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from chmpc.core.trace import Trace
from chmpc.studies.reproduce import CaseResult
from chmpc.viz import figure_for, save_case
from chmpc.viz.roads import RoadDrawer


def snapshot_steps(trace: Trace, n: int = 4) -> list[int]:
    """``n`` steps spread over the episode, always including the first and the last."""
    last = trace.n_steps
    return sorted({int(round(v)) for v in np.linspace(0, last, min(n, last + 1))})


def write_trace(result: CaseResult, out_dir: Path) -> Path:
    """The trace of one case as ``<stem>.json`` under ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{result.stem}.json"
    result.trace.save(path)
    return path


def write_case(result: CaseResult, drawer: RoadDrawer, out_dir: Path, gif: bool = True) -> dict[str, Path]:
    """The trace, scene figure, belief plot and (unless ``gif`` is False) GIF of one case."""
    trace_path = write_trace(result, out_dir)
    files = save_case(result.trace, drawer, out_dir, result.stem, steps=snapshot_steps(result.trace), gif=gif)
    return {"trace": trace_path, **files}


def write_comparison(cases: Sequence[CaseResult], drawer: RoadDrawer, path: Path) -> Path:
    """The paper-style figure of one scenario: the cases side by side, (a-1).. (b-1).., each step labelled."""
    titles = [f"({chr(ord('a') + i)}) level-{c.human_level} human" for i, c in enumerate(cases)]
    figure_for([c.trace for c in cases], drawer, titles=titles).savefig(path, dpi=150)
    return path
