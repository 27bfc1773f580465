"""``omnistream stream --serial`` against ``python -m firmware_protocol emulate --target
lm3s6965evb``: the unmodified C receiver as Cortex-M3 firmware under qemu-system-arm, at 100 Hz.

What is asserted is what the firmware applied, from its own per-tick records (the CSV), against the
table's int16: buffered, every row once, in order, on consecutive ticks, exact, no error counted;
live, every row accounted for (after a stalled streamer's trip too), no step, and the verdict's
count of rows applied the firmware's; SIGINT, a ramp within the accel step to DISARMED.
QEMU's SysTick loses the ticks of a host stall (the emulated clock runs slow: the emulator prints
it); until the host follows the firmware's clock, a buffered stream then ends a few rows early,
which the buffered test accepts only as the tail cut its measured clock loss explains."""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from tests.emulator_support import (Trace, applied_in_verdict, assert_no_step,
                                    assert_states_are_consistent, read_trace, start_streamer,
                                    summary_counts, wait_streaming)
from tests.emulator_support import pty_pair, reaper  # noqa: F401 (fixtures)
from tests.hoststream import short_table
from tests.qemu_support import ACCEL_STEP_100HZ, RATE_HZ, Ended, QemuRun, gone

pytestmark = pytest.mark.qemu
LEAD_MS = "500"  # 50 rows: this machine's stalls, and the relay through QEMU
ERRORS = ("crc", "missing", "bad_frame", "serial", "wrong_count", "rejected_rows", "overflow",
          "seq_gaps", "duplicates", "holes", "underruns", "config_errors", "link errors",
          "dropped rows", "watchdog trips")



