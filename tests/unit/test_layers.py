"""The packages' layers, read from the source with ``ast`` (docs/architecture.md).

``muav_core`` is the bottom and imports none of the others; ``sim_vehicles`` and
``ground_station`` sit above it and never import each other; ``muav`` (the ``muav``
command and the tools that span packages) is the top and may import all three.

Three rules, checked over every module of the four packages, counting imports at
module level and inside functions alike (an import inside a function is still an
edge of the graph; only an ``if TYPE_CHECKING:`` block is left out, since it never
runs):

- only ``muav_core/mavlink`` imports MAVLink's generated dialect
  (``pymavlink.dialects``, ``muav_core.mavlink.dialect``, ``pymavlink.mavutil``) or
  reaches it through ``translate.mav``; the tests are not walked, since they forge
  packets the station must refuse and so build raw frames on purpose;
- no import cycle among the modules;
- no module imports a package above its own, or a sibling.

A name passed to ``importlib.import_module`` that is not a literal hides an edge
from the walk, so it is itself a violation.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

LAYER = {"muav_core": 0, "sim_vehicles": 1, "ground_station": 1, "muav": 2}
"""Each package's layer: a module may import its own package and any package of a lower layer."""

DIALECT_MODULES = ("pymavlink.dialects", "muav_core.mavlink.dialect", "pymavlink.mavutil")
"""Modules (and their submodules) that only ``muav_core/mavlink`` may import."""

MAVLINK_HOME = "muav_core.mavlink"
TRANSLATE = "muav_core.mavlink.translate"



@dataclass(frozen=True)
class Import:
    """One import statement (or literal ``importlib.import_module``) of a module."""

    importer: str
    target: str
    line: int


