"""The loop's sleeps: absolute wake-ups on the deadline grid, and the timer slack at 1 ns while it
runs, put back after (the thread's own value, whatever the exit).  No timing is asserted: the
slack is read back with prctl (ctypes here, independently of streamer.realtime), the wake-ups are
the values handed to the sleeper."""

from __future__ import annotations

import ctypes
import sys
import threading
import time

import numpy as np
import pytest

import streamer.loop as loop_module
from streamer.errors import TransportError
from streamer.loop import SLEEP_SLICE_NS, Streamer
from streamer.realtime import absolute_sleeper, timer_slack
from streamer.safestop import StopCause
from tests.loopfakes import FakeClock, RecordingTransport, label_adapter

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"),
                                reason="prctl(PR_SET_TIMERSLACK) and clock_nanosleep are Linux's")

RATE_HZ = 1000.0
ACCEL = 400.0
PR_SET_TIMERSLACK, PR_GET_TIMERSLACK = 29, 30
LIBC = ctypes.CDLL(None, use_errno=True)
ODD_SLACK_NS = 77_777  # not the kernel's default: restoring "the default" would not pass


def slack_ns() -> int:
    return int(LIBC.prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))


@pytest.fixture
def odd_slack():
    """This thread's slack at an unusual value for the test, the original put back after."""
    before = slack_ns()
    assert LIBC.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ODD_SLACK_NS), 0, 0, 0) == 0
    try:
        yield
    finally:
        LIBC.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(before), 0, 0, 0)


class SlackWatching(RecordingTransport):
    """Reads the sending thread's timer slack at every send; may raise at one send."""

    def __init__(self, clock: FakeClock, raise_at: int | None = None,
                 exc: BaseException | None = None, **kw) -> None:
        super().__init__(clock, **kw)
        self.slacks: list[int] = []
        self.raise_at, self.exc = raise_at, exc

    def _send_tick(self, frames):
        self.slacks.append(slack_ns())
        if self.calls == self.raise_at and self.exc is not None:
            self.calls += 1
            raise self.exc
        super()._send_tick(frames)


def streamer_on(transport: RecordingTransport, rows: int = 40, **kw) -> Streamer:
    clock = transport.clock
    return Streamer(transport, label_adapter(rows, RATE_HZ, 10.0), rate_hz=RATE_HZ,
                    max_wheel_accel_radps2=ACCEL, clock_ns=clock.clock_ns, sleep_s=clock.sleep_s,
                    **kw)


def test_the_timer_slack_is_1_ns_while_streaming_and_put_back_after(odd_slack):
    transport = SlackWatching(FakeClock()).open()
    result = streamer_on(transport).run()
    assert result.cause is StopCause.END_OF_TABLE and result.stop_sent
    assert len(transport.slacks) == result.table.count + result.ramp.count + result.stop.count
    assert set(transport.slacks) == {1}  # start, table, ramp and STOP ticks alike
    assert slack_ns() == ODD_SLACK_NS


@pytest.mark.parametrize("exc", [OSError(105, "No buffer space available"), RuntimeError("bug")])
def test_the_slack_is_put_back_after_a_failed_stream(odd_slack, exc):
    transport = SlackWatching(FakeClock(), raise_at=10, exc=exc).open()
    result = streamer_on(transport).run()
    assert result.cause is StopCause.FAULT and result.error is not None
    if isinstance(exc, OSError):
        assert isinstance(result.error, TransportError)
    assert set(transport.slacks) == {1} and slack_ns() == ODD_SLACK_NS


def test_the_slack_is_put_back_when_an_interrupt_propagates(odd_slack):
    transport = SlackWatching(FakeClock(), raise_at=5, exc=KeyboardInterrupt()).open()
    streamer = streamer_on(transport, signal_guard=False)
    with pytest.raises(KeyboardInterrupt):
        streamer.run()
    assert streamer.live is not None and streamer.live.stop_sent  # the safe stop still ran
    assert set(transport.slacks) == {1} and slack_ns() == ODD_SLACK_NS


