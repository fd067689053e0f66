"""Region tables for the pair games of a game with several other agents (the pairwise model).

With the pairwise model (:class:`chmpc.engine.multi.PairwiseModels`) every number a decision
reads comes from the two-player pair games (ego, human j). Their region tables are the
two-player ones (:func:`chmpc.eval.region.build_store`), built from the starts of each pair:

- **which pair games**: pair j's tables are keyed by its game's configuration *without its
  start* (``initial``, which only places the cars: the game's numbers do not read it), its spec,
  its starts, D and the code digest. Pairs with equal keys (the crossing's humans: one
  intersection game and one prior) share one store;
- **which starts**: every (ego, human) row the start distribution can draw for a human j-th in
  its queue (``pair_support(game, j)`` for j = 1..``max_humans(game)``, the most one queue
  holds; ``check_room(game)`` refuses a game with more), so one region serves every M. A
  factored game's lattice is a product of per-player lattices (each player's
  block moves by its own action), so the region of a set of starts is the region of the
  product of its per-player blocks: the starts are replaced by that product
  (:func:`block_product`) and two start sets with the same blocks share one key and one store.

Decisions read the tables for the first D steps of an episode from any start; past them (or
out of the starts) the models compute on the spot, exactly.
"""

from __future__ import annotations

import hashlib
import inspect
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from chmpc.core.errors import ConfigError
from chmpc.core.factored import FactoredGame
from chmpc.core.game import FloatArray, Game, GameSpec
from chmpc.core.multigame import MultiGame, MultiSpec
from chmpc.core.validation import is_int
from chmpc.engine.lattice_store import FORMAT, LatticeStore
from chmpc.engine.multi import PairwiseModels
from chmpc.engine.tables import fingerprint
from chmpc.eval.region import RegionBuild, build_store, code_digest

#: D of the crossing's pair region (its stored models cover P_{D + N - 1}, 12 steps from the starts
#: at N = 3): about 115 s and 194 MB to build on the shared 2-core machine, and 12 of 397 M = 3
#: decisions at steps >= D (bench/README, ``bench_crossing.py``); D = 8 left the M = 4 p99 near 1 s.
PAIR_REGION_DEPTH = 10


class PairStarts(Protocol):
    """A start distribution of a game with several agents that enumerates its pair starts
    (:class:`chmpc.scenarios.crossing.CrossingStarts`)."""

    def max_humans(self, scenario: Any) -> int: ...

    def check_room(self, scenario: Any) -> None: ...

    def pair_support(self, scenario: Any, j: int) -> FloatArray: ...


def block_product(game: FactoredGame, rows: FloatArray) -> FloatArray:
    """The product of the distinct player blocks of ``rows`` (each player's columns, sorted), as
    state rows: every (ego block, other block) combination once, in a fixed order."""
    rows = np.asarray(rows, dtype=np.float64) + 0.0
    cols = [np.asarray(game.player_columns(p), dtype=np.int64) for p in (1, 2)]
    e, h = (np.unique(rows[:, c], axis=0) for c in cols)
    out = np.empty((len(e) * len(h), rows.shape[1]))
    out[:, cols[0]] = np.repeat(e, len(h), axis=0)
    out[:, cols[1]] = np.tile(h, (len(e), 1))
    return out


def pair_starts(game: MultiGame, starts: PairStarts) -> dict[int, FloatArray]:
    """For each pair j = 1..starts.max_humans(game), pair j's start rows."""
    return {j: starts.pair_support(game, j) for j in range(1, starts.max_humans(game) + 1)}


def pair_settings(game: MultiGame, j: int) -> dict[str, Any]:
    """Pair j's configuration without its start: the fields of ``game.config.pair_config(j)``
    but ``initial`` (ConfigError for a game whose config states no pair configs)."""
    config = getattr(getattr(game, "config", None), "pair_config", None)
    pair = config(j) if callable(config) else None
    if not is_dataclass(pair):
        raise ConfigError("game", "its .config must state each pair's config (pair_config(j)) to key "
                                  "the pair region tables")
    return {f.name: getattr(pair, f.name) for f in fields(pair) if f.name != "initial"}


