"""Games whose dynamics act on each player's part of the state alone (an optional protocol).

A game is *factored* when its state row splits into one block of columns per player and

    T(x, u^1, u^2) = (T_1(x_1, u^1), T_2(x_2, u^2))    (Eq. dynamic_1, block by block),

each player's next block depending only on its own block and its own action: the driving games
(a car's next (x, y, v) follows from its own (x, y, v) and acceleration). The players then
interact through the rewards and level 0 only, and the states reachable from a set of starts
lie in the product of two per-player lattices, which is what
:mod:`chmpc.engine.lattice` tabulates in bulk.

A factored game subclasses :class:`FactoredGame` and gives the blocks
(:meth:`FactoredGame.player_columns`) and the per-player step
(:meth:`FactoredGame.player_step`), which must be ``step`` read on the player's columns, bit
for bit; :func:`factored_step_problem` checks that on given states (as
:func:`chmpc.core.check.check_game` does). With :meth:`Game.level0_columns` (the columns its
level 0 reads) a bulk builder plans level 0 once per distinct key.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import FloatArray, Game, IntArray


class FactoredGame(Game):
    """A :class:`Game` whose step acts on each player's block of state columns alone."""

    @abstractmethod
    def player_columns(self, player: int) -> tuple[int, ...]:
        """The state columns of player ``player``'s block, sorted; the two players' blocks
        partition the row's columns."""

    @abstractmethod
    def player_step(self, player: int, sub_states: FloatArray, u: IntArray) -> FloatArray:
        """T_player(x_player, u^player): the next block, shape (M, len(player_columns(player))),
        for blocks ``sub_states`` of that shape and the player's actions ``u`` (M,)."""


def require_factored(game: Game) -> FactoredGame:
    """``game`` itself when it is a :class:`FactoredGame` with blocks that partition its row,
    else ConfigError saying why."""
    if not isinstance(game, FactoredGame):
        raise ConfigError("game", f"{type(game).__name__} is not a factored game (chmpc.core.factored.FactoredGame): "
                                  "its step does not act on each player's part of the state alone, so its states "
                                  "have no per-player lattices")
    cols = [tuple(int(c) for c in game.player_columns(p)) for p in (1, 2)]
    if sorted(cols[0] + cols[1]) != list(range(game.state_dim)) or any(list(c) != sorted(c) for c in cols):
        raise ConfigError("game.player_columns", f"the blocks {cols} must be sorted and partition the "
                                                 f"{game.state_dim} state columns")
    return game


def joined_rows(game: FactoredGame, sub1: FloatArray, sub2: FloatArray) -> FloatArray:
    """State rows made of the players' blocks: row[player_columns(i)] = sub_i (row by row)."""
    rows = np.empty((len(sub1), game.state_dim))
    rows[:, list(game.player_columns(1))] = sub1
    rows[:, list(game.player_columns(2))] = sub2
    return rows


def factored_step_problem(game: FactoredGame, states: FloatArray, u1: IntArray, u2: IntArray) -> str | None:
    """Where ``player_step`` is not ``step`` on each player's columns bit for bit (-0.0 read
    as 0.0, as the engine keys states), at the given (state, u^1, u^2) rows; None if nowhere."""
    s = np.asarray(states, dtype=np.float64).reshape(-1, game.state_dim)
    u1, u2 = np.asarray(u1, dtype=np.int64), np.asarray(u2, dtype=np.int64)
    whole = np.asarray(game.step(s, u1, u2), dtype=np.float64) + 0.0
    for player, u in ((1, u1), (2, u2)):
        cols = list(game.player_columns(player))
        part = np.asarray(game.player_step(player, np.ascontiguousarray(s[:, cols]), u), dtype=np.float64)
        if part.shape != (len(s), len(cols)):
            return f"player_step({player}) returned shape {part.shape}, expected {(len(s), len(cols))}"
        differs = ((part + 0.0).view(np.int64) != np.ascontiguousarray(whole[:, cols]).view(np.int64)).any(axis=1)
        if differs.any():
            i = int(np.flatnonzero(differs)[0])
            return (f"player_step({player}) at {s[i].tolist()} with actions ({int(u1[i])}, {int(u2[i])}) gives "
                    f"{part[i].tolist()}, step gives {whole[i, cols].tolist()} on columns {cols}")
    return None
