"""Segments mode of the receiver: the C (built with -DOMNI_RX_SEGMENTS) and its Python twin fed the
same scripts give the same trace, tick for tick (tests/receiver_cross_support.py), and what they
play is checked against an independent oracle: the evaluator of the fitted pieces
(``SegmentFit.values``: every tick of an example table within 1 LSB of its rows).

Scripts: fig2 and table2 streamed as pieces over CAN and serial with seq wrapping through 0; a
piece lost (a hole held and counted; the resend joins mid-piece at its place; never resent, it is
skipped when the next is due); CAN fragments lost, reordered or stray; pieces refused (wrong mode,
wheel, window, coefficient count); STOP discards every ring; no END is an underrun; HOLD and PLAY
resume; a firmware without segments refuses the mode; random hosts (hypothesis)."""

from __future__ import annotations

import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from firmware_protocol import ConfigResult, ControlClear, Flag, Mode, StatusFlag, StopReason
from firmware_protocol.receiver import ReceiverConfig

from .receiver_cross_support import check, counter, drivers, pages, states  # noqa: F401 (fixture)
from .receiver_scripts import HOLD, PLAY, can, can_tick, config, control, serial_tick, stop, ticks
from .segment_scripts import armed_rows, encoded, end_events, piece_events, session, tick_lines

pytestmark = pytest.mark.usefixtures("gcc_tool")
CFG = ReceiverConfig(3, accel_step_lsb=400, modes=Mode.LIVE | Mode.BUFFERED | Mode.SEGMENTS)


def assert_plays_the_pieces(trace, fit, seq0, holes=()) -> int:
    """Every ARMED tick outside ``holes`` (row indices) applied exactly the evaluator's value of its
    row, and every row was applied; returns the ARMED ticks."""
    rows = armed_rows(trace, seq0)
    played = {k for k, _ in rows}
    assert set(range(fit.rows)) <= played, sorted(set(range(fit.rows)) - played)[:10]
    wrong = [(k, out, tuple(fit.values[k])) for k, out in rows if k < fit.rows and k not in holes
             and out != tuple(int(v) for v in fit.values[k])]
    assert not wrong, wrong[:5]
    within = np.abs(fit.values.astype(int) - fit.payload.astype(int)).max()
    assert within <= 1  # the pieces are the table within 1 LSB: so is every applied tick
    return len(rows)


@pytest.mark.parametrize("name, link, seq0", [("fig2", "can", 65400), ("fig2", "serial", 100),
                                              ("table2", "can", 0), ("table2", "serial", 65300)])
def test_a_table_streamed_as_pieces_plays_the_evaluator_at_every_tick(drivers, name, link, seq0):
    fit, stream = encoded(name, link, seq0)
    trace = check(drivers, CFG, session(CFG, stream))
    assert_plays_the_pieces(trace, fit, seq0)
    for name_ in ("holes", "underruns", "rejected_pieces", "broken_pieces", "skipped_pieces", "watchdog_trips"):
        assert counter(trace, name_) == 0, name_
    assert counter(trace, "queued_pieces") == stream.pieces and counter(trace, "applied") == fit.rows
    assert states(trace)[-1] == "DISARMED" and counter(trace, "stops") == 1
    fields = tick_lines(trace)
    assert {f[4] for f in fields[2:]} == {str(int(Mode.SEGMENTS))}
    levels = [int(f[8]) for f in fields if f[6] == "1"]  # level while playing: the lead, then the end
    assert max(levels) >= 100 and levels[-1] <= 2
    kinds = {type(p).__name__ for _, p in pages(trace)}
    assert {"StatusBuffer", "StatusPieces", "StatusClock"} <= kinds


@pytest.mark.parametrize("link", ["can", "serial"])
def test_the_end_ramps_out_at_once_and_a_late_stop_trips_nothing(drivers, link):
    """At the END tick the output ramps to zero by itself (status STOPPED), as after a LAST row: a
    host whose STOP comes 300 ticks late (15 watchdog periods) finds it stopped, no trip."""
    fit, stream = encoded("table2", link, 500)
    trace = check(drivers, CFG, session(CFG, stream, late=300))
    assert_plays_the_pieces(trace, fit, 500)
    assert counter(trace, "watchdog_trips") == 0 and counter(trace, "underruns") == 0
    fields = tick_lines(trace)
    end = max(k for k, f in enumerate(fields) if f[2] == "ARMED") + 1
    assert int(fields[end][3]) == (500 + fit.rows - 1) & 0xFFFF  # the last tick played was the table's last
    assert fields[end][2] in ("STOPPING", "DISARMED") and int(fields[end][5]) & int(StatusFlag.STOPPED)
    assert end + 300 < len(fields) - 40 and states(trace)[-1] == "DISARMED"


