"""streamer/ARCHITECTURE.md: its module table is the code's, its prose names what exists, and it
stays short (at most 15 KB).

The table between the markers is written by tools/architecture_md.py; the test regenerates it and
fails when the document is stale.  The generator's import reader is checked on a small package
whose imports are known (every form: absolute, relative, a module imported by name, inside a
function); the table's cells are checked against it with the table's own convention written
here; every module of both packages must be listed once, and every dotted name
(``session.run_session``) and path the prose quotes must exist.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DOC = REPO / "streamer" / "ARCHITECTURE.md"
TOOL = REPO / "tools" / "architecture_md.py"
MAX_BYTES = 15 * 1024

sys.path.insert(0, str(REPO / "tools"))
import architecture_md  # noqa: E402


def generated_part() -> str:
    text = DOC.read_text()
    return text[text.index(architecture_md.BEGIN):text.index(architecture_md.END)]


def table_rows() -> dict[str, set[str]]:
    """Module (as the table writes it, ``streamer.`` left off) -> its imports cell's words."""
    rows: dict[str, set[str]] = {}
    for line in generated_part().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")] if line.startswith("| ") else []
        if len(cells) >= 3 and not cells[0].startswith(("**", "module", "---")):
            name = cells[0].strip("`")
            assert name not in rows, f"{name} is listed twice"
            rows[name] = set(cells[-1].split())
    return rows


def expected_cell(name: str, dep: str) -> str:
    """The table's convention: firmware_protocol as ``fp``; a module of another streamer
    package as that package; one of the module's own package as ``.module``."""
    if dep.startswith("firmware_protocol"):
        return "fp"
    own, dep = name.removeprefix("streamer.").split(".")[0], dep.removeprefix("streamer.")
    if dep.split(".")[0] != own:
        return dep.split(".")[0]
    return "." + dep.split(".", 1)[1] if "." in dep else dep


def test_the_import_reader_finds_every_form_of_import(tmp_path):
    pkg = tmp_path / "streamer"
    (pkg / "sub").mkdir(parents=True)
    files = {
        "__init__.py": "", "table.py": "", "sub/__init__.py": "", "sub/leaf.py": "",
        "mod.py": ("import os\nimport streamer.table\nfrom . import table\nfrom .sub import leaf\n"
                   "from firmware_protocol.codec import x\n"
                   "def later():\n    from .sub.leaf import y\n"),
        "sub/inner.py": "from .. import table\nfrom . import leaf as other\n",
    }
    for rel, text in files.items():
        (pkg / rel).write_text(text)
    known = {"streamer": pkg / "__init__.py", "streamer.table": pkg / "table.py",
             "streamer.sub": pkg / "sub" / "__init__.py", "streamer.sub.leaf": pkg / "sub" / "leaf.py",
             "streamer.mod": pkg / "mod.py", "streamer.sub.inner": pkg / "sub" / "inner.py"}
    assert architecture_md.imports("streamer.mod", pkg / "mod.py", known) == {
        "streamer.table", "streamer.sub.leaf", "firmware_protocol.codec"}
    assert architecture_md.imports("streamer.sub.inner", pkg / "sub" / "inner.py", known) == {
        "streamer.table", "streamer.sub.leaf"}


def test_the_generated_part_is_what_the_code_says_now():
    proc = subprocess.run([sys.executable, str(TOOL), "--check"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_every_streamer_module_has_one_row_and_its_imports_are_the_code_s():
    modules = architecture_md.modules()
    rows = table_rows()
    streamer = {n for n in modules if n.startswith("streamer")}
    assert set(rows) == {n.removeprefix("streamer.") for n in streamer}
    wrong = []
    for name in sorted(streamer):
        actual = {expected_cell(name, d) for d in architecture_md.imports(name, modules[name], modules)}
        written = rows[name.removeprefix("streamer.")]
        if actual != written:
            wrong.append(f"{name}: code imports {sorted(actual)}, document says {sorted(written)}")
    assert not wrong, "\n".join(wrong)


def test_every_firmware_protocol_module_is_named_and_imports_nothing_of_streamer():
    modules = architecture_md.modules()
    listed = generated_part().split("imports nothing of `streamer`):", 1)[1]
    for name, path in modules.items():
        if name.startswith("firmware_protocol."):
            assert re.search(rf"`?{re.escape(name.split('.', 1)[1])}`?[,.]", listed), name
            assert not any(d.startswith("streamer") for d in architecture_md.imports(name, path, modules)), name


def test_the_names_and_paths_the_prose_quotes_exist():
    text = DOC.read_text().replace(generated_part(), "")
    missing = []
    for ref in sorted(set(re.findall(r"`([a-z_]+(?:\.[A-Za-z_]+)+)`", text))):
        if ref.endswith((".py", ".md")):
            continue  # a file: checked with the paths below
        head, _, rest = ref.partition(".")
        root = "firmware_protocol" if head == "firmware_protocol" else f"streamer.{head}"
        try:
            obj = importlib.import_module(root)
        except ImportError:
            continue  # not a module of ours (a file name, a method of a class named in words)
        for part in rest.split("."):
            obj = getattr(obj, part, None)
        if obj is None:
            missing.append(ref)
    for path in sorted(set(re.findall(r"`((?:[a-z_]+/)*[a-z_*<>]*(?:/|\.py|\.md))`", text))):
        if "<" not in path and "*" not in path and not any(
                (base / path).exists() for base in (REPO, REPO / "streamer")):
            missing.append(path)
    assert not missing, f"streamer/ARCHITECTURE.md names what does not exist: {missing}"


def test_the_document_is_at_most_15_kb():
    size = len(DOC.read_bytes())
    assert size <= MAX_BYTES, f"streamer/ARCHITECTURE.md is {size} bytes, more than {MAX_BYTES}"


def test_the_check_fails_on_a_stale_table(tmp_path, monkeypatch):
    stale = DOC.read_text().replace("| session |", "| sessions |")
    monkeypatch.setattr(architecture_md, "DOC", tmp_path / "ARCHITECTURE.md")
    (tmp_path / "ARCHITECTURE.md").write_text(stale)
    assert architecture_md.main(["--check"]) == 1
    assert architecture_md.main([]) == 0 and "| session |" in (tmp_path / "ARCHITECTURE.md").read_text()
