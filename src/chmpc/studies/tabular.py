"""A finite game's report: level-k policies, the belief after an observed history, the
decision (Eq. DM_3) at the current state and, optionally, a closed-loop episode.

What ``chmpc tabular`` prints is computed here; the CLI reads the files, formats and reports
errors. Imports: core and engine.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from chmpc.core.errors import ChmpcError, ConfigError
from chmpc.core.game import FloatArray, GameSpec
from chmpc.core.tabular import TabularGame
from chmpc.core.trace import Trace
from chmpc.engine.agent import AgentOptions, CHAgent
from chmpc.engine.belief import prior_belief, update_belief
from chmpc.engine.decision import Decision
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.simulate import LevelKHuman, run_episode

#: The keys of a decision in the JSON output of ``chmpc tabular``.
DECISION_KEYS = ("gamma", "value", "safety", "upper_bound", "feasible", "action")
#: The keys of a history file.
HISTORY_KEYS = ("states", "ego_actions")


# -- history files -------------------------------------------------------------------------
@dataclass(frozen=True)
class History:
    """An observed history x_0..x_t (state indices) and u^1_0..u^1_{t-1} (ego actions)."""

    states: tuple[int, ...]
    ego_actions: tuple[int, ...]

    @property
    def t(self) -> int:
        """The number of observed transitions, which is the current time."""
        return len(self.ego_actions)

    @property
    def current_state(self) -> int:
        return self.states[-1]


def read_history(path: Path, game: TabularGame) -> History:
    """Read ``{"states": [...], "ego_actions": [...]}`` and check it against ``game``.

    Every problem is a :class:`ConfigError` whose field names the key and index, e.g.
    ``history: ego_actions[2]``.
    """
    return parse_history(_read_json("history", path), game)


def _read_json(field: str, path: Path) -> Any:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(field, f"no such file {str(path)!r}") from None
    except UnicodeDecodeError:
        raise ConfigError(field, f"{str(path)!r} is not valid JSON (not UTF-8 text)") from None
    except OSError as exc:
        raise ConfigError(field, f"cannot read {str(path)!r} ({exc.strerror})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(field, f"{str(path)!r} is not valid JSON ({exc.msg} at line "
                                 f"{exc.lineno}, column {exc.colno})") from None


def parse_history(data: Any, game: TabularGame) -> History:
    """Validate a decoded history object against ``game`` (see :func:`read_history`)."""
    if not isinstance(data, dict):
        raise ConfigError("history", f"must be a JSON object with keys {', '.join(HISTORY_KEYS)}, "
                                     f"got {type(data).__name__}")
    for key in HISTORY_KEYS:
        if key not in data:
            raise ConfigError(f"history: {key}", "is missing")
    for key in data:
        if key not in HISTORY_KEYS:
            raise ConfigError(f"history: {key}",
                              f"is not a key of a history (expected {', '.join(HISTORY_KEYS)})")
    states, actions = data["states"], data["ego_actions"]
    for key, value in (("states", states), ("ego_actions", actions)):
        if not isinstance(value, list):
            raise ConfigError(f"history: {key}", f"must be a list of integers, got {type(value).__name__}")
    if not states:
        raise ConfigError("history: states", "must hold at least the current state")
    if len(actions) != len(states) - 1:
        raise ConfigError("history: ego_actions", f"has {len(actions)} entries but needs one fewer "
                                                  f"than states, which has {len(states)}")
    xs = tuple(game.check_state(f"history: states[{i}]", x) for i, x in enumerate(states))
    us = tuple(game.check_ego_action(f"history: ego_actions[{i}]", u) for i, u in enumerate(actions))
    for i, (x, u, x_next) in enumerate(zip(xs, us, xs[1:])):
        reachable = np.unique(game.next_state[x, u])
        if x_next not in reachable:
            raise ConfigError(f"history: states[{i + 1}]",
                              f"no environment action takes state {x} to state {x_next} under "
                              f"ego action {u} (ego_actions[{i}]); reachable: {reachable.tolist()}")
    return History(states=xs, ego_actions=us)


# -- the computations behind ``chmpc tabular`` ---------------------------------------------
@dataclass(frozen=True)
class TabularReport:
    """Everything ``chmpc tabular`` prints."""

    game: TabularGame
    spec: GameSpec
    pi2: dict[int, FloatArray]
    pi1: dict[int, FloatArray]
    history: History | None
    state: int
    t: int
    belief: FloatArray
    decision: Decision
    episode: Trace | None

    def to_json_dict(self) -> dict[str, Any]:
        """The JSON object: pi2, pi1, belief, decision (and episode, if run)."""
        full = self.decision.to_dict()
        out: dict[str, Any] = {
            "pi2": {str(k): p.tolist() for k, p in self.pi2.items()},
            "pi1": {str(k): p.tolist() for k, p in self.pi1.items()},
            "belief": self.belief.tolist(),
            "decision": {key: full[key] for key in DECISION_KEYS},
        }
        if self.episode is not None:
            out["episode"] = self.episode.to_dict()
        return out


def resolve_state(game: TabularGame, state: int | None, history: History | None) -> int:
    """The state to decide at: the history's last state, else ``--state``, else 0."""
    if history is None:
        return game.check_state("--state", 0 if state is None else state)
    if state is not None and state != history.current_state:
        raise ConfigError("--state", f"is {state} but the history ends in state {history.current_state}")
    return history.current_state


def history_belief(models: LevelKModels, game: TabularGame, history: History | None,
                   likelihood_floor: float | None = None) -> FloatArray:
    """The belief over K after ``history`` (the prior without one), Eq. Bayesian step by step.

    An observation that no level explains is reported with the index of its transition.
    """
    belief = prior_belief(models)
    if history is None:
        return belief
    for i, (x, u, x_next) in enumerate(zip(history.states, history.ego_actions, history.states[1:])):
        try:
            belief = update_belief(models, belief, game.row(x), u, game.row(x_next), likelihood_floor)
        except ConfigError:
            raise
        except ChmpcError as exc:  # an impossible observation: name the transition
            raise ConfigError(f"history: states[{i + 1}]", str(exc)) from None
    return belief


def level_policies(models: LevelKModels, game: TabularGame) -> tuple[dict[int, FloatArray], dict[int, FloatArray]]:
    """pi^{2,k} on all states for k in K, and pi^{1,k} for k = 0..max(K)-1."""
    states = game.all_states()
    spec = models.spec
    pi2 = {k: models.policy(2, k, states) for k in spec.levels}
    pi1 = {k: models.policy(1, k, states) for k in range(spec.max_level)}
    return pi2, pi1


def run_tabular_episode(models: LevelKModels, game: TabularGame, state: int, t: int,
                        belief: FloatArray, true_level: int, steps: int, seed: int,
                        likelihood_floor: float | None = None) -> Trace:
    """A closed-loop episode from ``state`` at time t with ``belief``, the environment of
    level ``true_level`` drawing its actions with ``numpy.random.default_rng(seed)``."""
    agent = CHAgent(models, AgentOptions(likelihood_floor=likelihood_floor))
    human = LevelKHuman(models, true_level)
    return run_episode(game, agent, human, game.row(state), steps, np.random.default_rng(seed),
                       t0=t, belief0=belief, seed=seed)