@pytest.mark.parametrize("link", ["can", "serial"])
def test_a_lost_piece_is_held_and_counted_and_its_resend_joins_at_its_place(drivers, link):
    fit, stream = encoded("table2", link, 40)
    lost = next(i for i in range(stream.pieces) if stream.start[i] > 300 and stream.wheel[i] == 1)
    start, length = stream.start[lost], stream.length[lost]
    resend_at = start + length // 3  # a third of it missed: the rest plays at its place

    def drop(i, k, frames):
        return [] if i == lost else frames
    trace = check(drivers, CFG, session(CFG, stream, fault=drop, resend=[(lost, resend_at)]))
    held = set(range(start, resend_at + 1))
    assert_plays_the_pieces(trace, fit, 40, holes=held)
    assert counter(trace, "holes") == resend_at - start and counter(trace, "underruns") == 0
    rows = dict(armed_rows(trace, 40))
    assert all(rows[k][1] == rows[start - 1][1] for k in range(start, resend_at))  # wheel 1 held
    assert rows[start][0] == fit.values[start][0]  # the other wheels went on
    assert counter(trace, "skipped_pieces") == 0 and counter(trace, "queued_pieces") == stream.pieces  # one lost, one resent
    levels = [int(f[8]) for f in tick_lines(trace)]  # the level stopped at the hole: where to resend
    assert 0 < min(levels[start - 20:start]) and max(levels[start - 20:start]) <= start - (start - 20) + 1


@pytest.mark.parametrize("link", ["can", "serial"])
def test_a_piece_never_resent_is_skipped_when_the_next_is_due(drivers, link):
    fit, stream = encoded("table2", link, 7)
    lost = next(i for i in range(stream.pieces) if stream.start[i] > 200 and stream.wheel[i] == 0)
    start, length = stream.start[lost], stream.length[lost]
    trace = check(drivers, CFG, session(CFG, stream, fault=lambda i, k, f: [] if i == lost else f))
    assert counter(trace, "holes") == length and counter(trace, "skipped_pieces") == 1
    assert counter(trace, "underruns") == 0
    assert_plays_the_pieces(trace, fit, 7, holes=set(range(start, start + length)))


def test_can_fragments_lost_reordered_or_stray_drop_the_piece_and_are_counted_once(drivers):
    fit, stream = encoded("table2", "can", 65000)
    victims = [i for i in range(stream.pieces) if len(stream.messages[i]) >= 3 and stream.start[i] > 100][:3]

    def mangle(i, k, frames):
        if i == victims[0]:
            return frames[:1] + frames[2:]          # a DATA frame lost
        if i == victims[1]:
            return frames[:1] + frames[2:3] + frames[1:2] + frames[3:]  # two DATA frames swapped
        if i == victims[2]:
            return frames[1:]                       # the HEAD lost: its DATA frames are stray
        return frames
    resend = [(v, stream.start[v] - 5) for v in victims]  # resent in time: no hole
    trace = check(drivers, CFG, session(CFG, stream, fault=mangle, resend=resend))
    assert counter(trace, "broken_pieces") == 3 and counter(trace, "holes") == 0
    assert_plays_the_pieces(trace, fit, 65000)


@pytest.mark.parametrize("link", ["can", "serial"])
def test_pieces_the_firmware_refuses(drivers, link):
    _, stream = encoded("table2", link, 0, ring=4)
    cfg = CFG
    first = [e for i in range(stream.pieces) if stream.ring_free[i] == 0 for e in piece_events(stream, i)]
    events = config(cfg, Mode.BUFFERED, link) + ticks(1) + first + ticks(1)        # buffered: refused
    events += config(cfg, Mode.SEGMENTS, link) + ticks(1) + control(cfg, ControlClear(0), link)
    events += first + first + ticks(2)                                             # a resend is fine
    beyond = [i for i in range(stream.pieces) if stream.ring_free[i] > 0]
    for i in beyond:                                                               # beyond the ring
        events += piece_events(stream, i)
    events += serial_tick([1, 2, 3], 0, int(Flag.ENABLE | Flag.QUEUE)) if link == "serial" else \
        can_tick(cfg, [1, 2, 3], 0, int(Flag.ENABLE | Flag.QUEUE))                 # a row: refused
    trace = check(drivers, cfg, events + ticks(3), pieces=4)
    n_first = len([i for i in range(stream.pieces) if stream.ring_free[i] == 0])
    assert counter(trace, "queued_pieces") == 2 * n_first
    assert counter(trace, "rejected_pieces") == n_first + len(beyond)
    assert counter(trace, "rejected_rows") == 1


