"""An episode's record: states, actions, beliefs and decisions per step, with a JSON round trip."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class StepDecision:
    """The DM_3 solution applied at one step (see :class:`chmpc.engine.decision.Decision`)."""

    gamma: tuple[tuple[float, ...], ...]
    value: float | None
    safety: float | None
    upper_bound: float | None
    feasible: bool | None

    @classmethod
    def of(cls, decision: object) -> StepDecision:
        """The recorded fields of a decision (a Decision, or a baseline's plan)."""
        d = decision
        return cls(gamma=tuple(tuple(float(v) for v in r) for r in np.asarray(d.gamma).tolist()),
                   value=_opt(d.value, float), safety=_opt(d.safety, float),
                   upper_bound=_opt(d.upper_bound, float), feasible=_opt(d.feasible, bool))

    @classmethod
    def from_dict(cls, s: dict) -> StepDecision:
        return cls(gamma=tuple(tuple(float(v) for v in r) for r in s["gamma"]),
                   value=_opt(s["value"], float), safety=_opt(s["safety"], float),
                   upper_bound=_opt(s["upper_bound"], float), feasible=_opt(s["feasible"], bool))


def _opt(value: object, kind: type) -> object:
    return None if value is None else kind(value)


#: The sampling period [s] of a trace that records none (one written before traces held it).
DEFAULT_DT = 1.0

#: The belief in a level above which the level counts as identified (the metrics, the
#: reports and the belief plots all use this one threshold).
IDENTIFY_THRESHOLD = 0.9


@dataclass(frozen=True)
class Trace:
    """One closed-loop episode of T steps.

    states: x_0..x_T; ego_actions, env_actions: u^1_0..u^1_{T-1}, u^2_0..u^2_{T-1};
    beliefs: b_0..b_T over ``levels``; decisions and decision_times (seconds): one per step.
    ``true_level`` is the environment's level, ``seed`` the root seed (None if not seeded);
    ``dt`` the sampling period [s] between consecutive states (what the pictures' clock and
    the GIF's interpolation along the double integrator need).
    """

    levels: tuple[int, ...]
    true_level: int | None
    seed: int | None
    states: tuple[tuple[float, ...], ...]
    ego_actions: tuple[int, ...]
    env_actions: tuple[int, ...]
    beliefs: tuple[tuple[float, ...], ...]
    decisions: tuple[StepDecision, ...]
    decision_times: tuple[float, ...]
    dt: float = DEFAULT_DT

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0.0):
            raise ValueError(f"trace field dt must be a finite number > 0, got {self.dt!r}")
        steps = len(self.ego_actions)
        lengths = {"states": len(self.states) - 1, "env_actions": len(self.env_actions),
                   "beliefs": len(self.beliefs) - 1, "decisions": len(self.decisions),
                   "decision_times": len(self.decision_times)}
        for name, n in lengths.items():
            if n != steps:
                raise ValueError(f"trace field {name} does not match {steps} steps")

    @property
    def n_steps(self) -> int:
        return len(self.ego_actions)

    @property
    def infeasible_decisions(self) -> int:
        """How many decisions met no rule satisfying the chance constraint (feasible False;
        a decision that does not say, feasible None, is not counted)."""
        return sum(d.feasible is False for d in self.decisions)

    def without_times(self) -> Trace:
        """The same trace with decision times zeroed: what a seed determines bit for bit."""
        return Trace(**{**self._fields(), "decision_times": tuple(0.0 for _ in self.decision_times)})

    def _fields(self) -> dict:
        return {f: getattr(self, f) for f in self.__dataclass_fields__}

    def to_dict(self) -> dict:
        return asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d: dict) -> Trace:
        tup = lambda rows: tuple(tuple(float(v) for v in r) for r in rows)  # noqa: E731
        decisions = tuple(StepDecision.from_dict(s) for s in d["decisions"])
        return cls(levels=tuple(int(k) for k in d["levels"]),
                   true_level=None if d["true_level"] is None else int(d["true_level"]),
                   seed=None if d["seed"] is None else int(d["seed"]),
                   states=tup(d["states"]), ego_actions=tuple(int(u) for u in d["ego_actions"]),
                   env_actions=tuple(int(u) for u in d["env_actions"]), beliefs=tup(d["beliefs"]),
                   decisions=decisions, decision_times=tuple(float(x) for x in d["decision_times"]),
                   dt=float(d.get("dt", DEFAULT_DT)))

    @classmethod
    def from_json(cls, text: str) -> Trace:
        return cls.from_dict(json.loads(text))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json())

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        return cls.from_json(Path(path).read_text())


def identification_step(trace: Trace, level: int | None, threshold: float = IDENTIFY_THRESHOLD) -> int | None:
    """The first step t with b_t(level) > ``threshold`` (None if never, or ``level`` not in K)."""
    if level is None or level not in trace.levels:
        return None
    b = np.asarray(trace.beliefs)[:, list(trace.levels).index(level)]
    hits = np.flatnonzero(b > threshold)
    return int(hits[0]) if len(hits) else None
