"""Shared test helpers: run the real ``omnistream`` command in a subprocess."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "streamer" / "examples"


def cli_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    env.update(extra or {})
    return env


def run_cli(*args: str, cwd: str | Path | None = None, timeout: float = 120.0,
            env: dict[str, str] | None = None, input: bytes | None = None) -> subprocess.CompletedProcess:
    """Run ``python -m streamer ARGS`` and return the completed process (text output)."""
    return subprocess.run([sys.executable, "-m", "streamer", *map(str, args)], cwd=cwd,
                          env=cli_env(env), capture_output=True, timeout=timeout, text=True,
                          input=None if input is None else input.decode())


def assert_bad_input(proc: subprocess.CompletedProcess, *needles: str) -> None:
    """Exit 2, exactly one line on stderr, no traceback, and each needle in the message."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
