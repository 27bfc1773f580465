"""The C receiver fuzzed under AddressSanitizer and UndefinedBehaviorSanitizer with preemption at its
barriers (tests/c/omni_rx_fuzz.c): ``OMNI_RX_BARRIER()`` is a hook that, at random barriers, runs the
other context right there -- the receive ISR inside the control tick (the documented priority), or
the control tick inside the receive ISR (a firmware whose control loop has the higher priority) --
and a snapshot reader inside either.  The fuzz fails on a torn snapshot, a step above the accel step,
a torn row at the motors, a STOP that does not stop, an EMERGENCY that does not latch, a STOP taken
twice, a STATUS frame that is no page, a hang (a slot read that waits for the ISR it preempted), or,
in segments mode (the receiver built with OMNI_RX_SEGMENTS=8), a loaded piece that is not word for
word a piece the host sent (a torn piece slot); the host also sends garbage SEGMENT frames (any
head, shifts, coefficients) that the evaluator and the fragment assembly must survive.

Preempted at a barrier the ISR has no half-copied slot, so while the tick preempts the ISR the fuzz
scribbles over the slot being written (as an interrupt between two stores would leave it) and puts
it back after: a tick that read it would play a row or piece nobody sent (a seqlock broken on
purpose is caught this way, for rows and for pieces).

``OMNISTREAM_FUZZ_TICKS`` (default 50000) is the ticks per run; 4 seeds x 2 preemption modes x 2
links run by default (800,000 ticks)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.tools_support import missing, require_tool

REPO = Path(__file__).resolve().parent.parent
SOURCE = REPO / "tests" / "c" / "omni_rx_fuzz.c"
FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
         "-Wsign-conversion", "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
         "-fno-omit-frame-pointer", f"-I{REPO / 'firmware_protocol' / 'c'}"]
TICKS = int(os.environ.get("OMNISTREAM_FUZZ_TICKS", "50000"))
SEEDS = (1, 2, 3, 4)  # odd seeds: an accel step that reaches any row in one tick (torn-row check)


def sanitizers_work(tmp: Path) -> bool:
    if shutil.which("gcc") is None:
        return False
    probe = tmp / "probe"
    proc = subprocess.run(["gcc", "-fsanitize=address,undefined", "-x", "c", "-", "-o", str(probe)],
                          input="int main(void){return 0;}", capture_output=True, text=True)
    return proc.returncode == 0 and subprocess.run([str(probe)], capture_output=True).returncode == 0


@pytest.fixture(scope="module")
def fuzzer(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("fuzz")
    require_tool("gcc", "apt install gcc")
    if not sanitizers_work(tmp):  # a gcc without its sanitizer runtimes: fails where required
        missing("gcc cannot build and run a program with -fsanitize=address,undefined "
                "(fix: apt install gcc libasan8 libubsan1)")
    exe = tmp / "omni_rx_fuzz"
    proc = subprocess.run(["gcc", *FLAGS, str(SOURCE), "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def run(exe: Path, seed: int, mode: str, link: str) -> dict[str, int]:
    proc = subprocess.run([str(exe), str(seed), str(TICKS), mode, link], capture_output=True, text=True,
                          timeout=600, env={**os.environ, "ASAN_OPTIONS": "abort_on_error=0:detect_leaks=1",
                                            "UBSAN_OPTIONS": "print_stacktrace=1", "FUZZ_TRAIL": "1"})
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert proc.stderr == "", proc.stderr[-4000:]  # no sanitizer report, even a recovered one
    line = proc.stdout.strip().splitlines()[-1]
    return {k: int(v) for k, v in re.findall(r"([a-z_]+) (\d+)", line)}


@pytest.mark.parametrize("link", ["can", "serial"])
@pytest.mark.parametrize("mode", ["isr", "tick"])
def test_preempted_at_every_barrier_the_receiver_stays_consistent(fuzzer, mode, link):
    totals: dict[str, int] = {}
    for seed in SEEDS:
        counts = run(fuzzer, seed, mode, link)
        assert counts["ticks"] >= TICKS
        for key, value in counts.items():
            totals[key] = totals.get(key, 0) + value
    preempted = totals["isr_in_tick"] if mode == "isr" else totals["tick_in_isr"]
    assert preempted > TICKS // 10, totals      # the other context really ran inside this one
    assert totals["snapshots"] > TICKS // 10 and totals["stop_checks"] > 100 and totals["latch_checks"] > 50
    assert totals["armed"] > TICKS and totals["applied"] > TICKS and totals["stale"] > 0
    assert totals["overflow"] > 0 and totals["emergencies"] > 0 and totals["holes"] > 0
    if mode == "tick":  # the tick caught the ISR rewriting the slot it was to play: held, counted
        assert 0 < totals["slot_busy"] <= totals["holes"], totals
        assert totals["seg_busy"] > 0, totals  # a piece slot too
        assert totals["scribbles"] > TICKS // 10, totals  # half-written slots it did not read
    # segments: sessions played pieces, every loaded piece checked, pieces refused and skipped
    assert totals["seg_armed"] > TICKS // 10 and totals["pieces"] > TICKS // 10, totals
    assert totals["loaded_checks"] > TICKS and totals["refused"] > 0 and totals["skipped"] > 0, totals
    print(f"fuzz {mode} {link}: {totals['ticks']} ticks, {totals['barriers']} barriers, "
          f"{preempted} preemptions, {totals['snapshots']} snapshots checked, slot_busy {totals['slot_busy']}, "
          f"segments: {totals['seg_armed']} armed ticks, {totals['pieces']} pieces queued, "
          f"{totals['loaded_checks']} loaded pieces checked, {totals['seg_busy']} piece slots busy")
