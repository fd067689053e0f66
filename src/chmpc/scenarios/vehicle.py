"""Vehicle kinematics of Section V: a discrete-time double integrator per axis, sampled every dt.

    s_{t+1} = s_t + v_t dt + a_t dt^2 / 2,    v_{t+1} = v_t + a_t dt,

with a_t from a finite set A of integer accelerations [m/s^2], integer speeds [m/s] and dt the
sampling period [s] (``episode.dt``; the paper's is :data:`PAPER_DT` = 1 s, Section V).

The lattice. The engine caches by the bytes of a state, so equal states must be equal bit for
bit; they are when every state stays on an exact binary lattice. Two conditions on dt keep it
(:func:`time_step_problem` checks them on construction): every a dt (a in A) is an integer, so
speeds stay on the integer grid that level-0's plan tables enumerate; and every position change
v dt + a dt^2 / 2 from an integer speed v in [v_min, v_max] is a multiple of
:data:`POSITION_LATTICE`, so positions stay on the 0.25 m lattice of the starts. With dt = 1
and integer accelerations a step moves by v + a / 2, a multiple of 0.5 m; dt = 2 moves by
2 v + 2 a; dt = 0.5 needs even accelerations (0.5 v + a / 8); dt = 0.3 breaks both. Such a dt is
a multiple of 0.25 s (every action set holds a = 0, which moves two consecutive speeds by v dt
and v dt + dt), and the check confirms that each step's arithmetic is exact in floating point.

Speed bounds are enforced by *masking*: an acceleration with v + a dt outside [v_min, v_max] is
not available in that state. The games give it zero probability at level 0 and a penalty
that makes its softmax probability underflow to exactly zero at the higher levels. So that
``step`` stays a total function on the lattice, a masked acceleration is mapped to its
documented equivalent, the acceleration (v' - v) / dt that brings the speed exactly to the
violated bound v'; it is never taken with positive probability. Its position change is
dt (v + v') / 2, which the lattice check covers too.

Within a step the path is followed at the fraction tau in [0, 1] of the step: in step units
(speed v dt, acceleration a dt^2, :func:`step_units`) the position is s + v dt tau + a dt^2
tau^2 / 2, one formula (:func:`path_along`) for the motion, the sampled checks and the exact
check (chmpc.scenarios.exact), so they agree bit for bit.

Lane changes (highway only) are instantaneous: the car's y jumps to the other lane's centre
within the step, at the fraction ``lane_change_at`` of the step (see chmpc.scenarios.base).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray, IntArray

#: The paper's sampling period [s] (Section V); the packaged scenarios use it.
PAPER_DT = 1.0
#: Initial positions in a config must be multiples of this [m]; a dt that passes
#: :func:`time_step_problem` keeps every position reached on it.
POSITION_LATTICE = 0.25
#: The campaigns draw their starts on this coarser grid [m], the one the default starts lie
#: on, so that sampled episodes share the default's states (and the level-k memo).
START_LATTICE = 0.5


def feasible(v: FloatArray, a: FloatArray, v_min: float, v_max: float, dt: float) -> BoolArray:
    """Whether v + a dt stays in [v_min, v_max] (the mask), elementwise."""
    nxt = v + a * dt
    return (nxt >= v_min) & (nxt <= v_max)


def effective_acceleration(v: FloatArray, a: FloatArray, v_min: float, v_max: float,
                           dt: float) -> FloatArray:
    """a where available, else the acceleration reaching the violated bound exactly:
    (clip(v + a dt, v_min, v_max) - v) / dt."""
    return (np.clip(v + a * dt, v_min, v_max) - v) / dt


def step_units(v: FloatArray, a: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """(v dt, a dt^2): speed and acceleration per step, so that the path within a step is
    s + v dt tau + a dt^2 tau^2 / 2 for the fraction tau of the step."""
    return v * dt, a * dt * dt


def path_along(v_step: FloatArray, a_step: FloatArray, tau: FloatArray | float) -> FloatArray:
    """Distance covered after the fraction tau of a step, in step units: v_step tau + a_step tau^2 / 2."""
    tau = np.asarray(tau)
    return v_step * tau + 0.5 * a_step * tau * tau


def displacement(v: FloatArray, a: FloatArray, tau: FloatArray | float, dt: float) -> FloatArray:
    """Distance covered after the fraction tau in [0, 1] of a step of dt: v tau dt + a (tau dt)^2 / 2."""
    return path_along(*step_units(v, a, dt), tau)


def advance(s: FloatArray, v: FloatArray, a: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """One step of the double integrator: (s + v dt + a dt^2 / 2, v + a dt)."""
    return s + displacement(v, a, 1.0, dt), v + a * dt


def braking_distance(v: float, decel: float, dt: float) -> float:
    """Distance covered while braking at ``decel`` from v to standstill on the lattice: per
    step a = -min(decel, v / dt) (the last step stops exactly), d += v dt + a dt^2 / 2, v += a dt."""
    d, v = 0.0, float(v)
    while v > 0.0:
        a = -min(decel, v / dt)
        d += float(displacement(v, a, 1.0, dt))
        v += a * dt
    return d


def time_step_problem(dt: float, accelerations: Sequence[float], v_min: float, v_max: float) -> str | None:
    """Why the sampling period dt takes a car off the state lattice, or None if it does not.

    Checked exactly (rational arithmetic on the floats' values): dt > 0; a dt an integer for
    every a in A; and for every integer speed v in [v_min, v_max] and every a in A the step's
    position change (v dt + a dt^2 / 2, or dt (v + v') / 2 when a is masked and mapped to the
    bound v') a multiple of POSITION_LATTICE, computed exactly in floating point too.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        return f"must be a finite number > 0 [s], got {dt!r}"
    return _speed_grid_problem(dt, accelerations) or _position_lattice_problem(dt, accelerations, v_min, v_max)


def _speed_grid_problem(dt: float, accelerations: Sequence[float]) -> str | None:
    """The first a in A whose speed change a dt is not an integer."""
    for a in accelerations:
        change = Fraction(a) * Fraction(dt)
        if change.denominator != 1:
            return (f"acceleration {a:g} m/s^2 changes the speed by a dt = {float(change):g} m/s per "
                    f"step, not an integer: speeds must stay on the integer grid level 0 enumerates")
    return None


def _position_lattice_problem(dt: float, accelerations: Sequence[float], v_min: float, v_max: float) -> str | None:
    """The first (v, a) whose step moves the car off the lattice, or not exactly in floats."""
    step, lattice = Fraction(dt), Fraction(POSITION_LATTICE)
    for v in range(math.ceil(v_min), math.floor(v_max) + 1):
        for a in accelerations:
            v_next = min(max(Fraction(v) + Fraction(a) * step, Fraction(v_min)), Fraction(v_max))
            exact = step * (v + v_next) / 2  # = v dt + a dt^2 / 2 when a is available
            a_eff = effective_acceleration(np.float64(v), np.float64(a), v_min, v_max, dt)
            computed = float(displacement(np.float64(v), a_eff, 1.0, dt))
            masked = "" if v_next == v + Fraction(a) * step else f" (masked, mapped to the bound {float(v_next):g} m/s)"
            if (exact / lattice).denominator != 1:
                return (f"speed {v} m/s with acceleration {a:g} m/s^2{masked} moves the car "
                        f"{float(exact):g} m in a step, not a multiple of the {POSITION_LATTICE} m "
                        f"position lattice")
            if not math.isfinite(computed) or Fraction(computed) != exact:
                return (f"speed {v} m/s with acceleration {a:g} m/s^2{masked}: the step's position "
                        f"change {float(exact):g} m is not exact in floating point")
    return None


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