def module_name(path: Path) -> str:
    """``muav_core/mavlink/links.py`` -> ``muav_core.mavlink.links``."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def modules() -> dict[str, Path]:
    """Every module of the four packages, by dotted name."""
    found: dict[str, Path] = {}
    for package in LAYER:
        for path in sorted((ROOT / package).rglob("*.py")):
            found[module_name(path)] = path
    return found


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def _walk_runtime(tree: ast.AST) -> Iterator[ast.AST]:
    """Every node of ``tree`` except the bodies of ``if TYPE_CHECKING:`` blocks."""
    stack: list[ast.AST] = [tree]
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, ast.If) and _is_type_checking(node.test):
            stack.extend(node.orelse)
            continue
        stack.extend(ast.iter_child_nodes(node))


def _resolve(importer: str, is_package: bool, level: int, module: str | None) -> str:
    """The absolute name of ``from <level dots><module> import ...`` in ``importer``."""
    if level == 0:
        return module or ""
    base = importer.split(".")
    base = base if is_package else base[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join([*base, module] if module else base)


@dataclass(frozen=True)
class Parsed:
    """What the walk reads from one module."""

    imports: tuple[Import, ...]
    dynamic: tuple[int, ...]
    """Lines calling ``importlib.import_module``/``__import__`` with a non-literal name."""
    translate_mav: tuple[int, ...]
    """Lines reaching the dialect as ``<translate>.mav``."""


@cache
def parse(name: str) -> Parsed:
    """The imports of module ``name``, its dynamic imports and its uses of ``translate.mav``."""
    path = modules()[name]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    is_package = path.name == "__init__.py"
    imports: list[Import] = []
    dynamic: list[int] = []
    translate_aliases: set[str] = set()
    nodes = list(_walk_runtime(tree))
    for node in nodes:
        if isinstance(node, ast.Import):
            for alias in node.names:
                imports.append(Import(name, alias.name, node.lineno))
                if alias.name == TRANSLATE and alias.asname:
                    translate_aliases.add(alias.asname)
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(name, is_package, node.level, node.module)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                # ``from package import module`` imports the module; ``from module import
                # name`` imports the module that defines the name.
                is_module = sub in modules() or sub.startswith(DIALECT_MODULES)
                imports.append(Import(name, sub if is_module else base, node.lineno))
                if sub == TRANSLATE:
                    translate_aliases.add(alias.asname or alias.name)
                if base == TRANSLATE and alias.name == "mav":
                    imports.append(Import(name, f"{TRANSLATE}.mav", node.lineno))
        elif isinstance(node, ast.Call) and _is_dynamic_import(node.func):
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                imports.append(Import(name, arg.value, node.lineno))
            else:
                dynamic.append(node.lineno)
    translate_mav = [
        node.lineno
        for node in nodes
        if isinstance(node, ast.Attribute)
        and node.attr == "mav"
        and isinstance(node.value, ast.Name)
        and node.value.id in translate_aliases
    ]
    return Parsed(tuple(imports), tuple(dynamic), tuple(translate_mav))


def _is_dynamic_import(func: ast.expr) -> bool:
    return (isinstance(func, ast.Name) and func.id == "__import__") or (
        isinstance(func, ast.Attribute) and func.attr == "import_module"
    )


def _owner(target: str) -> str | None:
    """The module of the four packages that ``target`` names, or ``None`` for others."""
    parts = target.split(".")
    while parts:
        candidate = ".".join(parts)
        if candidate in modules():
            return candidate
        parts.pop()
    return None


def graph() -> dict[str, set[str]]:
    """Module -> the modules of the four packages it imports (at run time)."""
    edges: dict[str, set[str]] = {name: set() for name in modules()}
    for name in modules():
        for imp in parse(name).imports:
            target = _owner(imp.target)
            if target is not None and target != name:
                edges[name].add(target)
    return edges


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0

    def visit(start: str) -> None:
        # Iterative, so that a deep chain of imports cannot exhaust Python's recursion.
        nonlocal counter
        work: list[tuple[str, Iterator[str]]] = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is None:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        top = stack.pop()
                        on_stack.discard(top)
                        component.append(top)
                        if top == node:
                            break
                    if len(component) > 1:
                        found.append(sorted(component))
            elif child not in index:
                index[child] = low[child] = counter
                counter += 1
                stack.append(child)
                on_stack.add(child)
                work.append((child, iter(sorted(edges[child]))))
            elif child in on_stack:
                low[node] = min(low[node], index[child])

    for name in sorted(edges):
        if name not in index:
            visit(name)
    return sorted(found)


def cycle_violations() -> set[str]:
    """One ``cycle: a <-> b <-> ...`` line per import cycle."""
    return {"cycle: " + " <-> ".join(c) for c in cycles(graph())}


def dialect_violations() -> set[str]:
    """Modules outside ``muav_core/mavlink`` that import or reach the generated dialect."""
    found: set[str] = set()
    for name in modules():
        if name == MAVLINK_HOME or name.startswith(MAVLINK_HOME + "."):
            continue
        parsed = parse(name)
        for imp in parsed.imports:
            if imp.target.startswith(DIALECT_MODULES) or imp.target == f"{TRANSLATE}.mav":
                found.add(f"dialect: {name} imports {imp.target} (line {imp.line})")
        if parsed.translate_mav:
            found.add(f"dialect: {name} uses translate.mav")
    return found


def layer_violations() -> set[str]:
    """Imports of a package above the importer's, or of a sibling; and dynamic imports."""
    found: set[str] = set()
    for name in modules():
        own = name.split(".")[0]
        parsed = parse(name)
        for imp in parsed.imports:
            other = imp.target.split(".")[0]
            if other in LAYER and other != own and LAYER[other] >= LAYER[own]:
                found.add(f"layer: {name} imports {imp.target} (line {imp.line})")
        for line in parsed.dynamic:
            found.add(f"layer: {name} imports a computed module name (line {line})")
    return found


def all_violations() -> set[str]:
    return cycle_violations() | dialect_violations() | layer_violations()


def test_the_walk_sees_every_package() -> None:
    """Guards the walk itself: every package is found and the known edges are read."""
    found = {name.split(".")[0] for name in modules()}
    assert found == set(LAYER)
    edges = graph()
    assert "muav_core.config" in edges["muav_core.sources"]
    # A function-level import is an edge: the demo imports the SITL launcher inside one.
    assert "muav.sitl" in edges["muav.demo"]


def test_cycles_are_found() -> None:
    """The cycle search finds a cycle in a graph made for it, and none in a chain."""
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


def test_type_checking_blocks_are_left_out_and_functions_are_not() -> None:
    tree = ast.parse(
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import hidden\nelse:\n    import shown\n"
        "def f() -> None:\n    import local\n"
    )
    seen = {a.name for n in _walk_runtime(tree) if isinstance(n, ast.Import) for a in n.names}
    assert seen == {"shown", "local"}


def test_relative_imports_resolve() -> None:
    assert _resolve("muav_core.mavlink.links", False, 1, "framing") == "muav_core.mavlink.framing"
    assert _resolve("muav_core.mavlink", True, 1, "links") == "muav_core.mavlink.links"
    assert _resolve("muav_core.mavlink.links", False, 2, "config") == "muav_core.config"


def test_no_violation() -> None:
    """No dialect import outside muav_core/mavlink, no import cycle, no upward import."""
    found = sorted(all_violations())
    assert not found, "\n".join(found)
