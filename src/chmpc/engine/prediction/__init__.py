"""Eq. ``state_prediction`` and Propositions 1 and 2: the predicted distributions of the
augmented state, the value and the chance of staying safe of a decision rule.

- :mod:`~chmpc.engine.prediction.sparse`: sparse distributions over (x, sigma, still-safe),
  the reference walk in numpy and the driver of the compiled one;
- :mod:`~chmpc.engine.prediction.compiled`: the same walk as one compiled loop (numba);
- :mod:`~chmpc.engine.prediction.dense`: the paper's literal matrix formulas (the oracle of
  the tests).
"""

from chmpc.engine.prediction.sparse import Prediction, SequenceTables, predict, sequence_tables

__all__ = ["Prediction", "SequenceTables", "predict", "sequence_tables"]