def pair_key(settings: dict[str, Any], pair_game: Game, spec: GameSpec, starts: FloatArray, depth: int) -> str:
    """The store key of a pair game's region (module docstring): its config without ``initial``
    (``settings``), the game's class, the spec (every field), the digest of the start rows, D,
    the format and the code digest (chmpc's and the pair game's module)."""
    rows = hashlib.sha256(np.ascontiguousarray(starts, dtype=np.float64).tobytes()).hexdigest()[:16]
    code = code_digest(inspect.getsourcefile(type(pair_game)) or "")
    return fingerprint((type(pair_game).__name__, settings, repr(spec), rows, int(depth), FORMAT, code), spec)


def _regions(game: MultiGame, spec: MultiSpec, starts: PairStarts, depth: int
             ) -> tuple[dict[str, tuple[Game, GameSpec, FloatArray]], tuple[str, ...]]:
    """The distinct pair regions {key: (pair game, pair spec, start rows)} and each agent's key."""
    if not (is_int(depth) and depth >= 0):
        raise ConfigError("table_depth", f"must be an integer >= 0, got {depth!r}")
    spec.for_agents(game.n_agents)
    starts.check_room(game)
    support = pair_starts(game, starts)
    rows = np.concatenate(list(support.values()))  # every pair start any human can have
    regions: dict[str, tuple[Game, GameSpec, FloatArray]] = {}
    keys = []
    for j in range(1, game.n_agents + 1):
        pair_game, pair_spec = game.pair_game(j), spec.pair_spec(j)
        if not isinstance(pair_game, FactoredGame):
            raise ConfigError("game", f"pair game {j} is not a FactoredGame: it can have no region tables")
        product = block_product(pair_game, rows)
        key = pair_key(pair_settings(game, j), pair_game, pair_spec, product, depth)
        regions.setdefault(key, (pair_game, pair_spec, product))
        keys.append(key)
    return regions, tuple(keys)


def pair_region_keys(game: MultiGame, spec: MultiSpec, starts: PairStarts, depth: int = PAIR_REGION_DEPTH
                     ) -> tuple[str, ...]:
    """Each agent's region key (``[j-1]`` pair j's): agents with one key read one store."""
    return _regions(game, spec, starts, depth)[1]


def pair_directory(cache_dir: str | Path, key: str, name: str = "pair") -> Path:
    """Where a pair region's store lives: ``cache_dir / "{name}-pair-region-{key}"``."""
    return Path(cache_dir) / f"{name}-pair-region-{key}"


def build_pair_regions(game: MultiGame, spec: MultiSpec, starts: PairStarts, cache_dir: str | Path,
                       depth: int = PAIR_REGION_DEPTH, name: str = "pair",
                       progress: bool = False) -> dict[str, RegionBuild]:
    """Each distinct pair region's store ({key: build}), found in ``cache_dir`` or built."""
    return _build(_regions(game, spec, starts, depth)[0], cache_dir, depth, name, progress)


def _build(regions: dict[str, tuple[Game, GameSpec, FloatArray]], cache_dir: str | Path, depth: int,
           name: str, progress: bool) -> dict[str, RegionBuild]:
    return {key: build_store(g, sp, rows, depth, pair_directory(cache_dir, key, name), key,
                             label=f"tables {name} pair", progress=progress)
            for key, (g, sp, rows) in regions.items()}


def pair_region_models(game: MultiGame, spec: MultiSpec, starts: PairStarts, cache_dir: str | Path,
                       depth: int = PAIR_REGION_DEPTH, name: str = "pair", backend: str = "auto",
                       progress: bool = False) -> PairwiseModels:
    """Pairwise models whose pairs read their regions' stores (built first where absent); one
    store object per distinct region, so the pairs that share it share one memo."""
    regions, keys = _regions(game, spec, starts, depth)
    _build(regions, cache_dir, depth, name, progress)
    opened: dict[tuple[str, int], LatticeStore] = {}  # one store object per region and pair game object
    stores = []
    for j, key in enumerate(keys, start=1):
        g = game.pair_game(j)
        if (key, id(g)) not in opened:
            opened[(key, id(g))] = LatticeStore(pair_directory(cache_dir, key, name), g, spec.pair_spec(j), key=key)
        stores.append(opened[(key, id(g))])
    return PairwiseModels(game, spec, backend=backend, stores=stores)


__all__ = ("PAIR_REGION_DEPTH", "PairStarts", "block_product", "build_pair_regions", "pair_directory",
           "pair_key", "pair_region_keys", "pair_region_models", "pair_settings", "pair_starts")
