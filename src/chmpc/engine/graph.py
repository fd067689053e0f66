"""The explored part of a game, as integer state ids with cached transitions.

The engine never works on state rows directly: it interns each distinct row once and keeps,
per id, the successors T(x, u1, u2), the rewards R^1, R^2 and the level-0 policies, so every
later computation is integer indexing into arrays. The graph grows on demand, which is what
makes large lattices (the driving scenarios) and small tables (tabular games) the same case.
"""

from __future__ import annotations

import itertools

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from chmpc.core.factored import FactoredGame, factored_step_problem
from chmpc.core.game import BoolArray, FloatArray, Game, IntArray, level0_columns_problem
from chmpc.engine.intern import StateIndex

if TYPE_CHECKING:  # the store reads lattices, which read the models, which read this module
    from chmpc.engine.lattice_store import LatticeStore


def distinct_ids(values: IntArray, bound: int) -> IntArray:
    """The distinct values of ``values`` (integers in [0, bound)), sorted: ``np.unique(values)``,
    by marking a [0, bound) table when ``values`` fills a good part of it, else by a plain sort
    (both far cheaper than the hashing np.unique does on integers)."""
    values = np.asarray(values, dtype=np.int64).ravel()
    if len(values) <= 1:
        return values.copy()
    if bound <= 4 * len(values):
        mark = np.zeros(bound, dtype=np.bool_)
        mark[values] = True
        return np.flatnonzero(mark)
    v = np.sort(values)
    keep = np.empty(len(v), dtype=np.bool_)
    keep[0] = True
    np.not_equal(v[1:], v[:-1], out=keep[1:])
    return v[keep]


#: Each new GrowingRows starts at 64 * 2^phase rows, phase = frac(i * golden ratio) for the
#: i-th one made in the process: the dozens of per-id caches that grow in lockstep then double
#: at different sizes, so no single decision copies them all at once (a latency spike of up
#: to 0.5 s at a million states). Capacity only: no number depends on it.
_GROWTH_PHASES = itertools.count()
_GOLDEN = (5 ** 0.5 - 1) / 2


def _filled(shape: tuple[int, ...], fill: float | int | bool, dtype: type) -> np.ndarray:
    """np.full, by np.zeros when the fill is 0 (its pages are mapped lazily, on first write)."""
    return np.zeros(shape, dtype=dtype) if fill == 0 else np.full(shape, fill, dtype=dtype)


class GrowingRows:
    """An (n, *shape) array that grows by doubling; rows are filled in id order (the storage
    behind every per-id cache of the engine: this graph's and the level-k memo's). Storage
    past row n always holds ``fill``, so :meth:`grow` appends rows of it without writing."""

    def __init__(self, shape: tuple[int, ...], dtype: type, fill: float | int | bool = 0) -> None:
        phase = (next(_GROWTH_PHASES) * _GOLDEN) % 1.0
        self._fill = fill
        self._data = _filled((int(64 * 2 ** phase), *shape), fill, dtype)
        self.n = 0

    def _reserve(self, need: int) -> None:
        if need > len(self._data):
            size = 2 * len(self._data)
            while size < need:  # by powers of two, keeping the phase
                size *= 2
            bigger = _filled((size, *self._data.shape[1:]), self._fill, self._data.dtype)
            bigger[: self.n] = self._data[: self.n]
            self._data = bigger

    def extend(self, rows: np.ndarray) -> None:
        """Append ``rows`` (ids n..n+len(rows)-1), doubling the storage as often as it needs."""
        need = self.n + len(rows)
        self._reserve(need)
        self._data[self.n: need] = rows
        self.n = need

    def grow(self, count: int) -> None:
        """Append ``count`` rows holding the fill value."""
        self._reserve(self.n + count)
        self.n += count

    @property
    def view(self) -> np.ndarray:
        """The n rows filled so far (a view: writes go to the store)."""
        return self._data[: self.n]


