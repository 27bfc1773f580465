"""Small functions: no function or method of the product (every module of streamer/ and
firmware_protocol/, read with ``ast``) is longer than 60 lines, decorators and docstring
included; the test names each one that is."""

from __future__ import annotations

import ast
from pathlib import Path


REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("streamer", "firmware_protocol")
MAX_LINES = 60
# functions known to be over the limit, each with the work that shortens it; an entry that is
# no longer needed fails below, so the list only shrinks
PENDING: dict[str, str] = {
}


def functions(path: Path) -> list[tuple[str, int]]:
    """(qualified name, lines) of every function in ``path``, methods as ``Class.method``."""
    found: list[tuple[str, int]] = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                first = min([child.lineno] + [d.lineno for d in child.decorator_list])
                assert child.end_lineno is not None
                found.append((prefix + child.name, child.end_lineno - first + 1))
                visit(child, f"{prefix}{child.name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(ast.parse(path.read_text(encoding="utf-8")), "")
    return found


def all_functions() -> dict[str, int]:
    out = {}
    for package in PACKAGES:
        for path in sorted((REPO / package).rglob("*.py")):
            rel = path.relative_to(REPO).as_posix()
            out.update({f"{rel}:{name}": lines for name, lines in functions(path)})
    return out


def test_no_product_function_is_over_60_lines() -> None:
    long = {name: lines for name, lines in all_functions().items()
            if lines > MAX_LINES and name not in PENDING}
    assert not long, "over %d lines (split them): %s" % (
        MAX_LINES, ", ".join(f"{name} ({lines})" for name, lines in sorted(long.items())))


def test_every_pending_entry_is_still_over_the_limit() -> None:
    """An exemption ends with the rework it waits for (empty today: nothing is exempt)."""
    found = all_functions()
    short = {name: found.get(name) for name in PENDING
             if found.get(name) is None or found[name] <= MAX_LINES}
    assert not short, f"remove from PENDING, now within {MAX_LINES} lines or gone: {short}"


def test_the_walk_finds_a_long_method_in_a_class(tmp_path: Path) -> None:
    body = "\n".join(f"        x{i} = {i}" for i in range(61))
    src = tmp_path / "m.py"
    src.write_text(f"class A:\n    @staticmethod\n    def f():\n{body}\n\n\ndef g():\n    pass\n")
    assert dict(functions(src)) == {"A.f": 63, "g": 2}
