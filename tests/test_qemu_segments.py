"""Segments played by the unmodified C receiver as Cortex-M3 firmware under qemu-system-arm
(``emulate --target lm3s6965evb --mode segments``: built with 16-piece rings), at 100 Hz, fed by
the test host of tests/segment_host.py over the pty: every ARMED tick is exactly the evaluator's
value of its row (from the firmware's own per-tick records), no hole, no underrun, DISARMED at the
end.  QEMU's clock loses the ticks of a host stall; content is asserted, not timing."""

from __future__ import annotations

import time

import numpy as np
import pytest

from firmware_protocol import Mode
from firmware_protocol.segstream import encode_segments
from streamer.segments import fit_payload
from tests.emulator_support import assert_no_step, summary_counts
from tests.emulator_support import reaper  # noqa: F401 (fixture)
from tests.hoststream import short_table
from tests.qemu_support import ACCEL_STEP_100HZ, RATE_HZ, QemuRun

pytestmark = pytest.mark.qemu


def test_the_arm_firmware_plays_streamed_pieces_exactly(tmp_path, reaper):
    from tests.segment_host import SegmentHost
    table = short_table(tmp_path, length_m=0.8, speed_mps=0.5, rate_hz=float(RATE_HZ))
    fit = fit_payload(table.payload_lsb())
    values = fit.values().astype(np.int64)
    stream = encode_segments(fit.wheels, "serial")
    run = QemuRun(reaper, tmp_path, "--mode", "segments")
    host = SegmentHost(str(run.link), stream, 3, ACCEL_STEP_100HZ, 0.01, lead_ticks=50, rate_hz=RATE_HZ)
    try:
        host.handshake(timeout_s=30.0)
        seen = host.stream_table(timeout_s=120.0)
    finally:
        time.sleep(0.2)
        host.close()
    ended = run.end()
    counts = summary_counts(ended.summary)
    print(ended.summary, "\n", seen)
    assert seen.echo_a is not None and seen.echo_a.modes & Mode.SEGMENTS and seen.echo_b.result == 0
    trace = ended.trace
    idx = np.array([k for k, s in enumerate(trace.state) if s == "ARMED"], dtype=int)
    seq = trace.seq[idx]
    assert seq[0] == 0 and (np.diff(seq[seq < table.rows - 1]) == 1).all()
    assert set(range(table.rows)) <= set(seq.tolist())
    exact = (trace.w[idx] == values[seq]).all(axis=1)
    assert exact[int(np.argmax(exact)):].all() and seq[int(np.argmax(exact))] <= 3
    assert counts["holes"] == 0 and counts["underruns"] == 0 and counts["queued_pieces"] == stream.pieces
    assert trace.state[-1] == "DISARMED"
    assert_no_step(trace, ACCEL_STEP_100HZ)
