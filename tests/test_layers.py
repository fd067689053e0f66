"""The layers of the package, read off its source: every import (at the top, inside functions,
under TYPE_CHECKING) runs from a layer to one it may use, and no module imports a private name
of another.

    core      <- nothing of chmpc but core
    engine    <- core
    scenarios <- core
    studies   <- core, engine, scenarios
    eval      <- core, engine, scenarios (not viz, studies or the CLI)
    viz       <- anything but the CLI, the engine and gym
    gym       <- core, engine, scenarios, eval, viz (the Gymnasium environments and the policy)
    adapters  <- core, engine, scenarios, eval, gym (other simulators: highway-env)
    cli       <- anything
    chmpc     (the facade, chmpc/__init__.py) <- core, engine, eval's episode API

Importing the facade (``import chmpc``, ``from chmpc import x``) counts as importing the engine.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from functools import cache
from pathlib import Path


SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "chmpc"
FACADE = "chmpc"

#: Which layers each layer may import (its own always).
ALLOWED: dict[str, frozenset[str]] = {
    "core": frozenset({"core"}),
    "engine": frozenset({"core", "engine"}),
    "scenarios": frozenset({"core", "scenarios"}),
    "studies": frozenset({"core", "engine", "scenarios", "studies"}),
    "eval": frozenset({"core", "engine", "scenarios", "eval"}),
    "viz": frozenset({"core", "scenarios", "studies", "eval", "viz"}),
    "gym": frozenset({"core", "engine", "scenarios", "eval", "viz", "gym"}),
    "adapters": frozenset({"core", "engine", "scenarios", "eval", "gym", "adapters"}),
    "cli": frozenset({"core", "engine", "scenarios", "studies", "eval", "viz", "gym", "adapters", "cli", FACADE}),
    FACADE: frozenset({"core", "engine"}),
}
#: Modules outside those layers that the facade may import too: eval's episode API.
FACADE_EXTRA = ("chmpc.eval", "chmpc.eval.episode")



@dataclass(frozen=True)
class Arrow:
    """``importer`` (at path:line) imports ``imported`` (a module, or module.name for a name
    inside it), or reads it as an attribute of an imported module."""

    path: str
    line: int
    importer: str
    imported: str
    attribute: bool = False  # an attribute read of an imported module, not an import statement

    def __str__(self) -> str:
        return f"{self.path}:{self.line} {self.importer} -> {self.imported}"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_package(path: Path) -> bool:
    return path.name == "__init__.py"


def resolve(importer: str, package: bool, module: str | None, level: int) -> str:
    """The absolute name of a (possibly relative) ``from`` import's module."""
    if level == 0:
        return module or ""
    base = importer.split(".") if package else importer.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, module] if module else base)


def is_module(name: str) -> bool:
    """Whether ``name`` is a module or package of chmpc (as opposed to a name inside one)."""
    rel = Path(*name.split("."))
    return (SRC / rel).with_suffix(".py").is_file() or (SRC / rel / "__init__.py").is_file()


def imports_of(node: ast.AST, importer: str, package: bool) -> list[tuple[str, str, str]]:
    """(imported, local name, what the local name refers to) of an import statement;
    ``from m import x`` imports m.x (a module or a name inside m)."""
    if isinstance(node, ast.Import):  # ``import a.b`` binds a; ``import a.b as c`` binds c to a.b
        return [(a.name, a.asname, a.name) if a.asname else (a.name, *[a.name.partition(".")[0]] * 2)
                for a in node.names]
    if isinstance(node, ast.ImportFrom):
        base = resolve(importer, package, node.module, node.level)
        return [(base, "*", base) if a.name == "*" else (f"{base}.{a.name}", a.asname or a.name, f"{base}.{a.name}")
                for a in node.names]
    return []


