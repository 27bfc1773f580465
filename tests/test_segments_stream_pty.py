"""``omnistream stream --serial PATH --baud 115200 --mode segments`` against ``python -m
firmware_protocol emulate --pty PATH --baud 115200 --mode segments`` (the C receiver, paced at
11520 bytes a second each way), each in its own process: a 4-wheel table at 1 kHz, whose rows
need 156 % of that line.  The emulator's per-tick log is the record: every tick applied within
1 LSB of the table's int16 rows, each row once and in order, no hole, no underrun, the host's
bytes (counted by the emulator) under half the line, exit 0.  The same table as rows is refused
before a byte goes; with no ``--mode`` the host picks segments, or refuses naming the load when
the firmware has none (or, where live rows fit, plays them); SIGINT mid-table stops at once.
Content is asserted, not timing."""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from tests.emulator_support import (ACCEL_STEP_LSB, EmulatorRun, assert_no_step, start_streamer,
                                    summary_counts, wait_streaming)
from tests.emulator_support import pty_links, reaper  # noqa: F401 (fixtures)
from tests.segment_host import omni4_table

pytestmark = pytest.mark.usefixtures("cc_tool")
BAUD = "115200"


@pytest.fixture(scope="module")
def omni4(tmp_path_factory):
    """(table file, table) of the examples planned for a 4-wheel base."""
    tmp = tmp_path_factory.mktemp("segpty")
    out = {}
    for name in ("table2", "table3"):
        table = omni4_table(name)
        table.save(tmp / f"{name}-omni4.npz")
        out[name] = (tmp / f"{name}-omni4.npz", table)
    return out


def run_pair(reaper, tmp_path: Path, links, source: Path, emu_mode: str, *stream_args: str,
             sigint_after_s: float | None = None, baud: str = BAUD):
    """Emulator + streamer over the pty; (streamer rc, stdout, stderr, emulator counts, trace)."""
    run = EmulatorRun(reaper, tmp_path, links[0], 4, "--mode", emu_mode, "--baud", baud)
    streamer = start_streamer(reaper, source, links[1], "--baud", baud, *stream_args)
    if sigint_after_s is not None:
        wait_streaming(streamer)
        time.sleep(sigint_after_s)
        os.kill(streamer.pid, signal.SIGINT)
    out, err = streamer.communicate(timeout=600)
    time.sleep(0.1)  # the emulator's ticks after the STOP frames
    code, summary, trace = run.stop()
    assert code == 128 + 15, summary
    print(" ".join(streamer.args), "\n", out, err, "\n", summary)  # the figures, with -s
    return streamer.returncode, out, err, summary_counts(summary), trace


def armed(trace) -> tuple[np.ndarray, np.ndarray]:
    idx = np.array([k for k, s in enumerate(trace.state) if s == "ARMED"], dtype=int)
    return idx, trace.seq[idx]


def check_table_played(trace, payload: np.ndarray, counts) -> int:
    """Every row once, in order, within 1 LSB of the table (after a ramp-in at the accel step if
    it starts at speed), then held until the STOP; no hole, underrun or refused piece.  Returns
    the largest difference."""
    idx, seq = armed(trace)
    rows = len(payload)
    end = int(np.argmax(seq == rows - 1))
    assert seq[0] == 0 and (np.diff(seq[:end + 1]) == 1).all() and end == rows - 1
    assert (seq[end:] == rows - 1).all() and (np.diff(idx) == 1).all()  # one run of ARMED ticks
    diff = np.abs(trace.w[idx[:rows]] - payload.astype(np.int64)).max(axis=1)
    ramp_in = int(np.abs(payload[0]).max()) // ACCEL_STEP_LSB + 1
    assert (diff[ramp_in:] <= 1).all(), int(diff[ramp_in:].max())
    for name in ("holes", "underruns", "skipped_pieces", "rejected_pieces", "broken_pieces", "serial"):
        assert counts[name] == 0, (name, counts)
    assert counts["watchdog trips"] == 0 and trace.state[-1] == "DISARMED"
    assert_no_step(trace, ACCEL_STEP_LSB)
    return int(diff[ramp_in:].max())


def report_load(out: str) -> float:
    return float(re.search(r"^bus load +([\d.]+) %", out, re.M).group(1)) / 100


def check_segments_stream(rc, out, err, counts, trace, table) -> None:
    assert rc == 0, err
    assert "mode segments (supports live, buffered, segments)" in out
    check_table_played(trace, table.payload_lsb(), counts)
    pieces = int(re.search(r"^segments +(\d+) pieces for 4 wheels", out, re.M).group(1))
    assert counts["queued_pieces"] >= pieces and re.search(r"holes 0, underruns 0", out)
    assert report_load(out) < 0.5  # the pre-stream worst case: the busiest 100 ms of pieces
    measured = counts["rx bytes"] * 10 / (len(trace.state) / 1000.0) / int(BAUD)
    assert 0 < measured < 0.5, measured  # what the emulator received, over its run
    assert "the end confirmed played" in out and "verdict        ok" in out


