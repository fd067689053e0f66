"""The receding-horizon ego agent: observe -> update the belief (Eq. Bayesian) -> decide (DM_3) -> act.

At every step the agent re-solves DM_3 from the current state and belief and applies one
action of gamma_0: the most likely one by default, or a draw from gamma_0 with a Generator the
caller passes in. Level-k models are memoized inside ``models`` and so shared across steps.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from chmpc.engine.belief import prior_belief, update_belief
from chmpc.engine.decision import Decision, SolverOptions, decide
from chmpc.core.game import BoolArray, FloatArray
from chmpc.engine.levelk import LevelKModels


@dataclass(frozen=True)
class AgentOptions:
    """act: 'argmax' applies the most likely action of gamma_0, 'sample' draws from gamma_0;
    likelihood_floor: None for strict Bayesian updates, or a floor > 0 (robust mode);
    switch_rate: the chance per step that the human's level is redrawn uniformly from K
    (0: the paper's fixed level; :func:`chmpc.engine.belief.switched`)."""

    act: Literal["argmax", "sample"] = "argmax"
    likelihood_floor: float | None = None
    solver: SolverOptions = SolverOptions()
    switch_rate: float = 0.0

    def __post_init__(self) -> None:
        if self.act not in ("argmax", "sample"):
            raise ValueError(f"act must be 'argmax' or 'sample', got {self.act!r}")
        if self.likelihood_floor is not None and not self.likelihood_floor > 0.0:
            raise ValueError(f"likelihood_floor must be > 0 or None, got {self.likelihood_floor!r}")
        if not 0.0 <= self.switch_rate < 1.0:
            raise ValueError(f"switch_rate must be in [0, 1), got {self.switch_rate!r}")


class CHAgent:
    """The paper's cognitive-hierarchy ego: a belief over K and a chance-constrained decision."""

    def __init__(self, models: LevelKModels, options: AgentOptions = AgentOptions(),
                 belief: FloatArray | None = None, levels: tuple[int, ...] | None = None,
                 learn: bool = True) -> None:
        """``levels``: the candidate levels K the agent reasons over (the spec's by default);
        ``belief``: its prior over them (the spec's prior by default, uniform for other levels);
        ``learn=False`` keeps the belief fixed (an agent that assumes it knows the level)."""
        self.models = models
        self.options = options
        self.levels = models.spec.levels if levels is None else tuple(int(k) for k in levels)
        self.learn = learn
        if belief is not None:
            self._initial_belief = np.asarray(belief, dtype=np.float64)
        elif self.levels == models.spec.levels:
            self._initial_belief = prior_belief(models)
        else:
            self._initial_belief = np.full(len(self.levels), 1.0 / len(self.levels))
        if self._initial_belief.shape != (len(self.levels),):
            raise ValueError(f"belief must have {len(self.levels)} entries, got {self._initial_belief.shape}")
        self.belief = self._initial_belief.copy()
        self.state: FloatArray | None = None
        self.t = 0
        self.last_decision: Decision | None = None

    def reset(self, state: FloatArray, t: int = 0, belief: FloatArray | None = None) -> None:
        """Start an episode at ``state``, time t, with the given belief (the prior by default)."""
        self.state = np.asarray(state, dtype=np.float64).ravel()
        self.t = int(t)
        self.belief = (self._initial_belief if belief is None else np.asarray(belief, float)).copy()
        self.last_decision = None

    def decide(self, clear: BoolArray | None = None) -> Decision:
        """Solve DM_3 at the current state and belief (``clear``: the ego sequences clear of
        agents outside the game, :func:`chmpc.engine.decision.decide`)."""
        if self.state is None:
            raise RuntimeError("call reset(state) before decide()")
        self.last_decision = decide(self.models, self.state, self.belief, self.t, self.options.solver,
                                    self.levels, clear)
        return self.last_decision

    def act(self, rng: np.random.Generator | None = None, clear: BoolArray | None = None) -> int:
        """The action to apply now, from the last decision (deciding first if needed, with ``clear``)."""
        decision = self.last_decision or self.decide(clear)
        if self.options.act == "argmax":
            return decision.action
        if rng is None:
            raise ValueError("act='sample' needs a numpy Generator")
        g0 = decision.gamma[0]
        return int(rng.choice(len(g0), p=g0 / g0.sum()))

    def observe(self, ego_action: int, next_state: FloatArray) -> None:
        """Take in x_{t+1} after applying ``ego_action`` at x_t: Bayesian update, advance t."""
        if self.state is None:
            raise RuntimeError("call reset(state) before observe()")
        if self.learn:
            self.belief = update_belief(self.models, self.belief, self.state, ego_action, next_state,
                                        self.options.likelihood_floor, self.levels, self.options.switch_rate)
        self._advance(next_state)

    def _advance(self, next_state: FloatArray) -> None:
        """Move to x_{t+1}: the next decision is made there."""
        self.state = np.asarray(next_state, dtype=np.float64).ravel()
        self.t += 1
        self.last_decision = None
