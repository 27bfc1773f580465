"""A new user's bad inputs, a few hundred of them, against every command (tests/badinputs.py).

Each case must meet the contract: exit 2 for bad input (1 for a bus or port failure), exactly one
line on stderr naming the file or option, the field and a fix, no traceback, and the case's
directory exactly as before (no output file, no temporary, the inputs byte for byte).
Run them all: ``python3 -m pytest -q -p no:cacheprovider tests/test_bad_inputs.py``.
"""

from __future__ import annotations

import hashlib
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_protocol.__main__ import main as fw_main
from streamer.cli import main as omnistream_main

from .badinputs import DIR, Case, all_cases, mission
from .helpers import cli_env
from .tools_support import require_matplotlib

CASES = all_cases()
# Stream-time behaviour another part owns and that needs more than a small edit here.
XFAIL: dict[str, str] = {}


@pytest.fixture(scope="session")
def good_table(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The bytes of a valid table of the base mission (planned once)."""
    d = tmp_path_factory.mktemp("good")
    (d / "m.toml").write_bytes(mission())
    assert omnistream_main(["plan", str(d / "m.toml"), "-o", str(d / "t.npz")]) == 0
    return (d / "t.npz").read_bytes()


def snapshot(root: Path) -> dict[str, str]:
    """Every path under ``root`` with its content hash ('dir' for directories)."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        if p.is_symlink():
            out[rel] = "-> " + os.readlink(p)
        elif stat.S_ISFIFO(p.stat().st_mode):
            out[rel] = "fifo"  # never opened: a FIFO without a writer blocks
        else:
            out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def make_files(case: Case, d: Path, good: bytes) -> None:
    for name, maker in case.files.items():
        path = d / name
        if maker is DIR:
            path.mkdir()
        elif isinstance(maker, bytes):
            path.write_bytes(maker)
        else:
            maker(path, good)


def run_case(case: Case, d: Path, capsys: pytest.CaptureFixture) -> tuple[int, str]:
    argv = [a.replace("{d}", str(d)) for a in case.argv]
    if case.subprocess or case.env:
        proc = subprocess.run([sys.executable, "-m", case.prog, *argv], cwd=d,
                              env=cli_env({k: v.replace("{d}", str(d))
                                           for k, v in case.env.items()}), capture_output=True, text=True, timeout=120,
                              stdin=subprocess.DEVNULL)
        return proc.returncode, proc.stderr
    entry = omnistream_main if case.prog == "streamer" else fw_main
    try:
        code = entry(argv)
    except SystemExit as exc:  # argparse
        code = exc.code if isinstance(exc.code, int) else 1
    return code, capsys.readouterr().err


@pytest.mark.parametrize("case", [pytest.param(c, id=c.id, marks=(
    [pytest.mark.xfail(strict=True, reason=XFAIL[c.id])] if c.id in XFAIL else []))
    for c in CASES])
def test_a_bad_input_meets_the_contract(case: Case, tmp_path: Path, good_table: bytes,
                                        capsys: pytest.CaptureFixture,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    if case.argv[:1] == ("plot",) and "without-matplotlib" not in case.id:
        require_matplotlib()  # plot says "needs matplotlib" first, whatever else is wrong
    d = tmp_path / "case"
    d.mkdir()
    make_files(case, d, good_table)
    before = snapshot(d)
    monkeypatch.chdir(d)
    code, stderr = run_case(case, d, capsys)
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert code == case.code, (code, stderr)
    assert len(lines) == 1, stderr
    for needle in case.needles:
        assert needle.replace("{d}", str(d)) in lines[0], (needle, lines[0])
    if case.code == 2:
        assert "fix" in lines[0] or "use " in lines[0], lines[0]
    assert snapshot(d) == before  # nothing written, nothing left behind, inputs untouched


def test_the_cases_are_a_few_hundred_and_cover_every_command() -> None:
    commands = {(c.prog, c.argv[0] if c.argv else "") for c in CASES}
    for name in ("plan", "export", "info", "stream", "demo", "examples", "plot"):
        assert ("streamer", name) in commands, name
    for name in ("generate", "check", "busload"):
        assert ("firmware_protocol", name) in commands, name
    assert len(CASES) >= 300


@pytest.mark.parametrize("prog,argv", [("firmware_protocol", ["busload"]),
                                       ("streamer", ["examples"])])
def test_a_report_into_a_pipe_nobody_reads_is_no_traceback(prog: str, argv: list[str]) -> None:
    """``... | head -0``: the reader is gone before the first line; the writer exits 0 without a
    traceback (its standard output is a pipe whose read end is already closed)."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        proc = subprocess.run([sys.executable, "-m", prog, *argv], env=cli_env(),
                              stdout=write_end, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write_end)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
