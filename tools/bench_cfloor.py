"""The C floor loop of tools/bench_loop.py (``cfloor``): tools/floor_loop.c, built with ``cc``.

The streamer's deadline rule compiled: absolute ``clock_nanosleep(TIMER_ABSTIME)`` wake-ups with
the thread's timer slack at 1 ns, the same frames written to the same kind of pty, the same
lateness records.  Built once per source and compiler, as the firmware emulator is (``$CC``, else
``cc``; cached under ``$XDG_CACHE_HOME/omnistream/bench/<hash>/``).
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from firmware_protocol.emulator import EmulatorError, compiler

SOURCE = Path(__file__).resolve().parent / "floor_loop.c"
CFLAGS = ("-O2", "-std=c11", "-Wall", "-Wextra")


class BuildError(Exception):
    """No C compiler, or it failed on floor_loop.c."""


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "omnistream" / "bench"


def build() -> Path:
    """The floor loop's binary, compiled now or found in the cache."""
    try:
        cc = compiler()
    except EmulatorError as err:
        raise BuildError(str(err).replace("emulate: ", "bench_loop: ")) from err
    version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    digest = hashlib.sha256()
    for part in (os.path.realpath(cc), version, " ".join(CFLAGS)):
        digest.update(part.encode() + b"\0")
    digest.update(SOURCE.read_bytes())
    target = cache_dir() / digest.hexdigest()[:32] / "floor_loop"
    if target.is_file() and os.access(target, os.X_OK):
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        exe = Path(tmp) / "floor_loop"
        proc = subprocess.run([cc, *CFLAGS, str(SOURCE), "-o", str(exe)], capture_output=True,
                              text=True, timeout=300)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["no message"])[0]
            raise BuildError(f"bench_loop: the C compiler {cc} failed on {SOURCE.name}: {first}")
        os.replace(exe, target)  # atomic: a concurrent build of the same key is harmless
    return target


def write_frames(frames: list[bytes], path: Path) -> None:
    """u32 row count, then per row a u16 length and its bytes (what floor_loop.c reads)."""
    parts = [struct.pack("<I", len(frames))]
    parts += [struct.pack("<H", len(f)) + bytes(f) for f in frames]
    path.write_bytes(b"".join(parts))


def run(frames: list[bytes], rate_hz: float, tty: str, spin_ns: int = 0) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Run the C loop over ``frames`` (one per row) at ``rate_hz`` on the pty ``tty`` (``""`` or
    ``virtual``: write nothing); (lateness ns, send times ns, its JSON line: cpu_s, elapsed_s, ...)."""
    exe = build()
    with tempfile.TemporaryDirectory(prefix="cfloor.") as tmp:
        frames_path, out = Path(tmp) / "frames.bin", Path(tmp) / "late.bin"
        write_frames(frames, frames_path)
        target = "-" if tty in ("", "virtual") else tty
        proc = subprocess.run([str(exe), repr(float(rate_hz)), str(int(spin_ns)), str(frames_path),
                               target, str(out)], capture_output=True, text=True,
                              timeout=60 + 3 * len(frames) / rate_hz)
        if proc.returncode != 0:
            raise SystemExit(f"bench_loop: the C floor loop exited {proc.returncode}: {proc.stderr.strip()}")
        facts = json.loads(proc.stdout)
        records = np.fromfile(out, dtype=np.int64).reshape(2, -1)
    return records[0], records[1], facts
