"""The thresholds of the DM_3 solver, one definition for both backends.

:mod:`~chmpc.engine.solver.numpy_backend` and :mod:`~chmpc.engine.solver.kernels` (the loops of
:mod:`~chmpc.engine.solver.numba_backend`) read these names, so the two take the same decisions at
the same margins. The compiled kernels take them in as constants when they are compiled; numba's
on-disk cache does not notice an edit here, so after changing a value delete the ``__pycache__``
folders of ``chmpc/engine/solver`` (or the kernels keep the old one).
"""

from __future__ import annotations

import numpy as np

#: Slack of the KKT test: on the interval of multipliers mu and on first-order gains.
KKT_TOL = 1e-9

#: An action is in the support of gamma_tau when its weight exceeds this.
SUPPORT_TOL = 1e-12

#: A difference of safety slopes at most this in magnitude is no difference (to first order).
SLOPE_TOL = 1e-15

#: Coordinate ascent takes a block's LP optimum, and sweeps again, only for a gain above this.
ASCENT_GAIN = 1e-13

#: The search stops once the value is within BOUND_RTOL (1 + |upper|) of the LP upper bound.
BOUND_RTOL = 1e-12

#: The rules (1 - s) start + s end tried on the segment towards the LP optimum's marginals.
SEGMENT_GRID = np.linspace(0.0, 1.0, 65)[1:]

#: The two-block step takes a rule only for a gain above TWO_BLOCK_GAIN (1 + |value|): less is
#: rounding (the current rule lies in every square it tries).
TWO_BLOCK_GAIN = 1e-12

#: The two-block step evaluates the rules of at most this many best squares directly and takes the
#: first that is feasible and better (a closed-form point on safety = level can miss by rounding).
CHECKED_SQUARES = 4
