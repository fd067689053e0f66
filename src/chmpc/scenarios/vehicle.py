"""Vehicle kinematics of Section V: a discrete-time double integrator per axis, dt = 1 s.

    s_{t+1} = s_t + v_t dt + a_t dt^2 / 2,    v_{t+1} = v_t + a_t dt,

with a_t from a finite set A of integer accelerations [m/s^2] and integer speeds [m/s]. With
dt = 1 every position stays on the 0.5 m lattice reached from its start (exact in binary
floating point), so equal states are equal bit for bit and the engine's caching is exact.

Speed bounds are enforced by *masking*: an acceleration with v + a outside [v_min, v_max] is
not available in that state. The games give it zero probability at level 0 and a penalty
that makes its softmax probability underflow to exactly zero at the higher levels. So that
``step`` stays a total function on the lattice, a masked acceleration is mapped to its
documented equivalent, the acceleration that brings the speed exactly to the violated bound
(an integer, so the lattice is kept); it is never taken with positive probability.

Lane changes (highway only) are instantaneous: the car's y jumps to the other lane's centre
within the step, at the fraction ``lane_change_at`` of the step (see chmpc.scenarios.base).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray, IntArray

#: The paper's sampling period [s]; the lattice argument above relies on it being 1.
DT = 1.0
#: Initial positions in a config must be multiples of this [m]: from such a start every
#: position reached stays on it (a step moves by v + a / 2, a multiple of 0.5 m).
POSITION_LATTICE = 0.25
#: The campaigns draw their starts on this coarser grid [m], the one the default starts lie
#: on, so that sampled episodes share the default's states (and the level-k memo).
START_LATTICE = 0.5


def feasible(v: FloatArray, a: FloatArray, v_min: float, v_max: float) -> BoolArray:
    """Whether v + a dt stays in [v_min, v_max] (the mask), elementwise."""
    nxt = v + a * DT
    return (nxt >= v_min) & (nxt <= v_max)


def effective_acceleration(v: FloatArray, a: FloatArray, v_min: float, v_max: float) -> FloatArray:
    """a where available, else the acceleration reaching the violated bound exactly."""
    return (np.clip(v + a * DT, v_min, v_max) - v) / DT


def displacement(v: FloatArray, a: FloatArray, tau: FloatArray | float) -> FloatArray:
    """Distance covered after tau in [0, 1] of a step: v tau dt + a (tau dt)^2 / 2."""
    s = np.asarray(tau) * DT
    return v * s + 0.5 * a * s * s


def advance(s: FloatArray, v: FloatArray, a: FloatArray) -> tuple[FloatArray, FloatArray]:
    """One step of the double integrator: (s + v dt + a dt^2 / 2, v + a dt)."""
    return s + displacement(v, a, 1.0), v + a * DT


def braking_distance(v: float, decel: float) -> float:
    """Distance covered while braking at ``decel`` from v to standstill on the lattice:
    per step a = -min(decel, v), d += v + a / 2 (the double integrator, dt = 1 s)."""
    d, v = 0.0, float(v)
    while v > 0.0:
        a = -min(decel, v)
        d += v + 0.5 * a
        v += a
    return d


def toggle_lane(y: FloatArray, change: BoolArray, right_y: float, left_y: float) -> FloatArray:
    """y after an instantaneous lane change where ``change`` is set (two lanes)."""
    in_right = np.abs(y - right_y) < np.abs(y - left_y)
    other = np.where(in_right, left_y, right_y)
    return np.where(change, other, y)


@dataclass(frozen=True)
class ActionSet:
    """A car's finite action set U^i, as parallel tuples indexed by the action number.

    With lane changes the actions are A x {keep lane, change lane}, numbered
    u = 2 * (index of the acceleration in A) + (1 if changing lane); otherwise u indexes A.
    ``effort`` orders equally good plans for level-0's tie rule: |a| plus one per lane change.
    """

    accelerations: tuple[float, ...]
    lane_change: tuple[bool, ...]

    @classmethod
    def build(cls, accelerations: tuple[int, ...], lane_changes: bool) -> ActionSet:
        if lane_changes:
            acc = tuple(float(a) for a in accelerations for _ in (0, 1))
            chg = tuple(c for _ in accelerations for c in (False, True))
        else:
            acc = tuple(float(a) for a in accelerations)
            chg = tuple(False for _ in accelerations)
        return cls(acc, chg)

    def __post_init__(self) -> None:
        if len(self.accelerations) != len(self.lane_change) or not self.accelerations:
            raise ConfigError("accelerations", "action set must be non-empty and consistent")

    @property
    def n(self) -> int:
        return len(self.accelerations)

    @property
    def accel_array(self) -> FloatArray:
        return np.asarray(self.accelerations, dtype=np.float64)

    @property
    def change_array(self) -> BoolArray:
        return np.asarray(self.lane_change, dtype=np.bool_)

    @property
    def effort(self) -> FloatArray:
        return np.abs(self.accel_array) + self.change_array.astype(np.float64)

    def label(self, u: int) -> str:
        a = self.accelerations[u]
        return f"a={a:+g}" + (", change lane" if self.lane_change[u] else "")


def action_sequences(n_actions: int, horizon: int) -> IntArray:
    """All |U|^N open-loop sequences, shape (|U|^N, N), in lexicographic order."""
    grids = np.indices((n_actions,) * horizon).reshape(horizon, -1)
    return np.ascontiguousarray(grids.T, dtype=np.int64)
