"""Buffered playback in the dry run: the simulated base plays the ring on its own clock from the
frames' arrival times, so a real stall of the sending thread (injected into its sleep) shows what
the lead absorbs; an underrun, a STOP with a full ring, and live mode under the same stall; by
default a dry run's lead and ring cover a stall of a second; the progress line follows the rows
played."""

from __future__ import annotations

import re

import numpy as np
import pytest

import firmware_protocol as fp
from streamer.cli.streaming import exit_code
from streamer.errors import FirmwareError
from streamer.session import LinkOptions, LoopOptions, PlaybackOptions, SessionHooks, run_session
from streamer.sim import DRY_RUN_LEAD_MS, dry_run_ring_rows
from tests.hoststream import StallOnce, short_table, sigint_self

STOPPING, DISARMED = int(fp.ReceiverState.STOPPING), int(fp.ReceiverState.DISARMED)


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return short_table(tmp_path_factory.mktemp("buf"))


def dry_run(table, stall, **playback):
    return run_session(table, table.stream, LinkOptions(dry_run=True),
                       playback=PlaybackOptions(**playback), loop=LoopOptions(sleep_s=stall))


def test_a_host_stall_within_the_lead_changes_nothing(table):
    stall = StallOnce(after_s=0.6, stall_s=0.06)
    session = dry_run(table, stall, lead_ms=240)
    sim, buf = session.sim, session.buffered
    assert stall.fired_at is not None and session.result.error is None, session.result.error
    assert exit_code(session) == 0
    # every row played once, in order, by the firmware's clock: nothing held, nothing ran dry
    assert sim.buffered and sim.rows_in_order and sim.ticks_applied == table.rows
    assert (sim.holes, sim.underruns, sim.watchdog_trips) == (0, 0, 0)
    assert sim.largest_step_lsb <= sim.accel_step_lsb
    # the stall happened, and the report says the lead absorbed it
    assert buf.late_max_ms >= 60 and buf.underruns == 0 and buf.stalls >= 1
    assert buf.lead_min_ms < buf.lead_median_ms <= 240
    # the commanded rows, played on the firmware's grid: real time within 1 mm of them
    assert abs(sim.realtime_pose_error_mm - sim.pose_error_mm) < 1.0


def test_the_same_stall_in_live_mode_trips_the_watchdog(table):
    stall = StallOnce(after_s=0.6, stall_s=0.06)
    session = dry_run(table, stall, mode="live")
    sim = session.sim
    assert session.buffered is None and not sim.buffered
    assert sim.watchdog_trips >= 1  # 60 ms without a row > the 20 ms watchdog
    assert sim.largest_step_lsb <= sim.accel_step_lsb
    assert session.stall is not None and session.stall.rows_lost == 50


def test_a_stall_longer_than_the_lead_is_an_underrun_exit_1_with_a_clean_ramp(table):
    stall = StallOnce(after_s=0.5, stall_s=0.4)
    session = dry_run(table, stall, lead_ms=100)
    sim, err = session.sim, session.result.error
    assert isinstance(err, FirmwareError) and exit_code(session) == 1
    match = re.search(r"underrun at row (\d+):.*lead 100 ms\); a lead of about (\d+) ms", str(err))
    assert match, str(err)
    # the row named is the first one the firmware did not have; the lead named covers the stall
    assert int(match.group(1)) == sim.ticks_applied
    assert int(match.group(2)) >= 400
    assert sim.underruns == 1 and sim.rows_in_order  # rows 0..k-1 played, then it ran dry
    assert sim.largest_step_lsb <= sim.accel_step_lsb  # the ramp-out, not a jump
    assert sim.tick_output_lsb[-1].tolist() == [0] * table.n_wheels
    assert session.buffered.underruns == 1 and session.buffered.underrun_row == sim.ticks_applied


