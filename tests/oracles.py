"""Slow, plain oracles written from the paper's definitions, independently of chmpc's code.

Nothing here imports chmpc: every function works on plain tables (numpy arrays indexed by
state index) and enumerates what the definitions enumerate.

* :class:`LevelKOracle` -- Eq. levelk_policy: pi^{i,k} = softmax(Q^{i,k} / temperature) with
  Q^{i,k}(x, u) = max over player i's own open-loop continuation u_1..u_{N-1} (max OUTSIDE the
  expectation) of E[sum_tau lambda^tau R^i | x_0 = x, u^i_0 = u, other player ~ pi^{-i,k-1}],
  the expectation enumerated over the other player's action tree.
* :func:`enumerate_prediction` -- value and safety of a randomized open-loop rule Gamma by
  enumerating every trajectory (sigma, u^1_0, u^2_0, ..., u^1_{N-1}, u^2_{N-1}).
* :func:`monte_carlo_prediction` -- the same quantities by sampling trajectories.
* :func:`bayes_direct` -- Eq. Bayesian written directly on the levels.
* :func:`multilinear_enum`, :func:`best_feasible_pure`, :func:`lp_upper_bound`,
  :func:`lp_on_simplex` -- brute force / scipy linprog for the decision problem DM_3.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from scipy.optimize import linprog


# -- level-k models --------------------------------------------------------------------------
class LevelKOracle:
    """Level-k policies and Q-functions of a tabular game by recursive plain enumeration."""

    def __init__(self, next_state, reward1, reward2, pi1_level0, pi2_level0, horizon: int,
                 discount: float, temperature: float) -> None:
        self.T = np.asarray(next_state)
        self.R = {1: np.asarray(reward1, float), 2: np.asarray(reward2, float)}
        self.pi0 = {1: np.asarray(pi1_level0, float), 2: np.asarray(pi2_level0, float)}
        self.N = int(horizon)
        self.lam = float(discount)
        self.temp = float(temperature)
        self.n_states, a1, a2 = self.T.shape
        self.A = {1: a1, 2: a2}
        self._pi: dict[tuple[int, int, int], list[float]] = {}
        self._q: dict[tuple[int, int, int], list[float]] = {}

    @classmethod
    def from_game(cls, game, spec) -> LevelKOracle:
        """From any object with the tabular fields and a spec (plain attribute access only)."""
        return cls(game.next_state, game.reward1, game.reward2, game.pi1_level0, game.pi2_level0,
                   spec.horizon, spec.discount, spec.temperature)

    def policy(self, player: int, k: int, x: int) -> list[float]:
        key = (player, k, x)
        if key not in self._pi:
            if k == 0:
                self._pi[key] = [float(v) for v in self.pi0[player][x]]
            else:
                q = self.q(player, k, x)
                m = max(q)
                e = [math.exp((v - m) / self.temp) for v in q]
                z = sum(e)
                self._pi[key] = [v / z for v in e]
        return self._pi[key]

    def q(self, player: int, k: int, x: int) -> list[float]:
        assert k >= 1
        key = (player, k, x)
        if key not in self._q:
            own = self.A[player]
            out = []
            for u in range(own):
                best = -math.inf
                for cont in itertools.product(range(own), repeat=self.N - 1):
                    best = max(best, self.expected_return(player, k, x, (u, *cont)))
                out.append(best)
            self._q[key] = out
        return self._q[key]

    def expected_return(self, player: int, k: int, x: int, own_seq: Sequence[int]) -> float:
        """E[sum_tau lambda^tau R^player] for player's fixed own sequence, the other ~ pi^{-player,k-1}."""
        if len(own_seq) == 0:
            return 0.0
        other = 3 - player
        a = own_seq[0]
        total = 0.0
        for o, p in enumerate(self.policy(other, k - 1, x)):
            u1, u2 = (a, o) if player == 1 else (o, a)
            future = self.expected_return(player, k, int(self.T[x, u1, u2]), own_seq[1:])
            total += p * (self.R[player][x, u1, u2] + self.lam * future)
        return total

    def policy_table(self, player: int, k: int) -> np.ndarray:
        return np.array([self.policy(player, k, x) for x in range(self.n_states)])

    def q_table(self, player: int, k: int) -> np.ndarray:
        return np.array([self.q(player, k, x) for x in range(self.n_states)])


# -- prediction ------------------------------------------------------------------------------
StepSafe = Callable[[int, int, int, int, int], bool]   # (t, x, u1, u2, x_next) -> safe?


def safe_set_step(safe: Callable[[int], np.ndarray] | np.ndarray) -> StepSafe:
    """The step predicate x_{t+1} in X_{t+1} from a safe set (an array, or t -> array)."""
    if callable(safe):
        return lambda t, x, u1, u2, y: bool(safe(t + 1)[y])
    arr = np.asarray(safe, bool)
    return lambda t, x, u1, u2, y: bool(arr[y])


