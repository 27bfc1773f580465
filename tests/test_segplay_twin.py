"""The segments sender against the receiver's twin on a fake clock (tests/segtwin.py): what the
firmware played, tick by tick, with rings of 16, 4 and 2 pieces, a lost piece, a lost PLAY or
SEGMENT_END, a slow link, a host stall past the lead, a stop request, and a firmware whose ring
is smaller than the host assumes.  Every tick is checked against the evaluator's values of the
fit (firmware_protocol.segments, independent of the sender) and the table's int16 rows."""

from __future__ import annotations

import re

import numpy as np
import pytest

import firmware_protocol as fp
from streamer.errors import FirmwareError
from streamer.safestop import StopCause
from streamer.segplan import plan_segments
from tests.hoststream import short_table
from tests.segtwin import run_twin


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return short_table(tmp_path_factory.mktemp("segtwin"))


def plan(table, ring=16):
    return plan_segments(table, "can", 1_000_000, ring_pieces=ring)


def drop_once(data: bytes):
    """A link that loses the first frame carrying ``data``."""
    dropped: list[int] = []

    def drop(k: int, frame: tuple[int, bytes]) -> bool:
        if not dropped and frame[1] == data:
            dropped.append(k)
            return True
        return False
    return drop


def check_whole_table(table, p, run, trips: int = 0) -> None:
    """Every row once, in order, each the evaluator's value (so within 1 LSB of the rows); the
    firmware refused, skipped, held and ran dry nothing; STOP reason 0 after the end played
    (``trips``: a link slower than the 20 ms watchdog brings the STOP after it tripped, at the
    end, where the last row was held)."""
    seq, out = run.played()
    values = p.fit.values().astype(np.int64)
    assert seq.tolist() == list(range(table.rows))
    assert (out == values[seq]).all()
    assert int(np.abs(out - table.payload_lsb().astype(np.int64)).max()) <= 1
    assert (run.counter("holes"), run.counter("underruns"), run.counter("skipped_pieces")) == (0, 0, 0)
    assert run.counter("queued_pieces") >= p.pieces and run.counter("stops") == 3
    assert run.result.error is None and run.result.cause == StopCause.END_OF_TABLE
    state = run.link.ticked.state
    assert state[-1] == int(fp.ReceiverState.DISARMED)
    assert run.counter("watchdog_trips") <= trips  # the STOP came once the end played


@pytest.mark.parametrize("ring,lead_ms", [(16, 100), (4, 2000), (2, 100)])
def test_the_table_plays_exact_and_the_ring_never_refuses(table, ring, lead_ms):
    p = plan(table, ring)
    run = run_twin(table, p, lead_ms=lead_ms, ring=ring)
    check_whole_table(table, p, run)
    assert run.counter("rejected_pieces") == 0 and run.counter("broken_pieces") == 0
    assert run.report.resends == 0 and run.report.sent == p.pieces
    if lead_ms > p.ring_lead_ticks:  # the ring, not the lead, bounds how far ahead pieces went
        assert run.report.level_min_ms < lead_ms


@pytest.mark.parametrize("part", [0, 1])  # the SEGMENT_HEAD, or a SEGMENT_DATA frame
def test_a_lost_frame_of_a_piece_is_sent_again_before_its_ticks(table, part):
    p = plan(table)
    lost = 7
    run = run_twin(table, p, drop=drop_once(p.stream.messages[lost][part][1]))
    check_whole_table(table, p, run)
    assert run.report.resends >= 1 and run.report.refused == 1  # broken (a fragment lost) or never begun
    assert p.stream.start[lost] > 100  # it was resent ahead of its start: no tick held


