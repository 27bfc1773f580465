"""The import graph of streamer and firmware_protocol, read from the source (ast): no cycle, and
every arrow points down the layers (firmware_protocol knows nothing of streamer; the planner nothing
of tables, protocols, transports, the loop or the command line; and so on)."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("firmware_protocol", "streamer")

# Layers, lowest first, as streamer/ARCHITECTURE.md shows them (one list, in its generator): a
# module may import modules of its own layer or of a lower one.  Each entry is a module name or a
# package prefix (ending in ".").
sys.path.insert(0, str(ROOT / "tools"))
from architecture_md import LAYERS as NAMED_LAYERS  # noqa: E402

LAYERS: tuple[tuple[str, ...], ...] = tuple(entries for _, entries in NAMED_LAYERS)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


FILES = {module_name(p): p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))}


def is_package(name: str) -> bool:
    return FILES[name].name == "__init__.py"


def imports_of(name: str) -> set[str]:
    """The modules of ours that ``name`` imports anywhere (top level, functions, TYPE_CHECKING),
    plus the packages whose ``__init__`` such an import runs first (when ``name`` is outside)."""
    base = name if is_package(name) else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(FILES[name].read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = ".".join(base.split(".")[:len(base.split(".")) - node.level + 1])
                module = f"{anchor}.{node.module}" if node.module else anchor
            else:
                module = node.module or ""
            found.add(module)
            found |= {f"{module}.{alias.name}" for alias in node.names}  # submodules by name
    ours = {m for m in found if m in FILES and m != name}
    for target in list(ours):
        parts = target.split(".")
        for i in range(1, len(parts)):
            package = ".".join(parts[:i])
            if not (name == package or name.startswith(package + ".")):
                ours.add(package)  # importing a.b.c from outside a.b runs a.b/__init__ first
    ours.discard(name)
    return ours


GRAPH = {name: imports_of(name) for name in FILES}


def layer_of(name: str) -> int:
    best, level = -1, None
    for index, entries in enumerate(LAYERS):
        for entry in entries:
            hit = (name == entry[:-1] or name.startswith(entry)) if entry.endswith(".") else name == entry
            if hit and len(entry) > best:
                best, level = len(entry), index
    assert level is not None, f"{name} is in no layer: add it to LAYERS in tools/architecture_md.py"
    return level


def test_every_module_has_a_layer():
    for name in FILES:
        layer_of(name)


@pytest.mark.parametrize("name", sorted(FILES))
def test_arrows_point_down(name):
    upward = sorted(t for t in GRAPH[name] if layer_of(t) > layer_of(name))
    assert not upward, f"{name} (layer {layer_of(name)}) imports higher layers: {upward}"


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as a path a -> ... -> a, or None (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_no_import_cycle():
    cycle = find_cycle(GRAPH)
    assert cycle is None, " -> ".join(cycle or [])


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_graph_sees_relative_and_lazy_imports():
    assert "streamer.mission" in GRAPH["streamer.planner.trajectory"]  # from ..mission import
    assert "streamer.tablebuild" in GRAPH["streamer.source"]  # inside a function
    assert "streamer.planner" in GRAPH["streamer.tablebuild"]  # a package's __init__


@pytest.mark.parametrize("name", sorted(n for n in FILES if n.startswith("streamer.cli.cmd_")))
def test_command_modules_do_not_import_each_other(name):
    others = sorted(t for t in GRAPH[name] if t.startswith("streamer.cli.cmd_"))
    assert not others, f"{name} imports {others}: move what they share to streamer.cli.common"