def test_a_4_wheel_table_at_1khz_streams_as_segments_over_115200_baud(tmp_path, pty_links, reaper, omni4):
    source, table = omni4["table2"]
    result = run_pair(reaper, tmp_path, pty_links, source, "segments", "--mode", "segments")
    check_segments_stream(*result, table)


@pytest.mark.slow
def test_the_case_study_on_4_wheels_streams_as_segments_over_115200_baud(tmp_path, pty_links, reaper, omni4):
    source, table = omni4["table3"]
    result = run_pair(reaper, tmp_path, pty_links, source, "segments", "--mode", "segments")
    check_segments_stream(*result, table)
    assert result[3]["applied"] == table.rows == 10705


def test_with_no_mode_the_host_picks_segments_the_line_needs(tmp_path, pty_links, reaper, omni4):
    source, table = omni4["table2"]
    rc, out, err, counts, trace = run_pair(reaper, tmp_path, pty_links, source, "segments")
    check_segments_stream(rc, out, err, counts, trace, table)


@pytest.mark.parametrize("mode", ["buffered", "live"])
def test_the_same_table_as_rows_is_refused_before_a_byte(tmp_path, pty_links, reaper, omni4, mode):
    source, _ = omni4["table3"]
    rc, out, err, counts, trace = run_pair(reaper, tmp_path, pty_links, source, "segments", "--mode", mode)
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "156.2 % of a 115200 baud" in err and "--mode segments" in err and "Traceback" not in err
    assert "8N1" in err and "bit stuffing" not in err and "bit/s bus" not in err  # a UART's words
    assert re.search(r"as polynomial segments the table needs [\d.]+ % of this link", err)
    assert counts["rx bytes"] == 0 and set(trace.state) == {"DISARMED"}  # not one byte sent


def test_a_firmware_without_segments_is_refused_naming_the_load(tmp_path, pty_links, reaper, omni4):
    source, _ = omni4["table2"]
    rc, out, err, counts, trace = run_pair(reaper, tmp_path, pty_links, source, "buffered")
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert "156.2 % of a 115200" in err and "does not play segments" in err, err
    assert counts["applied"] == 0 and set(trace.state) == {"DISARMED"}


def test_a_firmware_without_segments_gets_live_rows_where_they_fit(tmp_path, pty_links, reaper, omni4):
    """At 230400 baud live rows fit (78 %), the buffered refill does not (156 %): the host asks
    for segments, the firmware has none, the host shakes hands again for live and plays rows."""
    source, table = omni4["table2"]
    rc, out, err, counts, trace = run_pair(reaper, tmp_path, pty_links, source, "buffered",
                                           baud="230400")
    assert re.search(r"^handshake .* mode live \(supports live, buffered\)", out, re.M), (out, err)
    assert "segments       " not in out and counts["queued_pieces"] == 0
    assert re.search(r"^rows sent +\d+ / 813 at 1000 Hz", out, re.M) and counts["rx frames"] > 400
    assert counts["applied"] > 0 and (rc == 0 or counts["watchdog trips"] > 0), (err, counts)
    assert_no_step(trace, ACCEL_STEP_LSB)  # live rows under a stall: skipped, never a step


def test_sigint_mid_table_stops_at_once(tmp_path, pty_links, reaper, omni4):
    source, table = omni4["table3"]
    rc, out, err, counts, trace = run_pair(reaper, tmp_path, pty_links, source, "segments",
                                           "--mode", "segments", sigint_after_s=2.0)
    assert rc == 130 and "interrupted by SIGINT" in err and "ticks of pieces queued ahead" in err, err
    idx, seq = armed(trace)
    assert 1000 < seq[-1] < table.rows - 1000  # mid-table
    last = int(idx[-1])
    assert "ARMED" not in trace.state[last + 1:] and trace.state[-1] == "DISARMED"
    assert counts["stops"] == 3 and counts["underruns"] == 0 and counts["watchdog trips"] == 0
    payload = table.payload_lsb().astype(np.int64)
    ramp_in = int(np.abs(payload[0]).max()) // ACCEL_STEP_LSB + 1
    assert (np.abs(trace.w[idx[ramp_in:]] - payload[seq[ramp_in:]]).max(axis=1) <= 1).all()
    assert_no_step(trace, ACCEL_STEP_LSB)  # the ramp-out from its own output
