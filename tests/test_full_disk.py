"""Outputs on a file system that refuses the write: ``plan``, ``export`` and ``plot -o`` end with
exit 1 and one line naming the file and the error, no traceback, and nothing left behind (the
temporary removed; with ``plot --split`` the figures written before the failure removed too).

Two ways to a refused write: a real full disk (a 32 KiB tmpfs, mounted when the tests run as root,
else skipped) and a file-size limit (RLIMIT_FSIZE with SIGXFSZ ignored: EFBIG, anywhere)."""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from .helpers import EXAMPLES, cli_env

TABLE3 = EXAMPLES / "table3.toml"


@pytest.fixture(scope="module")
def table(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("table") / "t.npz"
    proc = subprocess.run([sys.executable, "-m", "streamer", "plan", str(TABLE3), "-o", str(path)],
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return path


@pytest.fixture()
def full_dir(tmp_path: Path):
    """A directory on a 32 KiB tmpfs (the outputs are larger)."""
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root; the RLIMIT_FSIZE cases run without")
    d = tmp_path / "small"
    d.mkdir()
    mount = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=32k", "tmpfs", str(d)],
                           capture_output=True, text=True)
    if mount.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mount.stderr.strip()}")
    try:
        yield d
    finally:
        subprocess.run(["umount", "-l", str(d)], check=True)


COMMANDS = {
    "plan": ["plan", str(TABLE3), "-o", "{d}/t.npz"],
    "export-csv": ["export", "{table}", "--format", "csv", "-o", "{d}/o.csv"],
    "export-bin": ["export", "{table}", "--format", "bin", "-o", "{d}/o.bin"],
    "export-c-header": ["export", "{table}", "--format", "c-header", "-o", "{d}/o.h"],
    "plot": ["plot", str(TABLE3), "-o", "{d}/f.png"],
    "plot-split": ["plot", str(TABLE3), "-o", "{d}/f.png", "--split"],
}


def run(argv: list[str], d: Path, table: Path, limit_bytes: int | None = None):
    args = [a.replace("{d}", str(d)).replace("{table}", str(table)) for a in argv]

    def cap() -> None:
        if limit_bytes is not None:
            signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails: EFBIG
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))
    return subprocess.run([sys.executable, "-m", "streamer", *args], cwd=d,
                          env=cli_env({"PYTHONDONTWRITEBYTECODE": "1"}), capture_output=True,
                          text=True, timeout=120, preexec_fn=cap)


def assert_refused_write(proc: subprocess.CompletedProcess, d: Path, argv: list[str],
                         strerror: str) -> None:
    if argv[0] == "plot" and "matplotlib" in proc.stderr:
        from .tools_support import require_matplotlib
        require_matplotlib()
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert f"{d}/" in lines[0] and strerror in lines[0] and "fix:" in lines[0], lines[0]
    assert os.listdir(d) == []  # no output, no temporary, no figure of a split left behind


@pytest.mark.parametrize("name", COMMANDS)
def test_a_full_disk_is_exit_1_one_line_and_nothing_left(name: str, full_dir: Path,
                                                         table: Path) -> None:
    proc = run(COMMANDS[name], full_dir, table)
    assert_refused_write(proc, full_dir, COMMANDS[name], "No space left on device")


@pytest.mark.parametrize("name", COMMANDS)
def test_a_file_size_limit_is_exit_1_one_line_and_nothing_left(name: str, tmp_path: Path,
                                                               table: Path) -> None:
    d = tmp_path / "out"
    d.mkdir()
    proc = run(COMMANDS[name], d, table, limit_bytes=16 * 1024)
    assert_refused_write(proc, d, COMMANDS[name], "File too large")


def test_the_same_commands_write_their_files_without_the_limit(tmp_path: Path, table: Path) -> None:
    """The cases above fail because of the file system, not the command lines."""
    for name, argv in COMMANDS.items():
        d = tmp_path / name
        d.mkdir()
        proc = run(argv, d, table)
        if argv[0] == "plot" and "matplotlib" in proc.stderr:
            continue
        assert proc.returncode == 0, (name, proc.stderr)
        assert os.listdir(d), name
