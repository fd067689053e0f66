"""The forward walk of Propositions 1 and 2 as one compiled loop (numba, the ``fast`` extra),
driven by :mod:`chmpc.engine.prediction.numba_walk`.

:mod:`chmpc.engine.prediction.numpy_walk` walks the tree of (u^1, u^2) branches layer by layer in
numpy; at the sizes of a receding-horizon decision (a few thousand entries) the calls' own
overhead is most of its time. :func:`walk` does the same walk in one call on the memoized
one-step data: the successor ids T(x, u1, u2), the step-safety flags and the rows
[reward | survival | pi^{2,k}] of :meth:`chmpc.engine.levelk.LevelKModels.step_terms_ids`. Data it
needs and does not find (states the graph has not expanded yet) is reported back as ids, the
caller computes it and walks again, so the numbers always come from one complete walk.
Duplicates are merged under the same rule as the numpy walk; sums may be taken in another order
(last bits).

Two modes: ``tables`` (every pure sequence, the prefix of each entry kept) and a single rule
Gamma (the ego's action weights folded into the masses).
"""

from __future__ import annotations

import numpy as np

from chmpc.engine.backend import jit

#: Kinds of missing one-step data :func:`walk` reports, as 3 id + kind.
TERMS, SUCCESSORS, SAFETY = 0, 1, 2