def enumerate_prediction(next_state, reward1, step_safe: StepSafe, pi2: Mapping[int, np.ndarray],
                         levels: Sequence[int], belief, gamma, discount: float, x0: int,
                         t0: int = 0) -> tuple[float, float]:
    """(value, safety) by enumerating every trajectory of the augmented system.

    value = E[sum_tau lambda^tau R^1(x_tau, u1_tau, u2_tau)], safety = P(every step safe),
    with sigma ~ belief, u1_tau ~ gamma[tau] (independent of everything), u2_tau ~ pi2[sigma](x_tau).
    """
    T = np.asarray(next_state)
    r1 = np.asarray(reward1, float)
    gamma = np.asarray(gamma, float)
    n_h, a1 = gamma.shape
    a2 = T.shape[2]
    acc = [0.0, 0.0]

    def walk(x: int, tau: int, prob: float, ret: float, alive: bool, k: int) -> None:
        if tau == n_h:
            acc[0] += prob * ret
            acc[1] += prob * (1.0 if alive else 0.0)
            return
        for u1 in range(a1):
            for u2 in range(a2):
                p = prob * gamma[tau, u1] * pi2[k][x, u2]
                if p == 0.0:
                    continue
                y = int(T[x, u1, u2])
                ok = alive and step_safe(t0 + tau, x, u1, u2, y)
                walk(y, tau + 1, p, ret + discount**tau * r1[x, u1, u2], ok, k)

    for j, k in enumerate(levels):
        if belief[j] > 0:
            walk(int(x0), 0, float(belief[j]), 0.0, True, k)
    return acc[0], acc[1]


def _sample_rows(rng: np.random.Generator, probs: np.ndarray) -> np.ndarray:
    """One categorical draw per row of ``probs`` (n, m)."""
    cdf = np.cumsum(probs, axis=1)
    u = rng.random(len(probs))[:, None] * cdf[:, -1:]
    return np.minimum((u >= cdf).sum(axis=1), probs.shape[1] - 1)


