"""Level-k behaviour models of both players (Section IV-A, Eq. levelk_policy).

    pi^{i,k}(x, u) = softmax_u( Q^{i,k}(x, u) / temperature ),

    Q^{i,k}(x, u) = max_{u^i_1..u^i_{N-1}} E[ sum_{tau=0}^{N-1} lambda^tau R^i(x_tau, u^1_tau, u^2_tau)
                                            | x_0 = x, u^i_0 = u, the other player ~ pi^{-i,k-1} ],

with the max over player i's own open-loop continuation taken outside the expectation, as the
paper writes it, and no safety constraint inside the models. Level 0 is the game's own.

How it is computed: for a fixed own action sequence a_0..a_{m-1} (m steps to go) the expected
reward-to-go satisfies the backward recursion

    W_m(x, a_0 a_1..a_{m-1}) = sum_o pi^{-i,k-1}(x, o) [ R^i(x, a_0, o) + lambda W_{m-1}(T(x, a_0, o), a_1..a_{m-1}) ],

so W_m(x, .) is a vector over |U^i|^m sequences, shared by every start state whose tree
passes through x. Q^{i,k}(x, u) = max over the continuation of W_N(x, u ...). Both W_m (m < N)
and the policies are memoized per state id, across decisions and time steps, and computed in
batches (one step of the recursion for a block of states: :mod:`chmpc.engine.levelk_kernels`);
branches the other player takes with probability exactly zero are skipped, their successors
and rewards never computed (exact), and the last step computes no successors at all. Where a
state's bracket R^i + lambda W_{m-1} does not depend on the other's action, W_m is the bracket
itself (the expectation of a constant, :mod:`chmpc.engine.levelk_kernels`) and the other's
policy is not computed there: against a level-k-1 model that is not known yet, every pair is
stepped and rewarded first to find those states.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from chmpc.core.game import FloatArray, Game, GameSpec, IntArray
from chmpc.engine import levelk_kernels as kernels
from chmpc.engine.backend import use_compiled
from chmpc.engine.graph import GameGraph, GrowingRows, distinct_ids

if TYPE_CHECKING:  # the store reads lattices, which read this module
    from chmpc.engine.lattice_store import LatticeStore

#: Largest number of floats one batch of the W recursion may hold at once.
_CHUNK_FLOATS = 4_000_000


def softmax(q: FloatArray, temperature: float) -> FloatArray:
    """Row-wise softmax of q / temperature, stable (the row maximum is subtracted first)."""
    z = (q - q.max(axis=1, keepdims=True)) / temperature
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


class _MemoRows:
    """Per-id memo of fixed-width float rows, aligned with a graph's id space."""

    def __init__(self, width: int) -> None:
        self.rows = GrowingRows((width,), np.float64)
        self.known = GrowingRows((), np.bool_)

    def grow_to(self, n: int) -> None:
        if self.rows.n < n:
            extra = n - self.rows.n
            self.rows.grow(extra)
            self.known.grow(extra)

    def has_all(self, ids: IntArray) -> bool:
        """Whether every id is memoized already."""
        return len(ids) == 0 or (int(ids.max()) < self.known.n and bool(self.known.view[ids].all()))

    def missing(self, ids: IntArray) -> IntArray:
        if len(ids) == 0:
            return ids
        self.grow_to(int(ids.max()) + 1)
        unknown = ~self.known.view[ids]
        return distinct_ids(ids[unknown], self.known.n) if unknown.any() else ids[:0]

    def store(self, ids: IntArray, values: FloatArray) -> None:
        self.grow_to(int(ids.max()) + 1)
        self.rows.view[ids] = values
        self.known.view[ids] = True