@pytest.fixture(scope="module")
def table(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("qemu")
    table = short_table(tmp, length_m=0.8, speed_mps=0.5, rate_hz=float(RATE_HZ))
    path = tmp / "short100.npz"
    table.save(path)
    return path, table.payload_lsb()


def stream(reaper, run: QemuRun, source, *args: str, sigint_after_s: float | None = None):
    """The streamer on the run's pty; returns (exit status, stdout, stderr, how the run ended)."""
    streamer = start_streamer(reaper, source, ["--serial", str(run.link)], *args)
    if sigint_after_s is not None:
        wait_streaming(streamer)
        time.sleep(sigint_after_s)
        os.kill(streamer.pid, signal.SIGINT)
    out, err = streamer.communicate(timeout=600)
    time.sleep(0.3)  # the firmware's ticks after the STOP frames
    ended = run.end()
    assert ended.code == 128 + signal.SIGTERM, ended.stderr
    assert gone(run.qemu_pid), "QEMU still runs after the emulator ended"
    print(" ".join(streamer.args), "\n", out, err, "\n", ended.stderr)  # the figures, with -s
    return streamer.returncode, out, err, ended


def armed(trace: Trace) -> list[int]:
    return [k for k, s in enumerate(trace.state) if s == "ARMED"]


@pytest.mark.parametrize("link", ["pty", "serial"])
def test_buffered_every_row_once_in_order_on_consecutive_ticks_and_exact(tmp_path, table, reaper,
                                                                         link, request):
    source, payload = table
    n = len(payload)
    serial = request.getfixturevalue("pty_pair") if link == "serial" else None
    run = QemuRun(reaper, tmp_path, "--mode", "buffered", serial=serial)
    rc, out, err, ended = stream(reaper, run, source, "--mode", "buffered", "--lead-ms", LEAD_MS)
    assert rc == 0, err
    assert "mode buffered" in out and f"rows sent      {n} / {n}" in out, out
    counts, trace = summary_counts(ended.summary), ended.trace
    assert {name: counts[name] for name in ERRORS} == dict.fromkeys(ERRORS, 0), ended.summary
    ticks = armed(trace)
    seqs = trace.seq[ticks]
    played = len(ticks)
    # row 0 first, then one row per tick: each once, in order, on consecutive firmware ticks
    assert seqs.tolist() == list(range(played)), seqs
    assert ticks == list(range(ticks[0], ticks[0] + played))
    assert counts["applied"] == played
    exact = [k for k in ticks if (trace.w[k] == payload[trace.seq[k]]).all()]
    assert exact == ticks  # the table's int16 on every armed tick
    assert trace.state[-1] == "DISARMED" and not trace.w[-1].any()
    assert "state DISARMED" in ended.summary
    if played < n:
        # the host ended on its own clock while the firmware's had lost ticks: the STOP cut the
        # last rows; more rows than the measured loss (plus the host's margin) is a failure
        assert n - played <= ended.lost_ticks() + 1, (n - played, ended.clock_hz, ended.wall_s)
        print(f"the emulated clock lost {ended.lost_ticks():.1f} ticks: the STOP came "
              f"{n - played} rows early")
    else:
        assert played == n and counts["ramp ticks"] == 0


def test_live_every_row_accounted_for_and_no_step(tmp_path, table, reaper):
    source, payload = table
    n = len(payload)
    run = QemuRun(reaper, tmp_path, "--mode", "live")
    rc, out, err, ended = stream(reaper, run, source)
    # a streamer that the machine stalled past the 20 ms watchdog ends on the firmware's trip
    # (exit 1 naming it): every row it sent is still accounted for below
    tripped = rc == 1 and "the firmware's watchdog tripped" in err
    assert rc == 0 or tripped, err
    assert "mode live (supports live)" in out, out
    sent = int(re.search(r"rows sent +(\d+) / (\d+)", out).group(1))
    ramp = int(re.search(r"safe stop: (\d+) ramp ticks", out).group(1))
    counts, trace = summary_counts(ended.summary), ended.trace
    assert counts["watchdog trips"] >= 1 or not tripped, (err, ended.summary)  # as the host said
    # every table row the host sent ended in exactly one of the receiver's counters, none lost on
    # the way, whatever the machine's stalls did to the timing (the safe stop's ramp rows may end
    # there too, or disarm it)
    fates = ("applied", "overwritten", "duplicates", "ignored", "rejected_rows", "overflow")
    accounted = sum(counts[name] for name in fates)
    assert sent <= accounted <= sent + ramp, (sent, ramp, ended.summary)
    # the verdict's count is the firmware's (the ramp rows carry STOP: none of them is applied)
    said_applied = applied_in_verdict(out, n)
    assert said_applied == counts["applied"] or said_applied is None, (out, ended.summary)
    assert counts["crc"] == counts["serial"] == counts["link errors"] == 0, ended.summary
    seqs = trace.seq[armed(trace)]
    assert (np.diff(seqs) >= 0).all()  # rows in order (a stall: some overwritten, none back)
    assert len(set(seqs.tolist())) <= counts["applied"]
    assert_states_are_consistent(trace, payload)
    assert_no_step(trace, ACCEL_STEP_100HZ)
    assert trace.state[-1] == "DISARMED" and not trace.w[-1].any()


def test_sigint_mid_table_ramps_within_the_accel_step_then_disarms(tmp_path, table, reaper):
    source, payload = table
    run = QemuRun(reaper, tmp_path, "--mode", "buffered")
    rc, out, err, ended = stream(reaper, run, source, "--mode", "buffered", "--lead-ms", LEAD_MS,
                                 sigint_after_s=1.5)
    assert rc == 130, err
    queued = int(err.split(") at once with ")[1].split(" rows")[0])
    assert queued >= 10  # rows were still queued in the firmware when the STOP went out
    counts, trace = summary_counts(ended.summary), ended.trace
    assert counts["stops"] >= 1 and counts["underruns"] == counts["watchdog trips"] == 0, counts
    ticks = armed(trace)
    last = ticks[-1]
    assert trace.seq[ticks].tolist() == list(range(len(ticks)))  # the rows before: once, in order
    assert trace.w[last].any()  # it stopped while moving
    assert trace.state[last + 1] in ("STOPPING", "DISARMED")
    tail = trace.w[last:]
    assert (np.diff(np.abs(tail), axis=0) <= 0).all() and not tail[-1].any()
    assert set(trace.seq[last:].tolist()) == {trace.seq[last]}  # no row after the STOP
    worst = assert_no_step(trace, ACCEL_STEP_100HZ)
    print(f"ramp: {int(np.abs(tail[0]).max())} LSB to 0 in {len(tail) - 1} ticks, largest step "
          f"{worst} LSB (accel step {ACCEL_STEP_100HZ})")
    assert trace.state[-1] == "DISARMED"


def test_six_wheels_for_a_duration_every_tick_logged_on_the_tick_grid(tmp_path, reaper):
    run = QemuRun(reaper, tmp_path, "--mode", "live", "--duration", "0.5", wheels=6)
    _, err = run.proc.communicate(timeout=120)
    assert run.proc.returncode == 0, err
    assert gone(run.qemu_pid)
    trace = read_trace(run.log, 6)
    assert len(trace.state) == 50 and set(trace.state) == {"DISARMED"}  # 0.5 s at 100 Hz exactly
    assert trace.t_ns.tolist() == [k * 10_000_000 for k in range(50)]
    assert "emulator: ticks 50," in err.splitlines()[-1]
    assert not run.link.exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_halts_the_firmware_reaps_qemu_and_leaves_the_log(tmp_path, reaper, sig):
    run = QemuRun(reaper, tmp_path, "--mode", "live")
    time.sleep(0.5)
    ended: Ended = run.end(sig)
    assert ended.code == 128 + sig
    assert gone(run.qemu_pid), "QEMU still runs"
    assert not run.link.exists()  # the pty link is removed
    assert not [p for p in tmp_path.iterdir() if ".tmp." in p.name]
    ticks = summary_counts(ended.summary)["ticks"]
    assert ticks >= 1 and len(ended.trace.state) == ticks  # every tick it ran, logged


def test_qemu_ends_when_the_emulator_is_killed(tmp_path, reaper):
    run = QemuRun(reaper, tmp_path, "--mode", "live")
    fifos = [os.readlink(p) for p in Path(f"/proc/{run.proc.pid}/fd").iterdir()]
    fifo = next(link for link in fifos if link.endswith("trace.out (deleted)"))
    run.proc.kill()
    run.proc.wait(timeout=60)
    assert gone(run.qemu_pid), "QEMU outlived the emulator (PR_SET_PDEATHSIG)"
    assert not os.path.exists(os.path.dirname(fifo))  # nothing left on disk


def test_qemu_dying_ends_the_emulator_with_exit_1(tmp_path, reaper):
    run = QemuRun(reaper, tmp_path, "--mode", "live")
    os.kill(run.qemu_pid, signal.SIGKILL)
    _, err = run.proc.communicate(timeout=120)
    assert run.proc.returncode == 1, err
    assert "ended before the firmware halted" in err
    assert not run.link.exists()


def test_a_corrupt_trace_is_exit_1_and_qemu_is_reaped(tmp_path, reaper):
    """The exception path: bytes that are no record, written into the trace FIFO."""
    run = QemuRun(reaper, tmp_path, "--mode", "live")
    fds = Path(f"/proc/{run.proc.pid}/fd").iterdir()
    fifo = next(p for p in fds if os.readlink(p).endswith("/trace.out (deleted)"))
    fd = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)  # the FIFO its path no longer names
    try:
        os.write(fd, b"\x77" * 64)
    finally:
        os.close(fd)
    _, err = run.proc.communicate(timeout=120)
    assert run.proc.returncode == 1 and "unknown record" in err, err
    assert "Traceback" not in err
    assert gone(run.qemu_pid) and not run.link.exists()
    assert not [p for p in tmp_path.iterdir() if ".tmp." in p.name or p.name == "emulator.csv"]
