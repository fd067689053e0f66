"""One step of the W recursion (Eq. levelk_policy) over a whole rectangle of the product lattice.

On the product lattice of a factored game (:mod:`chmpc.engine.lattice`) a state is a pair
(e, h) of per-player lattice indices and its successors are (T_1[e, u^1], T_2[h, u^2]). For
player i against the other's policy pi (its own action a, the other's o) one step is

    W_m((e, h), a r) = sum_o pi((e, h), o) [ R^i((e, h), a, o) + lambda W_{m-1}(T((e, h), a, o), r) ],

W_0 = 0, over every (e, h) of the rectangle [0, n_e) x [0, n_h) at once. The terms are summed
exactly as :mod:`chmpc.engine.levelk_kernels` sums them for the memo of
:class:`chmpc.engine.levelk.LevelKModels`: terms with pi = 0 skipped (their successors never
read), o = 0, 1, ... outermost, each as ``p * (r + lambda * w)`` (``p * r`` in the last step),
and the bracket ``r + lambda * w`` itself where a state's is one value over the o taken (the
expectation of a constant, :mod:`~chmpc.engine.levelk_kernels`),
so the compiled loops here give the compiled memo's numbers bit for bit, and the numpy forms
(which gather a block and call :func:`~chmpc.engine.levelk_kernels.step_numpy` /
:func:`~chmpc.engine.levelk_kernels.last_step_numpy` on it, with the memo's array layout) the
numpy memo's.

W_N itself is only needed through Q^i = max over the continuation, and W_{N-1} (the widest
table) only where W_N reads it: :func:`fused_q_table_compiled` computes each W_{N-1} row it
reads on the spot by the same per-state function a stored table uses, so its numbers are those
of :func:`step_q_table_compiled` on a stored W_{N-1}, without holding it.

Validity: a state's W_m is *valid* when the other's policy is valid there and every successor a
taken term reads lies in W_{m-1}'s rectangle and is valid; a successor index of -1 (outside
the lattice) or beyond the rectangle makes the state invalid. Invalid rows are NaN.

Arrays (player i, own action a, the other's o): ``pi`` (P_e, P_h, |U^-i|) and ``pi_ok``
(P_e, P_h) the other's policy on a rectangle containing this one; ``rew_codes`` (R_e, R_h, |U^1|, |U^2|)
codes into ``rew_values`` of R^i indexed [e, h, u^1, u^2] (read where taken:
:class:`~chmpc.engine.reward_codes.RewardCodes`); ``t1`` (n_E, |U^1|), ``t2`` (n_H, |U^2|) the
per-player transitions; ``prev`` (W_e, W_h, width) and ``prev_ok`` W_{m-1} and its validity;
``out`` (n_e, n_h, |U^i| width) and ``ok`` (n_e, n_h) are written.
"""

from __future__ import annotations

import numpy as np

from chmpc.engine import levelk_kernels
from chmpc.engine.backend import jit

#: Floats one numpy block may hold in its widest temporary (as the memo's batches).
_BLOCK_FLOATS = 4_000_000


# -- compiled ---------------------------------------------------------------------------
@jit
def _succ(player: int, e: int, h: int, a: int, o: int, t1: np.ndarray, t2: np.ndarray) -> tuple[int, int]:
    """(e', h') of own action a and the other's o, for player 1 or 2."""
    if player == 1:
        return t1[e, a], t2[h, o]
    return t1[e, o], t2[h, a]


@jit
def _reward(player: int, rew_values: np.ndarray, rew_codes: np.ndarray, e: int, h: int, a: int, o: int) -> float:
    return rew_values[rew_codes[e, h, a, o]] if player == 1 else rew_values[rew_codes[e, h, o, a]]


@jit
def _rewards_flat(player: int, e: int, h: int, pi: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                  a_own: int, f: int) -> bool:
    """Whether R^i((e, h), a, o) equals its value at o = f for every a and taken o > f: a
    bracket one value over the o taken needs it (the cheap test first)."""
    for a in range(a_own):
        r_f = _reward(player, rew_values, rew_codes, e, h, a, f)
        for o in range(f + 1, pi.shape[2]):
            if pi[e, h, o] > 0.0 and _reward(player, rew_values, rew_codes, e, h, a, o) != r_f:
                return False
    return True


