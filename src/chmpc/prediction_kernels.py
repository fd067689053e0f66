"""The forward walk of Propositions 1 and 2 as one compiled loop (numba, the ``fast`` extra).

:mod:`chmpc.prediction` walks the tree of (u^1, u^2) branches layer by layer in numpy; at the
sizes of a receding-horizon decision (a few thousand entries) the calls' own overhead is most
of its time. :func:`walk` does the same walk in one call on the memoized one-step data: the
successor ids T(x, u1, u2), the step-safety flags and the rows [reward | survival | pi^{2,k}]
of :meth:`chmpc.levelk.LevelKModels.step_terms_ids`. Data it needs and does not find (states
the graph has not expanded yet) is reported back as ids, the caller computes it and walks
again, so the numbers always come from one complete walk. Duplicates are merged under the same
rule as the numpy walk; sums may be taken in another order (last bits).

Two modes: ``tables`` (every pure sequence, the prefix of each entry kept) and a single rule
Gamma (the ego's action weights folded into the masses).
"""

from __future__ import annotations

import numpy as np

from chmpc.compiled import jit

#: What :func:`walk` reports: everything was there, or some data is missing.
DONE, MISSING = 0, 1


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
         discount: float, gamma: np.ndarray, tables: bool, merge_above: int, merge_last_above: int):
    """(status, missing terms ids, missing successor ids, missing safety ids, value table,
    safety table, value, safety).

    From the entries (sid0, lev0, p0) (all still safe, empty prefix): at each step tau the
    entries' expected reward (Prop. 1) is added, then each entry branches over (u^1, u^2) with
    mass p pi^{2,k}(x, u^2) (times gamma[tau, u^1] for a single rule) to T(x, u^1, u^2), still
    safe while every step stayed in the safe set; at the last step the surviving mass is
    P(safe for all tau) (Prop. 2). ``terms[x, k*w:(k+1)*w]`` is the row of state x at level
    index k (w = 2 a1 + a2), known where ``known[x]``; ``safe[x]`` is -1 where not computed.
    The tables are flat in C order over (U^1)^N; in single-rule mode value and safety are the
    two scalars (the tables empty).
    """
    width = 2 * a1 + a2
    miss_terms = np.empty(0, dtype=np.int64)
    miss_next = np.empty(0, dtype=np.int64)
    miss_safe = np.empty(0, dtype=np.int64)
    n_miss_t, n_miss_n, n_miss_s = 0, 0, 0
    n_states = nxt.shape[0]
    n_seq = a1**horizon if tables else 0
    value_table = np.zeros(n_seq)
    safety_table = np.zeros(n_seq)
    value, safety = 0.0, 0.0
    pre = np.zeros(len(sid0), dtype=np.int64)
    sid, lev = sid0.copy(), lev0.copy()
    alive = np.ones(len(sid0), dtype=np.bool_)
    p = p0.copy()
    for tau in range(horizon):
        lam = discount**tau
        last = tau == horizon - 1
        n_prefix = a1**tau if tables else 1
        step_value = np.zeros(n_prefix * a1 if tables else 1)
        m = len(p)
        ok = np.ones(m, dtype=np.bool_)
        for j in range(m):
            x = sid[j]
            if x >= len(known) or not known[x]:
                miss_terms, n_miss_t = _append(miss_terms, n_miss_t, x)
                ok[j] = False
                continue
            base = lev[j] * width
            if tables:
                row = pre[j] * a1
                for a in range(a1):
                    step_value[row + a] += p[j] * terms[x, base + a]
                if last and alive[j]:
                    for a in range(a1):
                        safety_table[row + a] += p[j] * terms[x, base + a1 + a]
            else:
                r, s = 0.0, 0.0
                for a in range(a1):
                    r += terms[x, base + a] * gamma[tau, a]
                    s += terms[x, base + a1 + a] * gamma[tau, a]
                step_value[0] += p[j] * r
                if last and alive[j]:
                    safety += p[j] * s
        if tables:  # the reward at step tau depends on the first tau + 1 actions only
            stride = a1 ** (horizon - 1 - tau)
            for q in range(n_seq):
                value_table[q] += lam * step_value[q // stride]
        else:
            value += lam * step_value[0]
        if last:
            break
        # the next layer: every (u^1, u^2) branch of every entry
        cap = m * a1 * a2
        c_pre = np.empty(cap, dtype=np.int64)
        c_sid = np.empty(cap, dtype=np.int64)
        c_lev = np.empty(cap, dtype=np.int64)
        c_alive = np.empty(cap, dtype=np.bool_)
        c_p = np.empty(cap)
        n = 0
        for j in range(m):
            if not ok[j]:
                continue
            x = sid[j]
            if x >= len(has_next) or not has_next[x]:
                miss_next, n_miss_n = _append(miss_next, n_miss_n, x)
                continue
            if x >= safe.shape[0] or safe[x, 0, 0] < 0:
                miss_safe, n_miss_s = _append(miss_safe, n_miss_s, x)
                continue
            base = lev[j] * width + 2 * a1
            for a in range(a1):
                if not tables and gamma[tau, a] == 0.0:
                    continue
                for b in range(a2):
                    w = terms[x, base + b] * p[j]
                    if not tables:
                        w = w * gamma[tau, a]
                    if not w > 0.0:
                        continue
                    c_pre[n] = pre[j] * a1 + a if tables else 0
                    c_sid[n] = nxt[x, a, b]
                    c_lev[n] = lev[j]
                    c_alive[n] = alive[j] and safe[x, a, b] == 1
                    c_p[n] = w
                    n += 1
        threshold = merge_above if tau < horizon - 2 else merge_last_above
        if n > threshold:
            pre, sid, lev, alive, p = _merge(c_pre[:n], c_sid[:n], c_lev[:n], c_alive[:n], c_p[:n],
                                             n_prefix * a1 if tables else 1, n_states)
        else:
            pre, sid, lev, alive, p = c_pre[:n], c_sid[:n], c_lev[:n], c_alive[:n], c_p[:n]
    status = DONE if n_miss_t + n_miss_n + n_miss_s == 0 else MISSING
    return (status, miss_terms[:n_miss_t], miss_next[:n_miss_n], miss_safe[:n_miss_s],
            value_table, safety_table, value, safety)


@jit
def _append(buf: np.ndarray, n: int, x: int) -> tuple[np.ndarray, int]:
    """buf[:n] with x appended (the buffer doubled when full)."""
    if n == len(buf):
        bigger = np.empty(max(16, 2 * len(buf)), dtype=np.int64)
        bigger[:n] = buf
        buf = bigger
    buf[n] = x
    return buf, n + 1