def test_serial_pieces_of_a_wrong_wheel_or_coefficient_count_are_refused(drivers):
    from firmware_protocol.serial import encode_serial_segment
    _, stream = encoded("fig2", "serial", 0)
    piece = stream.messages[0][0]
    events = config(CFG, Mode.SEGMENTS, "serial") + ticks(1) + control(CFG, ControlClear(0), "serial")
    events += [("serial", piece)]
    events += [("serial", encode_serial_segment(0, 3, 0x8000 | 10, [1]))]     # wheel 3 of 3: refused
    events += [("serial", encode_serial_segment(0, 1, 0x8000 | 10, [1]))]     # degree 1, one coefficient
    events += [("serial", encode_serial_segment(0, 1, 0, [1]))]               # length 0
    trace = check(drivers, CFG, events + ticks(2))
    assert counter(trace, "rejected_pieces") == 3 and counter(trace, "queued_pieces") == 1


@pytest.mark.parametrize("link", ["can", "serial"])
def test_stop_discards_every_ring_and_no_end_is_an_underrun(drivers, link):
    fit, stream = encoded("fig2", link, 65530)
    events = session(CFG, stream, end=False, tail=5)  # no END: the rings run dry at the table's end
    events += config(CFG, Mode.SEGMENTS, link) + ticks(1) + control(CFG, ControlClear(65530), link)
    events += [e for i in range(stream.pieces) if stream.ring_free[i] == 0 for e in piece_events(stream, i)]
    events += control(CFG, PLAY, link) + ticks(60) + stop(CFG, StopReason.OPERATOR_ABORT, link) + ticks(1)
    events += control(CFG, PLAY, link) + ticks(5)  # the rings are gone: PLAY underruns, nothing moves
    trace = check(drivers, CFG, events + ticks(40))
    assert counter(trace, "underruns") == 2
    seen = states(trace)
    stopped = len(seen) - 46
    assert seen[stopped - 1] == "ARMED" and "ARMED" not in seen[stopped:] and seen[-1] == "DISARMED"


@pytest.mark.parametrize("link", ["can", "serial"])
def test_hold_keeps_the_rings_and_play_resumes_at_the_play_index(drivers, link):
    fit, stream = encoded("fig2", link, 500)
    events = config(CFG, Mode.SEGMENTS, link) + ticks(1) + control(CFG, ControlClear(500), link)
    events += [e for i in range(stream.pieces) for e in piece_events(stream, i)] + end_events(CFG, stream)
    events += control(CFG, PLAY, link) + ticks(100) + control(CFG, HOLD, link) + ticks(80)
    events += control(CFG, PLAY, link) + ticks(260) + stop(CFG, 0, link) + ticks(40)
    trace = check(drivers, CFG, events)
    rows = armed_rows(trace, 500)
    resumed = [k for k, _ in rows if k >= 100]
    assert resumed and resumed[0] == 100 and counter(trace, "underruns") == 0
    exact = [(k, out) for k, out in rows if out == tuple(int(v) for v in fit.values[k])]
    assert len(exact) > 250  # the ramp-in after PLAY aside, the evaluator's values


