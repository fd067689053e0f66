"""Finite games given as tables, and the ``.npz`` file format for writing them from any language.

The file holds exactly these arrays (S states, A1 and A2 actions):

==============  =============  ====================================================
key             dtype, shape   meaning
==============  =============  ====================================================
next_state      int [S,A1,A2]  T as state indices
reward1/2       float [S,A1,A2] R^1, R^2
safe            bool [S]       the time-invariant safe set X_t = X_safe
pi1_level0      float [S,A1]   pi^{1,0}, rows summing to 1
pi2_level0      float [S,A2]   pi^{2,0}, rows summing to 1
horizon         int, 0-d       N >= 1
discount        float, 0-d     lambda in (0, 1]
epsilon         float, 0-d     in [0, 1]
temperature     float, 0-d     optional, > 0 (default 1.0): the softmax is exp(Q / temperature)
levels          int [L]        the candidate levels K
prior           float [L]      P(sigma = k), a distribution
==============  =============  ====================================================

A state of a tabular game is the row ``[i]`` (its index as a float); :meth:`TabularGame.row`
makes one. Every problem with a file is a :class:`chmpc.core.errors.ConfigError` naming the field.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import BoolArray, FloatArray, Game, GameSpec, IntArray
from chmpc.core.validation import bool_array, float_array, numeric_array

REQUIRED = ("next_state", "reward1", "reward2", "safe", "pi1_level0", "pi2_level0",
            "horizon", "discount", "epsilon", "levels", "prior")
OPTIONAL = ("temperature",)
ROW_ATOL = 1e-9


@dataclass(frozen=True, eq=False)
class TabularGame(Game):
    """A game on states 0..S-1 given by its tables (validated on construction)."""

    next_state: IntArray
    reward1: FloatArray
    reward2: FloatArray
    safe: BoolArray
    pi1_level0: FloatArray
    pi2_level0: FloatArray

    def __post_init__(self) -> None:
        ns = _int_array("next_state", self.next_state, ndim=3)
        s_count, a1, a2 = ns.shape
        if min(ns.shape) < 1:
            raise ConfigError("next_state", f"needs at least one state and action, shape {ns.shape}")
        if ns.min() < 0 or ns.max() >= s_count:
            bad = int(ns[(ns < 0) | (ns >= s_count)][0])
            raise ConfigError("next_state", f"index {bad} is out of range 0..{s_count - 1}")
        fields = {"next_state": ns,
                  "reward1": float_array("reward1", self.reward1, (s_count, a1, a2)),
                  "reward2": float_array("reward2", self.reward2, (s_count, a1, a2)),
                  "safe": bool_array("safe", self.safe, (s_count,)),
                  "pi1_level0": _policy_table("pi1_level0", self.pi1_level0, (s_count, a1)),
                  "pi2_level0": _policy_table("pi2_level0", self.pi2_level0, (s_count, a2))}
        for name, value in fields.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    # -- the Game interface --------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return int(self.next_state.shape[0])

    @property
    def n_actions(self) -> tuple[int, int]:
        return int(self.next_state.shape[1]), int(self.next_state.shape[2])

    @property
    def state_dim(self) -> int:
        return 1

    def step(self, states: FloatArray, u1: IntArray, u2: IntArray) -> FloatArray:
        return self.next_state[self.index(states), u1, u2].astype(np.float64)[:, None]

    def reward(self, player: int, states: FloatArray, u1: IntArray, u2: IntArray) -> FloatArray:
        table = self.reward1 if player == 1 else self.reward2
        return table[self.index(states), u1, u2]

    def level0_policy(self, player: int, states: FloatArray) -> FloatArray:
        table = self.pi1_level0 if player == 1 else self.pi2_level0
        return table[self.index(states)]

    def is_safe(self, states: FloatArray, t: int) -> BoolArray:
        return self.safe[self.index(states)]

    # -- helpers -------------------------------------------------------------------------
    @staticmethod
    def row(i: int) -> FloatArray:
        """The state row of state index i."""
        return np.array([float(i)])

    @staticmethod
    def index(states: FloatArray) -> IntArray:
        return np.asarray(states, dtype=np.float64).reshape(-1).astype(np.int64)

    def all_states(self) -> FloatArray:
        return np.arange(self.n_states, dtype=np.float64)[:, None]

    def check_state(self, field: str, i: object) -> int:
        """i as a state index, or a ConfigError naming ``field``."""
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise ConfigError(field, f"must be an integer state index, got {i!r}")
        if not 0 <= int(i) < self.n_states:
            raise ConfigError(field, f"state {i} is out of range 0..{self.n_states - 1}")
        return int(i)

    def check_ego_action(self, field: str, u: object) -> int:
        a1 = self.n_actions[0]
        if isinstance(u, bool) or not isinstance(u, (int, np.integer)):
            raise ConfigError(field, f"must be an integer ego action, got {u!r}")
        if not 0 <= int(u) < a1:
            raise ConfigError(field, f"ego action {u} is out of range 0..{a1 - 1}")
        return int(u)


def load_tabular(path: str | Path) -> tuple[TabularGame, GameSpec]:
    """Read and validate a game file; every problem is a ConfigError naming the field."""
    if not Path(path).is_file():
        raise ConfigError(str(path), "no such file")
    if not zipfile.is_zipfile(path):
        raise ConfigError(str(path), "not a readable .npz file (not a zip archive of arrays)")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise ConfigError(str(path), f"not a readable .npz file ({exc})") from None
    return tabular_from_arrays(arrays)


def tabular_from_arrays(arrays: dict[str, np.ndarray]) -> tuple[TabularGame, GameSpec]:
    """Validate the arrays of the file format and build the game and its settings."""
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise ConfigError(missing[0], "is missing")
    unknown = sorted(set(arrays) - set(REQUIRED) - set(OPTIONAL))
    if unknown:
        raise ConfigError(unknown[0], f"is not a field of the format (expected {', '.join(REQUIRED + OPTIONAL)})")
    game = TabularGame(**{k: arrays[k] for k in ("next_state", "reward1", "reward2", "safe",
                                                  "pi1_level0", "pi2_level0")})
    levels = _int_array("levels", arrays["levels"], ndim=1)
    prior = float_array("prior", arrays["prior"], levels.shape)
    spec = GameSpec(horizon=_scalar_int("horizon", arrays["horizon"]),
                    discount=_scalar_float("discount", arrays["discount"]),
                    epsilon=_scalar_float("epsilon", arrays["epsilon"]),
                    levels=tuple(levels.tolist()), prior=tuple(prior.tolist()),
                    temperature=_scalar_float("temperature", arrays.get("temperature", np.array(1.0))))
    return game, spec


def save_tabular(path: str | Path, game: TabularGame, spec: GameSpec) -> None:
    """Write ``game`` and ``spec`` in the file format."""
    np.savez(path, next_state=game.next_state, reward1=game.reward1, reward2=game.reward2,
             safe=game.safe, pi1_level0=game.pi1_level0, pi2_level0=game.pi2_level0,
             horizon=np.array(spec.horizon), discount=np.array(spec.discount),
             epsilon=np.array(spec.epsilon), temperature=np.array(spec.temperature),
             levels=np.array(spec.levels, dtype=np.int64), prior=np.array(spec.prior))


# -- validation --------------------------------------------------------------------------
def _int_array(field: str, value: object, ndim: int) -> IntArray:
    arr = numeric_array(field, value)
    if arr.dtype.kind not in "iu":
        raise ConfigError(field, f"must have an integer dtype, got {arr.dtype}")
    if arr.ndim != ndim:
        raise ConfigError(field, f"must have {ndim} dimensions, got shape {arr.shape}")
    return arr.astype(np.int64)


def _policy_table(field: str, value: object, shape: tuple[int, ...]) -> FloatArray:
    arr = float_array(field, value, shape)
    if (arr < 0).any():
        s = int(np.argwhere(arr < 0)[0, 0])
        raise ConfigError(field, f"row {s} has a negative probability")
    sums = arr.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_ATOL)
    if len(bad):
        raise ConfigError(field, f"row {int(bad[0])} sums to {float(sums[bad[0]])!r}, not 1")
    return arr


def _scalar(field: str, value: object) -> np.ndarray:
    arr = numeric_array(field, value)
    if arr.ndim != 0:
        raise ConfigError(field, f"must be a 0-d array (a single number), got shape {arr.shape}")
    return arr


def _scalar_int(field: str, value: object) -> int:
    arr = _scalar(field, value)
    if arr.dtype.kind not in "iu":
        raise ConfigError(field, f"must be an integer, got dtype {arr.dtype}")
    return int(arr)


def _scalar_float(field: str, value: object) -> float:
    arr = _scalar(field, value)
    if arr.dtype.kind not in "iuf":
        raise ConfigError(field, f"must be a real number, got dtype {arr.dtype}")
    return float(arr)