def test_the_slack_belongs_to_the_loops_thread_only(odd_slack):
    """A stream in another thread sets that thread's slack; this thread's never moves."""
    seen_here: list[int] = []
    transport = SlackWatching(FakeClock()).open()
    after: list[int] = []

    def play() -> None:
        before = slack_ns()
        streamer_on(transport, signal_guard=False).run()
        after.append(slack_ns() - before)

    worker = threading.Thread(target=play)
    worker.start()
    while worker.is_alive():
        seen_here.append(slack_ns())
        worker.join(0.001)
    assert set(transport.slacks) == {1} and after == [0]
    assert set(seen_here) <= {ODD_SLACK_NS} and slack_ns() == ODD_SLACK_NS


def test_no_slack_asked_leaves_the_thread_alone(odd_slack):
    transport = SlackWatching(FakeClock()).open()
    streamer_on(transport, timer_slack_ns=None).run()
    assert set(transport.slacks) == {ODD_SLACK_NS}


def test_timer_slack_yields_the_value_it_replaces(odd_slack):
    with timer_slack(5_000) as before:
        assert before == ODD_SLACK_NS and slack_ns() == 5_000
    assert slack_ns() == ODD_SLACK_NS


class AbsoluteFake(FakeClock):
    """A fake clock whose reads advance by uneven steps and whose sleeper takes absolute times."""

    def __init__(self) -> None:
        super().__init__()
        self.steps = iter(np.random.default_rng(7).integers(200, 9_000, size=1_000_000).tolist())
        self.wakes: list[int] = []
        self.ahead_ns: list[int] = []  # how far ahead of the last clock read each wake-up was

    def clock_ns(self) -> int:
        self.now_ns += next(self.steps)
        return self.now_ns

    def sleep_until_ns(self, wake_ns: int) -> None:
        self.wakes.append(wake_ns)
        self.ahead_ns.append(wake_ns - self.now_ns)
        self.now_ns = max(self.now_ns, wake_ns)

    def sleep_s(self, seconds: float) -> None:
        raise AssertionError("the relative sleep is not used when there is an absolute one")


@pytest.mark.parametrize("spin_ns", [0, 30_000, 150_000])
def test_the_loop_sleeps_until_absolute_times_on_the_deadline_grid(spin_ns):
    """Each wake-up asked for is a deadline minus the spin, exactly, however uneven the clock reads
    before it (a relative sleep computed from them would not land on the grid)."""
    clock = AbsoluteFake()
    transport = RecordingTransport(clock).open()
    streamer = Streamer(transport, label_adapter(200, RATE_HZ, 10.0), rate_hz=RATE_HZ,
                        max_wheel_accel_radps2=ACCEL, spin_ns=spin_ns, clock_ns=clock.clock_ns,
                        sleep_s=clock.sleep_s, sleep_until_ns=clock.sleep_until_ns)
    result = streamer.run()
    assert result.cause is StopCause.END_OF_TABLE and result.table.skipped == 0
    table = result.table
    deadlines = table.sent_ns[:table.count] - table.lateness_ns[:table.count]
    grid = set((deadlines - spin_ns).tolist())
    table_wakes = [w for w in clock.wakes if deadlines[0] - spin_ns <= w <= deadlines[-1] - spin_ns]
    assert len(table_wakes) >= table.count - 1
    assert set(table_wakes) <= grid  # on the grid: t0 + k * period - spin, nothing else
    assert np.all(np.diff(deadlines) == streamer.period_ns)


def test_a_long_wait_sleeps_in_absolute_slices_and_sees_a_stop_request():
    rate_hz = 2.0  # 500 ms periods: a wait is many slices
    clock = AbsoluteFake()
    transport = RecordingTransport(clock).open()
    streamer = Streamer(transport, label_adapter(10, rate_hz, 0.1), rate_hz=rate_hz,
                        max_wheel_accel_radps2=ACCEL, clock_ns=clock.clock_ns,
                        sleep_s=clock.sleep_s, sleep_until_ns=clock.sleep_until_ns)
    wake_before = clock.sleep_until_ns
    asked: list[int] = []

    def sleep_until_ns(wake_ns: int) -> None:
        wake_before(wake_ns)
        # 70 % of a period after row 1 went out (past the half-period rule), a stop request
        if len(transport.labels("row")) == 2 and not asked \
                and clock.now_ns >= transport.sent[-1].t_ns + 350_000_000:
            asked.append(clock.now_ns)
            streamer.request_stop()

    streamer._sleep_until_ns = sleep_until_ns
    result = streamer.run()
    assert result.cause is StopCause.OPERATOR_ABORT and len(transport.labels("row")) == 2
    assert len(clock.wakes) > 100 and max(clock.ahead_ns) <= SLEEP_SLICE_NS
    first_ramp_ns = next(s.t_ns for s in transport.sent if s.frames[0][0] == "ramp")
    assert first_ramp_ns - asked[0] <= 2 * 10_000  # at the next read: not a slice later


