"""Lattice tables on disk, memory-mapped, read by the models state by state.

A :class:`~chmpc.engine.lattice.LatticeTables` holds the level-k models of a factored game over
the whole region a start distribution reaches (Eq. levelk_policy on every product state of a
rectangle P_t). :func:`save_store` writes what a decision reads there to a directory of ``.npy``
files; :class:`LatticeStore` opens them as memory maps (nothing is read until asked for, and
processes that open the same files share one copy in the page cache) and answers, for any
state rows, the stored numbers of the states that lie in the region:

- Q^{i,k} (the policy is softmax(Q / temperature), recomputed row by row exactly as the memo
  computes it) for each stored model;
- the ego's step data on P_t: R^1(x, u^1, u^2) at every pair (stored as codes into the table
  of its distinct values: a driving game's R^1 takes a few hundred values, so one byte or two
  per entry instead of eight, exactly) and whether each step is safe (bits).

:class:`chmpc.engine.levelk.LevelKModels` and :class:`chmpc.engine.graph.GameGraph` take a store
and fill their memo from it before computing anything; a state outside the region, or a model
not stored, is computed on the spot as without a store. The numbers are the memo's own, bit for
bit (held to the cold models by the tests).

Layout of a store directory: ``meta.json`` (format, key, depth, shapes, the models stored) and
one file per array; written into a temporary directory renamed into place, so a store is
complete or absent, never half written.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.factored import require_factored
from chmpc.core.game import FloatArray, Game, GameSpec, IntArray
from chmpc.engine.lattice import LatticeTables

#: Bumped whenever the files' meaning changes.
FORMAT = 1
SCOPES = ("ego", "all")


@dataclass(frozen=True)
class StoreInfo:
    """What a store holds: its key, the depth t of P_t (the ego's step data), the models
    (player, level) stored, and its size on disk in bytes."""

    key: str
    depth: int
    models: tuple[tuple[int, int], ...]
    nbytes: int


def save_store(tables: LatticeTables, directory: str | Path, key: str, scope: str = "ego") -> StoreInfo:
    """Write ``tables`` (built with ``ego_steps=True``) to ``directory`` under ``key``: the
    models pi^{2,k}, k in K (``scope="ego"``: what the ego's decisions, its belief and level-k
    humans in K read) or every model built (``"all"``), and the ego's step data on P_depth."""
    if scope not in SCOPES:
        raise ConfigError("scope", f"must be one of {list(SCOPES)}, got {scope!r}")
    if tables.safe is None:
        raise ConfigError("tables", "the store needs the ego's step data: build with ego_steps=True")
    directory = Path(directory)
    tmp = directory.with_name(directory.name + f".tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    keys = sorted(tables.q) if scope == "all" else [(2, k) for k in tables.spec.levels if k >= 1]
    for p, lattice in zip((1, 2), tables.lattices):
        np.save(tmp / f"blocks{p}.npy", lattice.states)
    for player, k in keys:
        q = tables.q[(player, k)]
        np.save(tmp / f"q{player}_{k}.npy", q.values)
        np.save(tmp / f"ok{player}_{k}.npy", q.ok)
    ne, nh = tables.rect(tables.depth)
    try:
        values, codes = tables.rewards[1].recoded(ne, nh)
    except ValueError:
        raise ConfigError("tables", "R^1 is not known at every entry of P_depth") from None
    np.save(tmp / "r1_values.npy", values)
    np.save(tmp / "r1_codes.npy", codes)
    pairs = tables.safe.shape[2] * tables.safe.shape[3]
    np.save(tmp / "safe_bits.npy", np.packbits(tables.safe.reshape(ne, nh, pairs) > 0, axis=2))
    meta = {"format": FORMAT, "key": key, "depth": int(tables.depth), "n_actions": list(tables.game.n_actions),
            "state_dim": int(tables.game.state_dim), "rect": [int(ne), int(nh)],
            "models": [list(m) for m in keys]}
    (tmp / "meta.json").write_text(json.dumps(meta, indent=1))
    _move_into_place(tmp, directory)
    return StoreInfo(key, int(tables.depth), tuple(keys), _directory_bytes(directory))


def _move_into_place(tmp: Path, directory: Path) -> None:
    """Rename the complete store ``tmp`` to ``directory``. A complete store already there (a
    concurrent builder of the same key finished first) is kept and ``tmp`` dropped; an
    incomplete one (no meta.json) is replaced."""
    if directory.exists() and not (directory / "meta.json").is_file():
        shutil.rmtree(directory, ignore_errors=True)
    try:
        tmp.replace(directory)
    except OSError:
        if not (directory / "meta.json").is_file():
            raise
        shutil.rmtree(tmp, ignore_errors=True)


def _directory_bytes(directory: Path) -> int:
    return sum(f.stat().st_size for f in directory.iterdir() if f.is_file())


class _BlockIndex:
    """Exact lookup of one player's blocks (rows of floats, compared bit for bit) in a lattice."""

    def __init__(self, blocks: FloatArray) -> None:
        self._void = np.dtype((np.void, blocks.dtype.itemsize * blocks.shape[1]))
        keys = np.ascontiguousarray(blocks + 0.0).view(self._void).ravel()
        self._order = np.argsort(keys, kind="stable")
        self._sorted = keys[self._order]

    def find(self, blocks: FloatArray) -> IntArray:
        """The lattice index of each block, -1 where it is not in the lattice."""
        keys = np.ascontiguousarray(blocks, dtype=np.float64).view(self._void).ravel()
        if len(self._sorted) == 0:
            return np.full(len(keys), -1, dtype=np.int64)
        pos = np.minimum(np.searchsorted(self._sorted, keys), len(self._sorted) - 1)
        return np.where(self._sorted[pos] == keys, self._order[pos], -1).astype(np.int64)


class LatticeStore:
    """A store written by :func:`save_store`, opened as memory maps (module docstring).

    ``key``: when given, the store must have been saved under it (else ConfigError: a store
    made for another configuration is never read)."""

    def __init__(self, directory: str | Path, game: Game, spec: GameSpec, key: str | None = None) -> None:
        directory = Path(directory)
        meta_path = directory / "meta.json"
        if not meta_path.is_file():
            raise ConfigError("tables", f"no lattice store at {directory}")
        meta = json.loads(meta_path.read_text())
        if meta.get("format") != FORMAT:
            raise ConfigError("tables", f"{directory} holds store format {meta.get('format')}, this version reads {FORMAT}")
        if key is not None and meta["key"] != key:
            raise ConfigError("tables", f"{directory} was built for another configuration ({meta['key']}, not {key})")
        if tuple(meta["n_actions"]) != tuple(int(a) for a in game.n_actions) or meta["state_dim"] != game.state_dim:
            raise ConfigError("tables", f"{directory} was built for a game of other actions or states")
        self.game, self.spec, self.directory = require_factored(game), spec, directory
        self.key: str = meta["key"]
        self.depth: int = int(meta["depth"])
        self._columns = [np.asarray(self.game.player_columns(p), dtype=np.int64) for p in (1, 2)]
        self._index = [_BlockIndex(np.load(directory / f"blocks{p}.npy")) for p in (1, 2)]
        self._q = {(int(p), int(k)): (self._map(f"q{p}_{k}"), self._map(f"ok{p}_{k}")) for p, k in meta["models"]}
        #: The (player, level) models the store holds (read on every memo miss: kept, not rebuilt).
        self.models: tuple[tuple[int, int], ...] = tuple(self._q)
        self._rect = tuple(int(n) for n in meta["rect"])
        self._r1_values = np.load(directory / "r1_values.npy")
        self._r1_codes = self._map("r1_codes")
        self._safe_bits = self._map("safe_bits")

    def _map(self, name: str) -> np.ndarray:
        # a plain view of the map: indexing the memmap subclass costs more than the read
        return np.asarray(np.load(self.directory / f"{name}.npy", mmap_mode="r"))

    def info(self) -> StoreInfo:
        return StoreInfo(self.key, self.depth, self.models, _directory_bytes(self.directory))

    def locate(self, rows: FloatArray) -> tuple[IntArray, IntArray]:
        """(e, h): each state's block index in each player's lattice, -1 where it has none."""
        rows = np.asarray(rows, dtype=np.float64).reshape(-1, self.game.state_dim) + 0.0
        return tuple(index.find(rows[:, cols]) for index, cols in zip(self._index, self._columns))  # type: ignore[return-value]

    def q_rows(self, player: int, k: int, rows: FloatArray) -> tuple[FloatArray, np.ndarray]:
        """(Q^{player,k} rows, whether stored) at the states; rows not stored read 0."""
        return self.q_at(player, k, *self.locate(rows))

    def ego_step_rows(self, rows: FloatArray) -> tuple[FloatArray, np.ndarray, np.ndarray]:
        """(R^1 (M, |U^1|, |U^2|), step safe as int8 of that shape, whether stored) at the states."""
        return self.ego_steps_at(*self.locate(rows))

    def q_at(self, player: int, k: int, e: IntArray, h: IntArray) -> tuple[FloatArray, np.ndarray]:
        """:meth:`q_rows` at located states (e, h) (:meth:`locate`)."""
        q, ok = self._q[(player, k)]
        found = _inside(e, h, ok.shape)
        found[found] = ok[e[found], h[found]]
        out = np.zeros((len(e), q.shape[2]))
        out[found] = q[e[found], h[found]]
        return out, found

    def ego_steps_at(self, e: IntArray, h: IntArray) -> tuple[FloatArray, np.ndarray, np.ndarray]:
        """:meth:`ego_step_rows` at located states (e, h) (:meth:`locate`)."""
        a1, a2 = (int(a) for a in self.game.n_actions)
        found = _inside(e, h, self._rect)
        r1 = np.zeros((len(e), a1, a2))
        safe = np.zeros((len(e), a1, a2), dtype=np.int8)
        if found.any():
            r1[found] = self._r1_values[self._r1_codes[e[found], h[found]]]
            bits = np.unpackbits(self._safe_bits[e[found], h[found]], axis=1, count=a1 * a2)
            safe[found] = bits.reshape(-1, a1, a2).astype(np.int8)
        return r1, safe, found


def _inside(e: IntArray, h: IntArray, shape: Sequence[int]) -> np.ndarray:
    return (e >= 0) & (h >= 0) & (e < shape[0]) & (h < shape[1])


__all__ = ("FORMAT", "LatticeStore", "SCOPES", "StoreInfo", "save_store")
