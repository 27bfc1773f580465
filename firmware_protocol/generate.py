"""Writes and checks the files derived from ``definition``: the DBC, the C header and
PROTOCOL.md.  ``python -m firmware_protocol generate`` rewrites them; ``check`` lists
the ones that differ from a fresh generation (a test runs it)."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
REGENERATE_COMMAND = "python -m firmware_protocol generate"


def _dbc() -> str:
    from .gen_dbc import dbc_text
    return dbc_text()


def _header() -> str:
    from .gen_c import header_text
    return header_text()


def _doc() -> str:
    from .gen_doc import doc_text
    return doc_text()


TARGETS: dict[str, Callable[[], str]] = {
    "omnistream.dbc": _dbc,
    "c/omni_protocol.h": _header,
    "PROTOCOL.md": _doc,
}


def _write_atomic(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def generate(directory: Path = PACKAGE_DIR) -> list[Path]:
    """Write every generated file under ``directory``; returns the paths written.

    Raises ``ProtocolError`` if cantools is missing, ``OSError`` on write failure.
    """
    texts = {name: make() for name, make in TARGETS.items()}  # all or nothing
    written = []
    for name, text in texts.items():
        _write_atomic(directory / name, text)
        written.append(directory / name)
    return written


def stale_files(directory: Path = PACKAGE_DIR) -> list[str]:
    """Names of generated files that are missing or differ from a fresh generation."""
    stale = []
    for name, make in TARGETS.items():
        path = directory / name
        if not path.is_file() or path.read_text(encoding="utf-8") != make():
            stale.append(name)
    return stale