@jit
def _last_state(player: int, e: int, h: int, pi: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                buf: np.ndarray) -> None:
    """W_1 at (e, h) into buf (|U^i|): :func:`levelk_kernels.last_step_compiled`'s loop."""
    a_own = buf.shape[0]
    buf[:] = 0.0
    f = levelk_kernels.first_taken(pi[e, h])
    if f < 0:
        return
    if _rewards_flat(player, e, h, pi, rew_values, rew_codes, a_own, f):  # levelk_kernels' rule
        for a in range(a_own):
            buf[a] = _reward(player, rew_values, rew_codes, e, h, a, f)
        return
    for o in range(pi.shape[2]):
        p = pi[e, h, o]
        if p > 0.0:
            for a in range(a_own):
                buf[a] += p * _reward(player, rew_values, rew_codes, e, h, a, o)


@jit
def _step_state(player: int, e: int, h: int, pi: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                t1: np.ndarray, t2: np.ndarray,
                prev: np.ndarray, prev_ok: np.ndarray, lam: float, buf: np.ndarray) -> bool:
    """W_m at (e, h) from W_{m-1} into buf (|U^i| width): :func:`levelk_kernels.step_compiled`'s
    numbers; False (buf unfinished) as soon as a taken term's successor is missing or invalid.
    Where the rewards are one value over the o taken, one pass checks the successors and
    whether the whole bracket is (buf holds it: the rule on the expectation of a constant); the
    weighted sum otherwise."""
    width = prev.shape[2]
    a_own = buf.shape[0] // width
    f = levelk_kernels.first_taken(pi[e, h])
    if f < 0:
        buf[:] = 0.0
        return True
    if _rewards_flat(player, e, h, pi, rew_values, rew_codes, a_own, f):
        flat = True
        for o in range(f, pi.shape[2]):
            if pi[e, h, o] > 0.0:
                for a in range(a_own):
                    e2, h2 = _succ(player, e, h, a, o, t1, t2)
                    if e2 < 0 or h2 < 0 or e2 >= prev.shape[0] or h2 >= prev.shape[1] or not prev_ok[e2, h2]:
                        return False
                    r = _reward(player, rew_values, rew_codes, e, h, a, o)
                    base = a * width
                    if o == f:
                        for c in range(width):
                            buf[base + c] = r + lam * prev[e2, h2, c]
                    elif flat:
                        bad = 0
                        for c in range(width):  # branch-free: it vectorizes
                            bad += r + lam * prev[e2, h2, c] != buf[base + c]
                        flat = bad == 0
        if flat:
            return True
    buf[:] = 0.0
    for o in range(f, pi.shape[2]):
        p = pi[e, h, o]
        if p > 0.0:
            for a in range(a_own):
                r = _reward(player, rew_values, rew_codes, e, h, a, o)
                e2, h2 = _succ(player, e, h, a, o, t1, t2)
                if e2 < 0 or h2 < 0 or e2 >= prev.shape[0] or h2 >= prev.shape[1] or not prev_ok[e2, h2]:
                    return False
                base = a * width
                for c in range(width):
                    buf[base + c] += p * (r + lam * prev[e2, h2, c])
    return True


@jit
def last_table_compiled(player: int, pi: np.ndarray, pi_ok: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                        out: np.ndarray, ok: np.ndarray) -> None:
    """W_1 on the rectangle of ``out``."""
    buf = np.empty(out.shape[2])
    for e in range(out.shape[0]):
        for h in range(out.shape[1]):
            ok[e, h] = pi_ok[e, h]
            if pi_ok[e, h]:
                _last_state(player, e, h, pi, rew_values, rew_codes, buf)
                out[e, h, :] = buf
            else:
                out[e, h, :] = np.nan


@jit
def step_table_compiled(player: int, pi: np.ndarray, pi_ok: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                        t1: np.ndarray,
                        t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, lam: float,
                        out: np.ndarray, ok: np.ndarray) -> None:
    """W_m from W_{m-1} on the rectangle of ``out``."""
    buf = np.empty(out.shape[2])
    for e in range(out.shape[0]):
        for h in range(out.shape[1]):
            good = pi_ok[e, h] and _step_state(player, e, h, pi, rew_values, rew_codes, t1, t2, prev, prev_ok, lam, buf)
            ok[e, h] = good
            if good:
                out[e, h, :] = buf
            else:
                out[e, h, :] = np.nan


