"""A conformance check of a :class:`~chmpc.core.game.Game`: the contract the engine relies on.

Run :func:`check_game` on a game of your own before handing it to the engine (as Gymnasium's
``check_env`` is run on an environment); it raises :class:`GameCheckError` naming the method and
what is wrong, or returns the states it checked. On the given states and on those reached from
them in N = ``spec.horizon`` random steps, for every action pair (u^1, u^2):

- ``n_actions`` is two integers >= 1 and ``state_dim`` an integer >= 1;
- ``step`` gives finite float64 rows of shape (M, state_dim), bit for bit the same when called
  again, with the batch shuffled, on a batch of one, and from its own output re-interned (the
  engine keys a state by the bytes of its row, -0.0 read as 0.0: Eq. dynamic_1 on an exact lattice);
- ``reward`` gives finite floats of shape (M,) and ``level0_policy`` rows of shape (M, |U^i|)
  that are non-negative and sum to 1, both the same on every batch (to a few ulps:
  numpy's vectorized and scalar loops of exp, log, ... may differ in the last bit);
- ``rewards``, where the game overrides it, is each player's ``reward`` bit for bit;
- ``level0_columns`` names valid columns, and states that agree on them have the same level-0 rows;
- ``is_safe`` (X_t) and ``step_is_safe`` give bools of shape (M,); a step whose end state is
  outside X_{t+1} is never reported safe; with ``time_invariant_safety`` neither changes with t;
- a :class:`~chmpc.core.factored.FactoredGame`'s blocks partition the row and its
  ``player_step`` is ``step`` on each player's columns, bit for bit;
- no method writes into the arrays it is given (the engine passes views of its own rows).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.factored import FactoredGame, factored_step_problem, require_factored
from chmpc.core.game import BoolArray, FloatArray, Game, GameSpec, IntArray, level0_columns_problem
from chmpc.core.validation import is_int

#: Tolerance on the sum of a level-0 row (as for the tables of a tabular game).
ROW_ATOL = 1e-9
#: Agreement of rewards and policies across batches: a few ulps of float64.
BATCH_RTOL = 1e-12


class GameCheckError(ConfigError):
    """A game breaks the contract of :class:`Game`: ``field`` names the method (and player)."""


def check_game(game: Game, spec: GameSpec, states: FloatArray | None = None, *,
               rng: np.random.Generator) -> FloatArray:
    """Raise GameCheckError unless ``game`` keeps the contract above; return the states checked.

    ``states``: (M, state_dim) starting rows (a tabular game's are all its states by default);
    ``rng`` draws the random steps and the shuffles.
    """
    if not isinstance(spec, GameSpec):
        raise ConfigError("spec", f"must be a GameSpec, got {type(spec).__name__}")
    n_actions = checked_sizes(game)
    sample = reachable_states(game, starting_states(game, states), spec.horizon, rng)
    rows, u1, u2 = all_action_pairs(sample, n_actions)
    nxt = check_step(game, rows, u1, u2, rng)
    check_player_steps(game, rows, u1, u2)
    for player in (1, 2):
        check_reward(game, player, rows, u1, u2, rng)
        check_level0(game, player, sample, n_actions[player - 1], rng)
    check_joint_rewards(game, rows, u1, u2)
    check_safety(game, spec.horizon, rows, u1, u2, nxt, rng)
    return sample


# -- the states checked -------------------------------------------------------------------
def checked_sizes(game: Game) -> tuple[int, int]:
    """(|U^1|, |U^2|), after checking them and state_dim."""
    sizes = tuple(game.n_actions)
    if len(sizes) != 2 or not all(is_int(a) and a >= 1 for a in sizes):
        raise GameCheckError("n_actions", f"must be two integers >= 1, got {game.n_actions!r}")
    if not (is_int(game.state_dim) and game.state_dim >= 1):
        raise GameCheckError("state_dim", f"must be an integer >= 1, got {game.state_dim!r}")
    if not isinstance(game.time_invariant_safety, (bool, np.bool_)):
        raise GameCheckError("time_invariant_safety", f"must be a bool, got {game.time_invariant_safety!r}")
    return int(sizes[0]), int(sizes[1])


def starting_states(game: Game, states: FloatArray | None) -> FloatArray:
    """The caller's rows as an (M, state_dim) float64 array (a tabular game's all_states() if None)."""
    if states is None:
        if not hasattr(game, "all_states"):
            raise ConfigError("states", f"must be given: {type(game).__name__} has no all_states()")
        states = game.all_states()
    rows = np.asarray(states, dtype=np.float64)
    rows = rows.reshape(1, -1) if rows.ndim == 1 else rows
    if rows.ndim != 2 or rows.shape[1] != game.state_dim or len(rows) == 0:
        raise ConfigError("states", f"must be rows of {game.state_dim} numbers, got shape {np.shape(states)}")
    return rows


def reachable_states(game: Game, start: FloatArray, steps: int, rng: np.random.Generator) -> FloatArray:
    """``start`` and the states of one random walk of ``steps`` steps from each row, without repeats."""
    a1, a2 = game.n_actions
    found, frontier = [start], start
    for _ in range(steps):
        frontier = stepped(game, frontier, rng.integers(0, a1, len(frontier)), rng.integers(0, a2, len(frontier)))
        found.append(frontier)
    return unique_rows(np.concatenate(found))


def interned(rows: FloatArray) -> FloatArray:
    """The rows as the engine keys them: contiguous float64, -0.0 read as 0.0."""
    return np.ascontiguousarray(rows, dtype=np.float64) + 0.0


def unique_rows(rows: FloatArray) -> FloatArray:
    """The distinct rows (bit for bit, as interned), in order of first appearance."""
    keys = interned(rows)
    first = {keys[i].tobytes(): i for i in range(len(keys) - 1, -1, -1)}
    return keys[np.sort(np.fromiter(first.values(), dtype=np.int64))]


def all_action_pairs(states: FloatArray, n_actions: tuple[int, int]) -> tuple[FloatArray, IntArray, IntArray]:
    """Each row repeated for every (u^1, u^2), with those actions."""
    a1, a2 = n_actions
    m = len(states)
    return (np.repeat(states, a1 * a2, axis=0), np.tile(np.repeat(np.arange(a1), a2), m),
            np.tile(np.arange(a2), m * a1))


# -- calling the game ---------------------------------------------------------------------
def called(field: str, method: Callable[..., np.ndarray], *arrays: np.ndarray) -> np.ndarray:
    """``method(*arrays)`` on copies, checking that the copies are left unchanged; any
    exception becomes a GameCheckError naming ``field``."""
    copies = [a.copy() for a in arrays]
    try:
        out = method(*copies)
    except GameCheckError:
        raise
    except Exception as exc:  # noqa: BLE001  (the game's own failure, reported by name)
        raise GameCheckError(field, f"raised {type(exc).__name__}: {exc}") from exc
    for a, c in zip(arrays, copies):
        if a.tobytes() != c.tobytes():
            raise GameCheckError(field, "writes into the arrays it is given")
    if not isinstance(out, np.ndarray):
        raise GameCheckError(field, f"must return a numpy array, got {type(out).__name__}")
    return out


def require_array(field: str, out: np.ndarray, shape: tuple[int, ...], kinds: str) -> None:
    """``out`` has ``shape`` and a dtype of one of the numpy ``kinds`` ("f" float, "b" bool)."""
    if out.shape != shape:
        raise GameCheckError(field, f"returned shape {out.shape}, expected {shape}")
    if out.dtype.kind not in kinds:
        raise GameCheckError(field, f"returned dtype {out.dtype}, expected {'bool' if kinds == 'b' else 'float'}")
    if kinds == "f" and not np.all(np.isfinite(out)):
        bad = int(np.flatnonzero(~np.isfinite(out.reshape(len(out), -1)).all(axis=1))[0])
        raise GameCheckError(field, f"returned NaN or inf (row {bad})")


def stepped(game: Game, states: FloatArray, u1: IntArray, u2: IntArray) -> FloatArray:
    """T(x, u^1, u^2) after checking its shape, dtype (float64) and finiteness."""
    out = called("step", game.step, states, u1, u2)
    require_array("step", out, (len(states), game.state_dim), "f")
    if out.dtype != np.float64:
        raise GameCheckError("step", f"returned dtype {out.dtype}, expected float64 (state rows are keyed by their bytes)")
    return out


# -- the checks ---------------------------------------------------------------------------
def same_on_every_batch(field: str, compute: Callable[[IntArray], np.ndarray], n: int,
                        rng: np.random.Generator, exact: bool) -> np.ndarray:
    """``compute(index)`` on all n items, checked equal when called again, on a shuffled batch
    and on each item alone (batches of one); returns the full result."""
    everything = np.arange(n)
    full = compute(everything)
    for what, index in (("calling it again", everything), ("shuffling the batch", rng.permutation(n))):
        require_same(field, full[index], compute(index), what, exact)
    for i in range(n):
        require_same(field, full[i:i + 1], compute(np.array([i])), "a batch of one", exact, offset=i)
    return full


def require_same(field: str, expected: np.ndarray, got: np.ndarray, what: str, exact: bool,
                 offset: int = 0) -> None:
    """``got`` equals ``expected``: bit for bit as interned, or to BATCH_RTOL."""
    if exact:
        differs = interned(expected) != interned(got)
    else:
        differs = ~np.isclose(expected, got, rtol=BATCH_RTOL, atol=BATCH_RTOL)
    differs = differs.reshape(len(got), -1).any(axis=1)
    if differs.any():
        row = int(np.flatnonzero(differs)[0])
        kind = "bit for bit" if exact else f"to rtol {BATCH_RTOL:g}"
        raise GameCheckError(field, f"is not the same {kind} on {what} (item {offset + row}): "
                                    f"{expected[row].tolist()} then {got[row].tolist()}")


def check_step(game: Game, rows: FloatArray, u1: IntArray, u2: IntArray,
               rng: np.random.Generator) -> FloatArray:
    """step is deterministic on every batch, and re-stepping its re-interned output changes nothing."""
    nxt = same_on_every_batch("step", lambda i: stepped(game, rows[i], u1[i], u2[i]), len(rows), rng, exact=True)
    again = interned(nxt)
    u1b, u2b = np.roll(u1, 1), np.roll(u2, 1)
    require_same("step", stepped(game, nxt, u1b, u2b), stepped(game, again, u1b, u2b),
                 "its own output re-interned", exact=True)
    return nxt


def check_player_steps(game: Game, rows: FloatArray, u1: IntArray, u2: IntArray) -> None:
    """A factored game's blocks partition the row and each player's step is ``step`` on its columns."""
    if not isinstance(game, FactoredGame):
        return
    try:
        require_factored(game)
    except ConfigError as err:
        raise GameCheckError("player_columns", err.problem) from None
    problem = factored_step_problem(game, rows, u1, u2)
    if problem is not None:
        raise GameCheckError("player_step", problem)


def check_reward(game: Game, player: int, rows: FloatArray, u1: IntArray, u2: IntArray,
                 rng: np.random.Generator) -> None:
    """R^player: finite floats of shape (M,), the same on every batch."""
    field = f"reward(player {player})"

    def compute(i: IntArray) -> FloatArray:
        out = called(field, lambda s, a, b: game.reward(player, s, a, b), rows[i], u1[i], u2[i])
        require_array(field, out, (len(i),), "f")
        return out

    same_on_every_batch(field, compute, len(rows), rng, exact=False)


def check_joint_rewards(game: Game, rows: FloatArray, u1: IntArray, u2: IntArray) -> None:
    """rewards (where the game overrides it): the pair (R^1, R^2), each ``reward``'s bit for bit."""
    if type(game).rewards is Game.rewards:
        return
    field = "rewards"
    try:
        out = game.rewards(rows.copy(), u1.copy(), u2.copy())
    except Exception as exc:  # noqa: BLE001  (the game's own failure, reported by name)
        raise GameCheckError(field, f"raised {type(exc).__name__}: {exc}") from exc
    if not (isinstance(out, tuple) and len(out) == 2):
        raise GameCheckError(field, f"must return a pair (R^1, R^2), got {type(out).__name__}")
    for player, got in zip((1, 2), out):
        got = np.asarray(got)
        require_array(field, got, (len(rows),), "f")
        require_same(field, called(field, lambda s, a, b: game.reward(player, s, a, b), rows, u1, u2), got,
                     f"player {player}'s reward", exact=True)