def test_a_firmware_without_segments_refuses_the_mode_and_the_frames(drivers):
    _, stream = encoded("fig2", "can", 0)
    events = config(CFG, Mode.SEGMENTS) + ticks(1) + piece_events(stream, 0) + end_events(CFG, stream)
    events += [("serial", encoded("fig2", "serial", 0)[1].messages[0][0])] + ticks(2)
    trace = check(drivers, CFG, events, pieces=0)
    echo = [p for _, p in pages(trace) if type(p).__name__ == "StatusEchoB"]
    a = [p for _, p in pages(trace) if type(p).__name__ == "StatusEchoA"]
    assert echo[0].result == ConfigResult.MODE and a[0].modes == Mode.LIVE | Mode.BUFFERED
    assert counter(trace, "bad_frame") == len(stream.messages[0]) + 1 and counter(trace, "rejected_pieces") == 1
    with_segments = check(drivers, CFG, config(CFG, Mode.SEGMENTS) + ticks(1))
    assert [p for _, p in pages(with_segments) if type(p).__name__ == "StatusEchoB"][0].result == 0


# ---- hypothesis ---------------------------------------------------------------------------

ACTIONS = st.lists(st.one_of(
    st.tuples(st.just("refill"), st.integers(20, 300)),        # the pieces due, this far ahead
    st.tuples(st.just("pieces"), st.integers(1, 6)),           # the next pieces go out
    st.tuples(st.just("drop"), st.integers(1, 3)),             # the next pieces are lost
    st.tuples(st.just("resend"), st.integers(0, 40)),          # an earlier piece again
    st.tuples(st.just("fragment"), st.integers(0, 3)),         # CAN: a piece with a fragment lost
    st.tuples(st.just("ticks"), st.integers(0, 80)),
    st.tuples(st.just("control"), st.sampled_from(["play", "hold", "clear", "end", "config", "live"])),
    st.tuples(st.just("stop"), st.sampled_from([0, 1, 3])),
), min_size=1, max_size=50)


class RandomHost:
    """The events of a host that starts a segments session (a first fill of ``first`` pieces, PLAY)
    and then does what ``actions`` say, keeping count of the ticks since PLAY for its refills."""

    def __init__(self, cfg, stream, link: str) -> None:
        self.cfg, self.stream, self.link = cfg, stream, link
        self.events = config(cfg, Mode.SEGMENTS, link) + ticks(1) + control(cfg, ControlClear(stream.seq0), link)
        self.sent, self.elapsed = 0, 0
        self.rng = random.Random(stream.pieces)

    def send_next(self, kind: str = "pieces", arg: int = 0) -> None:
        if self.sent < self.stream.pieces:
            frames = piece_events(self.stream, self.sent)
            if kind == "fragment" and self.link == "can":
                del frames[min(arg, len(frames) - 1)]
            self.events += frames if kind != "drop" else []
            self.sent += 1

    def act(self, kind: str, arg) -> None:
        s = self.stream
        if kind == "refill":
            while self.sent < s.pieces and s.ring_free[self.sent] <= self.elapsed and s.start[self.sent] < self.elapsed + arg:
                self.send_next()
        elif kind in ("pieces", "drop", "fragment"):
            for _ in range(arg if kind != "fragment" else 1):
                self.send_next(kind, arg)
        elif kind == "resend":
            self.events += piece_events(s, max(0, self.sent - 1 - arg % self.sent)) if self.sent else []
        elif kind == "ticks":
            self.events += ticks(arg)
            self.elapsed += arg
        elif kind == "stop":
            self.events += stop(self.cfg, arg, self.link)
        elif arg == "end":
            self.events += end_events(self.cfg, s, s.seq0 + self.rng.choice([s.rows, 50, 0]))
        elif arg in ("config", "live"):
            self.events += config(self.cfg, Mode.SEGMENTS if arg == "config" else Mode.LIVE, self.link,
                                  session=self.rng.randrange(1, 0x10000))
        else:
            op = {"play": PLAY, "hold": HOLD, "clear": ControlClear(s.seq0)}[arg]
            self.events += control(self.cfg, op, self.link)
            if arg == "clear":
                self.sent, self.elapsed = 0, 0


def random_host(cfg, stream, actions, link, first: int = 12):
    host = RandomHost(cfg, stream, link)
    for _ in range(first):
        host.send_next()
    host.events += control(cfg, PLAY, link)
    for kind, arg in actions:
        host.act(kind, arg)
    return host.events + ticks(5)


@settings(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow])
@given(ACTIONS, st.sampled_from(["can", "serial"]), st.sampled_from([16, 4]), st.integers(0, 16))
def test_random_segment_hosts_give_identical_traces(drivers, actions, link, ring, first):
    _, stream = encoded("table2", link, 65500, ring)
    check(drivers, CFG, random_host(CFG, stream, actions, link, first), pieces=ring)
