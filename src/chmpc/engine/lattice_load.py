"""Lattice tables (:mod:`chmpc.engine.lattice`) loaded into the memo of :class:`LevelKModels`.

The valid entries become the arrays :meth:`LevelKModels.restore` reads: the chosen product
states interned into the graph (their rows), each one's successors among them
(T(x, u^1, u^2) = (T_1[e, u^1], T_2[h, u^2]); -1, computed when asked for, where the successor
is not interned), the reward entries and level-0 rows computed, and the policy and Q rows
(and optionally W_m) of every model at the states where they are valid. Everything else the
models are asked later is computed on the spot, exactly, as for any state.
"""

from __future__ import annotations

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.game import IntArray
from chmpc.engine.lattice import LatticeTables
from chmpc.engine.levelk import LevelKModels

SCOPES = ("ego", "all")


def lattice_models(tables: LatticeTables, backend: str = "auto", scope: str = "ego",
                   with_w: bool = False) -> LevelKModels:
    """Fresh models of ``tables.game`` whose memo holds the tables' valid entries at the states
    valid for pi^{2,k}, k in K (``scope="ego"``: what the ego's decisions and belief read) or
    valid for any model (``"all"``); with ``with_w`` the W_m rows (m < N) as well."""
    models = LevelKModels(tables.game, tables.spec, backend=backend)
    models.restore(model_arrays(tables, scope, with_w))
    return models


def loaded_codes(tables: LatticeTables, scope: str) -> IntArray:
    """The product states to intern, as sorted codes e n_H + h (n_H: player 2's whole lattice)."""
    if scope not in SCOPES:
        raise ConfigError("scope", f"must be one of {list(SCOPES)}, got {scope!r}")
    keys = [(2, k) for k in tables.spec.levels] if scope == "ego" else list(tables.policy)
    n_h = len(tables.lattices[1].states)
    found = []
    for key in keys:
        e, h = np.nonzero(tables.table(*key).ok)
        found.append(e * n_h + h)
    return np.unique(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)


def _rows_at(table_values: np.ndarray, table_ok: np.ndarray | None, e: IntArray, h: IntArray
             ) -> tuple[np.ndarray, np.ndarray]:
    """(rows, whether known) of a rectangle's array at (e, h): zeros and False outside it or
    where ``table_ok`` is False."""
    ne, nh = table_values.shape[:2]
    inside = (e < ne) & (h < nh)
    known = inside.copy()
    if table_ok is not None:
        known[inside] = table_ok[e[inside], h[inside]]
    rows = np.zeros((len(e), *table_values.shape[2:]), dtype=table_values.dtype)
    rows[known] = table_values[e[known], h[known]]
    return rows, known


def model_arrays(tables: LatticeTables, scope: str = "ego", with_w: bool = False) -> dict[str, np.ndarray]:
    """The named arrays of :meth:`LevelKModels.state_arrays` for the tables' valid entries."""
    codes = loaded_codes(tables, scope)
    lat1, lat2 = tables.lattices
    n_h = len(lat2.states)
    e, h = np.divmod(codes, n_h)
    t1, t2 = lat1.next[e][:, :, None], lat2.next[h][:, None, :]
    succ = np.where((t1 >= 0) & (t2 >= 0), t1 * n_h + t2, -1)
    pos = np.minimum(np.searchsorted(codes, succ), max(len(codes) - 1, 0))
    nxt = np.where((succ >= 0) & (codes[pos] == succ), pos, -1) if len(codes) else succ
    out = {"graph/rows": tables.rows(e, h), "graph/next": nxt, "graph/has_next": (nxt >= 0).all(axis=(1, 2))}
    for player, store in tables.rewards.items():
        codes, _ = _rows_at(store.codes, None, e, h)  # code 0 (not computed, reads 0.0) outside the store
        known = codes != 0
        values = store.values[codes]
        out |= {f"graph/r{player}": values, f"graph/known_r{player}": known,
                f"graph/has_r{player}": known.all(axis=(1, 2))}
    if tables.safe is not None:  # the graph's int8 flags, -1 where not computed
        flags, known = _rows_at(tables.safe, None, e, h)
        out["graph/safe_-1"] = np.where(np.broadcast_to(known.reshape(len(e), 1, 1), flags.shape), flags, -1).astype(np.int8)
    for player, table in tables.level0.items():
        out[f"graph/pi0_{player}"], out[f"graph/has_pi0_{player}"] = _rows_at(table.values, table.ok, e, h)
    memos: list[tuple[str, dict]] = [("policy", tables.policy), ("q", tables.q)]
    if with_w:
        memos.append(("w", tables.w))
    for prefix, memo in memos:
        for key, table in memo.items():
            name = f"{prefix}/{'_'.join(map(str, key))}"
            out[f"{name}/rows"], out[f"{name}/known"] = _rows_at(table.values, table.ok, e, h)
    return out


__all__ = ("lattice_models", "loaded_codes", "model_arrays")
