"""Stopping, on a fake clock: the ramp never skips (every step within max_wheel_accel / rate
however late the host is), a stop request is seen within 5 ms at any rate, the streamer
installs its own signal guard (SIGINT, SIGTERM, SIGHUP, SIGQUIT) and restores it, and the
fallback STOP continues the stream's seq."""

from __future__ import annotations

import os
import signal

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from streamer.loop import SLEEP_SLICE_NS, Streamer
from streamer.safestop import STOP_SIGNALS, StopCause, signal_exit_code
from tests.loopfakes import FakeClock, RecordingTransport, label_adapter

ACCEL = 400.0


class StopAt(RecordingTransport):
    """Asks for a stop (as the signal handler does) after ``stop_after`` ticks."""

    streamer: Streamer
    stop_after = 30

    def _send_tick(self, frames):
        super()._send_tick(frames)
        if self.calls == self.stop_after:
            self.streamer.request_stop(StopCause.OPERATOR_ABORT)


def stopping_stream(rate_hz: float, stalls: dict[int, int], wheel_radps: float = 12.0):
    clock = FakeClock()
    transport = StopAt(clock, stalls=stalls).open()
    streamer = Streamer(transport, label_adapter(200, rate_hz, wheel_radps), rate_hz=rate_hz,
                        max_wheel_accel_radps2=ACCEL, clock_ns=clock.clock_ns,
                        sleep_s=clock.sleep_s)
    transport.streamer = streamer
    return transport, streamer


def ramp_of(transport: RecordingTransport) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(seqs, wheel speeds from the last row on, send times) of the ramp as sent."""
    ramp = [s for s in transport.sent if s.frames[0][0] == "ramp"]
    seqs = np.array([s.frames[0][1] for s in ramp])
    wheels = np.array([s.frames[0][2] for s in ramp])
    return seqs, wheels, np.array([s.t_ns for s in ramp])


@settings(max_examples=40, deadline=None)  # values, not time
@given(st.dictionaries(st.integers(30, 59), st.integers(0, 40 * 1_000_000), min_size=1,
                       max_size=5))
def test_a_host_stalled_mid_ramp_never_steps_a_wheel_beyond_the_limit(stalls):
    """12 rad/s at 0.4 rad/s per tick is a 30-tick ramp (calls 30..59); stalls of up to
    40 periods anywhere in it: every ramp tick still goes out, in order, one step each."""
    transport, streamer = stopping_stream(1000.0, stalls)
    result = streamer.run()
    seqs, wheels, sent_ns = ramp_of(transport)
    assert result.ramp.count == result.ramp_len == 30 and result.ramp.skipped == 0
    assert seqs.tolist() == list(range(30, 60))  # seq continues from the last row, no gap
    steps = np.abs(np.diff(np.vstack([[12.0] * 3, wheels]), axis=0))
    assert steps.max() <= ACCEL / 1000.0 * (1 + 1e-9)  # the real rule, whatever the gap
    assert np.all(wheels[-1] == 0.0)
    # after a stall the ramp does not catch up: at most one short gap (>= half a period) per
    # stall, then a whole period between ticks again
    gaps_ns = np.diff(sent_ns)
    assert gaps_ns.min() >= 500_000 and np.sum(gaps_ns < 900_000) <= len(stalls)
    assert [lab[1] for lab in transport.labels("stop")] == [StopCause.OPERATOR_ABORT] * 2


@pytest.mark.parametrize("rate_hz", [10.0, 1.0])
def test_a_stop_request_is_seen_within_5_ms_at_a_low_rate(rate_hz):
    period_ns = int(1e9 / rate_hz)
    clock = FakeClock()
    transport = RecordingTransport(clock).open()
    adapter = label_adapter(50, rate_hz, 0.1)
    streamer = Streamer(transport, adapter, rate_hz=rate_hz, max_wheel_accel_radps2=ACCEL,
                        clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
    asked_ns: list[int] = []

    def sleep(seconds: float) -> None:
        clock.sleep_s(seconds)
        rows = transport.labels("row")
        # 70 % of a period after row 3 went out, the operator presses Ctrl-C
        if not asked_ns and len(rows) == 4 and clock.now_ns >= transport.sent[-1].t_ns \
                + 0.7 * period_ns:
            asked_ns.append(clock.now_ns)
            streamer.request_stop(StopCause.OPERATOR_ABORT)

    streamer._sleep_s = sleep
    result = streamer.run()
    assert asked_ns and result.cause is StopCause.OPERATOR_ABORT
    assert max(clock.sleeps) <= SLEEP_SLICE_NS * 1e-9
    first_ramp_ns = next(s.t_ns for s in transport.sent if s.frames[0][0] == "ramp")
    assert first_ramp_ns - asked_ns[0] <= SLEEP_SLICE_NS + 50_000  # one slice + clock reads
    assert len(transport.labels("row")) == 4  # row 4 was never sent


@pytest.mark.parametrize("sig", STOP_SIGNALS)
def test_the_streamer_installs_its_own_signal_guard_and_restores_it(sig):
    before = signal.getsignal(sig)
    clock = FakeClock()

    class Signalling(RecordingTransport):
        def _send_tick(self, frames):
            super()._send_tick(frames)
            if self.calls == 20:
                os.kill(os.getpid(), sig)  # a real signal, delivered to this (main) thread

    transport = Signalling(clock).open()
    result = Streamer(transport, label_adapter(100, 1000.0, 12.0), rate_hz=1000.0,
                      max_wheel_accel_radps2=ACCEL, clock_ns=clock.clock_ns,
                      sleep_s=clock.sleep_s).run()
    assert result.signals == (sig,) and result.cause is StopCause.OPERATOR_ABORT
    rows = [lab[1] for lab in transport.labels("row")]
    assert 20 <= len(rows) <= 21 and rows == list(range(len(rows)))
    assert result.ramp.count == result.ramp_len == 30 and result.stop_sent
    assert signal.getsignal(sig) == before
    assert signal_exit_code(sig) == {signal.SIGINT: 130, signal.SIGTERM: 143,
                                     signal.SIGHUP: 129, signal.SIGQUIT: 131}[sig]


def test_the_fallback_stop_continues_the_seq_of_the_stream():
    clock = FakeClock()
    transport = RecordingTransport(clock, fail_at={20}).open()
    adapter = label_adapter(100)
    streamer = Streamer(transport, adapter, rate_hz=1000.0, max_wheel_accel_radps2=ACCEL,
                        clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)

    def broken(from_row, ramp):
        raise RuntimeError("ramp bug")
    adapter.ramp_ticks = broken
    result = streamer.run()
    assert result.stop_sent and transport.labels("ramp") == []
    # rows 0..19 went out; the STOP ticks' seq follows row 19, not the end of the table
    assert [lab[2] for lab in transport.labels("stop")] == [20, 21]
