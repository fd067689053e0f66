"""Prediction over the augmented state (x, sigma): Propositions 1 and 2, fast.

For a randomized open-loop rule Gamma = (gamma_0..gamma_{N-1}) over U^1, starting from the
observed x_t and the belief b over K,

    value(Gamma)  = E[ sum_{tau=0}^{N-1} lambda^tau R^1(x_tau, u^1_tau, u^2_tau) ]      (Prop. 1)
    safety(Gamma) = P( x_{tau+1} in X_{t+tau+1} for all tau = 0..N-1 )               (Prop. 2)

with u^1_tau ~ gamma_tau and u^2_tau ~ pi^{2,sigma}(x_tau). The value is over the unconstrained
distribution (Eq. state_prediction); the safety over the distribution with the unsafe mass
removed at each step (Prop. 2, steps 2-4). Where Prop. 1 assumes R^1 of the next state, the
general R^1(x, u^1, u^2) is used here; the two agree when R^1 depends on the next state only.

Instead of dense |X x K| vectors, the distributions are kept as sparse lists of entries
(x, sigma, still-safe flag, probability), merged when two branches reach the same point, and
the last step is read off one-step tables instead of being expanded. The dense, literal
formulas are in :mod:`chmpc.engine.prediction.dense` and are the tests' oracle.

Both functions are multilinear in (gamma_0..gamma_{N-1}), so :func:`sequence_tables` computes
them once for every pure sequence (the tree of ego prefixes): any Gamma's value is then the
contraction of that table with the gammas (see :mod:`chmpc.engine.solver.multilinear` and :mod:`chmpc.engine.decision`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chmpc.engine.prediction import compiled as prediction_kernels
from chmpc.engine.backend import use_compiled
from chmpc.core.game import FloatArray, IntArray
from chmpc.engine.levelk import LevelKModels


@dataclass(frozen=True)
class Prediction:
    """Expected discounted reward (Prop. 1) and time-joint safety probability (Prop. 2)."""

    value: float
    safety: float


@dataclass(frozen=True)
class SequenceTables:
    """value[s] and safety[s] for every pure ego sequence s in (U^1)^N, arrays of shape (|U^1|,)*N."""

    value: FloatArray
    safety: FloatArray


@dataclass
class _Entries:
    """A sparse distribution: entry j is (prefix, state id, level index, still safe) with mass p."""

    prefix: IntArray
    sid: IntArray
    lev: IntArray
    alive: np.ndarray
    p: FloatArray
    levels: tuple[int, ...]


def _initial(models: LevelKModels, state: FloatArray, belief: FloatArray,
             levels: tuple[int, ...] | None) -> _Entries:
    """pi_{0|t}: the observed state with the belief over K (levels of zero belief dropped)."""
    levels = models.spec.levels if levels is None else tuple(int(k) for k in levels)
    b = np.asarray(belief, dtype=np.float64).ravel()
    if b.shape != (len(levels),):
        raise ValueError(f"belief must have {len(levels)} entries (levels {list(levels)}), got {b.shape}")
    x = models.graph.intern(np.asarray(state, dtype=np.float64).reshape(1, -1))[0]
    lev = np.flatnonzero(b > 0.0)
    n = len(lev)
    return _Entries(np.zeros(n, np.int64), np.full(n, x, np.int64), lev.astype(np.int64),
                    np.ones(n, np.bool_), b[lev], levels)


def _step_terms(models: LevelKModels, e: _Entries, t: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per entry: the expected one-step reward and the chance the step stays safe, per ego
    action, and pi^{2,sigma}(x, .), each against the entry's own level."""
    a1 = models.graph.n_actions[0]
    terms = models.step_terms_ids(e.levels, e.sid, e.lev, t)
    return terms[:, :a1], terms[:, a1:2 * a1], terms[:, 2 * a1:]


#: Merging duplicate entries costs a sort, worth it above this many entries where they are
#: expanded again, and only above the second (to bound memory) before the last step, whose
#: entries are only read.
_MERGE_ABOVE = 1024
_MERGE_BEFORE_LAST_ABOVE = 65536


def _merge_above(tau: int, horizon: int) -> int:
    return _MERGE_ABOVE if tau < horizon - 2 else _MERGE_BEFORE_LAST_ABOVE


def _keep(prefix: IntArray, sid: IntArray, lev: IntArray, alive: np.ndarray, p: FloatArray,
          levels: tuple[int, ...], n_states: int, merge_above: int) -> _Entries:
    """The entries of positive mass, summed over duplicates of (prefix, state, level, alive)
    when there are more than ``merge_above``."""
    keep = p > 0.0
    if not keep.all():
        prefix, sid, lev, alive, p = prefix[keep], sid[keep], lev[keep], alive[keep], p[keep]
    if len(p) <= merge_above:
        return _Entries(prefix, sid, lev, alive, p, levels)
    n_prefix = int(prefix.max()) + 1 if len(prefix) else 1
    key = ((lev * n_prefix + prefix) * n_states + sid) * 2 + alive
    uniq, inv = np.unique(key, return_inverse=True)
    mass = np.bincount(inv.ravel(), weights=p, minlength=len(uniq))
    alive_u = (uniq % 2).astype(np.bool_)
    rest = uniq // 2
    sid_u = rest % n_states
    rest //= n_states
    return _Entries(rest % n_prefix, sid_u, rest // n_prefix, alive_u, mass, levels)


def _branch(models: LevelKModels, e: _Entries, pi2: FloatArray, t: int, ego_weight: FloatArray | None,
            merge_above: int) -> _Entries:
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
                 e.levels, graph.n_states, merge_above)