def test_a_lost_first_piece_is_sent_again_and_joins_at_its_place(table):
    p = plan(table)
    run = run_twin(table, p, drop=drop_once(p.stream.messages[0][0][1]))
    seq, out = run.played()
    values = p.fit.values().astype(np.int64)
    held = run.counter("holes")
    wheel = p.stream.wheel[0]
    assert 0 < held < p.stream.length[0] and run.report.resends >= 1
    assert seq.tolist() == list(range(table.rows))
    # wheel 0 held its value while its piece was missing, then played its piece from its place
    ramp = held + 1 + int(abs(values[held, wheel])) // run.link.rx.cfg.accel_step_lsb
    assert (out[ramp:] == values[seq[ramp:]]).all()
    assert run.result.error is None


def test_a_lost_play_is_sent_again(table):
    p = plan(table)
    play = fp.encode_can_frame(fp.ControlPlay(), fp.DEFAULT_BASE_ID)[1]
    run = run_twin(table, p, drop=drop_once(play))
    check_whole_table(table, p, run)
    assert run.report.play_sends == 2


def test_a_lost_segment_end_has_copies(table):
    p = plan(table)
    end = fp.encode_can_frame(fp.ControlSegmentEnd(table.rows), fp.DEFAULT_BASE_ID)[1]
    run = run_twin(table, p, drop=drop_once(end))
    check_whole_table(table, p, run)
    assert run.report.end_sends == 3


def test_a_slow_link_delays_nothing_and_resends_nothing(table):
    p = plan(table)
    run = run_twin(table, p, delay_ns=30_000_000)
    check_whole_table(table, p, run, trips=1)
    assert run.report.resends == 0


def test_a_host_stall_within_the_lead_changes_nothing(table):
    p = plan(table)
    run = run_twin(table, p, stall=(0.5, 0.08))
    check_whole_table(table, p, run)
    assert run.report.stalls >= 1 and run.report.late_max_ms >= 80


def test_a_stall_past_every_wheels_pieces_is_an_underrun(table):
    p = plan(table)
    run = run_twin(table, p, stall=(0.5, 1.0))
    err = run.result.error
    assert isinstance(err, FirmwareError)
    match = re.search(r"underrun at tick (\d+) .*every wheel's ring of pieces ran dry.*--lead-ms (\d+)", str(err))
    assert match, str(err)
    seq, _ = run.played()
    # the tick named is where the firmware stopped: every tick before it played, none after
    assert int(match.group(1)) == len(seq) and seq.tolist() == list(range(len(seq)))
    assert int(match.group(2)) >= 1000  # a lead that would have covered the stall
    assert run.counter("underruns") == 1 and run.report.underruns == 1
    out = np.array(run.link.ticked.out, dtype=np.int64)
    assert not out[-1].any()  # ramped to zero
    assert np.abs(np.diff(out, axis=0)).max() <= run.link.rx.cfg.accel_step_lsb


def test_a_stop_request_stops_at_once_and_discards_the_rings(table):
    p = plan(table)
    run = run_twin(table, p, stop_at_s=0.7)
    assert run.result.cause == StopCause.OPERATOR_ABORT and run.result.stop_sent
    seq, _ = run.played()
    assert 600 < len(seq) < 800 and seq.tolist() == list(range(len(seq)))  # nothing after the STOP
    assert run.report.queued_at_stop > 0  # the rings held pieces ahead, and they were discarded
    snap = run.link.rx.snapshot()
    assert snap.state == fp.ReceiverState.DISARMED and snap.level == 0
    out = np.array(run.link.ticked.out, dtype=np.int64)
    assert not out[-1].any() and np.abs(np.diff(out, axis=0)).max() <= run.link.rx.cfg.accel_step_lsb
    assert abs(run.report.played + 1 - len(seq)) <= 3  # the host knows where it stopped


def test_a_firmware_ring_smaller_than_assumed_refuses_pieces_the_host_sends_again(table):
    """The handshake cannot report the ring; the host assumes 16.  A firmware of 2 pieces refuses
    the ones beyond its window, and the resends bring them once it has room."""
    p = plan(table)
    run = run_twin(table, p, ring=2)
    assert run.counter("rejected_pieces") > 0 and run.report.resends >= run.counter("rejected_pieces")
    check_whole_table(table, p, run)
