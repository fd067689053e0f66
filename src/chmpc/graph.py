"""The explored part of a game, as integer state ids with cached transitions.

The engine never works on state rows directly: it interns each distinct row once and keeps,
per id, the successors T(x, u1, u2), the rewards R^1, R^2 and the level-0 policies, so every
later computation is integer indexing into arrays. The graph grows on demand, which is what
makes large lattices (the driving scenarios) and small tables (tabular games) the same case.
"""

from __future__ import annotations

import numpy as np

from chmpc.game import BoolArray, FloatArray, Game, IntArray


class _GrowingRows:
    """An (n, *shape) array that grows by doubling; rows are filled in id order."""

    def __init__(self, shape: tuple[int, ...], dtype: type) -> None:
        self._data = np.zeros((64, *shape), dtype=dtype)
        self.n = 0

    def extend(self, rows: np.ndarray) -> None:
        need = self.n + len(rows)
        if need > len(self._data):
            bigger = np.zeros((max(need, 2 * len(self._data)), *self._data.shape[1:]),
                              dtype=self._data.dtype)
            bigger[: self.n] = self._data[: self.n]
            self._data = bigger
        self._data[self.n: need] = rows
        self.n = need

    @property
    def view(self) -> np.ndarray:
        return self._data[: self.n]


class GameGraph:
    """Interned states of ``game`` and their cached one-step data.

    ``expand(ids)`` must be called before ``successors``/``rewards``/``level0`` of those ids;
    the public helpers below do it for you.
    """

    def __init__(self, game: Game) -> None:
        self.game = game
        self.n_actions: tuple[int, int] = tuple(int(a) for a in game.n_actions)  # type: ignore[assignment]
        a1, a2 = self.n_actions
        self._dim = int(game.state_dim)
        self._index: dict[bytes, int] = {}
        self._rows = _GrowingRows((self._dim,), np.float64)
        self._expanded = _GrowingRows((), np.bool_)
        self._next = _GrowingRows((a1, a2), np.int64)
        self._r1 = _GrowingRows((a1, a2), np.float64)
        self._r2 = _GrowingRows((a1, a2), np.float64)
        self._pi0 = {1: _GrowingRows((a1,), np.float64), 2: _GrowingRows((a2,), np.float64)}
        self._safe: dict[int, _GrowingRows] = {}  # by time t (or -1 when time-invariant)
        self._safe_filled: dict[int, int] = {}

    # -- interning ---------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return self._rows.n

    def rows(self, ids: IntArray) -> FloatArray:
        return self._rows.view[ids]

    def intern(self, states: FloatArray) -> IntArray:
        """Ids of the state rows (M, state_dim), adding the new ones."""
        states = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, self._dim)
        states = states + 0.0  # -0.0 and 0.0 are the same state
        keys = states.view(np.dtype((np.void, 8 * self._dim))).ravel()
        uniq, inverse = np.unique(keys, return_inverse=True)
        uniq_ids = np.empty(len(uniq), dtype=np.int64)
        new_rows = []
        index = self._index
        for j, key in enumerate(uniq.tolist()):
            got = index.get(key)
            if got is None:
                got = len(index)
                index[key] = got
                new_rows.append(j)
            uniq_ids[j] = got
        if new_rows:
            fresh = uniq[np.asarray(new_rows)].view(np.float64).reshape(-1, self._dim)
            self._rows.extend(fresh)
            self._expanded.extend(np.zeros(len(new_rows), dtype=np.bool_))
            # keep per-id arrays aligned with the id space (filled by expand)
            a1, a2 = self.n_actions
            self._next.extend(np.full((len(new_rows), a1, a2), -1, dtype=np.int64))
            self._r1.extend(np.zeros((len(new_rows), a1, a2)))
            self._r2.extend(np.zeros((len(new_rows), a1, a2)))
            self._pi0[1].extend(np.zeros((len(new_rows), a1)))
            self._pi0[2].extend(np.zeros((len(new_rows), a2)))
        return uniq_ids[inverse.ravel()]

    # -- one-step data -----------------------------------------------------------------
    def expand(self, ids: IntArray) -> None:
        """Compute T, R^1, R^2 and pi^{i,0} for the ids not yet expanded."""
        ids = np.asarray(ids, dtype=np.int64)
        fresh = ~self._expanded.view[ids]
        if not fresh.any():
            return
        todo = np.unique(ids[fresh])
        a1, a2 = self.n_actions
        m = len(todo)
        rows = np.repeat(self._rows.view[todo], a1 * a2, axis=0)
        u1 = np.tile(np.repeat(np.arange(a1), a2), m)
        u2 = np.tile(np.arange(a2), m * a1)
        game = self.game
        nxt_rows = np.asarray(game.step(rows, u1, u2), dtype=np.float64)
        r1 = np.asarray(game.reward(1, rows, u1, u2), dtype=np.float64).reshape(m, a1, a2)
        r2 = np.asarray(game.reward(2, rows, u1, u2), dtype=np.float64).reshape(m, a1, a2)
        base = self._rows.view[todo]
        p1 = np.asarray(game.level0_policy(1, base), dtype=np.float64).reshape(m, a1)
        p2 = np.asarray(game.level0_policy(2, base), dtype=np.float64).reshape(m, a2)
        nxt = self.intern(nxt_rows).reshape(m, a1, a2)  # may grow the arrays: index after
        self._next.view[todo] = nxt
        self._r1.view[todo] = r1
        self._r2.view[todo] = r2
        self._pi0[1].view[todo] = p1
        self._pi0[2].view[todo] = p2
        self._expanded.view[todo] = True

    def successors(self, ids: IntArray) -> IntArray:
        """T as ids, shape (M, |U^1|, |U^2|)."""
        self.expand(ids)
        return self._next.view[ids]

    def rewards(self, player: int, ids: IntArray) -> FloatArray:
        """R^player(x, u1, u2), shape (M, |U^1|, |U^2|)."""
        self.expand(ids)
        return (self._r1 if player == 1 else self._r2).view[ids]

    def level0(self, player: int, ids: IntArray) -> FloatArray:
        """pi^{player,0}(x, .), shape (M, |U^player|)."""
        self.expand(ids)
        return self._pi0[player].view[ids]

    def step_safe(self, ids: IntArray, t: int) -> BoolArray:
        """Whether each step (x, u1, u2) taken at time t stays safe, shape (M, |U^1|, |U^2|)."""
        self.expand(ids)
        key = -1 if self.game.time_invariant_safety else int(t)
        a1, a2 = self.n_actions
        store = self._safe.get(key)
        if store is None:
            store = self._safe[key] = _GrowingRows((a1, a2), np.int8)
        if store.n < self.n_states:  # unknown: -1
            store.extend(np.full((self.n_states - store.n, a1, a2), -1, dtype=np.int8))
        ids = np.asarray(ids, dtype=np.int64)
        got = store.view[ids]
        unknown = got[:, 0, 0] < 0  # a row is filled whole or not at all
        if unknown.any():
            missing = np.unique(ids[unknown])
            m = len(missing)
            rows = np.repeat(self._rows.view[missing], a1 * a2, axis=0)
            u1 = np.tile(np.repeat(np.arange(a1), a2), m)
            u2 = np.tile(np.arange(a2), m * a1)
            ok = np.asarray(self.game.step_is_safe(rows, u1, u2, int(t)), dtype=np.bool_)
            store.view[missing] = ok.reshape(m, a1, a2).astype(np.int8)
            got = store.view[ids]
        return got.astype(np.bool_)
