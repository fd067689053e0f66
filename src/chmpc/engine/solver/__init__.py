"""The solver of Eq. ``DM_3`` on the tables of every pure sequence.

- :mod:`~chmpc.engine.solver.multilinear`: value and safety of any rule Gamma, multilinear in
  (gamma_0, ..., gamma_{N-1}), and their gradients;
- :mod:`~chmpc.engine.solver.lp`: the LP over all distributions on sequences in closed form
  (the upper bound, and its optimum as a pair of sequences);
- :mod:`~chmpc.engine.solver.backend`: the protocol of the solver's steps (LPs on a simplex,
  the forms at many rules, gradients, one-step mixes, segment values, the KKT test, coordinate
  ascent, pair exchange, the search) and :func:`~chmpc.engine.solver.backend.solver_backend`,
  which picks one of its two implementations with the same names:
  :mod:`~chmpc.engine.solver.numpy_backend` (numpy, the oracle) and
  :mod:`~chmpc.engine.solver.numba_backend` (the loops of :mod:`~chmpc.engine.solver.kernels`,
  compiled by numba);
- :mod:`~chmpc.engine.solver.search`: the search put together once from a backend's steps
  (bounds, candidates, local search) and the SLSQP polish on exact gradients;
- :mod:`~chmpc.engine.solver.thresholds`: the tolerances both backends share.
"""
