"""Segments streamed to the real emulator (``emulate --mode segments --baud 115200 --pty``) by a
test host over a real pty (tests/segment_host.py): 4-wheel tables at 1 kHz, the pieces encoded by
``firmware_protocol.segstream``; the emulator's per-tick log is the record of what ran.

Checked: every ARMED tick applied exactly the evaluator's value of its row (so within 1 LSB of the
row table), every row once and in order, no hole, no underrun, DISARMED at the end; the host's
bytes over the pty within half of 115200 baud (counted by the emulator); the emulator paces a pty at
its --baud; a piece held back is a hole (that wheel held, counted tick by tick) that its late copy
fills at its place; STOP discards the rings; and the same table as rows is refused at 115200 by the
streamer's pre-stream load check.  Content is asserted, not timing (the machine stalls)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol import ControlPlay, Mode
from firmware_protocol.segload import segment_load
from firmware_protocol.segstream import encode_segments
from streamer.segments import fit_payload
from tests.emulator_support import EmulatorRun, assert_no_step, summary_counts
from tests.emulator_support import pty_links, reaper  # noqa: F401 (fixtures)
from tests.helpers import cli_env
from tests.segment_host import RATE_HZ, SegmentHost, omni4_table

pytestmark = pytest.mark.usefixtures("cc_tool")
ACCEL, SCALE, BAUD = 40, 0.01, 115200


def fitted(name: str):
    table = omni4_table(name)
    payload = table.payload_lsb()
    fit = fit_payload(payload)
    return table, payload, fit, fit.values().astype(np.int64)


def start_emulator(reaper, tmp_path: Path, links, *extra: str) -> EmulatorRun:
    return EmulatorRun(reaper, tmp_path, links[0], 4, "--mode", "segments", "--baud", str(BAUD), *extra)


def stream(tmp_path, links, reaper, name: str, **host_args):
    table, payload, fit, values = fitted(name)
    pieces = encode_segments(fit.wheels, "serial")
    run = start_emulator(reaper, tmp_path, links)
    host = SegmentHost(links[1][1], pieces, 4, ACCEL, SCALE)
    try:
        host.handshake()
        seen = host.stream_table(**host_args)
    finally:
        time.sleep(0.05)
        host.close()
    code, summary, trace = run.stop()
    assert code == 128 + 15, summary
    print(summary, "\n", seen)
    return table, payload, fit, values, pieces, seen, summary_counts(summary), trace


def armed(trace) -> tuple[np.ndarray, np.ndarray]:
    idx = np.array([k for k, s in enumerate(trace.state) if s == "ARMED"], dtype=int)
    return idx, trace.seq[idx]


def check_whole_table(trace, values: np.ndarray, payload: np.ndarray, counts) -> None:
    idx, seq = armed(trace)
    rows = len(values)
    assert len(idx) >= rows and seq[0] == 0
    steps = np.diff(seq)
    first_end = int(np.argmax(seq == rows - 1))
    assert (steps[:first_end] == 1).all(), "a row skipped or repeated before the end"
    assert (seq[first_end:] == rows - 1).all()  # after END: the last row held until the STOP
    exact = (trace.w[idx] == values[seq]).all(axis=1)
    caught_up = int(np.argmax(exact))  # a table that starts at speed ramps in at the accel step first
    assert seq[caught_up] <= int(np.abs(values[0]).max()) // ACCEL + 10, seq[caught_up]
    assert exact[caught_up:].all(), "a tick that is not the evaluator's value"
    assert int(np.abs(values - payload.astype(np.int64)).max()) <= 1
    assert counts["holes"] == 0 and counts["underruns"] == 0 and counts["skipped_pieces"] == 0
    assert counts["rejected_pieces"] == 0 and counts["serial"] == 0
    assert trace.state[-1] == "DISARMED"
    assert (np.diff(idx) == 1).all()  # one run of ARMED ticks, to the end: no trip or ramp-out mid-table
    assert counts["watchdog trips"] <= 1  # a STOP later than 20 ms after the end (a stall): tripped there
    assert_no_step(trace, ACCEL)


def check_link_load(pieces, seen, counts, trace) -> float:
    """The host's bytes over the pty against 115200 baud, over the table's duration (counted by the
    emulator: its rx bytes), and the pre-stream figure."""
    duration_s = len(trace.state) / RATE_HZ
    measured = counts["rx bytes"] * 10 / duration_s / BAUD
    predicted = segment_load(pieces, RATE_HZ, BAUD).load
    assert counts["rx bytes"] == seen.bytes_sent  # every byte the host sent reached the firmware
    assert measured < 0.5 and predicted < 0.5, (measured, predicted)
    return measured


def test_a_4_wheel_table_at_1khz_plays_as_pieces_over_a_115200_baud_pty(tmp_path, pty_links, reaper):
    table, payload, fit, values, pieces, seen, counts, trace = stream(tmp_path, pty_links, reaper, "table2")
    assert seen.echo_a is not None and seen.echo_a.modes & Mode.SEGMENTS and seen.echo_b.result == 0
    check_whole_table(trace, values, payload, counts)
    assert counts["queued_pieces"] == pieces.pieces and counts["applied"] == table.rows
    load = check_link_load(pieces, seen, counts, trace)
    print(f"table2 omni4: {fit.pieces} pieces, {seen.bytes_sent} bytes, link load {100 * load:.1f} % of 115200")


@pytest.mark.slow
def test_the_case_study_on_4_wheels_at_1khz_over_115200_baud(tmp_path, pty_links, reaper):
    table, payload, fit, values, pieces, seen, counts, trace = stream(tmp_path, pty_links, reaper, "table3")
    check_whole_table(trace, values, payload, counts)
    assert counts["applied"] == table.rows == 10705
    load = check_link_load(pieces, seen, counts, trace)
    rows_load = 18 * 10 * RATE_HZ / BAUD  # a 4-wheel serial SETPOINT is 18 bytes on the wire
    print(f"table3 omni4: {table.rows} rows, {fit.pieces} pieces, {seen.bytes_sent} bytes: link load "
          f"{100 * load:.2f} % of 115200 (as rows: {100 * rows_load:.0f} %)")
    doc = (Path(__file__).resolve().parent.parent / "firmware_protocol" / "FIRMWARE.md").read_text()
    assert f"{fit.pieces} pieces, {seen.bytes_sent} bytes on the wire" in doc  # the figures FIRMWARE.md gives
    assert f"{100 * load:.1f} %" in doc and f"{100 * segment_load(pieces, RATE_HZ, BAUD).load:.1f} %" in doc


def test_a_piece_held_back_is_a_hole_its_late_copy_fills(tmp_path, pty_links, reaper):
    table, payload, fit, values = fitted("table2")
    enc = encode_segments(fit.wheels, "serial")
    lost = max(range(enc.pieces), key=lambda i: (enc.length[i] if enc.start[i] > 200 else 0))
    start, length, wheel = enc.start[lost], enc.length[lost], enc.wheel[lost]
    run = start_emulator(reaper, tmp_path, pty_links)
    host = SegmentHost(pty_links[1][1], enc, 4, ACCEL, SCALE)
    try:
        host.handshake()
        seen = host.stream_table(hold_back=lost, resend_after=30)
    finally:
        time.sleep(0.05)
        host.close()
    code, summary, trace = run.stop()
    counts = summary_counts(summary)
    print(summary, "\n", seen, "\npiece", lost, "wheel", wheel, "ticks", start, "..", start + length - 1)
    idx, seq = armed(trace)
    held = counts["holes"]
    assert held > 0 and counts["underruns"] == 0
    in_hole = idx[(seq >= start) & (seq < start + held)]
    assert len(in_hole) == held
    assert (trace.w[in_hole, wheel] == values[start - 1, wheel]).all()  # that wheel held its last value
    others = [w for w in range(4) if w != wheel]
    assert (trace.w[np.ix_(in_hole, others)] == values[np.ix_(trace.seq[in_hole], others)]).all()
    if counts["skipped_pieces"] == 0:   # the copy came in time: it plays from its place on
        assert held < length
        ramp = 1 + int(abs(values[start - 1, wheel] - values[start + held, wheel])) // ACCEL
        after = idx[seq >= start + held + ramp]  # after the ramp from the held value
        assert (trace.w[after] == values[trace.seq[after]]).all()
    else:                               # a stall longer than the piece: it was skipped, the next one played
        assert counts["skipped_pieces"] == 1 and held == length
    assert counts["queued_pieces"] == enc.pieces and trace.state[-1] == "DISARMED"
    assert_no_step(trace, ACCEL)


def test_stop_mid_table_discards_the_rings(tmp_path, pty_links, reaper):
    table, payload, fit, values = fitted("table3")  # 10.7 s: a STOP at 0.3 s is mid-table, whatever the stalls
    enc = encode_segments(fit.wheels, "serial")
    run = start_emulator(reaper, tmp_path, pty_links)
    host = SegmentHost(pty_links[1][1], enc, 4, ACCEL, SCALE)
    try:
        host.handshake()
        seen = host.stream_table(stop_at=300)
        time.sleep(0.1)
        host.control(ControlPlay())  # the rings are gone: an underrun
        time.sleep(0.1)
    finally:
        host.close()
    code, summary, trace = run.stop()
    counts = summary_counts(summary)
    print(summary, "\n", seen)
    idx, seq = armed(trace)
    last_armed = int(idx[-1])
    assert 300 <= int(seq[-1]) < table.rows - 100  # stopped mid-table
    assert "ARMED" not in trace.state[last_armed + 1:] and trace.state[-1] == "DISARMED"
    assert counts["underruns"] == 1 and counts["stops"] == 3 and counts["watchdog trips"] == 0
    exact = (trace.w[idx] == values[seq]).all(axis=1)
    assert exact[int(np.argmax(exact)):].all()
    assert_no_step(trace, ACCEL)


def test_the_emulator_paces_a_pty_at_its_baud(tmp_path, pty_links, reaper):
    """40 kB written at once: after a second the emulator has read at most 115200 / 10 bytes a
    second (an upper bound: a stall of the emulator only lowers it)."""
    import serial
    run = start_emulator(reaper, tmp_path, pty_links)
    port = serial.Serial(pty_links[1][1], BAUD, timeout=0, write_timeout=0)
    written, t0 = 0, time.monotonic()
    chunk = bytes(1000)  # 0x00 only: idle fill, no frame
    while written < 40_000 and time.monotonic() - t0 < 2.0:
        try:
            written += port.write(chunk) or 0
        except Exception:  # the pty is full (write timeout)
            time.sleep(0.01)
    time.sleep(1.0)
    _, summary, _ = run.stop()
    elapsed = time.monotonic() - t0
    port.close()
    counts = summary_counts(summary)
    print(summary, f"\nwritten {written} bytes, {elapsed:.2f} s")
    assert counts["rx bytes"] <= BAUD / 10 * elapsed + 64, (counts["rx bytes"], elapsed)
    assert 0 < counts["rx bytes"] < written


@pytest.mark.parametrize("mode", ["buffered", "live"])
def test_the_same_table_as_rows_is_refused_at_115200(tmp_path, mode):
    """Asked for rows, the host refuses before opening the port (with no ``--mode`` it opens it
    and lets the handshake choose: tests/test_segments_stream_pty.py)."""
    table = omni4_table("table3")
    path = tmp_path / "t4.npz"
    table.save(path)
    proc = subprocess.run([sys.executable, "-m", "streamer", "stream", str(path), "--serial",
                           str(tmp_path / "nowhere"), "--baud", str(BAUD), "--quiet", "--mode", mode],
                          env=cli_env(), capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "%" in proc.stderr and "115200" in proc.stderr, proc.stderr
    assert "--mode segments" in proc.stderr and "cannot open" not in proc.stderr, proc.stderr
    assert not os.path.exists(tmp_path / "nowhere")
    print(proc.stderr.strip())