def level0_key_columns(game: Game, player: int) -> IntArray | None:
    """The columns of :meth:`Game.level0_columns` as an index array, or None when they are the
    whole row (no keying to do); ValueError, naming the method, unless they are sorted,
    distinct indices into a state row."""
    cols = game.level0_columns(player)
    problem = level0_columns_problem(cols, int(game.state_dim))
    if problem is not None:
        raise ValueError(f"{type(game).__name__}.level0_columns({player}) {problem}")
    return None if len(cols) == int(game.state_dim) else np.asarray(cols, dtype=np.int64)


class GameGraph:
    """Interned states of ``game`` and their cached one-step data.

    Each kind of data (successors, rewards of either player, level-0 policy of either player,
    safety at a time) is computed the first time it is asked for at an id, and only then:
    the states at the leaves of a tree need their rewards but not their successors. Successors
    and rewards are kept per entry (x, u1, u2), so a caller that weighs the other player's
    actions by a policy with zeros asks only for the pairs it weighs. Where the game computes
    both players' rewards in one pass (:meth:`Game.rewards`), an entry's R^1 and R^2 are
    filled together when either is asked for. Level 0 is planned once
    per distinct value of the columns it reads (:meth:`Game.level0_columns`).
    """

    def __init__(self, game: Game, backend: str = "auto", store: LatticeStore | None = None) -> None:
        """``backend``: the state index's ("auto", "numba" or "numpy": :class:`StateIndex`);
        ``store``: a :class:`~chmpc.engine.lattice_store.LatticeStore` whose ego step data (R^1
        and step safety) fills each new state that lies in its region."""
        self.game = game
        self._store = store
        self._codes = GrowingRows((2,), np.int64)  # each state's (e, h) in the store, -1: none
        self.n_actions: tuple[int, int] = tuple(int(a) for a in game.n_actions)  # type: ignore[assignment]
        a1, a2 = self.n_actions
        self._dim = int(game.state_dim)
        self._index = StateIndex(self._dim, backend)
        self._rows = GrowingRows((self._dim,), np.float64)
        self._has_next = GrowingRows((), np.bool_)
        self._has_r1 = GrowingRows((), np.bool_)
        self._has_r2 = GrowingRows((), np.bool_)
        self._has_pi0 = {1: GrowingRows((), np.bool_), 2: GrowingRows((), np.bool_)}
        self._next = GrowingRows((a1, a2), np.int64, fill=-1)
        self._r1 = GrowingRows((a1, a2), np.float64)
        self._r2 = GrowingRows((a1, a2), np.float64)
        self._known_r1 = GrowingRows((a1, a2), np.bool_)  # entries of rows filled in part
        self._known_r2 = GrowingRows((a1, a2), np.bool_)
        self._pi0 = {1: GrowingRows((a1,), np.float64), 2: GrowingRows((a2,), np.float64)}
        # level 0 planned once per distinct key (the columns it reads), kept per key across calls
        self._pi0_cols = {p: level0_key_columns(game, p) for p in (1, 2)}
        self._pi0_keys = {p: StateIndex(len(c), backend) for p, c in self._pi0_cols.items() if c is not None}
        self._pi0_by_key = {p: GrowingRows((self.n_actions[p - 1],), np.float64) for p in self._pi0_keys}
        self._safe: dict[int, GrowingRows] = {}  # by time t (or -1 when time-invariant)
        # a game that computes R^1 and R^2 together (Game.rewards overridden) fills both at once
        self._joint_rewards = type(game).rewards is not Game.rewards
        # a factored game's blocks are stepped once per own action (checked against step on the
        # first rows stepped: None when it is not factored or its player_step disagrees)
        self._factored: FactoredGame | None = game if isinstance(game, FactoredGame) else None
        self._factored_checked = False

    # -- persistence -------------------------------------------------------------------
    def state_arrays(self, ego_only: bool = False) -> dict[str, np.ndarray]:
        """Everything computed so far, as named arrays (see :meth:`restore`); with ``ego_only``
        just what the ego's prediction reads (states, successors, R^1, safety): the rest is
        recomputed on demand after a restore."""
        out = {"rows": self._rows.view, "next": self._next.view, "r1": self._r1.view,
               "has_next": self._has_next.view, "has_r1": self._has_r1.view, "known_r1": self._known_r1.view}
        if not ego_only:
            out |= {"r2": self._r2.view, "has_r2": self._has_r2.view, "known_r2": self._known_r2.view}
            for p in (1, 2):
                out[f"pi0_{p}"] = self._pi0[p].view
                out[f"has_pi0_{p}"] = self._has_pi0[p].view
        for key, store in self._safe.items():
            out[f"safe_{key}"] = store.view
        return {k: v.copy() for k, v in out.items()}

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Load what :meth:`state_arrays` saved into this (empty) graph of the same game."""
        if self.n_states:
            raise ValueError("restore needs an empty graph")
        rows = np.ascontiguousarray(arrays["rows"], dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != self._dim:
            raise ValueError(f"saved states have shape {rows.shape}, the game's rows have {self._dim} numbers")
        if arrays["next"].shape[1:] != self.n_actions:
            raise ValueError("saved tables are for another number of actions")
        _, new = self._index.add(rows)
        if len(new) != len(rows):
            raise ValueError("saved states repeat a row")
        self._append_rows(rows)
        stores = {"next": self._next, "r1": self._r1, "r2": self._r2, "has_next": self._has_next,
                  "has_r1": self._has_r1, "has_r2": self._has_r2}
        for p in (1, 2):
            known = self._reward_stores(p)[2]
            if f"known_r{p}" in arrays:
                stores[f"known_r{p}"] = known
            elif f"has_r{p}" in arrays:  # saved when rows were filled whole
                known.view[:] = np.asarray(arrays[f"has_r{p}"])[:, None, None]
        for p in (1, 2):
            stores[f"pi0_{p}"], stores[f"has_pi0_{p}"] = self._pi0[p], self._has_pi0[p]
        for name, store in stores.items():
            if name in arrays:  # absent: computed again when asked for
                store.view[:] = arrays[name]
        for name, value in arrays.items():
            if name.startswith("safe_"):
                store = self._safe[int(name[5:])] = GrowingRows(self.n_actions, np.int8, fill=-1)
                store.extend(value)

    # -- interning ---------------------------------------------------------------------
    @property
    def n_states(self) -> int:
        return self._rows.n

    def rows(self, ids: IntArray) -> FloatArray:
        return self._rows.view[ids]

    def intern(self, states: FloatArray) -> IntArray:
        """Ids of the state rows (M, state_dim), adding the new ones (in order of first appearance)."""
        states = np.ascontiguousarray(states, dtype=np.float64).reshape(-1, self._dim)
        states = states + 0.0  # -0.0 and 0.0 are the same state
        if len(states) == 1:  # the common single-state query, without the batch machinery
            got = self._index.get_one(states[0])
            if got is not None:
                return np.array([got], dtype=np.int64)
        ids, new = self._index.add(states)
        if len(new):
            self._append_rows(states[new])
        return ids

    def _append_rows(self, rows: FloatArray) -> None:
        """Store new state rows (ids in order) with empty per-id data, filled when asked for."""
        n = len(rows)
        self._rows.extend(rows)
        for store in (self._has_next, self._has_r1, self._has_r2, *self._has_pi0.values(), self._next,
                      self._r1, self._r2, self._known_r1, self._known_r2, *self._pi0.values()):
            store.grow(n)
        if self._store is not None:
            self._fill_from_store(self.n_states - n, rows)

    def _fill_from_store(self, first: int, rows: FloatArray) -> None:
        """R^1 and the step safety of new states (ids first, first + 1, ...) where the store
        holds them: the numbers the game would give, bit for bit."""
        e, h = self._store.locate(rows)  # type: ignore[union-attr]
        self._codes.extend(np.stack([e, h], axis=1))
        r1, safe, found = self._store.ego_steps_at(e, h)  # type: ignore[union-attr]
        if not found.any():
            return
        ids = first + np.flatnonzero(found)
        self._r1.view[ids] = r1[found]
        self._known_r1.view[ids] = True
        self._has_r1.view[ids] = True
        if self.game.time_invariant_safety:  # the store's flags are X's, the same at every t
            flags = self._safe_store(-1)
            flags.view[ids] = safe[found]

    # -- one-step data, each computed lazily for the ids that need it ---------------------
    def _todo(self, done: GrowingRows, ids: IntArray) -> IntArray:
        """The distinct ids among ``ids`` whose entry in ``done`` is still False."""
        fresh = ~done.view[ids]
        return distinct_ids(ids[fresh], self.n_states) if fresh.any() else ids[:0]

    def _pending(self, ids: IntArray, known: np.ndarray, pairs: BoolArray | None) -> IntArray:
        """Flat codes id * |U^1||U^2| + u1 |U^2| + u2 of the distinct entries among ``ids`` (all
        pairs, or those where ``pairs`` holds) that ``known`` (M, |U^1|, |U^2|) lacks."""
        need = ~known if pairs is None else pairs & ~known
        if not need.any():
            return ids[:0]
        a1, a2 = self.n_actions
        codes = ids[:, None] * (a1 * a2) + np.arange(a1 * a2)[None, :]
        return distinct_ids(codes[need.reshape(len(ids), -1)], self.n_states * a1 * a2)

    def _split_blank(self, ids: IntArray, known: Callable[[IntArray], np.ndarray],
                     pairs: BoolArray | None) -> tuple[IntArray, IntArray]:
        """(ids to fill whole, ids to fill in part): with every pair wanted (``pairs`` None) the
        distinct ids none of whose entries is known yet (``known(ids)``: which are, (n, |U^1|,
        |U^2|)) are filled whole, each state row gathered once; the rest by :meth:`_pending`."""
        if pairs is not None:
            return ids[:0], ids
        uniq = distinct_ids(ids, self.n_states)
        blank = ~known(uniq).any(axis=(1, 2))
        return uniq[blank], uniq[~blank]

    def _all_pairs(self, ids: IntArray) -> tuple[FloatArray, IntArray, IntArray]:
        """Every pair (u1, u2) of each of ``ids`` as entry rows (u1-major), each state row gathered once."""
        a1, a2 = self.n_actions
        rows = np.repeat(self._rows.view[ids], a1 * a2, axis=0)
        u1 = np.tile(np.repeat(np.arange(a1), a2), len(ids))
        u2 = np.tile(np.arange(a2), len(ids) * a1)
        return rows, u1, u2

    def _pair_rows(self, codes: IntArray) -> tuple[FloatArray, IntArray, IntArray]:
        """The state rows and actions (u1, u2) of flat pair codes (see :meth:`_pending`)."""
        a1, a2 = self.n_actions
        ids, pair = np.divmod(codes, a1 * a2)
        return self._rows.view[ids], pair // a2, pair % a2

    def successors(self, ids: IntArray, pairs: BoolArray | None = None) -> IntArray:
        """T as ids, shape (M, |U^1|, |U^2|): every entry, or (with ``pairs``, a mask of that shape)
        at least those where ``pairs`` holds; an entry not computed yet reads -1."""
        ids = np.asarray(ids, dtype=np.int64)
        if pairs is None and (len(ids) == 0 or self._has_next.view[ids].all()):
            return self._next.view[ids]
        whole, part = self._split_blank(ids, lambda at: self._next.view[at] >= 0, pairs)
        if len(whole):
            got = self.intern(self._successor_rows(whole))  # may grow the arrays: index the stores after it
            self._next.view[whole] = got.reshape(len(whole), *self.n_actions)
            self._has_next.view[whole] = True
        codes = self._pending(part, self._next.view[part] >= 0, pairs)
        if len(codes):
            rows, u1, u2 = self._pair_rows(codes)
            got = self.intern(np.asarray(self.game.step(rows, u1, u2), dtype=np.float64))
            self._next.view.reshape(-1)[codes] = got
            touched = distinct_ids(codes // (self.n_actions[0] * self.n_actions[1]), self.n_states)
            self._has_next.view[touched] = (self._next.view[touched] >= 0).all(axis=(1, 2))
        return self._next.view[ids]

    def _successor_rows(self, ids: IntArray) -> FloatArray:
        """T(x, u1, u2) as rows for every pair of each of ``ids`` (u1-major); for a factored game
        from each player's block stepped once per own action (:meth:`FactoredGame.player_step`,
        held to ``step`` bit for bit on the first rows a graph steps; ``step`` from then on if
        they differ)."""
        if self._factored is None:
            return np.asarray(self.game.step(*self._all_pairs(ids)), dtype=np.float64)
        rows = self._block_steps(ids)
        if not self._factored_checked:
            self._factored_checked = True
            pairs = self._all_pairs(ids)
            if factored_step_problem(self._factored, *pairs) is not None:
                self._factored = None
                return np.asarray(self.game.step(*pairs), dtype=np.float64)
        return rows

    def _block_steps(self, ids: IntArray) -> FloatArray:
        """:meth:`_successor_rows` of a factored game, by ``player_step``."""
        game, (a1, a2) = self._factored, self.n_actions
        base = self._rows.view[ids]
        out = np.empty((len(ids), a1, a2, self._dim))
        for player, a in ((1, a1), (2, a2)):
            cols = list(game.player_columns(player))
            block = np.repeat(base[:, cols], a, axis=0)
            nxt = np.asarray(game.player_step(player, block, np.tile(np.arange(a), len(ids))), dtype=np.float64)
            nxt = nxt.reshape(len(ids), a, len(cols))
            out[..., cols] = nxt[:, :, None, :] if player == 1 else nxt[:, None, :, :]
        return out.reshape(-1, self._dim)

    def rewards(self, player: int, ids: IntArray, pairs: BoolArray | None = None) -> FloatArray:
        """R^player(x, u1, u2), shape (M, |U^1|, |U^2|): every entry, or (with ``pairs``) at
        least those where ``pairs`` holds; an entry not computed yet reads 0."""
        ids = np.asarray(ids, dtype=np.int64)
        store, done, known = self._reward_stores(player)
        if pairs is None and (len(ids) == 0 or done.view[ids].all()):
            return store.view[ids]
        whole, part = self._split_blank(ids, lambda at: known.view[at], pairs)
        if len(whole):
            for p, values in self._game_rewards(player, *self._all_pairs(whole)).items():
                p_store, p_done, p_known = self._reward_stores(p)
                p_store.view[whole] = values.reshape(len(whole), *self.n_actions)
                p_known.view[whole] = True
                p_done.view[whole] = True
        codes = self._pending(part, known.view[part], pairs)
        if len(codes):
            touched = distinct_ids(codes // (self.n_actions[0] * self.n_actions[1]), self.n_states)
            for p, values in self._game_rewards(player, *self._pair_rows(codes)).items():
                p_store, p_done, p_known = self._reward_stores(p)
                p_store.view.reshape(-1)[codes] = values
                p_known.view.reshape(-1)[codes] = True
                p_done.view[touched] = p_known.view[touched].all(axis=(1, 2))
        return store.view[ids]

    def _game_rewards(self, player: int, rows: FloatArray, u1: IntArray, u2: IntArray) -> dict[int, FloatArray]:
        """R^player at the entries, and R^other too from a game that computes both in one pass."""
        if self._joint_rewards:  # both players' from the one call: the other's comes free
            both = self.game.rewards(rows, u1, u2)
            return {p: np.asarray(both[p - 1], dtype=np.float64) for p in (1, 2)}
        return {player: np.asarray(self.game.reward(player, rows, u1, u2), dtype=np.float64)}

    def _reward_stores(self, player: int) -> tuple[GrowingRows, GrowingRows, GrowingRows]:
        """R^player's values, whether each id's row is complete, and which entries are known."""
        if player == 1:
            return self._r1, self._has_r1, self._known_r1
        return self._r2, self._has_r2, self._known_r2

    def level0(self, player: int, ids: IntArray) -> FloatArray:
        """pi^{player,0}(x, .), shape (M, |U^player|)."""
        ids = np.asarray(ids, dtype=np.int64)
        store, done = self._pi0[player], self._has_pi0[player]
        todo = self._todo(done, ids)
        if len(todo):
            rows = self._rows.view[todo]
            if self._pi0_cols[player] is None:
                p = np.asarray(self.game.level0_policy(player, rows), dtype=np.float64).reshape(len(todo), -1)
            else:
                p = self._level0_by_key(player, rows)
            store.view[todo] = p
            done.view[todo] = True
        return store.view[ids]

    def _level0_by_key(self, player: int, rows: FloatArray) -> FloatArray:
        """pi^{player,0} at ``rows``, planned once per key not seen before (at the first row
        holding it): equal keys have equal policies (:meth:`Game.level0_columns`)."""
        keys = np.ascontiguousarray(rows[:, self._pi0_cols[player]])  # rows are interned: no -0.0
        key_ids, new = self._pi0_keys[player].add(keys)
        by_key = self._pi0_by_key[player]
        if len(new):
            p = np.asarray(self.game.level0_policy(player, rows[new]), dtype=np.float64)
            by_key.extend(p.reshape(len(new), -1))
        return by_key.view[key_ids]

    def walk_arrays(self) -> tuple[IntArray, BoolArray, np.ndarray]:
        """Views for :func:`chmpc.engine.prediction.kernels.walk` of a game with time-invariant safety:
        successor ids (-1 where unknown), whether they are known, and the step-safety flags
        (int8, -1 where unknown; as many rows as have been asked for)."""
        store = self._safe.get(-1)
        safe = store.view if store is not None else np.zeros((0, *self.n_actions), dtype=np.int8)
        return self._next.view, self._has_next.view, safe

    def step_safe(self, ids: IntArray, t: int) -> BoolArray:
        """Whether each step (x, u1, u2) taken at time t stays safe, shape (M, |U^1|, |U^2|)."""
        a1, a2 = self.n_actions
        store = self._safe_store(-1 if self.game.time_invariant_safety else int(t))
        ids = np.asarray(ids, dtype=np.int64)
        got = store.view[ids]
        unknown = got[:, 0, 0] < 0  # a row is filled whole or not at all
        if unknown.any():
            missing = distinct_ids(ids[unknown], self.n_states)
            m = len(missing)
            rows = np.repeat(self._rows.view[missing], a1 * a2, axis=0)
            u1 = np.tile(np.repeat(np.arange(a1), a2), m)
            u2 = np.tile(np.arange(a2), m * a1)
            ok = np.asarray(self.game.step_is_safe(rows, u1, u2, int(t)), dtype=np.bool_)
            store.view[missing] = ok.reshape(m, a1, a2).astype(np.int8)
            got = store.view[ids]
        return got.astype(np.bool_)

    @property
    def store(self) -> LatticeStore | None:
        """The store whose data fills new states, if any."""
        return self._store

    def store_codes(self, ids: IntArray) -> tuple[IntArray, IntArray]:
        """(e, h) of each id's state in the store's lattices (-1 where it has none); only with a store."""
        codes = self._codes.view[ids]
        return codes[:, 0], codes[:, 1]

    def _safe_store(self, key: int) -> GrowingRows:
        """The step-safety flags of time ``key`` (-1: every time), one row per state (-1: unknown)."""
        a1, a2 = self.n_actions
        store = self._safe.get(key)
        if store is None:
            store = self._safe[key] = GrowingRows((a1, a2), np.int8, fill=-1)
        if store.n < self.n_states:
            store.grow(self.n_states - store.n)
        return store