@jit
def _store_q_row(good: bool, buf: np.ndarray, width: int, q: np.ndarray, e: int, h: int) -> None:
    """q[e, h, a] = max over the continuations c of W_N((e, h), a c) = buf[a * width + c]
    (NaN where the state is not ``good``)."""
    for a in range(q.shape[2]):
        if good:
            best = buf[a * width]
            for c in range(1, width):
                best = max(best, buf[a * width + c])
            q[e, h, a] = best
        else:
            q[e, h, a] = np.nan


@jit
def step_q_table_compiled(player: int, pi: np.ndarray, pi_ok: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                          t1: np.ndarray,
                          t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, lam: float,
                          q: np.ndarray, ok: np.ndarray) -> None:
    """Q((e, h), a) = max_r W_N((e, h), a r) from W_{N-1}, on the rectangle of ``q``
    (|U^i| wide): the W_N rows are never stored."""
    a_own = q.shape[2]
    width = prev.shape[2]
    buf = np.empty(a_own * width)
    for e in range(q.shape[0]):
        for h in range(q.shape[1]):
            good = pi_ok[e, h] and _step_state(player, e, h, pi, rew_values, rew_codes, t1, t2, prev, prev_ok, lam, buf)
            ok[e, h] = good
            _store_q_row(good, buf, width, q, e, h)


@jit
def _fused_state(player: int, e: int, h: int, pi: np.ndarray, pi_ok: np.ndarray,
                 rew_values: np.ndarray, rew_codes: np.ndarray,
                 t1: np.ndarray,
                 t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, mid_ne: int, mid_nh: int,
                 mid_last: bool, lam: float, inner: np.ndarray, buf: np.ndarray) -> bool:
    """W_m at (e, h) into buf with each W_{m-1} row it reads computed on the spot into
    ``inner`` (|U^-i| |U^i|, width: row o |U^i| + a; by :func:`_last_state` when m = 2,
    ``mid_last``, else by :func:`_step_state` from W_{m-2} = ``prev``):
    the numbers of :func:`_step_state` on a stored W_{m-1} of rectangle [0, mid_ne) x [0, mid_nh)."""
    width = inner.shape[1]
    a_own = buf.shape[0] // width
    f = levelk_kernels.first_taken(pi[e, h])
    if f < 0:
        buf[:] = 0.0
        return True
    for o in range(f, pi.shape[2]):
        if pi[e, h, o] > 0.0:
            for a in range(a_own):
                e2, h2 = _succ(player, e, h, a, o, t1, t2)
                if e2 < 0 or h2 < 0 or e2 >= mid_ne or h2 >= mid_nh or not pi_ok[e2, h2]:
                    return False
                row = inner[o * a_own + a]
                if mid_last:
                    _last_state(player, e2, h2, pi, rew_values, rew_codes, row)
                elif not _step_state(player, e2, h2, pi, rew_values, rew_codes, t1, t2, prev, prev_ok, lam, row):
                    return False
    if _rewards_flat(player, e, h, pi, rew_values, rew_codes, a_own, f) and \
            _inner_rows_flat(player, e, h, pi, rew_values, rew_codes, a_own, f, lam, inner):
        for a in range(a_own):  # the expectation of a constant (levelk_kernels' rule)
            r = _reward(player, rew_values, rew_codes, e, h, a, f)
            row = inner[f * a_own + a]
            for c in range(width):
                buf[a * width + c] = r + lam * row[c]
        return True
    buf[:] = 0.0
    for o in range(f, pi.shape[2]):
        p = pi[e, h, o]
        if p > 0.0:
            for a in range(a_own):
                r = _reward(player, rew_values, rew_codes, e, h, a, o)
                row = inner[o * a_own + a]
                base = a * width
                for c in range(width):
                    buf[base + c] += p * (r + lam * row[c])
    return True