def test_a_stop_with_a_full_ring_ramps_at_once(table):
    stall = StallOnce(after_s=0.8, action=sigint_self)
    session = dry_run(table, stall, lead_ms=200)
    sim, res = session.sim, session.result
    assert session.signals and exit_code(session) == 130
    assert res.stop_sent and sim.stop_arrival_s is not None
    sent = res.table.last_index + 1
    assert sent - sim.ticks_applied >= 100  # rows queued ahead when the STOP went out: discarded
    after = np.flatnonzero(sim.tick_s >= sim.stop_arrival_s)
    first = int(after[0])
    # the firmware's next tick (or the one after) is already ramping, from the current output
    assert set(sim.tick_state[first:first + 2].tolist()) & {STOPPING, DISARMED}
    out = np.abs(sim.tick_output_lsb[first:])
    assert np.all(np.diff(out, axis=0) <= 0) and not out[-1].any()
    peak = int(np.abs(sim.tick_output_lsb[first - 1]).max())
    ramp_ticks = int(np.flatnonzero(~out.any(axis=1))[0])
    assert ramp_ticks <= -(-peak // sim.accel_step_lsb) + 1
    assert sim.largest_step_lsb <= sim.accel_step_lsb
    assert sim.stop_reason == int(fp.StopReason.OPERATOR_ABORT)


def test_the_log_records_every_frame_of_a_buffered_stream(table, tmp_path):
    import can
    log = tmp_path / "sent.log"
    session = run_session(table, table.stream, LinkOptions(dry_run=True, log_path=str(log)),
                          playback=PlaybackOptions(lead_ms=250))
    assert session.buffered is not None and session.result.error is None
    logged = list(can.LogReader(str(log)))
    assert len(logged) == session.result.frames_sent
    base = table.stream.base_id
    controls = [m for m in logged if m.arbitration_id == base + 7]
    assert [m.data[0] for m in controls] == [6, 1, 2, 5, 3]  # SESSION, CONFIG_A, CONFIG_B, CLEAR, PLAY
    syncs = [m for m in logged if m.arbitration_id == base + 2]
    assert all(m.data[2] & fp.Flag.QUEUE for m in syncs) and len(syncs) >= table.rows
    assert [m.arbitration_id for m in logged[-3:]] == [base + 3] * 3  # the STOPs, last


@pytest.fixture(scope="module")
def long_table(tmp_path_factory):
    return short_table(tmp_path_factory.mktemp("long"), length_m=2.4, speed_mps=0.8)


def test_a_dry_run_covers_a_host_stall_of_half_a_second_by_default(long_table):
    """The simulated base is not an MCU: by default its ring and the lead cover a second, so a
    500 ms stall of the sending thread changes nothing the firmware plays."""
    stall = StallOnce(after_s=1.5, stall_s=0.5)
    session = run_session(long_table, long_table.stream, LinkOptions(dry_run=True),
                          loop=LoopOptions(sleep_s=stall))
    sim, buf = session.sim, session.buffered
    assert stall.fired_at is not None and session.result.error is None, session.result.error
    assert buf is not None and buf.lead_target_ms == DRY_RUN_LEAD_MS
    assert buf.ring_rows == dry_run_ring_rows(long_table.rate_hz, DRY_RUN_LEAD_MS) >= 1024
    assert buf.late_max_ms >= 500 and buf.underruns == 0  # the stall happened, the lead took it
    assert sim.rows_in_order and sim.ticks_applied == long_table.rows
    assert (sim.holes, sim.underruns, sim.watchdog_trips) == (0, 0, 0)
    assert exit_code(session) == 0


def test_a_real_link_keeps_the_firmware_ring_and_the_100ms_lead():
    from streamer.buffered import DEFAULT_LEAD_MS
    assert PlaybackOptions().lead_for(dry_run=False) == DEFAULT_LEAD_MS == 100.0
    assert PlaybackOptions().lead_for(dry_run=True) == DRY_RUN_LEAD_MS
    assert PlaybackOptions(lead_ms=40).lead_for(dry_run=True) == 40
    assert dry_run_ring_rows(1000.0, 40) == 2048 and dry_run_ring_rows(20000.0, 1000) == 32768


def test_the_progress_line_follows_a_buffered_stream(long_table):
    shown: list[tuple[int, int, int]] = []
    session = run_session(long_table, long_table.stream, LinkOptions(dry_run=True),
                          hooks=SessionHooks(progress=lambda row, rows, recent:
                                             shown.append((row, rows, recent.size))))
    assert session.buffered is not None and session.result.error is None
    rows = long_table.rows
    assert len(shown) >= 2, shown  # every 0.25 s while the table plays
    assert all(r == rows and 0 <= row < rows and n > 0 for row, r, n in shown), [x for x in shown if not (x[1] == rows and 0 <= x[0] < rows and x[2] > 0)]
    played = [row for row, _, _ in shown]
    assert played == sorted(played) and played[-1] > played[0]  # the row the firmware plays


def test_a_play_the_firmware_never_got_is_named_and_nothing_moves(table, monkeypatch):
    """PLAY lost on the way (the link dropped that one frame): the firmware's pages keep showing
    the ring at row 0 past the window, the stream ends (exit 1) naming it, and the simulated
    base never armed."""
    from streamer.buffered import BufferedStreamer
    send = BufferedStreamer._send

    def drop_play(self, ticks, index, rec):
        if len(ticks) == 1 and ticks[index] is self._play:
            return self._clock_ns()  # recorded as sent, never on the wire
        return send(self, ticks, index, rec)

    monkeypatch.setattr(BufferedStreamer, "_send", drop_play)
    session = dry_run(table, None, lead_ms=100)
    err = session.result.error
    assert isinstance(err, FirmwareError) and exit_code(session) == 1, err
    assert "did not start playing" in str(err) and "PLAY was lost or refused" in str(err), err
    assert session.sim.ticks_applied == 0 and session.sim.largest_step_lsb == 0


def test_the_last_rows_bound_is_judged_by_the_pages_that_came_not_by_the_hosts_clock():
    """The end's bound: pages that arrived more than LAST_WAIT_S past the LAST row's time and do
    not show it played end the stream (exit 1); a reader thread that is behind -- its latest page
    arrived before that, however late the host's clock is -- is waited for, up to the backstop."""
    from types import SimpleNamespace

    from streamer import buffered as b

    n, s = 100, 1_000_000_000
    last_row_ns = 50 * s

    def check(now_ns: int, last_page_ns: int) -> bool:
        sender = object.__new__(b.BufferedStreamer)  # the rule alone: no link, no firmware
        sender.n, sender._confirm_ticks = n, 30
        sender._stats = b._Counts(play=80)
        sender._watch = SimpleNamespace(clock_point=None, last_page_ns=last_page_ns)
        sender.head = SimpleNamespace(played_past=lambda row, play: False, origin=0, t_play=0,
                                      host_ns_of=lambda row: last_row_ns, reported=lambda play: 80)
        return sender._last_played(now_ns)

    # the host is 3 s past the LAST row, its reader's latest page came 0.5 s before it: wait
    assert check(last_row_ns + 3 * s, last_row_ns - s // 2) is False
    with pytest.raises(FirmwareError, match="did not confirm the LAST row played: .* row 80 of 100"):
        check(last_row_ns + 3 * s, last_row_ns + int((b.LAST_WAIT_S + 0.1) * s))  # pages past it
    with pytest.raises(FirmwareError):  # nothing read for the backstop: give up
        check(last_row_ns + int((b.LAST_WAIT_S + b.LAST_BACKSTOP_S + 0.1) * s), last_row_ns - s)
