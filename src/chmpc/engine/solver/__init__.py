"""The solver of Eq. ``DM_3`` on the tables of every pure sequence.

- :mod:`~chmpc.engine.solver.multilinear`: value and safety of any rule Gamma, multilinear in
  (gamma_0, ..., gamma_{N-1}), and their gradients;
- :mod:`~chmpc.engine.solver.steps`: the solver's steps in numpy (LP bound, candidates,
  coordinate ascent, pair exchange, KKT test, SLSQP on exact gradients);
- :mod:`~chmpc.engine.solver.compiled`: the same steps as compiled loops (numba).
"""
