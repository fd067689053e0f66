"""The engine with M = 1..4 other agents (the paper's future work), on finite games first.

- :mod:`~chmpc.engine.multi.models`: what a level-k other agent responds to: the pairwise model
  (one two-player :class:`~chmpc.engine.levelk.LevelKModels` per agent, linear in M) and the
  joint model (classic multi-agent level-k by enumeration, exponential in M);
- :mod:`~chmpc.engine.multi.belief`: one Bayesian belief per agent (Eq. Bayesian per agent),
  and why their product is the joint posterior;
- :mod:`~chmpc.engine.multi.tables`: the pure-sequence tables F, G with the chance constraint
  over all agents jointly (Props. 1 and 2 generalised);
- :mod:`~chmpc.engine.multi.decision`: DM_3 on those tables (``decide_pairwise``, ``decide_joint``);
- :mod:`~chmpc.engine.multi.maximin`: Eq. DM_maximin against every agent jointly, from the pair
  games' open-loop tables (``decide_maximin``).

The games are :class:`chmpc.core.multigame.MultiGame` (:class:`chmpc.core.multitabular.MultiTabularGame`).
"""

from chmpc.engine.multi.belief import (
    joint_posterior,
    prior_beliefs,
    update_beliefs_joint,
    update_beliefs_pairwise,
)
from chmpc.engine.multi.decision import MultiDecision, decide_joint, decide_pairwise
from chmpc.engine.multi.maximin import MaximinDecision, decide_maximin, maximin_tables
from chmpc.engine.multi.models import JointModels, PairwiseModels
from chmpc.engine.multi.tables import MultiTables, joint_tables, pairwise_tables

__all__ = ["JointModels", "MaximinDecision", "MultiDecision", "MultiTables", "PairwiseModels", "decide_joint",
           "decide_maximin", "decide_pairwise", "joint_posterior", "joint_tables", "maximin_tables",
           "pairwise_tables", "prior_beliefs", "update_beliefs_joint", "update_beliefs_pairwise"]