@jit
def _merge(pre: np.ndarray, sid: np.ndarray, lev: np.ndarray, alive: np.ndarray, p: np.ndarray,
           n_prefix: int, n_states: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The entries summed over duplicates of (prefix, state, level, alive), in key order."""
    key = ((lev * n_prefix + pre) * n_states + sid) * 2 + alive.astype(np.int64)
    order = np.argsort(key, kind="mergesort")
    m = 0
    out_key = np.empty(len(key), dtype=np.int64)
    out_p = np.empty(len(key))
    for j in order:
        if m > 0 and key[j] == out_key[m - 1]:
            out_p[m - 1] += p[j]
        else:
            out_key[m] = key[j]
            out_p[m] = p[j]
            m += 1
    out_key, out_p = out_key[:m], out_p[:m]
    alive_u = (out_key % 2) == 1
    rest = out_key // 2
    sid_u = rest % n_states
    rest = rest // n_states
    return rest % n_prefix, sid_u, rest // n_prefix, alive_u, out_p


@jit
def walk(sid0: np.ndarray, lev0: np.ndarray, p0: np.ndarray, nxt: np.ndarray, has_next: np.ndarray,
         safe: np.ndarray, terms: np.ndarray, known: np.ndarray, a1: int, a2: int, horizon: int,
         discount: float, gamma: np.ndarray, tables: bool,
         merge_above: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(missing, value, safety): the value and safety tables over (U^1)^N, flat in C order
    (in single-rule mode, arrays of one number), complete when ``missing`` is empty; else
    missing holds 3 id + kind (:data:`TERMS`, :data:`SUCCESSORS`, :data:`SAFETY`) for the data
    the walk needed and did not find.

    From the entries (sid0, lev0, p0) (all still safe, empty prefix): at each step tau the
    entries' expected reward (Prop. 1) is added, then each entry branches over (u^1, u^2) with
    mass p pi^{2,k}(x, u^2) (times gamma[tau, u^1] for a single rule) to T(x, u^1, u^2), still
    safe while every step stayed in the safe set; at the last step the surviving mass times the
    chance that step stays safe is P(safe for all tau) (Prop. 2). The last layer is never built:
    the layer before it adds its children's terms directly. ``terms[x, k*w:(k+1)*w]`` is the
    row of state x at level index k (w = 2 a1 + a2), known where ``known[x]``; ``safe[x]`` is -1
    where not computed.
    """
    miss = np.empty(16, dtype=np.int64)
    n_miss = 0
    n_seq = a1**horizon if tables else 1
    value = np.zeros(n_seq)
    safety = np.zeros(n_seq)
    pre = np.zeros(len(sid0), dtype=np.int64)
    sid, lev, p = sid0.copy(), lev0.copy(), p0.copy()
    alive = np.ones(len(sid0), dtype=np.bool_)
    for tau in range(horizon):
        ok, miss, n_miss = _add_step(value, safety, pre, sid, lev, alive, p, terms, known, a1, a2,
                                     horizon, tau, discount, gamma, tables, miss, n_miss)
        if tau == horizon - 1:
            break
        if tau == horizon - 2:
            miss, n_miss = _add_last_step(value, safety, pre, sid, lev, alive, p, ok, nxt, has_next, safe,
                                          terms, known, a1, a2, horizon, discount, gamma, tables, miss, n_miss)
            break
        pre, sid, lev, alive, p, miss, n_miss = _branch(pre, sid, lev, alive, p, ok, nxt, has_next, safe,
                                                        terms, a1, a2, tau, gamma, tables, merge_above,
                                                        miss, n_miss)
    return miss[:n_miss], value, safety


@jit
def _known(known: np.ndarray, x: int) -> bool:
    return x < len(known) and known[x]


@jit
def _add_step(value: np.ndarray, safety: np.ndarray, pre: np.ndarray, sid: np.ndarray, lev: np.ndarray,
              alive: np.ndarray, p: np.ndarray, terms: np.ndarray, known: np.ndarray, a1: int, a2: int,
              horizon: int, tau: int, discount: float, gamma: np.ndarray, tables: bool, miss: np.ndarray,
              n_miss: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Add lambda^tau E[R^1 at step tau] of the entries (and, at the last step, their chance
    of staying safe) to the tables; which entries had their terms."""
    width = 2 * a1 + a2
    stride = a1 ** (horizon - 1 - tau) if tables else 1  # the reward depends on the first tau + 1 actions
    lam = discount**tau
    step = np.zeros(a1 ** (tau + 1) if tables else 1)
    ok = np.ones(len(p), dtype=np.bool_)
    last = tau == horizon - 1
    for j in range(len(p)):
        x = sid[j]
        if not _known(known, x):
            miss, n_miss = _append(miss, n_miss, 3 * x + TERMS)
            ok[j] = False
            continue
        base = lev[j] * width
        for a in range(a1):
            w = p[j] if tables else p[j] * gamma[tau, a]
            slot = pre[j] * a1 + a if tables else 0
            step[slot] += w * terms[x, base + a]
            if last and alive[j]:
                safety[slot] += w * terms[x, base + a1 + a]
    for q in range(len(value)):
        value[q] += lam * step[q // stride]
    return ok, miss, n_miss


@jit
def _add_last_step(value: np.ndarray, safety: np.ndarray, pre: np.ndarray, sid: np.ndarray, lev: np.ndarray,
                   alive: np.ndarray, p: np.ndarray, ok: np.ndarray, nxt: np.ndarray, has_next: np.ndarray,
                   safe: np.ndarray, terms: np.ndarray, known: np.ndarray, a1: int, a2: int, horizon: int,
                   discount: float, gamma: np.ndarray, tables: bool, miss: np.ndarray,
                   n_miss: int) -> tuple[np.ndarray, int]:
    """Step N-1 from the entries of step N-2: each branch's child adds its expected reward
    and, if still safe, its chance of staying safe, without being stored."""
    width = 2 * a1 + a2
    tau = horizon - 2
    lam = discount ** (horizon - 1)
    can, miss, n_miss = _expandable(sid, ok, has_next, safe, miss, n_miss)
    for j in range(len(p)):
        if not can[j]:
            continue
        x = sid[j]
        base = lev[j] * width
        for a in range(a1):
            ga = 1.0 if tables else gamma[tau, a]
            if ga == 0.0:
                continue
            for b in range(a2):
                w = terms[x, base + 2 * a1 + b] * p[j] * ga
                if not w > 0.0:
                    continue
                y = nxt[x, a, b]
                if not _known(known, y):
                    miss, n_miss = _append(miss, n_miss, 3 * y + TERMS)
                    continue
                stays = alive[j] and safe[x, a, b] == 1
                for c in range(a1):
                    wc = w if tables else w * gamma[tau + 1, c]
                    slot = (pre[j] * a1 + a) * a1 + c if tables else 0
                    value[slot] += lam * wc * terms[y, base + c]
                    if stays:
                        safety[slot] += wc * terms[y, base + a1 + c]
    return miss, n_miss


@jit
def _expandable(sid: np.ndarray, ok: np.ndarray, has_next: np.ndarray, safe: np.ndarray, miss: np.ndarray,
                n_miss: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Which entries can branch: their terms, successors and step safety are known (the
    missing ones recorded)."""
    can = ok.copy()
    for j in range(len(sid)):
        x = sid[j]
        if not can[j]:
            continue
        if x >= len(has_next) or not has_next[x]:
            miss, n_miss = _append(miss, n_miss, 3 * x + SUCCESSORS)
            can[j] = False
        elif x >= safe.shape[0] or safe[x, 0, 0] < 0:
            miss, n_miss = _append(miss, n_miss, 3 * x + SAFETY)
            can[j] = False
    return can, miss, n_miss


@jit
def _branch(pre: np.ndarray, sid: np.ndarray, lev: np.ndarray, alive: np.ndarray, p: np.ndarray, ok: np.ndarray,
            nxt: np.ndarray, has_next: np.ndarray, safe: np.ndarray, terms: np.ndarray, a1: int, a2: int,
            tau: int, gamma: np.ndarray, tables: bool, merge_above: int, miss: np.ndarray, n_miss: int):
    """The next layer: every (u^1, u^2) branch of every entry, merged above ``merge_above`` entries."""
    width = 2 * a1 + a2
    cap = len(p) * a1 * a2
    c_pre = np.empty(cap, dtype=np.int64)
    c_sid = np.empty(cap, dtype=np.int64)
    c_lev = np.empty(cap, dtype=np.int64)
    c_alive = np.empty(cap, dtype=np.bool_)
    c_p = np.empty(cap)
    n = 0
    can, miss, n_miss = _expandable(sid, ok, has_next, safe, miss, n_miss)
    for j in range(len(p)):
        if not can[j]:
            continue
        x = sid[j]
        base = lev[j] * width + 2 * a1
        for a in range(a1):
            ga = 1.0 if tables else gamma[tau, a]
            if ga == 0.0:
                continue
            for b in range(a2):
                w = terms[x, base + b] * p[j] * ga
                if not w > 0.0:
                    continue
                c_pre[n] = pre[j] * a1 + a if tables else 0
                c_sid[n] = nxt[x, a, b]
                c_lev[n] = lev[j]
                c_alive[n] = alive[j] and safe[x, a, b] == 1
                c_p[n] = w
                n += 1
    if n > merge_above:
        n_prefix = a1 ** (tau + 1) if tables else 1
        merged = _merge(c_pre[:n], c_sid[:n], c_lev[:n], c_alive[:n], c_p[:n], n_prefix, nxt.shape[0])
        return merged[0], merged[1], merged[2], merged[3], merged[4], miss, n_miss
    return c_pre[:n], c_sid[:n], c_lev[:n], c_alive[:n], c_p[:n], miss, n_miss


@jit
def _append(buf: np.ndarray, n: int, x: int) -> tuple[np.ndarray, int]:
    """buf[:n] with x appended (the buffer doubled when full)."""
    if n == len(buf):
        bigger = np.empty(2 * len(buf), dtype=np.int64)
        bigger[:n] = buf
        buf = bigger
    buf[n] = x
    return buf, n + 1
