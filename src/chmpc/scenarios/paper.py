"""The outcomes Section V of the paper reports, as checks on a closed-loop run.

- intersection: the ego crosses first against a level-1 human and yields (the human crosses
  first) against a level-2 human (Fig. 1);
- overtaking: the ego completes the overtake and returns to the right lane, in fewer steps
  against level-1 than against level-2 (Fig. 2; the comparison is :func:`overtake_quicker`);
- merging: the ego merges inside the section, ahead of a level-1 human and behind a level-2
  human (Fig. 3);
- every case: the safe set holds at every step (no collision).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from chmpc.core.trace import Trace

#: What the paper reports for (scenario, human level).
EXPECTED: dict[tuple[str, int], str] = {
    ("intersection", 1): "ego crosses first",
    ("intersection", 2): "ego yields: human crosses first",
    ("overtaking", 1): "ego overtakes and returns to the right lane (sooner than against level-2)",
    ("overtaking", 2): "ego overtakes and returns to the right lane (later than against level-1)",
    ("merging", 1): "ego merges ahead of the human, inside the section",
    ("merging", 2): "ego merges behind the human, inside the section",
}


def outcome_holds(name: str, level: int, outcome: Any) -> bool:
    """The paper's outcome for this case (the overtaking comparison aside) and no collision."""
    if not outcome.safe:
        return False
    if name == "intersection":
        return outcome.first == ("ego" if level == 1 else "human")
    if name == "overtaking":
        return bool(outcome.completed)
    if name == "merging":
        return bool(outcome.merged and outcome.inside_section and outcome.ahead is (level == 1))
    raise ValueError(f"unknown scenario {name!r}")


def overtake_quicker(against_level1: Any, against_level2: Any) -> bool:
    """Fewer steps in the passing lane against level-1 than against level-2 (both completed)."""
    return bool(against_level1.completed and against_level2.completed
                and against_level1.steps_in_passing_lane < against_level2.steps_in_passing_lane)


def describe(name: str, outcome: Any) -> str:
    """One line on what happened in the run."""
    safe = "no collision" if outcome.safe else "SAFE SET VIOLATED"
    if name == "intersection":
        who = {"ego": "ego crossed first", "human": "human crossed first", None: "nobody crossed"}
        return f"{who[outcome.first]} (ego at step {outcome.ego_cross_step}, human at step {outcome.human_cross_step}); {safe}"
    if name == "overtaking":
        if not outcome.completed:
            return f"overtake not completed; {safe}"
        return (f"overtook, back in the right lane at step {outcome.return_step} after "
                f"{outcome.steps_in_passing_lane} steps in the passing lane; {safe}")
    if name == "merging":
        if not outcome.merged:
            return f"did not merge; {safe}"
        where = "ahead of" if outcome.ahead else "behind"
        inside = "inside" if outcome.inside_section else "OUTSIDE"
        return (f"merged {where} the human at step {outcome.merge_step}, x = {outcome.x_change:.1f} m "
                f"({inside} the section); {safe}")
    raise ValueError(f"unknown scenario {name!r}")


def identification_step(trace: Trace, level: int, threshold: float = 0.9) -> int | None:
    """The first step at which the belief in ``level`` exceeds ``threshold`` (None if never)."""
    if level not in trace.levels:
        return None
    b = np.asarray(trace.beliefs)[:, list(trace.levels).index(level)]
    hits = np.flatnonzero(b > threshold)
    return int(hits[0]) if len(hits) else None