def check_level0(game: Game, player: int, states: FloatArray, n_actions: int, rng: np.random.Generator) -> None:
    """pi^{player,0}: rows of |U^player| non-negative numbers summing to 1, the same on every batch."""
    field = f"level0_policy(player {player})"

    def compute(i: IntArray) -> FloatArray:
        out = called(field, lambda s: game.level0_policy(player, s), states[i])
        require_array(field, out, (len(i), n_actions), "f")
        return out

    pi = same_on_every_batch(field, compute, len(states), rng, exact=False)
    if (pi < 0.0).any():
        row = int(np.argwhere(pi < 0.0)[0, 0])
        raise GameCheckError(field, f"has a negative probability at state {states[row].tolist()}: {pi[row].tolist()}")
    sums = pi.sum(axis=1)
    bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_ATOL)
    if len(bad):
        row = int(bad[0])
        raise GameCheckError(field, f"row at state {states[row].tolist()} sums to {float(sums[row])!r}, not 1")
    check_level0_columns(game, player, states, pi)


def check_level0_columns(game: Game, player: int, states: FloatArray, pi: FloatArray) -> None:
    """level0_columns: valid indices, and checked states that agree on them have the same
    level-0 rows (the engine plans once per distinct key and shares the row)."""
    field = f"level0_columns(player {player})"
    cols = game.level0_columns(player)
    problem = level0_columns_problem(cols, game.state_dim)
    if problem is not None:
        raise GameCheckError(field, problem)
    first: dict[bytes, int] = {}
    keys = np.ascontiguousarray(interned(states)[:, list(cols)])
    for i in range(len(states)):
        j = first.setdefault(keys[i].tobytes(), i)
        if not np.allclose(pi[i], pi[j], rtol=BATCH_RTOL, atol=BATCH_RTOL):
            raise GameCheckError(field, f"states {states[j].tolist()} and {states[i].tolist()} agree on columns "
                                        f"{list(cols)} but level0_policy differs: {pi[j].tolist()} and {pi[i].tolist()}")


