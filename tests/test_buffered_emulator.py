"""``omnistream stream --serial`` against ``python -m firmware_protocol emulate --mode buffered``,
each in its own process, linked by a real pty (``emulate --pty``): the streamer SIGSTOPped mid-table.

Buffered, a 100 ms stop within the lead changes nothing the firmware plays (every row once, in
order, one per emulator tick, no hole, no underrun, no watchdog trip); live, the same stop trips the
watchdog, the rest of that stream never arms again and the streamer exits 1 naming the trip; a 300 ms stop with --lead-ms 100 is a clean underrun ramp and exit 1;
SIGINT with a full ring ramps out at once.  Content is asserted, not timing (the machine stalls)."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time

import numpy as np
import pytest

from tests.emulator_support import (ACCEL_STEP_LSB, EmulatorRun, Reaper, Trace, assert_no_step,
                                    stall, start_streamer, summary_counts, wait_streaming)
from tests.hoststream import short_table
from tests.emulator_support import pty_links, reaper  # noqa: F401 (fixtures)

pytestmark = pytest.mark.usefixtures("cc_tool")
LEAD_MS = "200"  # generous: the 100 ms stop plus this machine's own stalls


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bufemu")
    table = short_table(tmp, length_m=0.8, speed_mps=0.5)
    path = tmp / "short.npz"
    table.save(path)
    return path, table.payload_lsb()




def after_startup(_streamer: subprocess.Popen) -> None:
    """On this host: the table plays 0.8 s after the streamer's first line."""
    time.sleep(0.8)


def run_pair(reaper, tmp_path, links, source, *stream_args, stop_for_s=0.0, sigint=False,
             emu_args=(), playing=after_startup, realtime=True, stream_extra=()):
    """Emulator (buffered-capable) + streamer; returns (streamer rc, stdout, stderr, counts, trace)."""
    tmp_path.mkdir(exist_ok=True)
    run = EmulatorRun(reaper, tmp_path, links[0], 3, "--mode", "buffered", *emu_args)
    streamer = start_streamer(reaper, source, links[1], *stream_args, *stream_extra,
                              *(("--realtime",) if realtime else ()))
    wait_streaming(streamer)
    playing(streamer)  # returns once the table is playing, mid-table
    if stop_for_s:
        stall(streamer, after_s=0.0, for_s=stop_for_s)
    if sigint and streamer.poll() is None:
        os.kill(streamer.pid, signal.SIGINT)
    out, err = streamer.communicate(timeout=600)
    time.sleep(0.1)  # the emulator's ticks after the STOP frames
    code, summary, trace = run.stop()
    assert code == 128 + 15, summary
    print(" ".join(streamer.args), "\n", out, err, "\n", summary)  # the figures, with -s
    return streamer.returncode, out, err, summary_counts(summary), trace


def played_seqs(trace: Trace) -> np.ndarray:
    """The seq of each ARMED tick (buffered: the row it played, or held)."""
    return np.array([trace.seq[k] for k, s in enumerate(trace.state) if s == "ARMED"])


def test_buffered_a_100ms_stop_changes_nothing_live_shows_the_hole_and_the_trip(
        tmp_path, table, pty_links, reaper):
    check_100ms_stop(tmp_path, table, pty_links, reaper)


def test_a_300ms_stop_past_a_100ms_lead_is_a_clean_underrun_and_exit_1(tmp_path, table, pty_links,
                                                                        reaper):
    check_300ms_stop(tmp_path, table, pty_links, reaper)


def test_sigint_with_a_full_ring_ramps_out_at_once(tmp_path, table, pty_links, reaper):
    check_sigint(tmp_path, table, pty_links, reaper)