def dotted(node: ast.AST) -> str | None:
    """``a.b.c`` of an attribute chain on a plain name, else None."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        head = dotted(node.value)
        return None if head is None else f"{head}.{node.attr}"
    return None


def in_chmpc(name: str) -> bool:
    return name == FACADE or name.startswith(FACADE + ".")


def arrows_in(source: str, importer: str, package: bool, path: str) -> list[Arrow]:
    """Every chmpc -> chmpc import in ``source`` (also inside functions and under
    TYPE_CHECKING), and every attribute read of an imported chmpc module (``kernels._x``)."""
    tree = ast.parse(source, filename=path)
    arrows = []
    modules: dict[str, str] = {}  # local name -> the chmpc module it is bound to
    for node in ast.walk(tree):
        for imported, local, target in imports_of(node, importer, package):
            if in_chmpc(imported):
                arrows.append(Arrow(path, node.lineno, importer, imported))
                if is_module(target):
                    modules[local] = target
    inner = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Attribute)}
    for node in ast.walk(tree):
        chain = dotted(node) if isinstance(node, ast.Attribute) and id(node) not in inner else None
        head, _, rest = (chain or "").partition(".")
        if head in modules:
            read = attribute_read(f"{modules[head]}.{rest}")
            if read is not None:
                arrows.append(Arrow(path, node.lineno, importer, read, attribute=True))
    return arrows


def attribute_read(chain: str) -> str | None:
    """module.name for the name read from the deepest module of a dotted chain (None if it
    names a module only)."""
    parts = chain.split(".")
    deepest = max(i for i in range(1, len(parts) + 1) if is_module(".".join(parts[:i])))
    return ".".join(parts[: deepest + 1]) if deepest < len(parts) else None


@cache
def all_arrows() -> tuple[Arrow, ...]:
    """The arrows of every module of the package."""
    return tuple(arrow for path in sorted(PACKAGE.rglob("*.py"))
                 for arrow in arrows_in(path.read_text(), module_name(path), is_package(path),
                                        str(path.relative_to(SRC.parent))))


def imported_module(arrow: Arrow) -> str:
    """The module an arrow loads: m.x itself if it is a module, else m."""
    return arrow.imported if is_module(arrow.imported) else arrow.imported.rpartition(".")[0]


def layer(module: str) -> str:
    """The layer of a chmpc module: its first sub-package, or the facade for ``chmpc`` itself."""
    parts = module.split(".")
    return FACADE if len(parts) == 1 else parts[1]


def wrong_way(arrow: Arrow) -> bool:
    """An import statement to a layer its importer may not use (attribute reads follow their import)."""
    if arrow.attribute:
        return False
    source, target = layer(arrow.importer), imported_module(arrow)
    if arrow.importer == FACADE and target in FACADE_EXTRA:
        return False
    return layer(target) not in ALLOWED.get(source, frozenset())  # a module outside the layers may use none


def private_import(arrow: Arrow) -> bool:
    """``from m import _x`` / ``import m._x`` with m another module (dunders are not private)."""
    last = arrow.imported.rpartition(".")[2]
    private = last.startswith("_") and not (last.startswith("__") and last.endswith("__"))
    return private and imported_module(arrow) != arrow.importer


def offending(predicate) -> list[Arrow]:  # noqa: ANN001
    return [a for a in all_arrows() if predicate(a)]


def report(title: str, arrows: list[Arrow]) -> str:
    return "\n".join([title, *(f"  {a}" for a in arrows)])


# -- the walk sees what it must ------------------------------------------------------------
def test_the_walk_reads_every_layer() -> None:
    arrows = all_arrows()
    assert {layer(a.importer) for a in arrows} == set(ALLOWED)
    modules = {module_name(p) for p in PACKAGE.rglob("*.py")}
    assert {layer(m) for m in modules} == set(ALLOWED)  # no module outside the layers
    assert module_name(PACKAGE / "engine" / "solver" / "__init__.py") == "chmpc.engine.solver"


SAMPLE = """
from __future__ import annotations
import numpy as np
from typing import TYPE_CHECKING
import chmpc.core.game
from chmpc.core import tabular as tables
from . import levelk
from ..core.errors import ConfigError as E
if TYPE_CHECKING:
    from chmpc.scenarios.base import DrivingGame

def later():
    from chmpc.studies.reproduce import reproduce
    return tables._int_array, chmpc.core.game._hidden.attr, levelk.softmax, np.pi
"""


def test_the_walk_sees_imports_anywhere_and_attributes_of_imported_modules() -> None:
    arrows = arrows_in(SAMPLE, "chmpc.engine.belief", False, "x.py")
    assert {(a.imported, a.attribute): a.line for a in arrows} == {
        ("chmpc.core.game", False): 5, ("chmpc.core.tabular", False): 6,
        ("chmpc.engine.levelk", False): 7, ("chmpc.core.errors.ConfigError", False): 8,
        ("chmpc.scenarios.base.DrivingGame", False): 10, ("chmpc.studies.reproduce.reproduce", False): 13,
        ("chmpc.core.tabular._int_array", True): 14, ("chmpc.core.game._hidden", True): 14,
        ("chmpc.engine.levelk.softmax", True): 14,
    }
    assert {a.imported for a in arrows if wrong_way(a)} == {"chmpc.scenarios.base.DrivingGame",
                                                          "chmpc.studies.reproduce.reproduce"}
    assert {a.imported for a in arrows if private_import(a)} == {"chmpc.core.tabular._int_array",
                                                               "chmpc.core.game._hidden"}


# -- the package -------------------------------------------------------------------------
def test_every_import_runs_down_the_layers() -> None:
    bad = offending(wrong_way)
    assert not bad, report("imports that run the wrong way (file:line importer -> imported):", bad)


def test_no_module_imports_a_private_name_of_another() -> None:
    bad = offending(private_import)
    assert not bad, report("private names imported across modules (file:line importer -> imported):", bad)