def test_the_real_sleeper_takes_monotonic_absolute_times():
    sleep_until = absolute_sleeper()
    assert sleep_until is not None
    sleep_until(time.perf_counter_ns() - 3600 * 10**9)  # an hour ago: returns (relative: hangs)
    deadline = time.perf_counter_ns() + 2_000_000
    sleep_until(deadline)
    # never early on perf_counter's clock: the sleeper's clock is CLOCK_MONOTONIC too
    assert time.perf_counter_ns() >= deadline
    assert time.clock_gettime_ns(time.CLOCK_MONOTONIC) >= deadline


def test_by_default_the_loop_sleeps_until_absolute_times_of_the_real_clock(monkeypatch):
    """With the real clock and time.sleep, the loop asks the absolute sleeper for times of its
    own clock (none before the stream started nor after it ended), and a relative sleep is
    never used."""
    real = absolute_sleeper()
    assert real is not None
    wakes: list[int] = []

    def recording() -> object:
        def sleep_until_ns(wake_ns: int) -> None:
            wakes.append(wake_ns)
            real(wake_ns)
        return sleep_until_ns

    monkeypatch.setattr(loop_module, "absolute_sleeper", recording)
    monkeypatch.setattr(loop_module.time, "sleep", time.sleep)  # the default is this object

    class Clocked(RecordingTransport):
        def _send_tick(self, frames):
            self.clock.now_ns = time.perf_counter_ns()
            super()._send_tick(frames)

    transport = Clocked(FakeClock()).open()
    streamer = Streamer(transport, label_adapter(30, RATE_HZ, 10.0), rate_hz=RATE_HZ,
                        max_wheel_accel_radps2=ACCEL)
    t0 = time.perf_counter_ns()
    result = streamer.run()
    t1 = time.perf_counter_ns()
    assert result.cause is StopCause.END_OF_TABLE and transport.calls == len(transport.sent)
    assert wakes and all(t0 <= w <= t1 for w in wakes)


def test_a_real_signal_during_an_absolute_sleep_stops_the_stream_safely(odd_slack):
    """Real clock, real sleeper, a real SIGINT from another thread while the loop sleeps between
    two ticks half a second apart: the stream stops safely (ramp, STOP), the handler and the
    slack are put back.  Nothing is timed: the table would take 10 s, it is cut short."""
    import os
    import signal

    class Clocked(RecordingTransport):
        def _send_tick(self, frames):
            self.clock.now_ns = time.perf_counter_ns()
            super()._send_tick(frames)
            if self.calls == 2:
                threading.Timer(0.1, os.kill, (os.getpid(), signal.SIGINT)).start()

    before = signal.getsignal(signal.SIGINT)
    transport = Clocked(FakeClock()).open()
    result = Streamer(transport, label_adapter(20, 2.0, 0.1), rate_hz=2.0,
                      max_wheel_accel_radps2=ACCEL).run()
    assert result.cause is StopCause.OPERATOR_ABORT and result.signals == (signal.SIGINT,)
    rows = [lab[1] for lab in transport.labels("row")]
    assert 2 <= len(rows) < 20 and rows == list(range(len(rows)))
    assert result.stop_sent and [lab[1] for lab in transport.labels("stop")] == [
        StopCause.OPERATOR_ABORT] * 2
    assert signal.getsignal(signal.SIGINT) == before and slack_ns() == ODD_SLACK_NS