def _sum_by_prefix(prefix: IntArray, rows: FloatArray, n_prefix: int) -> FloatArray:
    """out[q, a] = sum of rows[j, a] over the entries j with prefix q."""
    a = rows.shape[1]
    flat = (prefix[:, None] * a + np.arange(a)[None, :]).ravel()
    return np.bincount(flat, weights=rows.ravel(), minlength=n_prefix * a).reshape(n_prefix, a)


def _compiled_walk(models: LevelKModels, e: _Entries, t: int,
                   gamma: FloatArray | None) -> tuple[FloatArray, FloatArray]:
    """:func:`chmpc.engine.prediction.compiled.walk` from the entries ``e``, the one-step data it
    reports missing computed (in numpy, memoized) until one walk finds it all."""
    graph, spec = models.graph, models.spec
    a1, a2 = graph.n_actions
    rule = np.zeros((spec.horizon, a1)) if gamma is None else np.ascontiguousarray(gamma)
    for _ in range(2 * spec.horizon + 1):  # each round gets at least one layer further
        nxt, has_next, safe = graph.walk_arrays()
        terms, known = models.step_terms_memo(e.levels, t)
        missing, value, safety = prediction_kernels.walk(
            e.sid, e.lev, e.p, nxt, has_next, safe, terms, known, a1, a2, spec.horizon,
            spec.discount, rule, gamma is None, _MERGE_ABOVE)
        if len(missing) == 0:
            return value, safety
        _compute_missing(models, e.levels, missing, t)
    raise AssertionError("the walk kept finding missing data")


def _compute_missing(models: LevelKModels, levels: tuple[int, ...], missing: IntArray, t: int) -> None:
    """The one-step data the compiled walk reported missing (3 id + kind), memoized."""
    ids, kind = np.divmod(np.unique(missing), 3)
    terms = ids[kind == prediction_kernels.TERMS]
    if len(terms):
        models.step_terms_ids(levels, terms, np.zeros(len(terms), np.int64), t)
    successors = ids[kind == prediction_kernels.SUCCESSORS]
    if len(successors):
        models.graph.successors(successors)
    safety = ids[kind == prediction_kernels.SAFETY]
    if len(safety):
        models.graph.step_safe(safety, t)


def _walk_compiled(models: LevelKModels, backend: str) -> bool:
    """The compiled walk covers time-invariant safe sets (one safety table for every step)."""
    return use_compiled(backend) and models.game.time_invariant_safety


def predict(models: LevelKModels, state: FloatArray, belief: FloatArray, gamma: FloatArray,
            t: int = 0, levels: tuple[int, ...] | None = None, backend: str = "auto") -> Prediction:
    """value(Gamma) and safety(Gamma) for one randomized rule ``gamma`` of shape (N, |U^1|).

    ``belief`` is over ``levels`` (the spec's K by default). ``backend``: "auto" (the compiled
    walk of :mod:`chmpc.engine.prediction.compiled` when numba is installed and the safe sets are
    time-invariant), "numba" (the same, numba required) or "numpy".
    """
    gamma = np.asarray(gamma, dtype=np.float64)
    n_h = models.spec.horizon
    if gamma.shape != (n_h, models.graph.n_actions[0]):
        raise ValueError(f"gamma must have shape {(n_h, models.graph.n_actions[0])}, got {gamma.shape}")
    e = _initial(models, state, belief, levels)
    if _walk_compiled(models, backend):
        value, safety = _compiled_walk(models, e, t, gamma)
        return Prediction(value=float(value[0]), safety=float(safety[0]))
    lam = models.spec.discount
    value = 0.0
    for tau in range(n_h):
        rew, survive, pi2 = _step_terms(models, e, t + tau)
        value += lam**tau * float(e.p @ (rew @ gamma[tau]))
        if tau == n_h - 1:
            return Prediction(value=value, safety=float((e.p * e.alive) @ (survive @ gamma[tau])))
        e = _branch(models, e, pi2, t + tau, gamma[tau], _merge_above(tau, n_h))
    raise AssertionError("unreachable")


def sequence_tables(models: LevelKModels, state: FloatArray, belief: FloatArray,
                    t: int = 0, levels: tuple[int, ...] | None = None, backend: str = "auto") -> SequenceTables:
    """value and safety of every pure ego sequence (the multilinear forms' coefficients);
    ``backend`` as in :func:`predict`."""
    n_h = models.spec.horizon
    a1 = models.graph.n_actions[0]
    e = _initial(models, state, belief, levels)
    if _walk_compiled(models, backend):
        value, safety = _compiled_walk(models, e, t, None)
        shape = (a1,) * n_h
        return SequenceTables(value=value.reshape(shape), safety=safety.reshape(shape))
    lam = models.spec.discount
    value = np.zeros((a1,) * n_h)
    for tau in range(n_h):
        rew, survive, pi2 = _step_terms(models, e, t + tau)
        n_prefix = a1**tau
        # reward at step tau, indexed by the prefix of length tau + 1
        step_value = _sum_by_prefix(e.prefix, e.p[:, None] * rew, n_prefix)
        value += lam**tau * step_value.reshape((a1,) * (tau + 1) + (1,) * (n_h - tau - 1))
        if tau == n_h - 1:
            safety = _sum_by_prefix(e.prefix, (e.p * e.alive)[:, None] * survive, n_prefix)
            return SequenceTables(value=value, safety=safety.reshape((a1,) * n_h))
        e = _branch(models, e, pi2, t + tau, None, _merge_above(tau, n_h))
    raise AssertionError("unreachable")
