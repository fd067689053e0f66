"""The engine: the paper's mathematics on any :class:`chmpc.core.game.Game`.

- :mod:`~chmpc.engine.graph`: the explored part of a game, states interned to integer ids;
- :mod:`~chmpc.engine.levelk`: Eq. ``levelk_policy``, the level-k models of both players;
- :mod:`~chmpc.engine.belief`: Eq. ``Bayesian``, the posterior over the levels K;
- :mod:`~chmpc.engine.prediction`: Eq. ``state_prediction`` and Propositions 1 and 2;
- :mod:`~chmpc.engine.solver`: the solver of Eq. ``DM_3`` on the pure-sequence tables;
- :mod:`~chmpc.engine.decision`: Eq. ``DM_3`` put together (``decide``);
- :mod:`~chmpc.engine.multi`: the same with M = 1..4 other agents (pairwise and joint level-k
  models, one belief per agent, the chance constraint over all agents jointly);
- :mod:`~chmpc.engine.agent`, :mod:`~chmpc.engine.simulate`, :mod:`~chmpc.engine.baselines`:
  the receding-horizon agent, the closed loop, and the egos CH is compared with;
- :mod:`~chmpc.engine.tables`: offline tables of the level-k models (an exact memo);
- :mod:`~chmpc.engine.lattice`: the level-k models of a factored game tabulated in bulk over
  the product of per-player lattices (compiled loops in :mod:`~chmpc.engine.lattice_kernels`),
  loaded into the memo by :mod:`~chmpc.engine.lattice_load`;
- :mod:`~chmpc.engine.backend`: whether numba is there and what a ``backend`` string selects
  (the solver's and the walk's choices, :mod:`~chmpc.engine.solver.backend` and
  :mod:`~chmpc.engine.prediction.backend`, build on it).

Imports: :mod:`chmpc.core` only; never the scenarios, the studies, eval, viz, gym or the CLI.
"""
