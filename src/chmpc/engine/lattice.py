"""The level-k models tabulated in bulk over a product lattice of a factored game.

In a factored game (:class:`chmpc.core.factored.FactoredGame`: T(x, u^1, u^2) = (T_1(x_1, u^1),
T_2(x_2, u^2)), e.g. the driving games, one car's (x, y, v) per block) the states reachable
from a set of starts lie in a product E x H of two per-player lattices: E the blocks player 1
reaches within D steps from the starts' blocks (any actions), H player 2's. A product state is
a pair (e, h) of indices and its successors are (T_1[e, u^1], T_2[h, u^2]), so the one-step
data the level-k recursion needs is integer indexing, and the recursion itself (the W
recursion of :mod:`chmpc.engine.levelk`, Eq. levelk_policy) runs over whole rectangles of the
product in compiled loops (:mod:`chmpc.engine.lattice_kernels`) instead of per state. The
players couple through the rewards R^i(x, u^1, u^2) and level 0 only, which are the game's own
(``game.reward``, or ``game.rewards`` for both players at once where the game gives them
together; ``game.level0_policy``, once per distinct ``game.level0_columns`` key) called in
blocks on the entries the recursion reads.

Layers. Each per-player lattice is kept in breadth-first order, so the blocks first reached
within d steps are a prefix [0, n_i(d)) and the product states of depth <= d a rectangle
P_d = [0, n_1(d)) x [0, n_2(d)). pi^{2,k} for k in K is wanted on P_t (t = ``depth``, the
episode states and the steps the ego predicts beyond them); it reads pi^{1,k-1} on P_{t+N-1},
which reads pi^{2,k-2} on P_{t+2(N-1)}, ..., down to level 0: each level-k model is computed on
the rectangle its users need (W_m of (i, k) on P_{d+N-m} for (i, k) wanted on P_d), every
rectangle clipped to the lattice's own depth (``lattice_depth``, by default the depth that
holds all of it).

Validity. A state's entry is *valid* when everything it rests on lies inside the lattice: the
other player's policy is valid there and every successor a term with positive probability
reads is in the lattice and valid (terms the other player takes with probability 0 are skipped
exactly as the memo skips them, so their successors are not needed). With the default lattice
depth every state of every rectangle of pi^{i,k} and Q^{i,k} (k >= 1) is valid; a shallower
lattice leaves the states whose closure leaves it invalid (NaN, ``ok`` False).

Level 0 on demand. A model against level 0 reads pi^{-i,0} at every state of its own
rectangle P_d0 (its Q) but deeper only where its W_{N-1}, ..., W_1 are read: at the
successors of the states above under every own action and the actions level 0 takes with
positive probability (one, for the driving games' one-hot level 0). So level 0 is planned on
P_d0 in full (and on P_depth when 0 is in K) and then layer by layer on those successors only;
elsewhere its table is invalid, and so are the W_m (m < N) of the model against it there,
which nothing reads. With ``keep_w`` (every W_m kept) level 0 is planned on every state. Valid entries are the numbers
:class:`~chmpc.engine.levelk.LevelKModels` computes, bit for bit (same terms, same order, same
softmax), and :func:`chmpc.engine.lattice_load.lattice_models` loads them into its memo.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.factored import FactoredGame, joined_rows, require_factored
from chmpc.core.game import FloatArray, Game, GameSpec, IntArray
from chmpc.core.validation import is_int
from chmpc.engine import lattice_kernels as kernels
from chmpc.engine.backend import use_compiled
from chmpc.engine.intern import StateIndex
from chmpc.engine.levelk import softmax
from chmpc.engine.reward_codes import RewardCodes

#: Entries per call of the game's reward (measured on the driving games: 25 000 entries a
#: call ran 1.5-2x faster per entry than 100 000, whose temporaries leave the caches).
_REWARD_ROWS = 25_000
#: States per call of the game's level 0 (it blocks its own planning further).
_LEVEL0_ROWS = 20_000
#: Product states per block when finding the reward entries still needed (bounds the masks).
_MASK_STATES = 400_000
#: Frontier states per block when level 0's deeper layers are found (each takes |U| successors).
_FRONTIER_STATES = 500_000
#: Floats of Q per block of the softmax (its temporaries are a few times the block).
_SOFTMAX_FLOATS = 4_000_000


@dataclass(frozen=True, eq=False)
class PlayerLattice:
    """One player's blocks reachable within ``depth`` steps from the starts, in breadth-first order.

    states: (n, len(columns)) the blocks; counts[d]: how many are first reached within d steps
    (so they are states[:counts[d]]); next: (n, |U^player|) the index of T_player(s, u), -1
    where it lies outside the lattice (only blocks at the full depth have such successors).
    """

    player: int
    columns: tuple[int, ...]
    states: FloatArray
    counts: IntArray
    next: IntArray

    @property
    def depth(self) -> int:
        return len(self.counts) - 1

    def size(self, depth: int) -> int:
        """The number of blocks first reached within ``depth`` steps (all of them beyond the lattice's depth)."""
        return int(self.counts[min(depth, self.depth)])


def player_lattice(game: FactoredGame, player: int, starts: FloatArray, depth: int,
                   backend: str = "auto") -> PlayerLattice:
    """Player ``player``'s lattice: the blocks of ``starts`` (state rows) and all it reaches by
    ``game.player_step`` within ``depth`` steps under any actions, breadth first."""
    cols = tuple(int(c) for c in game.player_columns(player))
    a = int(game.n_actions[player - 1])
    index = StateIndex(len(cols), backend)
    first = np.ascontiguousarray(np.asarray(starts, dtype=np.float64)[:, list(cols)]) + 0.0
    _, new = index.add(first)
    frontier = first[new]
    blocks, nexts, counts = [frontier], [], [len(frontier)]
    for d in range(depth + 1):
        if len(frontier):
            nxt = np.asarray(game.player_step(player, np.repeat(frontier, a, axis=0), np.tile(np.arange(a), len(frontier))),
                             dtype=np.float64)
            nxt = np.ascontiguousarray(nxt) + 0.0  # -0.0 and 0.0 are one state, as the graph interns them
            ids, new = index.add(nxt)
        else:
            nxt, ids, new = frontier, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
        nexts.append(ids.reshape(-1, a))
        if d == depth:
            break
        frontier = nxt[new]
        blocks.append(frontier)
        counts.append(counts[-1] + len(new))
    nxt_all = np.concatenate(nexts)
    nxt_all[nxt_all >= counts[-1]] = -1  # first met beyond the depth: outside the lattice
    return PlayerLattice(player, cols, np.concatenate(blocks), np.asarray(counts, dtype=np.int64),
                         np.ascontiguousarray(nxt_all, dtype=np.int64))


@dataclass(frozen=True, eq=False)
class LatticeTable:
    """Rows of one quantity on a rectangle [0, n_1) x [0, n_2) of the product lattice:
    values (n_1, n_2, width), NaN where invalid; ok (n_1, n_2) whether valid."""

    values: FloatArray
    ok: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return self.ok.shape  # type: ignore[return-value]

    @property
    def n_valid(self) -> int:
        return int(self.ok.sum())


def model_demands(spec: GameSpec, depth: int, lattice_depth: int) -> dict[tuple[int, int], int]:
    """(player, level) -> the depth d of the rectangle P_d where the model is computed: pi^{2,k}
    for k in K on P_depth and what each rests on (pi^{-i,k-1} N - 1 steps deeper), clipped
    to the lattice; level 0 included."""
    demands: dict[tuple[int, int], int] = {}

    def need(player: int, k: int, d: int) -> None:
        d = min(d, lattice_depth)
        if demands.get((player, k), -1) >= d:
            return
        demands[(player, k)] = d
        if k > 0:
            need(3 - player, k - 1, d + spec.horizon - 1)

    for k in spec.levels:
        need(2, k, depth)
    return demands


def default_lattice_depth(spec: GameSpec, depth: int) -> int:
    """The lattice depth that holds everything pi^{2,k} (k in K) on P_depth rests on:
    depth + (N - 1) max(K), so every state of every rectangle is valid."""
    return depth + (spec.horizon - 1) * spec.max_level


@dataclass(frozen=True, eq=False)
class LatticeTables:
    """The level-k models on the product lattice of ``lattices``: policy[(i, k)] and q[(i, k)]
    (|U^i| wide) for k >= 1, level0[i] (valid where planned: module docstring), and with
    ``keep_w`` the W_m tables w[(i, k, m)] for m < N;
    the reward entries computed (rewards[i]: R^i on a rectangle, indexed [e, h, u^1, u^2], as
    exact codes: :class:`~chmpc.engine.reward_codes.RewardCodes`); with ``ego_steps`` the
    step safety on P_depth (``safe``, int8, indexed alike; else None); ``seconds`` /
    ``cpu_seconds`` (wall / CPU) per phase and ``entries`` per primitive called."""

    game: FactoredGame
    spec: GameSpec
    depth: int
    lattices: tuple[PlayerLattice, PlayerLattice]
    demands: dict[tuple[int, int], int]
    policy: dict[tuple[int, int], LatticeTable]
    q: dict[tuple[int, int], LatticeTable]
    level0: dict[int, LatticeTable]
    w: dict[tuple[int, int, int], LatticeTable]
    rewards: dict[int, RewardCodes]
    safe: np.ndarray | None
    seconds: dict[str, float]
    cpu_seconds: dict[str, float]
    entries: dict[str, int]

    @property
    def lattice_depth(self) -> int:
        return self.lattices[0].depth

    def rect(self, depth: int) -> tuple[int, int]:
        """(n_1, n_2) of P_depth."""
        return self.lattices[0].size(depth), self.lattices[1].size(depth)

    def rows(self, e: IntArray, h: IntArray) -> FloatArray:
        """The state rows of product states (e, h)."""
        return joined_rows(self.game, self.lattices[0].states[e], self.lattices[1].states[h])

    def table(self, player: int, k: int) -> LatticeTable:
        """pi^{player,k} (level 0 included) as computed, KeyError when it was not needed."""
        return self.level0[player] if k == 0 else self.policy[(player, k)]

    def nbytes(self, player: int = 2) -> int:
        """Bytes of the tables pi^{player,k} (rows and flags): k in K for player 2, every level
        computed for player 1."""
        levels = self.spec.levels if player == 2 else sorted({k for i, k in self.policy if i == 1})
        return sum(self.table(player, k).values.nbytes + self.table(player, k).ok.nbytes for k in levels)


def _block_keys(blocks: FloatArray, columns: list[int], backend: str) -> tuple[IntArray, IntArray]:
    """(key of each block, the first block of each key): blocks keyed by their values on
    ``columns`` (bit for bit), keys numbered by first appearance."""
    if not columns:
        return np.zeros(len(blocks), dtype=np.int64), np.zeros(min(1, len(blocks)), dtype=np.int64)
    index = StateIndex(len(columns), backend)
    key, first = index.add(np.ascontiguousarray(blocks[:, columns]))
    return key, first


def _flat_entries(shape: tuple[int, ...], e: IntArray, h: IntArray, u1: IntArray, u2: IntArray) -> IntArray:
    """Flat indices of entries [e, h, u1, u2] of a C-ordered store of ``shape`` (one gather
    instead of four-array fancy indexing, several times faster on large batches)."""
    return ((e * shape[1] + h) * shape[2] + u1) * shape[3] + u2


def _timed(phase: str) -> Callable:
    """Adds a builder method's wall and CPU seconds to ``seconds`` / ``cpu_seconds`` of ``phase``."""
    def wrap(method: Callable) -> Callable:
        @functools.wraps(method)
        def timed(self: _Builder, *args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            wall, cpu = time.perf_counter(), time.process_time()
            try:
                return method(self, *args, **kwargs)
            finally:
                self.seconds[phase] = self.seconds.get(phase, 0.0) + time.perf_counter() - wall
                self.cpu_seconds[phase] = self.cpu_seconds.get(phase, 0.0) + time.process_time() - cpu
        return timed
    return wrap


class _Builder:
    """The bulk computation behind :func:`build_lattice`: the lattices, then one model at a time."""

    def __init__(self, game: FactoredGame, spec: GameSpec, compiled: bool, keep_w: bool) -> None:
        self.game, self.spec, self.keep_w = game, spec, keep_w
        self.depth = 0
        self.backend = "numba" if compiled else "numpy"
        self.kern = {name: getattr(kernels, f"{name}_{'compiled' if compiled else 'numpy'}")
                     for name in ("last_table", "step_table", "step_q_table", "fused_q_table", "needed_entries",
                                 "keyed_rows")}
        self.lattices: tuple[PlayerLattice, ...] = ()
        self.demands: dict[tuple[int, int], int] = {}
        self.tables: dict[tuple[int, int], LatticeTable] = {}
        self.q: dict[tuple[int, int], LatticeTable] = {}
        self.w: dict[tuple[int, int, int], LatticeTable] = {}
        self.rewards: dict[int, RewardCodes] = {}
        self.seconds: dict[str, float] = {}
        self.cpu_seconds: dict[str, float] = {}
        self.entries = {"level0": 0, "reward1": 0, "reward2": 0}
        #: The ego's step safety on P_ego_depth (int8, -1 until known), filled by the reward passes
        #: of a game that gives it with both rewards (``rewards_and_step_safety``), else None.
        self.safe: np.ndarray | None = None

    @_timed("lattice")
    def prepare(self, starts: FloatArray, depth: int, lattice_depth: int, ego_depth: int | None) -> None:
        """The per-player lattices, the models' rectangles, and R^i's store on the largest
        rectangle any W_1 of player i (or the ego's steps) reads."""
        self.lattices = tuple(player_lattice(self.game, p, starts, lattice_depth, self.backend) for p in (1, 2))
        self.depth = depth
        self.demands = model_demands(self.spec, depth, lattice_depth)
        a1, a2 = (int(a) for a in self.game.n_actions)
        for player in (1, 2):
            depths = [d + self.spec.horizon - 1 for (i, k), d in self.demands.items() if i == player and k > 0]
            depths += [ego_depth] if player == 1 and ego_depth is not None else []
            if depths:
                ne, nh = self.rect(max(depths))
                self.rewards[player] = RewardCodes((ne, nh, a1, a2))
        if (ego_depth is not None and callable(getattr(self.game, "rewards_and_step_safety", None))
                and type(self.game).rewards is not Game.rewards):
            self.safe = np.full((*self.rect(ego_depth), a1, a2), -1, dtype=np.int8)

    def rect(self, depth: int) -> tuple[int, int]:
        return self.lattices[0].size(depth), self.lattices[1].size(depth)

    # -- the game's primitives ------------------------------------------------------------
    def level0_depths(self, player: int) -> tuple[int, int]:
        """(where pi^{player,0} is read at every state, its rectangle's depth d): every state of
        P_d0 for the model against it (W_N on P_d0; d0 the model's depth) and of P_depth when
        0 is in K; deeper (up to d = d0 + N - 1) only at what that model's W_{N-1}, ..., W_1
        read: the successors of the other's every action and this player's level-0 actions
        (level 0 reads no W, so nothing else is needed deeper). With ``keep_w`` (every W_m kept
        on its whole rectangle) all of P_d."""
        deepest = self.demands[(player, 0)]
        if self.keep_w:
            return deepest, deepest
        full = [self.demands[(3 - player, 1)]] if (3 - player, 1) in self.demands else []
        full += [min(self.depth, self.lattices[0].depth)] if player == 2 and 0 in self.spec.levels else []
        return min(max(full, default=deepest), deepest), deepest

    @_timed("level0")
    def level0_table(self, player: int) -> None:
        """pi^{player,0} on its rectangle, planned once per distinct key where it is read
        (:meth:`level0_depths`; invalid, NaN, elsewhere): a product state's key is (its block
        of player 1, its block of player 2) read on ``game.level0_columns``, so the keys of a
        rectangle are the product of each lattice's distinct projected blocks. Each deeper
        layer is the successors of the last: the model against level 0 weighs only the
        actions level 0 takes with positive probability (one, for a one-hot level 0)."""
        full, deepest = self.level0_depths(player)
        ne, nh = self.rect(deepest)
        reads = set(int(c) for c in self.game.level0_columns(player))
        keys = [_block_keys(lat.states[:size], [j for j, c in enumerate(lat.columns) if c in reads], self.backend)
                for lat, size in zip(self.lattices, (ne, nh))]
        (key_e, rep_e), (key_h, rep_h) = keys
        a = int(self.game.n_actions[player - 1])
        grid = np.full((len(rep_e) * len(rep_h), a), np.nan)
        planned = np.zeros(len(grid), dtype=np.bool_)
        ok = np.zeros(ne * nh, dtype=np.bool_)
        fe, fh = self.rect(full)
        ok.reshape(ne, nh)[:fe, :fh] = True
        # keys are numbered by first appearance: those of P_full are a rectangle of the key grid
        ke, kh = int(key_e[:fe].max(initial=-1)) + 1, int(key_h[:fh].max(initial=-1)) + 1
        self._plan_keys(player, (np.arange(ke)[:, None] * len(rep_h) + np.arange(kh)).ravel(), rep_e, rep_h,
                        grid, planned)
        frontier = np.flatnonzero(ok)
        t1, t2 = self.lattices[0].next, self.lattices[1].next
        for _ in range(self.spec.horizon - 1 if full < deepest else 0):  # W_{N-1}, ..., W_1's states
            new = np.zeros(ne * nh, dtype=np.bool_)
            for start in range(0, len(frontier), _FRONTIER_STATES):  # blocks bound the successor arrays
                e, h = np.divmod(frontier[start: start + _FRONTIER_STATES], nh)
                fi, act = np.nonzero(grid[key_e[e] * len(rep_h) + key_h[h]] > 0.0)  # the actions level 0 takes
                if player == 1:
                    e2, h2 = t1[e[fi], act][:, None], t2[h[fi]]
                else:
                    e2, h2 = t1[e[fi]], t2[h[fi], act][:, None]
                inside = (e2 >= 0) & (h2 >= 0) & (e2 < ne) & (h2 < nh)
                new[(e2 * nh + h2)[inside]] = True
            new &= ~ok
            ok |= new
            frontier = np.flatnonzero(new)
            e, h = np.divmod(frontier, nh)
            self._plan_keys(player, key_e[e] * len(rep_h) + key_h[h], rep_e, rep_h, grid, planned)
        ok = ok.reshape(ne, nh)
        values = np.empty((ne, nh, a))
        self.kern["keyed_rows"](grid.reshape(len(rep_e), len(rep_h), a), key_e, key_h, ok, values)
        self.tables[(player, 0)] = LatticeTable(values, ok)

    def _plan_keys(self, player: int, codes: IntArray, rep_e: IntArray, rep_h: IntArray, grid: FloatArray,
                   planned: np.ndarray) -> None:
        """game.level0_policy at the keys ``codes`` (ke |keys_h| + kh) not planned yet, into ``grid``."""
        todo = np.zeros(len(planned), dtype=np.bool_)
        todo[codes] = True
        todo = np.flatnonzero(todo & ~planned)
        for start in range(0, len(todo), _LEVEL0_ROWS):
            ge, gh = np.divmod(todo[start: start + _LEVEL0_ROWS], len(rep_h))
            rows = joined_rows(self.game, self.lattices[0].states[rep_e[ge]], self.lattices[1].states[rep_h[gh]])
            grid[todo[start: start + _LEVEL0_ROWS]] = np.asarray(self.game.level0_policy(player, rows),
                                                                 dtype=np.float64).reshape(len(rows), -1)
        planned[todo] = True
        self.entries["level0"] += len(todo)

    @_timed("rewards")
    def ensure_rewards(self, player: int, ne: int, nh: int, other: LatticeTable | None) -> None:
        """R^player at every entry (e, h, u^1, u^2) of [0, ne) x [0, nh) where the other's
        policy is valid and takes its action with positive probability (every entry when
        ``other`` is None), not yet known."""
        codes = self.rewards[player].codes
        rows_per = max(1, _MASK_STATES // max(1, nh))
        pi, pi_ok = (other.values, other.ok) if other is not None else (np.zeros((1, 1, 1)), np.zeros((1, 1), np.bool_))
        for e0 in range(0, ne, rows_per):
            todo = self.kern["needed_entries"](player, pi, pi_ok, codes, e0, min(ne, e0 + rows_per), nh, other is None)
            _, n_h, a1, a2 = codes.shape
            for start in range(0, len(todo), _REWARD_ROWS):
                at = todo[start: start + _REWARD_ROWS]
                state, pair = np.divmod(at, a1 * a2)
                e, h = np.divmod(state, n_h)
                self.reward_entries(player, e, h, pair // a2, pair % a2, at)
            self.entries[f"reward{player}"] += len(todo)
            codes = self.rewards[player].codes  # widened (uint32) if the values outgrew uint16

    def reward_entries(self, player: int, e: IntArray, h: IntArray, u1: IntArray, u2: IntArray,
                       at: IntArray | None = None) -> None:
        """R^player at the entries (their flat indices in its store: ``at``) into its store; from
        a game that computes both players' rewards in one pass (``Game.rewards`` overridden), the
        other's too where its store holds them."""
        rows = joined_rows(self.game, self.lattices[0].states[e], self.lattices[1].states[h])
        other = 3 - player
        at = _flat_entries(self.rewards[player].shape, e, h, u1, u2) if at is None else at
        if type(self.game).rewards is Game.rewards or other not in self.rewards:
            self.rewards[player].put(at, np.asarray(self.game.reward(player, rows, u1, u2), dtype=np.float64))
            return
        if self.safe is not None:  # the ego's step safety from the same pass where it is stored
            r1, r2, flags = self.game.rewards_and_step_safety(rows, u1, u2)
            both = (r1, r2)
            inside = (e < self.safe.shape[0]) & (h < self.safe.shape[1])
            self.safe.reshape(-1)[_flat_entries(self.safe.shape, e[inside], h[inside], u1[inside], u2[inside])] = \
                np.asarray(flags, dtype=np.bool_)[inside]
        else:
            both = self.game.rewards(rows, u1, u2)
        for p, values in ((player, both[player - 1]), (other, both[other - 1])):
            shape = self.rewards[p].shape
            values = np.asarray(values, dtype=np.float64)
            if p != player:  # the other's store may be a smaller rectangle
                inside = (e < shape[0]) & (h < shape[1])
                if not inside.all():
                    part = _flat_entries(shape, e[inside], h[inside], u1[inside], u2[inside])
                    self.rewards[p].put(part, values[inside])
                    continue
            where = at if p == player or shape == self.rewards[player].shape else _flat_entries(shape, e, h, u1, u2)
            self.rewards[p].put(where, values)

    def ego_steps(self, depth: int) -> np.ndarray:
        """What the ego's decisions read of each step on P_depth besides the policies: R^1 at
        every entry (into the reward store) and whether the step is safe (time-invariant
        safety), as int8 (n_1, n_2, |U^1|, |U^2|)."""
        ne, nh = self.rect(depth)
        self.ensure_rewards(1, ne, nh, None)
        return self.step_safety(ne, nh)

    @_timed("safety")
    def step_safety(self, ne: int, nh: int) -> np.ndarray:
        """game.step_is_safe at every entry of [0, ne) x [0, nh) not known yet (all of them,
        unless the reward passes gave them: ``safe``)."""
        a1, a2 = (int(a) for a in self.game.n_actions)
        safe = np.full(ne * nh * a1 * a2, -1, dtype=np.int8) if self.safe is None else self.safe.reshape(-1)
        todo = np.flatnonzero(safe < 0)
        for start in range(0, len(todo), _REWARD_ROWS):
            code = todo[start: start + _REWARD_ROWS]
            state, pair = np.divmod(code, a1 * a2)
            e, h = np.divmod(state, nh)
            rows = joined_rows(self.game, self.lattices[0].states[e], self.lattices[1].states[h])
            safe[code] = np.asarray(self.game.step_is_safe(rows, pair // a2, pair % a2, 0), dtype=np.bool_)
        self.entries["safety"] = len(safe)
        self.entries["safety_checked"] = len(todo)
        return safe.reshape(ne, nh, a1, a2)

    # -- the W recursion ------------------------------------------------------------------
    def model(self, player: int, k: int) -> None:
        """pi^{player,k} and Q^{player,k} on their rectangle, W_1 .. W_N in turn; W_{N-1}, the
        widest table, is not stored (unless kept) but computed where W_N reads it."""
        n = self.spec.horizon
        other = self.tables[(3 - player, k - 1)]
        d0 = self.demands[(player, k)]
        fuse = n >= 2 and not self.keep_w
        prev = LatticeTable(np.zeros((1, 1, 1)), np.zeros((1, 1), dtype=np.bool_))  # W_0: never read
        for m in range(1, n + 1):
            ne, nh = self.rect(d0 + n - m)
            self.ensure_rewards(player, ne, nh, other)
            if fuse and m == n - 1:
                continue
            prev = self.w_step(player, m, (ne, nh), other, prev, self.rect(d0 + 1) if m == n and fuse else None)
            if m < n and self.keep_w:
                self.w[(player, k, m)] = prev
        self.q[(player, k)] = prev
        self.tables[(player, k)] = self.policy_of(prev)

    @_timed("recursion")
    def w_step(self, player: int, m: int, rect: tuple[int, int], other: LatticeTable, prev: LatticeTable,
               fused_mid: tuple[int, int] | None) -> LatticeTable:
        """W_m on ``rect`` from W_{m-1} = ``prev`` (m = N: Q); with ``fused_mid`` (W_{N-1}'s
        rectangle), Q from W_{N-2} = ``prev`` with W_{N-1} computed where read."""
        n, lam = self.spec.horizon, self.spec.discount
        a_own = int(self.game.n_actions[player - 1])
        t1, t2 = self.lattices[0].next, self.lattices[1].next
        rew = self.rewards[player]
        rew_at = (rew.values, rew.codes)
        out = np.empty((*rect, a_own if m == n else a_own ** m))
        ok = np.empty(rect, dtype=np.bool_)
        if fused_mid is not None:
            self.kern["fused_q_table"](player, other.values, other.ok, *rew_at, t1, t2, prev.values, prev.ok,
                                       *fused_mid, a_own ** (n - 1), n == 2, lam, out, ok)
        elif m == 1:
            self.kern["last_table"](player, other.values, other.ok, *rew_at, out, ok)
        else:
            kernel = self.kern["step_q_table" if m == n else "step_table"]
            kernel(player, other.values, other.ok, *rew_at, t1, t2, prev.values, prev.ok, lam, out, ok)
        return LatticeTable(out, ok)

    @_timed("softmax")
    def policy_of(self, q: LatticeTable) -> LatticeTable:
        """pi = softmax(Q / temperature) where valid (levelk.softmax, row by row), NaN elsewhere;
        a block of lattice rows at a time (softmax's temporaries are the block's, not the table's)."""
        pi = np.full(q.values.shape, np.nan)
        rows = max(1, _SOFTMAX_FLOATS // max(1, q.values[:1].size))
        for start in range(0, len(pi), rows):
            ok, block = q.ok[start: start + rows], pi[start: start + rows]
            block[ok] = softmax(q.values[start: start + rows][ok], self.spec.temperature)
        return LatticeTable(pi, q.ok)


def build_lattice(game: Game, spec: GameSpec, starts: FloatArray, depth: int,
                  lattice_depth: int | None = None, backend: str = "auto", keep_w: bool = False,
                  ego_steps: bool = False, progress: Callable[[str, int, int], None] | None = None
                  ) -> LatticeTables:
    """pi^{2,k} for k in K (and all it rests on) on every product state within ``depth`` steps
    of ``starts`` (rows), by player (see the module docstring); the per-player lattices go
    ``lattice_depth`` steps deep (default :func:`default_lattice_depth`: everything valid).
    ``backend``: "auto" / "numba" (the compiled loops) or "numpy" (the references);
    ``keep_w``: keep every W_m table; ``ego_steps``: also R^1 at every entry and the step
    safety on P_depth (what a decision reads there besides pi^{2,k}; time-invariant safety only);
    ``progress(what, done, total)``: called before each part (a model, then the ego's steps).
    ConfigError for a game that is not factored or bad arguments."""
    factored = require_factored(game)
    if not isinstance(spec, GameSpec):
        raise ConfigError("spec", f"must be a GameSpec, got {type(spec).__name__}")
    if not (is_int(depth) and depth >= 0):
        raise ConfigError("depth", f"must be an integer >= 0, got {depth!r}")
    lattice_depth = default_lattice_depth(spec, int(depth)) if lattice_depth is None else lattice_depth
    if not (is_int(lattice_depth) and lattice_depth >= 0):
        raise ConfigError("lattice_depth", f"must be an integer >= 0, got {lattice_depth!r}")
    rows = np.asarray(starts, dtype=np.float64)
    rows = rows.reshape(1, -1) if rows.ndim == 1 else rows
    if rows.ndim != 2 or rows.shape[1] != game.state_dim or len(rows) == 0 or not np.all(np.isfinite(rows)):
        raise ConfigError("starts", f"must be finite rows of {game.state_dim} numbers, got shape {np.shape(starts)}")
    if ego_steps and not game.time_invariant_safety:
        raise ConfigError("ego_steps", f"needs a time-invariant safe set; {type(game).__name__}'s changes with t")
    ego_depth = min(int(depth), int(lattice_depth)) if ego_steps else None
    builder = _Builder(factored, spec, use_compiled(backend), keep_w)
    builder.prepare(rows, int(depth), int(lattice_depth), ego_depth)
    order = sorted(builder.demands, key=lambda key: (key[1], key[0]))
    for done, (player, k) in enumerate(order):
        if progress is not None:
            progress(f"pi^{{{player},{k}}}", done, len(order) + (ego_depth is not None))
        if k == 0:
            builder.level0_table(player)
        else:
            builder.model(player, k)
    if ego_depth is not None and progress is not None:
        progress("ego steps", len(order), len(order) + 1)
    safe = builder.ego_steps(ego_depth) if ego_depth is not None else None
    return LatticeTables(factored, spec, int(depth), builder.lattices, builder.demands,  # type: ignore[arg-type]
                         {key: t for key, t in builder.tables.items() if key[1] > 0}, builder.q,
                         {key[0]: t for key, t in builder.tables.items() if key[1] == 0}, builder.w,
                         builder.rewards, safe, builder.seconds, builder.cpu_seconds, builder.entries)
