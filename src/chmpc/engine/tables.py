"""Offline tables of the level-k models, and their cache on disk.

The online decision at x needs pi^{2,sigma} at the states the ego predicts, and each of those
the nested models below it; computed cold that is most of a decision's time. Tabulating the
models offline on every state reachable from a set of starts (any actions of either player,
up to a depth) makes the online decision a lookup. The tables are the exact memo of
:class:`chmpc.engine.levelk.LevelKModels` (nothing is approximated); a state outside them is simply
computed on the spot. Saved tables are keyed by a fingerprint of the game's configuration and
of the model settings, so a changed scenario never reads stale numbers.
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from chmpc.core.version import __version__
from chmpc.core.game import FloatArray, Game, GameSpec, IntArray
from chmpc.engine.graph import distinct_ids
from chmpc.engine.levelk import LevelKModels


@dataclass(frozen=True)
class TableBuild:
    """What :func:`tabulate` did: states tabulated (roots), states the graph holds, seconds."""

    roots: int
    states: int
    seconds: float


def reachable(models: LevelKModels, starts: FloatArray, depth: int,
              stop: Callable[[FloatArray], bool] | None = None) -> IntArray:
    """Ids of the states reachable from ``starts`` in at most ``depth`` steps under any actions,
    sorted; a state where ``stop(state)`` holds is kept but not expanded (the episode ends there).

    Breadth first, with the states seen so far marked in a table over the graph's ids (the
    graph grows as the frontier is stepped, so the table grows with it)."""
    if depth < 0:
        raise ValueError(f"depth must be >= 0, got {depth}")
    graph = models.graph
    ids = graph.intern(np.atleast_2d(np.asarray(starts, dtype=np.float64)))
    frontier = distinct_ids(ids, graph.n_states)
    seen = np.zeros(graph.n_states, dtype=np.bool_)
    seen[frontier] = True
    for _ in range(depth):
        if stop is not None and len(frontier):
            rows = graph.rows(frontier)
            frontier = frontier[~np.array([stop(r) for r in rows], dtype=bool)]
        if not len(frontier):
            break
        nxt = graph.successors(frontier).ravel()
        if len(seen) < graph.n_states:
            seen = np.concatenate([seen, np.zeros(graph.n_states - len(seen), dtype=np.bool_)])
        frontier = distinct_ids(nxt[~seen[nxt]], graph.n_states)
        seen[frontier] = True
    return np.flatnonzero(seen)


def tabulate(models: LevelKModels, starts: FloatArray, depth: int,
             stop: Callable[[FloatArray], bool] | None = None) -> TableBuild:
    """Compute pi^{2,k} for every k in K (and all it rests on) wherever an episode from ``starts``
    of at most ``depth`` steps can need it: on the states it can visit (:func:`reachable`, ending
    where ``stop`` holds) and the N - 1 steps the ego predicts beyond each of them."""
    t0 = time.perf_counter()
    visited = reachable(models, starts, depth, stop)
    ids = reachable(models, models.graph.rows(visited), models.spec.horizon - 1)
    for k in models.spec.levels:
        models.policy_ids(2, k, ids)
    graph = models.graph  # and what the ego's own prediction reads at those states
    graph.successors(ids)
    graph.rewards(1, ids)
    if graph.game.time_invariant_safety:
        graph.step_safe(ids, 0)
    return TableBuild(roots=len(ids), states=models.graph.n_states, seconds=time.perf_counter() - t0)


def fingerprint(config: object, spec: GameSpec) -> str:
    """A key for saved tables: the game's configuration, the model settings, the package version."""
    blob = json.dumps({"config": repr(config), "horizon": spec.horizon, "discount": spec.discount,
                       "temperature": spec.temperature, "version": __version__}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def save_tables(models: LevelKModels, path: str | Path, key: str) -> Path:
    """Write the models' memo to ``path`` (.npz) under ``key``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **{"key": np.array(key)}, **models.state_arrays(ego_only=True))
    tmp.replace(path)  # never a half-written table
    return path


def load_tables(game: Game, spec: GameSpec, path: str | Path, key: str) -> LevelKModels | None:
    """Models restored from ``path``, or None when there is no file or it was made for another key."""
    path = Path(path)
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        if str(data["key"]) != key:
            return None
        arrays = {k: data[k] for k in data.files if k != "key"}
    models = LevelKModels(game, spec)
    models.restore(arrays)
    return models


def cached_models(game: Game, spec: GameSpec, config: object, cache_dir: str | Path,
                  starts: FloatArray, depth: int,
                  stop: Callable[[FloatArray], bool] | None = None,
                  name: str = "game") -> tuple[LevelKModels, TableBuild | None]:
    """The models with tables for ``starts`` to ``depth``: from the cache when it has them,
    else built and saved. Returns the models and the build (None when read from the cache)."""
    key = fingerprint((config, np.asarray(starts).tolist(), depth), spec)
    path = Path(cache_dir) / f"{name}-{key}.npz"
    models = load_tables(game, spec, path, key)
    if models is not None:
        return models, None
    models = LevelKModels(game, spec)
    build = tabulate(models, starts, depth, stop)
    save_tables(models, path, key)
    return models, build


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/chmpc`` (``~/.cache/chmpc`` by default)."""
    import os

    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "chmpc"


__all__: Sequence[str] = ("TableBuild", "cached_models", "default_cache_dir", "fingerprint",
                          "load_tables", "reachable", "save_tables", "tabulate")