@jit
def _inner_rows_flat(player: int, e: int, h: int, pi: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                     a_own: int, f: int, lam: float, inner: np.ndarray) -> bool:
    """Whether r + lambda inner[o |U^i| + a] equals its value at o = f for every a and taken
    o > f, R^i being one value over the o taken (:func:`_rewards_flat`): the fused step's test
    of the rule on the expectation of a constant."""
    for a in range(a_own):
        r = _reward(player, rew_values, rew_codes, e, h, a, f)  # the same bits at every o taken
        row_f = inner[f * a_own + a]
        for o in range(f + 1, pi.shape[2]):
            if pi[e, h, o] > 0.0:
                row = inner[o * a_own + a]
                bad = 0
                for c in range(row.shape[0]):  # branch-free: it vectorizes
                    bad += r + lam * row[c] != r + lam * row_f[c]
                if bad:
                    return False
    return True


@jit
def fused_q_table_compiled(player: int, pi: np.ndarray, pi_ok: np.ndarray,
                           rew_values: np.ndarray, rew_codes: np.ndarray,
                           t1: np.ndarray,
                           t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, mid_ne: int, mid_nh: int,
                           mid_width: int, mid_last: bool, lam: float, q: np.ndarray, ok: np.ndarray) -> None:
    """:func:`step_q_table_compiled` without a stored W_{N-1} (``mid_width`` = |U^i|^(N-1) wide,
    on [0, mid_ne) x [0, mid_nh)): each row it reads is computed where it is read, from
    W_{N-2} = ``prev`` (or, for N = 2, ``mid_last``, from the rewards), so the widest table is
    never held."""
    a_own = q.shape[2]
    inner = np.empty((pi.shape[2] * a_own, mid_width))
    buf = np.empty(a_own * mid_width)
    for e in range(q.shape[0]):
        for h in range(q.shape[1]):
            good = pi_ok[e, h] and _fused_state(player, e, h, pi, pi_ok, rew_values, rew_codes, t1, t2, prev, prev_ok,
                                                mid_ne, mid_nh, mid_last, lam, inner, buf)
            ok[e, h] = good
            _store_q_row(good, buf, mid_width, q, e, h)


@jit
def needed_entries_compiled(player: int, pi: np.ndarray, pi_ok: np.ndarray, codes: np.ndarray, e0: int, e1: int,
                            nh: int, every: bool) -> np.ndarray:
    """The reward entries (e, h, u^1, u^2) of [e0, e1) x [0, nh) not known yet (code 0 in
    ``codes``, a :class:`~chmpc.engine.reward_codes.RewardCodes`' codes) where the
    other player's policy ``pi`` is valid and takes its action with positive probability
    (``every``: all entries), as flat indices into ``codes`` (C order, ascending):
    :func:`needed_entries_numpy`'s, without its masks."""
    n_h, a1, a2 = codes.shape[1], codes.shape[2], codes.shape[3]
    flat = codes.reshape(-1)
    out = np.empty(0, dtype=np.int64)
    for fill in range(2):  # count, then write
        n = 0
        for e in range(e0, e1):
            for h in range(nh):
                if not every and not pi_ok[e, h]:
                    continue
                base = (e * n_h + h) * a1
                for u1 in range(a1):
                    if not every and player == 2 and not pi[e, h, u1] > 0.0:
                        continue
                    row = (base + u1) * a2
                    for u2 in range(a2):
                        if flat[row + u2] != 0 or (not every and player == 1 and not pi[e, h, u2] > 0.0):
                            continue
                        if fill:
                            out[n] = row + u2
                        n += 1
        if not fill:
            out = np.empty(n, dtype=np.int64)
    return out


@jit
def keyed_rows_compiled(grid: np.ndarray, key_e: np.ndarray, key_h: np.ndarray, ok: np.ndarray,
                        out: np.ndarray) -> None:
    """out[e, h] = grid[key_e[e], key_h[h]] where ``ok``, NaN elsewhere: a table read per key
    (:func:`keyed_rows_numpy`'s rows, in one pass)."""
    for e in range(out.shape[0]):
        ke = key_e[e]
        for h in range(out.shape[1]):
            if ok[e, h]:
                kh = key_h[h]
                for c in range(out.shape[2]):
                    out[e, h, c] = grid[ke, kh, c]
            else:
                for c in range(out.shape[2]):
                    out[e, h, c] = np.nan


