"""The docs stand on their own: a short README, and no pointer to a document outside the repository."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
README_MAX_BYTES = 10 * 1024
# written in pieces so that this file does not match itself
OUTSIDE = re.compile(r"\b" + "SP" + r"EC\b|" + "STY" + r"LE\.md|" + "VCAN" + "-VM|" + "/work" + "/shared")
TEXT_SUFFIXES = {".py", ".md", ".in", ".h", ".c", ".toml", ".sh", ".txt", ""}


def repo_text_files() -> list[Path]:
    roots = [REPO / "README.md", REPO / "pyproject.toml"]
    for folder in ("streamer", "firmware_protocol", "tools", "tests", ".ci"):
        roots += [p for p in (REPO / folder).rglob("*") if p.is_file()]
    return [p for p in roots if p.is_file() and p.suffix in TEXT_SUFFIXES
            and "__pycache__" not in p.parts]


def test_readme_is_at_most_10_kb():
    size = (REPO / "README.md").stat().st_size
    assert size <= README_MAX_BYTES, f"README.md is {size} bytes; move detail to streamer/*.md"


def test_no_reference_to_a_document_outside_the_repository():
    hits = []
    for path in repo_text_files():
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line):
                hits.append(f"{path.relative_to(REPO)}:{number}: {line.strip()[:80]}")
    assert not hits, "\n".join(hits)


def test_the_check_sees_a_reference():
    assert OUTSIDE.search("keys: " + "SP" + "EC §3") and not OUTSIDE.search("SPECIFIED, spec")