class LevelKModels:
    """Memoized level-k policies pi^{i,k} and Q-functions Q^{i,k} of a game.

    ``policy(player, k, states)`` evaluates pi^{player,k} at state rows; ``policy_ids`` does the
    same on the ids of ``self.graph``. Everything computed is kept for later calls.
    """

    def __init__(self, game: Game, spec: GameSpec, graph: GameGraph | None = None,
                 backend: str = "auto", store: LatticeStore | None = None) -> None:
        """``backend``: "auto" (the compiled loops of :mod:`chmpc.engine.levelk_kernels` and of the
        graph's state index when numba is installed), "numba" or "numpy" (the references).
        ``store``: a :class:`~chmpc.engine.lattice_store.LatticeStore` of this game and spec:
        its models (and, for a graph made here, the ego's step data) fill the memo at the
        states of its region before anything is computed there."""
        if store is not None and (store.game is not game or store.spec != spec):
            raise ValueError("the store was opened for another game or spec")
        self.game = game
        self.spec = spec
        self._store = store
        self.graph = graph if graph is not None else GameGraph(game, backend, store)
        compiled = use_compiled(backend)
        self._last_step = kernels.last_step_compiled if compiled else kernels.last_step_numpy
        self._step = kernels.step_compiled if compiled else kernels.step_numpy
        self._policy: dict[tuple[int, int], _MemoRows] = {}
        self._q: dict[tuple[int, int], _MemoRows] = {}
        self._w: dict[tuple[int, int, int], _MemoRows] = {}
        self._step_terms: dict[tuple[tuple[int, ...], int], _MemoRows] = {}

    # -- persistence -------------------------------------------------------------------
    def state_arrays(self, ego_only: bool = False) -> dict[str, np.ndarray]:
        """The graph's and the memos' arrays, named for :meth:`restore`. With ``ego_only``
        just what the ego's decisions and belief updates read (the environment's policies and
        the graph's ego data): anything else is recomputed, exactly, when a restored model
        meets a new state."""
        out = {f"graph/{k}": v for k, v in self.graph.state_arrays(ego_only).items()}
        memos = [("policy", self._policy)] + ([] if ego_only else [("q", self._q), ("w", self._w)])
        for prefix, memo in memos:
            for key, rows in memo.items():
                if ego_only and key[0] != 2:
                    continue
                name = f"{prefix}/{'_'.join(map(str, key))}"
                out[f"{name}/rows"] = rows.rows.view.copy()
                out[f"{name}/known"] = rows.known.view.copy()
        return out

    def restore(self, arrays: dict[str, np.ndarray]) -> None:
        """Load :meth:`state_arrays` output into these (empty) models of the same game and spec."""
        self.graph.restore({k[len("graph/"):]: v for k, v in arrays.items() if k.startswith("graph/")})
        memos = {"policy": self._policy, "q": self._q, "w": self._w}
        for name, value in arrays.items():
            prefix, *rest = name.split("/")
            if prefix not in memos or rest[-1] != "rows":
                continue
            key = tuple(int(v) for v in rest[0].split("_"))
            memo = memos[prefix].setdefault(key, _MemoRows(value.shape[1]))
            memo.rows.extend(value)
            memo.known.extend(arrays[f"{prefix}/{rest[0]}/known"])

    # -- public, on state rows ---------------------------------------------------------
    def policy(self, player: int, k: int, states: FloatArray) -> FloatArray:
        """pi^{player,k}(x, .) for each row of ``states``, shape (M, |U^player|)."""
        return self.policy_ids(player, k, self.graph.intern(states))

    def q_values(self, player: int, k: int, states: FloatArray) -> FloatArray:
        """Q^{player,k}(x, .) for k >= 1, shape (M, |U^player|)."""
        return self.q_ids(player, k, self.graph.intern(states))

    # -- on ids ------------------------------------------------------------------------
    def policy_ids(self, player: int, k: int, ids: IntArray) -> FloatArray:
        ids = np.asarray(ids, dtype=np.int64)
        _check_player_level(player, k)
        if k == 0:
            return self.graph.level0(player, ids)
        memo = self._policy.get((player, k))
        if memo is None or not memo.has_all(ids):
            self._ensure(player, k, ids)
            memo = self._policy[(player, k)]
        return memo.rows.view[ids]

    def q_ids(self, player: int, k: int, ids: IntArray) -> FloatArray:
        ids = np.asarray(ids, dtype=np.int64)
        _check_player_level(player, k)
        if k == 0:
            raise ValueError("level 0 is given by the game and has no Q-function")
        self._ensure(player, k, ids)
        return self._q[(player, k)].rows.view[ids]

    def _ensure(self, player: int, k: int, ids: IntArray) -> None:
        a_own = self.graph.n_actions[player - 1]
        pol = self._policy.get((player, k))
        if pol is None:
            pol = self._policy[(player, k)] = _MemoRows(a_own)
        todo = pol.missing(ids)
        if len(todo) and self._store is not None and (player, k) in self._store.models:
            todo = self._fill_from_store(player, k, todo)
        if len(todo) == 0:
            return
        w_full = self._w_compute(player, k, self.spec.horizon, todo)
        q = w_full.reshape(len(todo), a_own, -1).max(axis=2)
        self._q.setdefault((player, k), _MemoRows(a_own)).store(todo, q)
        pol.store(todo, softmax(q, self.spec.temperature))

    def _fill_from_store(self, player: int, k: int, todo: IntArray) -> IntArray:
        """Memoize Q^{player,k} and pi^{player,k} = softmax(Q / temperature) at the ids the
        store holds; returns the ids still to compute."""
        if self.graph.store is self._store:  # located once, when the graph interned the state
            q, found = self._store.q_at(player, k, *self.graph.store_codes(todo))  # type: ignore[union-attr]
        else:
            q, found = self._store.q_rows(player, k, self.graph.rows(todo))  # type: ignore[union-attr]
        if found.any():
            got = todo[found]
            a_own = self.graph.n_actions[player - 1]
            self._q.setdefault((player, k), _MemoRows(a_own)).store(got, q[found])
            self._policy[(player, k)].store(got, softmax(q[found], self.spec.temperature))
        return todo[~found]

    def step_terms_ids(self, levels: tuple[int, ...], ids: IntArray, lev: IntArray, t: int) -> FloatArray:
        """The one-step terms of Props. 1 and 2 at (x, k) = (ids[i], levels[lev[i]]), memoized per
        id for all of ``levels`` at once: shape (len(ids), 2 |U^1| + |U^2|), each row
        [reward | survival | pi^{2,k}(x, .)] with
        reward[a] = sum_b pi^{2,k}(x, b) R^1(x, a, b) and survival[a] = sum_b pi^{2,k}(x, b) 1[T(x, a, b) in X_{t+1}]."""
        ids = np.asarray(ids, dtype=np.int64)
        a1, a2 = self.graph.n_actions
        width = 2 * a1 + a2
        memo = self._step_terms_store(levels, t)
        if not memo.has_all(ids):
            todo = memo.missing(ids)
            safe = self.graph.step_safe(todo, t).astype(np.float64)
            reward = self.graph.rewards(1, todo)
            rows = np.empty((len(todo), len(levels), width))
            for j, k in enumerate(levels):
                pi2 = self.policy_ids(2, k, todo)
                rows[:, j, :a1] = np.einsum("nab,nb->na", reward, pi2)
                rows[:, j, a1:2 * a1] = np.einsum("nab,nb->na", safe, pi2)
                rows[:, j, 2 * a1:] = pi2
            memo.store(todo, rows.reshape(len(todo), -1))
        return memo.rows.view.reshape(-1, width)[ids * len(levels) + lev]

    def step_terms_memo(self, levels: tuple[int, ...], t: int) -> tuple[FloatArray, np.ndarray]:
        """The memo behind :meth:`step_terms_ids` as views: rows (n, |levels| (2 |U^1| + |U^2|))
        and whether each id's row is known."""
        memo = self._step_terms_store(levels, t)
        return memo.rows.view, memo.known.view

    def _step_terms_store(self, levels: tuple[int, ...], t: int) -> _MemoRows:
        """The step-terms memo of ``levels`` for the safe set of time t (one for all t when
        the safe set does not change), created empty on first use."""
        key = (levels, -1 if self.game.time_invariant_safety else int(t))
        memo = self._step_terms.get(key)
        if memo is None:
            width = 2 * self.graph.n_actions[0] + self.graph.n_actions[1]
            memo = self._step_terms[key] = _MemoRows(len(levels) * width)
        return memo

    # -- the W recursion ---------------------------------------------------------------
    def _w_memo_rows(self, player: int, k: int, m: int, ids: IntArray) -> FloatArray:
        """The rows (by id) of the memo of W_m of player ``player`` against pi^{-player,k-1}
        (m < N), with every id of ``ids`` filled in."""
        memo = self._w.get((player, k, m))
        if memo is None:
            memo = self._w[(player, k, m)] = _MemoRows(self.graph.n_actions[player - 1] ** m)
        todo = memo.missing(ids)
        if len(todo):
            memo.store(todo, self._w_compute(player, k, m, todo))
        return memo.rows.view

    def _w_compute(self, player: int, k: int, m: int, ids: IntArray) -> FloatArray:
        """W_m(x, .) for the given ids, shape (len(ids), |U^player|^m), in batches."""
        a1, a2 = self.graph.n_actions
        a_own, a_oth = (a1, a2) if player == 1 else (a2, a1)
        per_state = a_own * a_oth * a_own ** (m - 1)
        chunk = max(1, _CHUNK_FLOATS // per_state)
        out = np.empty((len(ids), a_own**m))
        for start in range(0, len(ids), chunk):
            sl = slice(start, start + chunk)
            out[sl] = self._w_block(player, k, m, ids[sl])
        return out

    def _w_block(self, player: int, k: int, m: int, ids: IntArray) -> FloatArray:
        if m == 1:
            return self._w_last(player, k, ids)
        if k > 1 and not self._policy_known(3 - player, k - 1, ids):
            return self._w_step_unweighed(player, k, m, ids)
        graph = self.graph
        pi_o = self.policy_ids(3 - player, k - 1, ids)  # (n, A_oth)
        n, a_oth = pi_o.shape
        a_own = graph.n_actions[player - 1]
        # only the pairs the other player takes with positive probability are weighed: the
        # rest are neither stepped nor rewarded (their terms are 0 * (anything finite))
        taken = np.broadcast_to(pi_o[:, None, :] > 0.0, (n, a_own, a_oth))
        pairs = taken if player == 1 else taken.transpose(0, 2, 1)
        rew = graph.rewards(player, ids, pairs)
        if player == 2:  # index as [state, own action, other's action]
            rew = rew.transpose(0, 2, 1)
        nxt = graph.successors(ids, pairs)
        if player == 2:
            nxt = nxt.transpose(0, 2, 1)
        w_rows = self._w_memo_rows(player, k, m - 1, nxt[taken])
        return self._step(pi_o, rew, nxt, w_rows, self.spec.discount)

    def _policy_known(self, player: int, k: int, ids: IntArray) -> bool:
        memo = self._policy.get((player, k))
        return memo is not None and memo.has_all(ids)

    def _w_step_unweighed(self, player: int, k: int, m: int, ids: IntArray) -> FloatArray:
        """W_m against a policy not computed yet at ``ids``: every pair stepped and rewarded
        first; where the bracket R + lambda W_{m-1} is the same for all the other's actions,
        W_m is that bracket and the other's policy is never computed (the kernels' rule for
        the expectation of a constant, :mod:`chmpc.engine.levelk_kernels`); elsewhere the
        weighed step."""
        rew, nxt = self._own_first(self.graph.rewards(player, ids), player), self._own_first(self.graph.successors(ids), player)
        w_rows = self._w_memo_rows(player, k, m - 1, nxt.reshape(-1))
        bracket = rew[..., None] + self.spec.discount * w_rows[nxt]  # (n, A_own, A_oth, R)
        out = bracket[:, :, 0, :].reshape(len(ids), -1)
        weigh = ~kernels.constant_over_all(bracket)
        if weigh.any():
            pi_o = self.policy_ids(3 - player, k - 1, ids[weigh])
            out[weigh] = self._step(pi_o, np.ascontiguousarray(rew[weigh]), np.ascontiguousarray(nxt[weigh]),
                                    w_rows, self.spec.discount)
        return out

    def _w_last(self, player: int, k: int, ids: IntArray) -> FloatArray:
        """W_1 = sum_o pi(x, o) R(x, a, o): every reward of ``ids`` first; the other's policy is
        computed only where R(x, a, .) is not one value for all its actions (see
        :meth:`_w_step_unweighed`), and the last step computes no successors at all."""
        rew = self._own_first(self.graph.rewards(player, ids), player)
        out = rew[:, :, 0].copy()
        weigh = ~kernels.constant_over_all(rew)
        if weigh.any():
            pi_o = self.policy_ids(3 - player, k - 1, ids[weigh])
            out[weigh] = self._last_step(pi_o, np.ascontiguousarray(rew[weigh]))
        return out

    @staticmethod
    def _own_first(per_pair: np.ndarray, player: int) -> np.ndarray:
        """(n, |U^1|, |U^2|) data indexed as [state, own action, other's action]."""
        return per_pair if player == 1 else per_pair.transpose(0, 2, 1)


def _check_player_level(player: int, k: int) -> None:
    if player not in (1, 2):
        raise ValueError(f"player must be 1 or 2, got {player!r}")
    if k < 0:
        raise ValueError(f"level must be >= 0, got {k!r}")