def keyed_rows_numpy(grid: np.ndarray, key_e: np.ndarray, key_h: np.ndarray, ok: np.ndarray,
                     out: np.ndarray) -> None:
    """The reference of :func:`keyed_rows_compiled`: two gathers and a mask."""
    out[...] = grid[key_e][:, key_h]
    out[~ok] = np.nan


def needed_entries_numpy(player: int, pi: np.ndarray, pi_ok: np.ndarray, codes: np.ndarray, e0: int, e1: int,
                         nh: int, every: bool) -> np.ndarray:
    """The reference of :func:`needed_entries_compiled`: np.nonzero of the masks, as flat indices."""
    if every:
        need = np.ones(codes[e0:e1, :nh].shape, dtype=np.bool_)
    else:
        taken = pi_ok[e0:e1, :nh, None] & (pi[e0:e1, :nh] > 0.0)
        need = taken[:, :, None, :] if player == 1 else taken[:, :, :, None]
    ei, hi, u1, u2 = np.nonzero(need & (codes[e0:e1, :nh] == 0))
    return np.ravel_multi_index((ei + e0, hi, u1, u2), codes.shape)


# -- numpy references -------------------------------------------------------------------
def _blocks(n_e: int, n_h: int, per_state: int):
    """(e, h) index arrays of the rectangle, e-major, in blocks of at most _BLOCK_FLOATS / per_state."""
    step = max(1, _BLOCK_FLOATS // max(1, per_state))
    for start in range(0, n_e * n_h, step):
        e, h = np.divmod(np.arange(start, min(start + step, n_e * n_h)), n_h)
        yield e, h


def _block_terms(player: int, e: np.ndarray, h: np.ndarray, pi: np.ndarray,
                 rew_values: np.ndarray, rew_codes: np.ndarray):
    """The other's policy (n, |U^-i|) and R^i as the memo passes them: [state, own, other],
    for player 2 the transposed view of the (n, |U^1|, |U^2|) block."""
    block = rew_values[rew_codes[e, h]]
    return np.ascontiguousarray(pi[e, h]), (block if player == 1 else block.transpose(0, 2, 1))


def _block_successors(player: int, e: np.ndarray, h: np.ndarray, t1: np.ndarray, t2: np.ndarray,
                      shape: tuple[int, int], a_own: int, a_oth: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices e' W_h + h' into W_{m-1}'s rectangle (0 where outside) and whether inside,
    each (n, |U^i|, |U^-i|)."""
    if player == 1:
        e2, h2 = t1[e][:, :, None], t2[h][:, None, :]
    else:
        e2, h2 = t1[e][:, None, :], t2[h][:, :, None]
    e2, h2 = np.broadcast_arrays(e2, h2)
    inside = (e2 >= 0) & (h2 >= 0) & (e2 < shape[0]) & (h2 < shape[1])
    return np.where(inside, e2 * shape[1] + h2, 0), inside


def last_table_numpy(player: int, pi: np.ndarray, pi_ok: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                     out: np.ndarray, ok: np.ndarray) -> None:
    """:func:`last_table_compiled` by :func:`levelk_kernels.last_step_numpy` on blocks."""
    n_e, n_h, a_own = out.shape
    for e, h in _blocks(n_e, n_h, a_own * pi.shape[2]):
        p, r = _block_terms(player, e, h, pi, rew_values, rew_codes)
        good = pi_ok[e, h]
        rows = levelk_kernels.last_step_numpy(p, r)
        rows[~good] = np.nan
        out[e, h] = rows
        ok[e, h] = good


def _step_core(p: np.ndarray, r: np.ndarray, nxt: np.ndarray, inside: np.ndarray, pi_good: np.ndarray,
               prev_rows: np.ndarray, prev_good: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """W_m rows of a block by :func:`levelk_kernels.step_numpy` (``nxt`` indexing ``prev_rows``
    where ``inside``), NaN where invalid, and their validity."""
    taken = np.broadcast_to(p[:, None, :] > 0.0, nxt.shape)
    reads_ok = inside & prev_good[nxt]
    good = pi_good & (reads_ok | ~taken).all(axis=(1, 2))
    rows = levelk_kernels.step_numpy(p, r, nxt, prev_rows, lam)
    rows[~good] = np.nan
    return rows, good


def _step_rows(player: int, e: np.ndarray, h: np.ndarray, pi: np.ndarray, pi_ok: np.ndarray,
               rew_values: np.ndarray, rew_codes: np.ndarray,
               t1: np.ndarray, t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, lam: float,
               a_own: int) -> tuple[np.ndarray, np.ndarray]:
    """W_m rows (n, |U^i| width) of a block from the stored W_{m-1}, NaN where invalid, and their validity."""
    p, r = _block_terms(player, e, h, pi, rew_values, rew_codes)
    nxt, inside = _block_successors(player, e, h, t1, t2, prev.shape[:2], a_own, pi.shape[2])
    return _step_core(p, r, nxt, inside, pi_ok[e, h], prev.reshape(-1, prev.shape[2]), prev_ok.reshape(-1), lam)


def step_table_numpy(player: int, pi: np.ndarray, pi_ok: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                     t1: np.ndarray,
                     t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, lam: float,
                     out: np.ndarray, ok: np.ndarray) -> None:
    """:func:`step_table_compiled` by :func:`levelk_kernels.step_numpy` on blocks."""
    n_e, n_h, width_out = out.shape
    a_own = width_out // prev.shape[2]
    for e, h in _blocks(n_e, n_h, width_out * pi.shape[2]):
        out[e, h], ok[e, h] = _step_rows(player, e, h, pi, pi_ok, rew_values, rew_codes,
                                         t1, t2, prev, prev_ok, lam, a_own)


def step_q_table_numpy(player: int, pi: np.ndarray, pi_ok: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                       t1: np.ndarray,
                       t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, lam: float,
                       q: np.ndarray, ok: np.ndarray) -> None:
    """:func:`step_q_table_compiled`: the W_N rows of a block, then the memo's reshape-max."""
    n_e, n_h, a_own = q.shape
    for e, h in _blocks(n_e, n_h, a_own * prev.shape[2] * pi.shape[2]):
        rows, good = _step_rows(player, e, h, pi, pi_ok, rew_values, rew_codes, t1, t2, prev, prev_ok, lam, a_own)
        q[e, h], ok[e, h] = rows.reshape(len(rows), a_own, -1).max(axis=2), good


def fused_q_table_numpy(player: int, pi: np.ndarray, pi_ok: np.ndarray, rew_values: np.ndarray, rew_codes: np.ndarray,
                        t1: np.ndarray,
                        t2: np.ndarray, prev: np.ndarray, prev_ok: np.ndarray, mid_ne: int, mid_nh: int,
                        mid_width: int, mid_last: bool, lam: float, q: np.ndarray, ok: np.ndarray) -> None:
    """:func:`fused_q_table_compiled` on blocks: the W_{N-1} rows of each block's distinct
    successors computed first (by the numpy steps), then the block's W_N rows and their max."""
    n_e, n_h, a_own = q.shape
    for e, h in _blocks(n_e, n_h, a_own * mid_width * pi.shape[2]):
        p, r = _block_terms(player, e, h, pi, rew_values, rew_codes)
        nxt, inside = _block_successors(player, e, h, t1, t2, (mid_ne, mid_nh), a_own, pi.shape[2])
        need = np.unique(nxt[inside & (p[:, None, :] > 0.0)])
        if len(need) == 0:  # nothing read: one row stands in (state 0, never weighed)
            need = np.zeros(1, dtype=np.int64)
        me, mh = np.divmod(need, mid_nh)
        if mid_last:  # N = 2: W_1 from the rewards
            mp, mr = _block_terms(player, me, mh, pi, rew_values, rew_codes)
            mid_rows, mid_good = levelk_kernels.last_step_numpy(mp, mr), pi_ok[me, mh]
        else:
            mid_rows, mid_good = _step_rows(player, me, mh, pi, pi_ok, rew_values, rew_codes,
                                            t1, t2, prev, prev_ok, lam, a_own)
        compact = np.minimum(np.searchsorted(need, nxt), len(need) - 1)
        found = inside & (need[compact] == nxt)  # every successor a taken term reads is found
        rows, good = _step_core(p, r, np.where(found, compact, 0), found, pi_ok[e, h], mid_rows, mid_good, lam)
        q[e, h], ok[e, h] = rows.reshape(len(rows), a_own, -1).max(axis=2), good