def check_100ms_stop(tmp_path, table, links, reaper, lead_ms=LEAD_MS, emu_args=(),
                     step=ACCEL_STEP_LSB, **where):
    source, payload = table
    n = len(payload)
    rc, out, err, counts, trace = run_pair(reaper, tmp_path / "b", links, source, "--mode",
                                           "buffered", "--lead-ms", lead_ms,
                                           stop_for_s=0.1, emu_args=emu_args, **where)
    assert rc == 0, err
    assert "mode buffered" in out and "underruns 0" in out
    assert (counts["holes"], counts["underruns"]) == (0, 0), counts
    seqs = played_seqs(trace)
    first = int(np.flatnonzero(seqs == 0)[0])
    # one row per emulator tick from row 0 to the LAST row: each exactly once, in order, no hole
    assert seqs[first:first + n].tolist() == list(range(n))
    armed = [k for k, s in enumerate(trace.state) if s == "ARMED"]
    # the LAST row's tick is the last armed one (no further row): the firmware ends the table by
    # itself, however late the host's STOP (a slow machine, the VM) -- no watchdog trip at the end
    assert armed[-1] == armed[first + n - 1] and counts["watchdog trips"] == 0, counts
    assert trace.state[armed[-1] + 1] in ("STOPPING", "DISARMED")
    assert armed[first + n - 1] - armed[first] == n - 1  # consecutive ticks: on the tick grid
    exact = [k for k in armed[first:first + n] if (trace.w[k] == payload[trace.seq[k]]).all()]
    assert len(exact) >= n - 5  # the rows as planned (ramp-in from rest aside)
    assert_no_step(trace, step)
    stalls = int(out.split("host late      longest ")[1].split("; ")[1].split(" stalls")[0])
    assert stalls >= 1 and "absorbed by the lead" in out  # the stop happened, the lead took it

    # the same link, a fresh emulator: live mode under the same stop
    rc, out, err, counts, trace = run_pair(reaper, tmp_path / "l", links, source, "--mode", "live",
                                           stop_for_s=0.1, emu_args=emu_args, **where)
    # the firmware's trip during a real stream is a failure: exit 1 naming it, a safe stop
    assert rc == 1 and "the firmware's watchdog tripped" in err and "played by its last report" in err, err
    assert "stall cost     live mode" in out and "verdict        failed (exit 1)" in out
    assert counts["watchdog trips"] >= 1, counts
    seqs = played_seqs(trace)
    # the trip ends that stream's arming (nothing arms again without a new session): the rows
    # after it were never played, a hole to the end of the table
    assert [state for state, _, _ in trace.runs()].count("ARMED") == 1, trace.runs()
    assert seqs.max() < n - 1, counts  # (rows sent on after the trip, if any: refused)
    assert_no_step(trace, step)


def check_300ms_stop(tmp_path, table, links, reaper, emu_args=(), step=ACCEL_STEP_LSB, **where):
    source, payload = table
    rc, out, err, counts, trace = run_pair(reaper, tmp_path, links, source, "--mode", "buffered",
                                           "--lead-ms", "100", stop_for_s=0.3,
                                           emu_args=emu_args, **where)
    assert rc == 1
    assert "underrun at row" in err and "would have covered it" in err, err
    assert counts["underruns"] >= 1 and counts["watchdog trips"] == 0, counts
    assert_no_step(trace, step)  # the ramp-out of the underrun: no step above the accel step
    # the underrun's ramp: from a moving output down to zero (STOPPING, or DISARMED at once when
    # within one accel step), then DISARMED
    runs = trace.runs()
    ramps = [(a, b) for s, a, b in runs if s in ("STOPPING", "DISARMED") and a and trace.w[a - 1].any()]
    assert ramps, runs
    assert trace.state[-1] == "DISARMED" and not trace.w[-1].any()
    played = played_seqs(trace)
    assert played[0] == 0 and (np.diff(played) >= 0).all() and (np.diff(played) <= 1).all()


def check_sigint(tmp_path, table, links, reaper, lead_ms=LEAD_MS, emu_args=(),
                 step=ACCEL_STEP_LSB, **where):
    source, payload = table
    rc, out, err, counts, trace = run_pair(reaper, tmp_path, links, source, "--mode", "buffered",
                                           "--lead-ms", lead_ms, sigint=True,
                                           emu_args=emu_args, **where)
    assert rc == 130, err
    queued = int(err.split(") at once with ")[1].split(" rows")[0])
    assert queued >= 50  # the ring was full when the STOP went out (the lead is 100+ rows)
    assert counts["stops"] >= 1 and counts["underruns"] == 0 and counts["watchdog trips"] == 0
    # from the last row played straight into STOPPING: no further row, the output only shrinks
    last_armed = max(k for k, s in enumerate(trace.state) if s == "ARMED")
    # (STOPPING, or DISARMED at once when the output was within one accel step of zero)
    assert trace.state[last_armed + 1] in ("STOPPING", "DISARMED")
    tail = trace.w[last_armed:]
    assert (np.diff(np.abs(tail), axis=0) <= 0).all() and not tail[-1].any()
    assert trace.w[last_armed].any()  # it stopped while moving, with rows still queued
    assert set(trace.seq[last_armed:].tolist()) == {trace.seq[last_armed]}
    assert_no_step(trace, step)
