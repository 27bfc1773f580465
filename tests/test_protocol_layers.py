"""firmware_protocol stands alone: it imports nothing from streamer, and cantools only lazily."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "firmware_protocol"
MODULES = sorted(PACKAGE.glob("*.py"))


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize("path", MODULES, ids=lambda p: p.name)
def test_no_module_imports_streamer(path):
    assert not any(name == "streamer" or name.startswith("streamer.") for name in imported_modules(path))


def test_import_needs_neither_streamer_nor_cantools():
    code = ("import sys, firmware_protocol, firmware_protocol.__main__; "
            "assert not any(m == 'streamer' or m.startswith(('streamer.', 'cantools')) for m in sys.modules), "
            "sorted(m for m in sys.modules if m.startswith(('streamer', 'cantools')))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=PACKAGE.parent, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
