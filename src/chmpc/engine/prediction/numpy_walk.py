"""The forward walk of Propositions 1 and 2 in numpy, layer by layer: the reference, and the
walk of games whose safe sets change with t. :mod:`chmpc.engine.prediction.numba_walk` has the
same entry, :func:`walk`, for the compiled loop.

Each layer is a sparse distribution (:class:`chmpc.engine.prediction.entries.Entries`); every
entry branches over (u^1, u^2) to T(x, u^1, u^2) with mass p pi^{2,sigma}(x, u^2) (times
gamma_tau(u^1) for a single rule), still safe while every step stayed in the safe set, and
duplicates are merged above :func:`chmpc.engine.prediction.entries.merge_above` entries. The last
step is read off the one-step terms instead of being expanded.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.game import FloatArray, IntArray
from chmpc.engine.levelk import LevelKModels
from chmpc.engine.prediction.entries import Entries, merge_above

#: The ``backend`` string of this walk.
NAME = "numpy"


def walk(models: LevelKModels, start: Entries, t: int,
         gamma: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """(value, safety) from the entries ``start`` at time t: of the rule ``gamma`` (N, |U^1|) as
    arrays of one number, or with ``gamma`` None of every pure ego sequence, flat in C order
    (|U^1|^N numbers)."""
    if gamma is None:
        return _tables_walk(models, start, t)
    return _rule_walk(models, start, t, gamma)


def _rule_walk(models: LevelKModels, e: Entries, t: int, gamma: FloatArray) -> tuple[FloatArray, FloatArray]:
    """value(Gamma) (Prop. 1) and safety(Gamma) (Prop. 2), the ego's weights folded into the masses."""
    n_h, lam = models.spec.horizon, models.spec.discount
    value = 0.0
    for tau in range(n_h):
        rew, survive, pi2 = _step_terms(models, e, t + tau)
        value += lam**tau * float(e.p @ (rew @ gamma[tau]))
        if tau == n_h - 1:
            return np.array([value]), np.array([float((e.p * e.alive) @ (survive @ gamma[tau]))])
        e = _branch(models, e, pi2, t + tau, gamma[tau], merge_above(tau, n_h))
    raise AssertionError("unreachable")


def _tables_walk(models: LevelKModels, e: Entries, t: int) -> tuple[FloatArray, FloatArray]:
    """value and safety of every pure sequence, each entry keeping its prefix of ego actions."""
    n_h, lam = models.spec.horizon, models.spec.discount
    a1 = models.graph.n_actions[0]
    value = np.zeros((a1,) * n_h)
    for tau in range(n_h):
        rew, survive, pi2 = _step_terms(models, e, t + tau)
        n_prefix = a1**tau
        # reward at step tau, indexed by the prefix of length tau + 1
        step_value = _sum_by_prefix(e.prefix, e.p[:, None] * rew, n_prefix)
        value += lam**tau * step_value.reshape((a1,) * (tau + 1) + (1,) * (n_h - tau - 1))
        if tau == n_h - 1:
            safety = _sum_by_prefix(e.prefix, (e.p * e.alive)[:, None] * survive, n_prefix)
            return value.ravel(), safety.ravel()
        e = _branch(models, e, pi2, t + tau, None, merge_above(tau, n_h))
    raise AssertionError("unreachable")


def survival_walk(models: LevelKModels, e: Entries, t: int) -> tuple[FloatArray, ...]:
    """P(safe at steps 1..k) of every pure ego prefix of length k, for k = 1..N (Prop. 2 cut
    at step k): the k-th array flat in C order (|U^1|^k numbers). The walk of
    :func:`_tables_walk`, read at every step; its last array is that walk's safety."""
    n_h = models.spec.horizon
    a1 = models.graph.n_actions[0]
    out = []
    for tau in range(n_h):
        _, survive, pi2 = _step_terms(models, e, t + tau)
        out.append(_sum_by_prefix(e.prefix, (e.p * e.alive)[:, None] * survive, a1**tau).ravel())
        if tau < n_h - 1:
            e = _branch(models, e, pi2, t + tau, None, merge_above(tau, n_h))
    return tuple(out)


def _step_terms(models: LevelKModels, e: Entries, t: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per entry: the expected one-step reward and the chance the step stays safe, per ego
    action, and pi^{2,sigma}(x, .), each against the entry's own level."""
    a1 = models.graph.n_actions[0]
    terms = models.step_terms_ids(e.levels, e.sid, e.lev, t)
    return terms[:, :a1], terms[:, a1:2 * a1], terms[:, 2 * a1:]


def _keep(prefix: IntArray, sid: IntArray, lev: IntArray, alive: np.ndarray, p: FloatArray,
          levels: tuple[int, ...], n_states: int, threshold: int) -> Entries:
    """The entries of positive mass, summed over duplicates of (prefix, state, level, alive)
    when there are more than ``threshold``."""
    keep = p > 0.0
    if not keep.all():
        prefix, sid, lev, alive, p = prefix[keep], sid[keep], lev[keep], alive[keep], p[keep]
    if len(p) <= threshold:
        return Entries(prefix, sid, lev, alive, p, levels)
    n_prefix = int(prefix.max()) + 1 if len(prefix) else 1
    key = ((lev * n_prefix + prefix) * n_states + sid) * 2 + alive
    uniq, inv = np.unique(key, return_inverse=True)
    mass = np.bincount(inv.ravel(), weights=p, minlength=len(uniq))
    alive_u = (uniq % 2).astype(np.bool_)
    rest = uniq // 2
    sid_u = rest % n_states
    rest //= n_states
    return Entries(rest % n_prefix, sid_u, rest // n_prefix, alive_u, mass, levels)


def _branch(models: LevelKModels, e: Entries, pi2: FloatArray, t: int, ego_weight: FloatArray | None,
            threshold: int) -> Entries:
    """The next distribution: every (u^1, u^2) branch; prefixes extended unless ego_weight given."""
    graph = models.graph
    nxt = graph.successors(e.sid)
    safe = graph.step_safe(e.sid, t)
    a1 = nxt.shape[1]
    w = pi2[:, None, :] * e.p[:, None, None]
    if ego_weight is None:
        prefix = e.prefix[:, None, None] * a1 + np.arange(a1)[None, :, None]
    else:
        w = w * ego_weight[None, :, None]
        prefix = e.prefix[:, None, None]
    shape = nxt.shape
    return _keep(np.broadcast_to(prefix, shape).ravel(), nxt.ravel(),
                 np.broadcast_to(e.lev[:, None, None], shape).ravel(),
                 (e.alive[:, None, None] & safe).ravel(), np.broadcast_to(w, shape).ravel(),
                 e.levels, graph.n_states, threshold)


def _sum_by_prefix(prefix: IntArray, rows: FloatArray, n_prefix: int) -> FloatArray:
    """out[q, a] = sum of rows[j, a] over the entries j with prefix q."""
    a = rows.shape[1]
    flat = (prefix[:, None] * a + np.arange(a)[None, :]).ravel()
    return np.bincount(flat, weights=rows.ravel(), minlength=n_prefix * a).reshape(n_prefix, a)
