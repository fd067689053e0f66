"""Eq. ``state_prediction`` and Propositions 1 and 2: the predicted distributions of the
augmented state, the value and the chance of staying safe of a decision rule.

- :mod:`~chmpc.engine.prediction.sparse`: :func:`predict` (one rule) and
  :func:`sequence_tables` (every pure sequence) on sparse distributions over (x, sigma, still-safe);
- :mod:`~chmpc.engine.prediction.entries`: those distributions, their start and when they are merged;
- :mod:`~chmpc.engine.prediction.backend`: the choice of the walk
  (:func:`~chmpc.engine.prediction.backend.walk_backend`) between two with the same entry ``walk``:
  :mod:`~chmpc.engine.prediction.numpy_walk` (numpy, layer by layer: the reference) and
  :mod:`~chmpc.engine.prediction.numba_walk` (the loop of :mod:`~chmpc.engine.prediction.kernels`,
  compiled by numba);
- :mod:`~chmpc.engine.prediction.dense`: the paper's literal matrix formulas (the oracle of
  the tests).
"""

from chmpc.engine.prediction.sparse import Prediction, SequenceTables, predict, sequence_tables

__all__ = ["Prediction", "SequenceTables", "predict", "sequence_tables"]