def monte_carlo_prediction(next_state, reward1, safe_step_table, pi2: Mapping[int, np.ndarray],
                           levels: Sequence[int], belief, gamma, discount: float, x0: int,
                           n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Sample n trajectories; return the per-sample discounted return and all-steps-safe flag.

    ``safe_step_table(tau)`` is a bool array (S, A1, A2): whether the step at tau is safe.
    """
    T = np.asarray(next_state)
    r1 = np.asarray(reward1, float)
    gamma = np.asarray(gamma, float)
    n_h, a1 = gamma.shape
    pi2_stack = np.stack([np.asarray(pi2[k], float) for k in levels])   # (L, S, A2)
    sigma = _sample_rows(rng, np.broadcast_to(np.asarray(belief, float), (n, len(levels))))
    x = np.full(n, int(x0))
    ret = np.zeros(n)
    alive = np.ones(n, dtype=bool)
    for tau in range(n_h):
        u1 = _sample_rows(rng, np.broadcast_to(gamma[tau], (n, a1)))
        u2 = _sample_rows(rng, pi2_stack[sigma, x])
        ret += discount**tau * r1[x, u1, u2]
        alive &= np.asarray(safe_step_table(tau), bool)[x, u1, u2]
        x = T[x, u1, u2]
    return ret, alive.astype(float)


def hoeffding_halfwidth(value_range: float, n: int, delta: float) -> float:
    """t with P(|mean - mu| >= t) <= delta for n iid samples in an interval of width value_range."""
    return value_range * math.sqrt(math.log(2.0 / delta) / (2.0 * n))


# -- Bayesian inference ----------------------------------------------------------------------
def bayes_direct(next_state, pi2: Mapping[int, np.ndarray], levels: Sequence[int], belief,
                 x: int, u1: int, y: int) -> np.ndarray | None:
    """b'(k) ∝ b(k) * sum_{u2 : T(x, u1, u2) = y} pi^{2,k}(x, u2); None when the normaliser is 0."""
    T = np.asarray(next_state)
    post = []
    for j, k in enumerate(levels):
        lik = sum(pi2[k][x, u2] for u2 in range(T.shape[2]) if T[x, u1, u2] == y)
        post.append(belief[j] * lik)
    z = sum(post)
    if z == 0:
        return None
    return np.array([p / z for p in post])


# -- the decision problem --------------------------------------------------------------------
def multilinear_enum(table: np.ndarray, gamma: np.ndarray) -> float:
    """sum over pure sequences s of table[s] * prod_tau gamma[tau, s_tau]."""
    total = 0.0
    for s in itertools.product(*(range(d) for d in table.shape)):
        w = 1.0
        for tau, a in enumerate(s):
            w *= gamma[tau, a]
        total += table[s] * w
    return total


def best_feasible_pure(f: np.ndarray, g: np.ndarray, level: float) -> float | None:
    """Largest F[s] over pure sequences s with G[s] >= level (None if there is none)."""
    vals = [f[s] for s in itertools.product(*(range(d) for d in f.shape)) if g[s] >= level]
    return max(vals) if vals else None


def lp_upper_bound(f: np.ndarray, g: np.ndarray, level: float) -> float | None:
    """max_p sum_s p(s) F[s] s.t. sum_s p(s) G[s] >= level over all distributions p on sequences."""
    return lp_on_simplex(f.ravel(), g.ravel(), level)


def lp_on_simplex(a: np.ndarray, b: np.ndarray, level: float) -> float | None:
    """max a.p s.t. b.p >= level, p in the simplex, by scipy linprog (None if infeasible)."""
    n = len(a)
    if float(np.max(b)) < level:   # exact: the largest b.p over the simplex is max(b)
        return None
    res = linprog(c=-np.asarray(a, float), A_ub=-np.asarray(b, float)[None, :], b_ub=[-level],
                  A_eq=np.ones((1, n)), b_eq=[1.0], bounds=[(0, 1)] * n, method="highs",
                  options={"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10})
    if res.status == 2:
        return None
    assert res.status == 0, res.message
    return float(-res.fun)


def lp_on_simplex_by_pairs(a: np.ndarray, b: np.ndarray, level: float) -> float | None:
    """max a.p s.t. b.p >= level over the simplex by enumeration: an optimal vertex of this LP
    (one equality, one inequality) has at most two non-zero entries, so try every feasible vertex
    and every pair mixed to make the constraint tight."""
    best = None
    n = len(a)
    for i in range(n):
        if b[i] >= level:
            best = a[i] if best is None else max(best, a[i])
    for i in range(n):
        for j in range(n):
            if b[i] >= level > b[j]:
                th = (level - b[j]) / (b[i] - b[j])          # weight on i
                v = th * a[i] + (1 - th) * a[j]
                best = v if best is None else max(best, v)
    return None if best is None else float(best)


def best_one_step_mix(f: np.ndarray, g: np.ndarray, level: float) -> float | None:
    """The best product rule that is pure at every step but one: for each pure sequence s and
    step tau, the best gamma_tau with the other steps fixed at s (an LP on one simplex, by
    linprog). Every such rule is feasible for DM_3, so this is a lower bound on its optimum."""
    best = None
    for s in itertools.product(*(range(d) for d in f.shape)):
        for tau in range(f.ndim):
            idx = [s[:tau] + (u,) + s[tau + 1:] for u in range(f.shape[tau])]
            v = lp_on_simplex_by_pairs(np.array([f[i] for i in idx]), np.array([g[i] for i in idx]), level)
            if v is not None and (best is None or v > best):
                best = v
    return best


def grid_optimum_2x2(f: np.ndarray, g: np.ndarray, level: float, m: int = 401) -> float | None:
    """max of the bilinear value over a grid of (gamma_0, gamma_1) for N = 2, |U^1| = 2, subject to
    the bilinear safety >= level (every grid point checked is feasible, so this is a lower bound
    on the optimum of DM_3, within O(1/m) of it)."""
    p = np.linspace(0.0, 1.0, m)
    x, y = np.meshgrid(p, p, indexing="ij")
    w = [x, 1 - x], [y, 1 - y]

    def form(t):
        return sum(t[i, j] * w[0][i] * w[1][j] for i in range(2) for j in range(2))

    ok = form(g) >= level
    return float(form(f)[ok].max()) if ok.any() else None


def bilinear_square_scan(vc: np.ndarray, sc: np.ndarray, level: float, m: int = 401,
                         curve_m: int = 20001) -> float | None:
    """max of the bilinear V(p, q) over [0, 1]^2 subject to the bilinear S(p, q) >= level, where
    V(i, j) = vc[i, j] and S(i, j) = sc[i, j] at the corners, by brute force: an m x m grid of the
    square, plus the curve S = level scanned densely (q solved from p on a grid of p, and p from
    q). Every point counted meets S >= level - 1e-12 (a point solved onto the curve meets it to
    rounding), so this is a lower bound on the optimum, close to it; None if no point qualifies."""
    def form(c, p, q):
        return c[0, 0] * (1 - p) * (1 - q) + c[1, 0] * p * (1 - q) + c[0, 1] * (1 - p) * q + c[1, 1] * p * q

    x, y = np.meshgrid(np.linspace(0.0, 1.0, m), np.linspace(0.0, 1.0, m), indexing="ij")
    ps, qs = [x.ravel()], [y.ravel()]
    t = np.linspace(0.0, 1.0, curve_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        for solve_q in (True, False):
            base = form(sc, t, 0.0) if solve_q else form(sc, 0.0, t)
            slope = (form(sc, t, 1.0) if solve_q else form(sc, 1.0, t)) - base
            other = (level - base) / slope          # S is linear in the other variable
            keep = np.isfinite(other) & (other >= 0.0) & (other <= 1.0)
            ps.append(t[keep] if solve_q else other[keep])
            qs.append(other[keep] if solve_q else t[keep])
    p, q = np.concatenate(ps), np.concatenate(qs)
    ok = form(sc, p, q) >= level - 1e-12
    return float(form(vc, p, q)[ok].max()) if ok.any() else None
