"""The fixed-rate scheduler on a fake clock: deadlines, skips, send gaps, the miss
policy, and the safe stop on every exit path (end, stop request, exceptions)."""

from __future__ import annotations

import gc

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from streamer.errors import DeadlineError, TransportError
from streamer.loop import Streamer
from streamer.safestop import StopCause
from streamer.mission import StreamConfig
from tests.loopfakes import FakeClock, LabelAdapter, RecordingTransport, label_adapter

RATE_HZ = 1000.0
PERIOD_NS = 1_000_000
ACCEL = 400.0


def make(rows: int = 100, *, wheel_radps: float = 10.0, spin_ns: int = 200_000,
         max_skipped: int | None = None, **transport_kw):
    clock = FakeClock()
    transport = RecordingTransport(clock, **transport_kw).open()
    streamer = Streamer(transport, label_adapter(rows, RATE_HZ, wheel_radps), rate_hz=RATE_HZ,
                        max_wheel_accel_radps2=ACCEL, spin_ns=spin_ns, max_skipped=max_skipped,
                        clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
    return clock, transport, streamer


def sent_rows(transport: RecordingTransport) -> list[int]:
    return [label[1] for label in transport.labels("row")]


def send_gaps_ns(transport: RecordingTransport) -> np.ndarray:
    return np.diff([s.t_ns for s in transport.sent])


def test_on_time_run_sends_every_row_once_in_order_then_ramp_then_stop():
    _, transport, streamer = make(rows=50)
    result = streamer.run()
    assert result.error is None and result.cause is StopCause.END_OF_TABLE
    assert sent_rows(transport) == list(range(50))
    assert result.table.skipped == 0
    assert send_gaps_ns(transport).min() >= PERIOD_NS // 2
    kinds = [s.frames[0][0] for s in transport.sent]
    assert kinds == ["row"] * 50 + ["ramp"] * result.ramp_len + ["stop"] * 2
    assert np.all(result.table.sent_lateness_ns() >= 0)
    # ticks land on absolute deadlines: one period apart, no drift
    assert np.all(np.abs(send_gaps_ns(transport)[:49] - PERIOD_NS) < 20_000)


@pytest.mark.parametrize("periods", [0, 1, 2, 5, 40])
def test_stall_skips_exactly_the_rows_whose_time_passed(periods):
    # row 20 leaves on its deadline d20 and its send returns (periods + 1/2) periods later; the
    # next tick may leave half a period after that return, i.e. at d20 + (periods + 1) periods
    # plus the fake clock's 1-us reads: just past row 21 + periods's deadline (the clock only
    # moves forward, so never before it), and that is the row for the current time.  Rows
    # 21 .. 20 + periods had their time pass while the send was stalled: `periods` skipped.
    stall_ns = periods * PERIOD_NS + PERIOD_NS // 2
    _, transport, streamer = make(rows=200, stalls={20: stall_ns})
    result = streamer.run()
    rows = sent_rows(transport)
    expected_skipped = periods
    assert result.table.skipped == expected_skipped == 200 - len(rows)
    assert rows == sorted(set(rows)) and rows[-1] == 199
    assert rows[21] == 21 + expected_skipped  # the row for the current time, not a stale one
    assert send_gaps_ns(transport).min() >= PERIOD_NS // 2


@settings(max_examples=60, deadline=None)  # values, not time
@given(st.dictionaries(st.integers(0, 119), st.integers(0, 7 * PERIOD_NS), max_size=6),
       st.dictionaries(st.integers(0, 119), st.integers(0, 2 * PERIOD_NS), max_size=6))
def test_after_any_stalls_no_two_ticks_less_than_half_a_period_apart(stalls, delays):
    """Stalls after a frame left and delays before it leaves (the send times are when the
    frames left, not when the loop read its clock): never two frames under half a period."""
    _, transport, streamer = make(rows=120, stalls=stalls, delays=delays)
    result = streamer.run()
    rows = sent_rows(transport)
    assert send_gaps_ns(transport).min() >= PERIOD_NS // 2
    assert all(b > a for a, b in zip(rows, rows[1:]))
    assert rows[-1] == 119  # the final (LAST) row always goes out
    assert result.table.skipped == 120 - len(rows)
    assert [s.frames[0][0] for s in transport.sent][-2:] == ["stop", "stop"]


# row 10's send returns 10.5 periods after its deadline; the next tick may leave half a period
# later, on row 21's deadline (plus 1-us clock reads): rows 11..20, 10 in a row, are skipped
MISS_STALL = {10: 10 * PERIOD_NS + PERIOD_NS // 2}


def test_miss_policy_aborts_with_a_safe_stop():
    _, transport, streamer = make(rows=100, stalls=MISS_STALL, max_skipped=5)
    result = streamer.run()
    assert isinstance(result.error, DeadlineError)
    assert "10 rows in a row were skipped before row 21" in str(result.error)
    assert result.cause is StopCause.FAULT
    assert sent_rows(transport) == list(range(11))
    assert result.ramp.count == result.ramp_len > 0
    assert [lab[1] for lab in transport.labels("stop")] == [StopCause.FAULT] * 2


def test_miss_policy_tolerates_runs_up_to_the_limit():
    _, _, streamer = make(rows=100, stalls=MISS_STALL, max_skipped=10)
    result = streamer.run()
    assert result.error is None and result.table.skipped == 10 and result.table.max_run == 10


@pytest.mark.parametrize("fraction", [0.6, 0.8, 0.95])
def test_a_send_that_takes_most_of_a_period_does_not_make_the_next_one_burst(fraction):
    """Row 20's frame leaves `fraction` of a period after the loop read its clock (the process
    preempted before the write).  Ruled on the loop's own clock read, row 21 would leave on its
    deadline, (1 - fraction) of a period after row 20's frame: a burst.  Ruled on the read after
    the send returned, it leaves half a period after that: d20 + (fraction + 1/2) periods, under
    a period late, so it is still row 21 (nothing skipped), and row 22 is back on its deadline."""
    delay_ns = int(fraction * PERIOD_NS)
    _, transport, streamer = make(rows=50, delays={20: delay_ns})
    result = streamer.run()
    times = {s.frames[0][1]: s.t_ns for s in transport.sent if s.frames[0][0] == "row"}
    assert sent_rows(transport) == list(range(50)) and result.table.skipped == 0
    assert times[21] - times[20] >= PERIOD_NS // 2
    assert send_gaps_ns(transport).min() >= PERIOD_NS // 2
    # the grid is absolute: row 22 leaves on its deadline, two periods after row 20's
    assert abs(times[22] - (times[20] - delay_ns) - 2 * PERIOD_NS) < 20_000
    assert result.table.sent_lateness_ns()[21] >= (fraction - 0.5) * PERIOD_NS


def test_a_send_late_by_more_than_half_a_period_past_the_next_deadline_skips_a_row():
    """Row 20's frame leaves 1.6 periods after the loop read its clock.  The old rule sent row 21
    at once (0.6 periods late, right behind row 20's frame: a burst, nothing skipped); now the
    next tick waits until half a period after that send returned, d20 + 2.1 periods: row 22's
    time, so row 21 is skipped and counted instead of bursting."""
    _, transport, streamer = make(rows=50, delays={20: 16 * PERIOD_NS // 10})
    result = streamer.run()
    assert sent_rows(transport) == list(range(21)) + list(range(22, 50))
    assert result.table.skipped == 1 and result.table.max_run == 1
    assert send_gaps_ns(transport).min() >= PERIOD_NS // 2


def test_stop_request_mid_table_ramps_from_the_current_row_then_stops():
    clock = FakeClock()

    class Requesting(RecordingTransport):
        def _send_tick(self, frames):
            super()._send_tick(frames)
            if self.calls == 30:
                streamer.request_stop(StopCause.OPERATOR_ABORT)  # what the signal handler does

    transport = Requesting(clock).open()
    streamer = Streamer(transport, label_adapter(100, RATE_HZ, 12.0), rate_hz=RATE_HZ,
                        max_wheel_accel_radps2=ACCEL, clock_ns=clock.clock_ns,
                        sleep_s=clock.sleep_s)
    result = streamer.run()
    assert result.cause is StopCause.OPERATOR_ABORT and result.error is None
    assert sent_rows(transport) == list(range(30))
    ramp = transport.labels("ramp")
    assert [lab[1] for lab in ramp] == list(range(30, 30 + len(ramp)))  # seq continues
    speeds = np.array([lab[2] for lab in ramp])
    assert len(ramp) == 30  # 12 rad/s at 0.4 rad/s per tick
    assert np.all(np.abs(np.diff(np.vstack([[12.0] * 3, speeds]), axis=0)) <= ACCEL / RATE_HZ + 1e-12)
    assert np.all(speeds[-1] == 0)
    assert [lab[1] for lab in transport.labels("stop")] == [StopCause.OPERATOR_ABORT] * 2


def test_a_stall_before_the_ramp_delays_it_instead_of_skipping_it():
    """Stopping took 10 periods (a slow host building the ramp): every ramp tick still goes out."""
    clock, transport, streamer = make(rows=100, wheel_radps=12.0)
    build = streamer._adapter.ramp_ticks

    def slow_build(from_row, ramp_radps):
        clock.stall(10 * PERIOD_NS)
        return build(from_row, ramp_radps)

    streamer._adapter.ramp_ticks = slow_build
    original = transport._send_tick

    def send(frames):
        original(frames)
        if transport.calls == 30:
            streamer.request_stop(StopCause.OPERATOR_ABORT)

    transport._send_tick = send
    result = streamer.run()
    ramp = transport.labels("ramp")
    assert result.ramp.skipped == 0 and result.ramp.count == result.ramp_len == len(ramp) == 30
    assert [lab[1] for lab in ramp] == list(range(30, 60))  # from the row after the last one sent
    assert np.all(send_gaps_ns(transport)[-len(ramp) - 1:] >= PERIOD_NS // 2)


def test_exception_in_transport_triggers_ramp_and_stop():
    _, transport, streamer = make(rows=100, fail_at={40})
    result = streamer.run()
    assert isinstance(result.error, TransportError)
    assert "No buffer space" in str(result.error)
    assert result.cause is StopCause.FAULT and result.stop_sent
    assert sent_rows(transport) == list(range(40))
    assert len(transport.labels("ramp")) == result.ramp_len == 25
    assert [lab[1] for lab in transport.labels("stop")] == [StopCause.FAULT] * 2


def test_broken_transport_gets_one_bounded_stop_attempt():
    _, transport, streamer = make(rows=100, fail_always_from=40)
    result = streamer.run()
    assert isinstance(result.error, TransportError)
    assert not result.stop_sent and isinstance(result.stop_error, TransportError)
    assert transport.calls == 40 + 3  # 40 rows, then the failed row, one ramp tick, one STOP


def test_exception_other_than_transport_also_stops_safely():
    """A failure outside the transport (here the tick sequence itself) is not a TransportError,
    and the loop still ramps from the last row sent and sends the STOP ticks."""
    clock = FakeClock()

    class BrokenRows(LabelAdapter):
        def table_ticks(self):
            ticks = super().table_ticks()

            class Rows(list):
                def __getitem__(self, index):
                    if index == 15:
                        raise ZeroDivisionError("bug")
                    return list.__getitem__(self, index)
            return Rows(ticks)

    transport = RecordingTransport(clock).open()
    adapter = BrokenRows(label_adapter(60).table, "test", StreamConfig())
    streamer = Streamer(transport, adapter, rate_hz=RATE_HZ, max_wheel_accel_radps2=ACCEL,
                        clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
    result = streamer.run()
    assert isinstance(result.error, ZeroDivisionError) and not isinstance(result.error, TransportError)
    assert result.cause is StopCause.FAULT and result.stop_sent
    assert sent_rows(transport) == list(range(15))
    assert transport.labels("ramp")[0][1] == 15  # the ramp continues from row 14
    assert [lab[1] for lab in transport.labels("stop")] == [StopCause.FAULT] * 2


def test_gc_is_off_while_streaming_and_restored_after():
    states = []
    clock = FakeClock()

    class Watching(RecordingTransport):
        def _send_tick(self, frames):
            states.append(gc.isenabled())
            super()._send_tick(frames)

    transport = Watching(clock).open()
    Streamer(transport, label_adapter(20), rate_hz=RATE_HZ, max_wheel_accel_radps2=ACCEL,
             clock_ns=clock.clock_ns, sleep_s=clock.sleep_s).run()
    assert states and not any(states)
    assert gc.isenabled()


@pytest.mark.parametrize("spin_ns", [0, 50_000, 300_000, 2_000_000])
def test_sleep_ends_one_spin_margin_before_the_deadline(spin_ns):
    clock, _, streamer = make(rows=30, spin_ns=spin_ns)
    streamer.run()
    if spin_ns >= PERIOD_NS:
        assert clock.sleeps == []  # margin longer than a period: pure spin
    else:
        # steady-state sleeps end spin_ns before the next deadline (minus clock-read steps)
        steady = np.array(clock.sleeps[2:20]) * 1e9
        assert np.all(np.abs(steady - (PERIOD_NS - spin_ns)) < 10_000)


def test_progress_line_shows_elapsed_total_row_and_p99():
    import io
    from streamer.cli.streaming import ProgressLine
    out = io.StringIO()
    ProgressLine(1000.0, out)(1499, 3001, np.array([10_000] * 99 + [500_000]))
    text = out.getvalue()
    assert text.startswith("\r") and "1.50 / 3.00 s" in text and "row 1500/3001" in text
    assert "lateness p99   14.9 us" in text  # 99th percentile of the recent window


def test_a_failing_ramp_still_sends_the_stop_ticks():
    clock = FakeClock()
    transport = RecordingTransport(clock, fail_at={20}).open()
    adapter = label_adapter(100)
    streamer = Streamer(transport, adapter, rate_hz=RATE_HZ, max_wheel_accel_radps2=ACCEL,
                        clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)

    def broken(from_row, ramp):
        raise RuntimeError("ramp bug")
    adapter.ramp_ticks = broken
    result = streamer.run()
    assert isinstance(result.error, TransportError) and result.stop_sent
    assert [lab[1] for lab in transport.labels("stop")] == [StopCause.FAULT] * 2
    assert transport.labels("ramp") == []


def test_start_ticks_all_go_out_in_order_even_when_late():
    clock = FakeClock()
    transport = RecordingTransport(clock, stalls={0: 5 * PERIOD_NS}).open()
    adapter = label_adapter(30)
    adapter.start_len = 4
    Streamer(transport, adapter, rate_hz=RATE_HZ, max_wheel_accel_radps2=ACCEL,
             clock_ns=clock.clock_ns, sleep_s=clock.sleep_s).run()
    kinds = [s.frames[0] for s in transport.sent]
    assert kinds[:5] == [("start", 0), ("start", 1), ("start", 2), ("start", 3), ("row", 0)]
    assert send_gaps_ns(transport).min() >= PERIOD_NS // 2


def test_a_stall_before_row_0_delays_the_table_instead_of_skipping_its_first_rows():
    clock = FakeClock()
    transport = RecordingTransport(clock).open()
    first = [True]

    def oversleeping_once(seconds: float) -> None:
        clock.sleep_s(seconds)
        if first[0]:  # the first sleep (before row 0) overruns by 7.5 periods
            first[0] = False
            clock.stall(7 * PERIOD_NS + PERIOD_NS // 2)

    streamer = Streamer(transport, label_adapter(30, RATE_HZ), rate_hz=RATE_HZ,
                        max_wheel_accel_radps2=ACCEL, clock_ns=clock.clock_ns,
                        sleep_s=oversleeping_once)
    result = streamer.run()
    assert sent_rows(transport) == list(range(30))
    assert result.table.skipped == 0
    assert send_gaps_ns(transport).min() >= PERIOD_NS // 2
    # the rows after row 0 keep their absolute deadlines relative to row 0's send time
    assert np.all(np.abs(send_gaps_ns(transport)[:29] - PERIOD_NS) < 20_000)
