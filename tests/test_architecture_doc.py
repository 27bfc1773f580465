"""streamer/ARCHITECTURE.md names every module, and its "imports" column is what the code imports.

The imports are read from the code with ``ast`` (every ``import`` and ``from ... import``
naming a module of this repository, at any depth of the file), so the table cannot
drift from the tree: a new module, a moved one or a new dependency fails here until
the document says so.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "streamer" / "ARCHITECTURE.md"
PACKAGES = ("streamer", "firmware_protocol")


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def all_modules() -> dict[str, Path]:
    return {module_name(p): p for pkg in PACKAGES for p in sorted((REPO / pkg).rglob("*.py"))}


def repo_imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Modules of this repository that ``name`` imports (an imported name that is a module counts
    as that module, e.g. ``from . import table``)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ""
            targets = [f"{module}.{a.name}" if f"{module}.{a.name}" in modules else module
                       for a in node.names]
        else:
            continue
        out |= {t for t in targets if t.split(".")[0] in PACKAGES and t != name}
    return out


def shown(dep: str) -> str:
    """How the document writes a dependency: ``streamer.`` left off, firmware_protocol as one."""
    if dep.split(".")[0] == "firmware_protocol":
        return "firmware_protocol"
    return dep[len("streamer."):] if dep.startswith("streamer.") else dep


def documented_rows() -> dict[str, str | None]:
    """Module path -> its imports cell (None for tables without one)."""
    rows: dict[str, str | None] = {}
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("| `") else []
        if not cells:
            continue
        for path in re.findall(r"`((?:streamer|firmware_protocol)/[a-z0-9_/]*\.py)`", cells[0]):
            rows[path] = cells[2] if len(cells) > 2 else None
    return rows


def test_every_module_is_in_the_document():
    rows = documented_rows()
    missing = sorted(str(p.relative_to(REPO)) for p in all_modules().values()
                     if str(p.relative_to(REPO)) not in rows)
    assert not missing, f"streamer/ARCHITECTURE.md does not list: {', '.join(missing)}"


def test_the_document_lists_no_module_that_does_not_exist():
    gone = sorted(path for path in documented_rows() if not (REPO / path).is_file())
    assert not gone, f"streamer/ARCHITECTURE.md lists modules that do not exist: {', '.join(gone)}"


def test_the_imports_column_is_what_the_code_imports():
    modules = all_modules()
    rows = documented_rows()
    wrong = []
    for name, path in modules.items():
        rel = str(path.relative_to(REPO))
        if not rel.startswith("streamer/") or rel not in rows:
            continue
        actual = {shown(d) for d in repo_imports(name, path, modules)}
        written = set(re.findall(r"`([a-z0-9_.]+)`", rows[rel] or ""))
        if actual != written:
            wrong.append(f"{rel}: code imports {sorted(actual)}, document says {sorted(written)}")
    assert not wrong, "\n".join(wrong)


def test_firmware_protocol_imports_nothing_from_streamer_as_the_document_says():
    modules = all_modules()
    for name, path in modules.items():
        if name.startswith("firmware_protocol"):
            assert not any(d.startswith("streamer") for d in repo_imports(name, path, modules)), name