def check_safety(game: Game, horizon: int, rows: FloatArray, u1: IntArray, u2: IntArray, nxt: FloatArray,
                 rng: np.random.Generator) -> None:
    """The step safety at t and X_{t+1} (t = 0..N-1, and at least two t): bools, the same on
    every batch, a step ending outside X_{t+1} never safe, independent of t when the game says so."""
    has_is_safe = type(game).is_safe is not Game.is_safe
    if not has_is_safe and type(game).step_is_safe is Game.step_is_safe:
        raise GameCheckError("is_safe", f"{type(game).__name__} defines neither is_safe nor step_is_safe")
    times = range(max(horizon, 2))
    # X_t first: the default step_is_safe asks is_safe, and a fault is named where it lies
    end_ok = [sample_safety(game, nxt, t + 1, rng) for t in times] if has_is_safe else []
    if has_is_safe and game.time_invariant_safety:
        require_same_at_every_t("is_safe", end_ok, first_t=1)
    step_ok = [step_safety(game, rows, u1, u2, t, rng) for t in times]
    for t, (ok, end) in enumerate(zip(step_ok, end_ok)):
        require_end_state_safe(rows, u1, u2, nxt, ok, end, t)
    if game.time_invariant_safety:
        require_same_at_every_t("step_is_safe", step_ok, first_t=0)


