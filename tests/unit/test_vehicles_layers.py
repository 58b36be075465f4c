"""The emulated vehicles know no wire and form no import cycle (read from the source)."""

from __future__ import annotations

import ast
from pathlib import Path

import sim_vehicles

PACKAGE = Path(sim_vehicles.__file__).parent
TOOLS = frozenset({"bench", "calibrate", "faultgrid", "px4probe", "px4sitl", "sitl"})
"""Tools that drive a real wire peer (SITL, a ground station) and sit beside the runtime."""
MESSAGE_READERS = frozenset({"get_type", "get_srcSystem", "get_srcComponent", "get_msgbuf",
                             "get_msgId"})  # fmt: skip


def _modules() -> dict[str, ast.Module]:
    return {p.stem: ast.parse(p.read_text(), str(p)) for p in sorted(PACKAGE.glob("*.py"))}


def _imports(tree: ast.Module) -> set[str]:
    """Every module a tree imports, at any depth (function-level imports included)."""
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def _wire_uses(tree: ast.Module) -> list[str]:
    """What in ``tree`` reads or writes MAVLink itself instead of through muav_core.mavlink."""
    found = [f"import {m}" for m in _imports(tree) if m.split(".")[0] == "pymavlink"]
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in ("mav", "MAVLink"):
            found.append(f"line {node.lineno}: .{node.attr}")
        if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr in MESSAGE_READERS):  # fmt: skip
            found.append(f"line {node.lineno}: .{node.func.attr}()")
    return found


def test_the_tree_walked_is_the_package() -> None:
    mods = _modules()
    assert {"aircraft", "profiles", "payload", "fleet", "timesource"} <= set(mods)


def test_no_wire_outside_muav_core_mavlink() -> None:
    leaks = {name: uses for name, tree in _modules().items()
             if name not in TOOLS and (uses := _wire_uses(tree))}  # fmt: skip
    assert leaks == {}


def test_the_checker_sees_a_leak() -> None:
    tree = ast.parse("from muav_core.mavlink import translate as tr\n"
                     "p = tr.mav.MAVLink(None)\nt = m.get_type()\n")  # fmt: skip
    assert sorted(_wire_uses(tree)) == ["line 2: .MAVLink", "line 2: .mav", "line 3: .get_type()"]


def test_no_runtime_module_imports_the_ground_station() -> None:
    up = {name: sorted(m for m in _imports(tree) if m.split(".")[0] == "ground_station")
          for name, tree in _modules().items() if name not in TOOLS}  # fmt: skip
    assert {name: ms for name, ms in up.items() if ms} == {}


def test_no_import_cycle_within_the_package() -> None:
    mods = _modules()
    graph = {name: {m.split(".")[1] for m in _imports(tree)
                    if m.startswith("sim_vehicles.") and m.split(".")[1] in mods} - {name}
             for name, tree in mods.items()}  # fmt: skip
    done: set[str] = set()

    def visit(name: str, path: tuple[str, ...]) -> None:
        assert name not in path, f"import cycle: {' -> '.join((*path, name))}"
        if name in done:
            return
        for dep in sorted(graph[name]):
            visit(dep, (*path, name))
        done.add(name)

    for name in sorted(graph):
        visit(name, ())
    assert graph["profiles"] >= {"aircraft"} and "profiles" not in graph["aircraft"]