def require_end_state_safe(rows: FloatArray, u1: IntArray, u2: IntArray, nxt: FloatArray,
                           step_ok: BoolArray, end_ok: BoolArray, t: int) -> None:
    """x_{t+1} outside X_{t+1} implies the step is unsafe (step_is_safe asks x_{t+1} in X_{t+1}, at least)."""
    wrong = np.flatnonzero(step_ok & ~end_ok)
    if len(wrong):
        j = int(wrong[0])
        raise GameCheckError("step_is_safe", f"reports safe the step from {rows[j].tolist()} with (u1, u2) = "
                                             f"({u1[j]}, {u2[j]}) at t = {t}, but is_safe is False at its "
                                             f"end state {nxt[j].tolist()}")


def require_same_at_every_t(field: str, answers: list[BoolArray], first_t: int) -> None:
    """The answers at t = first_t, first_t + 1, ... are all the same (time_invariant_safety)."""
    for t, ok in enumerate(answers[1:], start=first_t + 1):
        if not np.array_equal(answers[0], ok):
            raise GameCheckError(field, f"differs at t = {first_t} and t = {t} although "
                                        "time_invariant_safety is True")


def step_safety(game: Game, rows: FloatArray, u1: IntArray, u2: IntArray, t: int,
                rng: np.random.Generator) -> BoolArray:
    field = "step_is_safe"

    def compute(i: IntArray) -> BoolArray:
        out = called(field, lambda s, a, b: game.step_is_safe(s, a, b, t), rows[i], u1[i], u2[i])
        require_array(field, out, (len(i),), "b")
        return out

    return same_on_every_batch(field, compute, len(rows), rng, exact=True)


def sample_safety(game: Game, states: FloatArray, t: int, rng: np.random.Generator) -> BoolArray:
    field = "is_safe"

    def compute(i: IntArray) -> BoolArray:
        out = called(field, lambda s: game.is_safe(s, t), states[i])
        require_array(field, out, (len(i),), "b")
        return out

    return same_on_every_batch(field, compute, len(states), rng, exact=True)
