"""``Receiver``: the firmware's receiver state machine in Python, the twin of ``c/omni_receiver.h``.

The same states (DISARMED, ARMED, STOPPING, LATCHED), counters, outputs and STATUS frames, tick for
tick, for the same inputs: a test feeds both the same event scripts and compares their traces.
PROTOCOL.md ("Receiver") is the specification.  The C splits the work between a receive ISR (the
``feed_*`` methods, ``receiver_rx``) and the control tick (``tick``, here) through an event FIFO of
``EVENTS`` entries; the twin keeps that FIFO (and its overflow rule) so that both agree even when a
burst overflows it.  Integers only (the scale is compared as its binary32 bit pattern).

Arming is an edge of a session: ``_arm_edge`` is set at boot, by an accepted CONFIG, by a STOP
reason 0..2 and by HOLD/CLEAR of an armed ring, and spent by arming; a watchdog trip, an underrun
and an EMERGENCY clear it.  A live row arms only if its seq is below ``START_ROWS`` (a stream's
first rows), and while armed a live row not ahead of the last applied seq is ignored.
"""

from __future__ import annotations

import struct

from .definition import (BUFFER_ROWS, MAX_WHEELS, SEQ_WINDOW, START_ROWS, STATUS_PERIOD_MS, WATCHDOG_MS,
                         END_WAIT_MS,
                         ConfigResult, Flag, Mode, ReceiverState, StatusFlag, StopReason, frames_per_tick)
from .errors import EncodeError
from .messages import ControlConfigA
from .player import ramp_vec
from .receiver_rx import EVENTS, ReceiveSide
from .receiver_seg import PLAYED, UNDERRUN, SegmentSide
from .receiver_status import StatusPages
from .receiver_types import COUNTER_NAMES, Counters, ReceiverConfig, Row, Snapshot, ms_ticks

__all__ = ["COUNTER_NAMES", "EVENTS", "Receiver", "ReceiverConfig", "Row", "Snapshot"]
_ARMED, _DISARMED = ReceiverState.ARMED, ReceiverState.DISARMED
_STOPPING, _LATCHED = ReceiverState.STOPPING, ReceiverState.LATCHED
RING_MODES = (Mode.BUFFERED, Mode.SEGMENTS)  # the modes whose ring the firmware's clock plays


def supported_modes(config: ReceiverConfig, segment_pieces: int, segment_wheels: int = MAX_WHEELS) -> Mode:
    """The modes a receiver advertises: the configured ones it was built for (SEGMENTS only with a
    segment ring sized for its wheels), live when none is left."""
    segments = segment_pieces and config.wheels <= segment_wheels
    built = Mode.LIVE | Mode.BUFFERED | (Mode.SEGMENTS if segments else Mode(0))
    return Mode(int(config.modes) & int(built)) or Mode.LIVE


class Receiver(SegmentSide, ReceiveSide, StatusPages):
    """The receiver of one base; methods as in the C API (feed_can, feed_serial, tick, snapshot, ...).

    ``buffer_rows`` is ``OMNI_BUFFER_ROWS``, ``segment_pieces`` ``OMNI_RX_SEGMENTS`` (0: built
    without segments; else the ring of pieces per wheel, a power of two 2..16) and
    ``segment_wheels`` ``OMNI_RX_SEG_WHEELS``."""

    def __init__(self, config: ReceiverConfig, buffer_rows: int = BUFFER_ROWS, segment_pieces: int = 0,
                 segment_wheels: int = MAX_WHEELS) -> None:
        if buffer_rows < 2 or buffer_rows & (buffer_rows - 1) or buffer_rows > 32768:
            raise EncodeError(f"buffer_rows = {buffer_rows}; expected a power of two, 2..32768")
        self.cfg, self.rows = config, buffer_rows
        self.watchdog_ticks = ms_ticks(WATCHDOG_MS, config.rate_mhz)
        self.end_wait_ticks = ms_ticks(END_WAIT_MS, config.rate_mhz)
        self.status_ticks = ms_ticks(STATUS_PERIOD_MS, config.rate_mhz)
        self.banks = frames_per_tick(config.wheels)
        self.c = Counters()
        self.modes = supported_modes(config, segment_pieces, segment_wheels)
        self.mode = next(m for m in (Mode.LIVE, Mode.BUFFERED, Mode.SEGMENTS) if self.modes & m)
        self._play_pub = (1, 0)
        self._init_receive_side()
        self._init_segments(segment_pieces)
        self.state = self.prev_state = _DISARMED
        self.status = StatusFlag(0)
        self.playing = self._unlatch_ok = self._row_this_tick = self.session_open = False
        self._end_due = False  # the LAST row played: the next tick ramps out (the table's end)
        self.end_wait = 0  # ticks left after a table's end: another session's CONFIG is BUSY
        self._arm_edge = True  # boot is a session edge (a live stream that starts now may arm)
        self.session = 0
        self.errors_latched = 0
        self.last_seq = self.play = 0
        self.play_epoch = 1
        self.silent_ticks = self.period_tick = self.periods = self.ticks = 0
        self.target = [0] * MAX_WHEELS
        self.out = [0] * MAX_WHEELS
        self.echo_result = 0
        self.tx_can = self.tx_serial = 0
        # Python-only statistics (not in the C): rows that reached the tick, the last STOP reason.
        self.rows_taken = 0
        self.last_row: Row | None = None
        self.stop_reason: int | None = None
        self._snapshot = self._publish_value()

    # ---- control tick -------------------------------------------------------------------

    def _ramp_out(self, why: StatusFlag | int) -> None:
        if self.state == _ARMED:
            self.state, self.playing = _STOPPING, False
            self.status |= why

    def _table_end(self) -> None:
        """The tick after the LAST row, or SEGMENT_END's tick: ramp out at once, as a STOP reason 0
        would (a late STOP never trips the watchdog); another session is BUSY for END_WAIT_MS."""
        self.playing = False
        self._ramp_out(StatusFlag.STOPPED)
        self.end_wait = self.end_wait_ticks

    def _end_session(self) -> None:
        """A watchdog trip, an underrun, an EMERGENCY: nothing arms until a new session."""
        self._arm_edge = self.session_open = False

    def _row(self, row: Row, played: bool = False) -> None:
        self.rows_taken += 1
        self.last_row = row
        enable = bool(row.flags & Flag.ENABLE) and not row.flags & Flag.STOP
        if self.state == _LATCHED:
            if self._unlatch_ok and not row.flags & Flag.ENABLE:
                self.state, self._unlatch_ok = _STOPPING, False
                self.status &= ~StatusFlag.LATCHED
                self.last_seq = row.seq
            else:
                self.c.ignored += 1
            return
        if self.state == _STOPPING:
            self.c.ignored += 1
            return
        if self.state == _DISARMED:
            if not enable:
                return
            if not self._arm_edge or (not played and row.seq >= START_ROWS):
                self.c.ignored += 1  # no session edge, or a stream that began before it
                return
            self.state, self._arm_edge, self.last_seq = _ARMED, False, row.seq
            self.status &= ~(StatusFlag.WATCHDOG | StatusFlag.STOPPED | StatusFlag.UNDERRUN)
        else:
            ahead = (row.seq - self.last_seq) & 0xFFFF
            if not played and ahead == 0:
                self.c.duplicates += 1
                return
            if not played and ahead > SEQ_WINDOW:
                self.c.stale += 1
                return
            if ahead != 1:
                self.c.seq_gaps += 1
            self.last_seq = row.seq
            if not enable:
                self.silent_ticks = 0
                self._ramp_out(StatusFlag.STOPPED)
                return
        if self._row_this_tick:
            self.c.overwritten += 1
        else:
            self.c.applied += 1
        self._row_this_tick = True
        self.silent_ticks = 0
        self.target = list(row.wheel_lsb) + [0] * (MAX_WHEELS - len(row.wheel_lsb))

    def _echo(self, result: int) -> None:
        self.echo_result = result
        if result:
            self.c.config_errors += 1
        self.tx_can |= self.ECHO_PAGES
        self.tx_serial |= self.ECHO_PAGES

    def _config(self, a: ControlConfigA, accel_step: int, scale_bits: int, session: int) -> None:
        result = ConfigResult(0)
        if a.wheels != self.cfg.wheels:
            result |= ConfigResult.WHEELS
        if scale_bits != self.cfg.scale_bits:
            result |= ConfigResult.SCALE
        if a.rate_mhz != self.cfg.rate_mhz:
            result |= ConfigResult.RATE
        if accel_step == 0 or accel_step > self.cfg.accel_step_lsb:
            result |= ConfigResult.ACCEL
        if int(a.mode) not in (Mode.LIVE, Mode.BUFFERED, Mode.SEGMENTS) or not int(a.mode) & self.modes:
            result |= ConfigResult.MODE
        if self.state == _LATCHED and not self._unlatch_ok:
            result |= ConfigResult.LATCHED
        elif (self.state not in (_DISARMED, _LATCHED) or self.playing or self.end_wait
              or (self.state == _LATCHED and any(self.out[:self.cfg.wheels]))):
            result |= ConfigResult.BUSY
        if not result:
            self.mode, self.session = Mode(int(a.mode)), session
            self._arm_edge = self.session_open = True
            if self.state == _LATCHED:  # STOP 0..2 then this handshake: released
                self.state, self._unlatch_ok = _DISARMED, False
                self.status &= ~StatusFlag.LATCHED
        self._echo(int(result))

    def _stop_event(self, reason: int, epoch: int) -> None:
        self.c.stops += 1
        self.stop_reason = reason
        self.playing, self.play_epoch, self.session_open = False, epoch, False
        self.end_wait = 0  # the host closed its session: another may begin
        self._seg_reset(self.play)
        if reason > StopReason.FAULT:
            self.c.emergencies += 1
            self._end_session()
            self.state, self._unlatch_ok = _LATCHED, False
            self.status |= StatusFlag.LATCHED
            return
        self._arm_edge = True  # the edge of a live stream that restarts (seq from 0)
        if self.state == _LATCHED:
            self._unlatch_ok = True
        else:
            self._ramp_out(StatusFlag.STOPPED)

    def _pause(self) -> None:
        """HOLD, CLEAR in buffered mode: ramp out; an armed session may arm again at PLAY."""
        if self.state == _ARMED:
            self._arm_edge = True
        self._ramp_out(0)

    def _event(self, event: tuple) -> None:
        kind, buffered = event[0], self.mode in RING_MODES
        if kind == "row":
            self._row(event[1])
        elif kind == "stop":
            self._stop_event(event[1], event[2])
        elif kind == "config":
            self._config(event[1], event[2], event[3], event[4])
        elif kind == "config_bad":
            self._echo(int(ConfigResult.INCOMPLETE))
        elif kind == "end":
            self._seg_end_event(event[1], event[2])
        elif kind == "play":
            if buffered and self.state in (_DISARMED, _ARMED):
                self.playing = True
            else:
                self.c.ignored += 1
        elif kind == "hold":
            if buffered and self.state != _LATCHED:
                self.playing = False
                self._pause()
            else:
                self.c.ignored += 1
        else:  # clear
            self.playing, self.play, self.play_epoch = False, event[1], event[2]
            self._seg_reset(event[1])
            if buffered and self.state != _LATCHED:
                self._pause()
            elif not buffered:
                self.c.ignored += 1

    def level(self) -> int:
        """Rows queued ahead of the play index (holes included); 0 without rows of this epoch.
        Segments mode: the ticks every wheel covers without a gap ahead of the play index."""
        if self.mode == Mode.SEGMENTS:
            return self.seg_level()
        epoch, head = self._head_pub
        level = (head - self.play) & 0xFFFF
        return 0 if epoch != self.play_epoch or level > self.rows else level

    def _play_segments(self) -> None:
        """One tick of the segment rings: every wheel's value at the play index, as one played row."""
        t = self.play
        if self._seg_end is not None and t == self._seg_end:
            self._table_end()
            return
        results = [self._seg_value(w, t) for w in range(self.cfg.wheels)]
        if all(r == UNDERRUN for r in results):  # every ring ran dry
            self.c.underruns += 1
            self.playing = False
            self._end_session()
            self._ramp_out(StatusFlag.UNDERRUN)
            return
        if any(r != PLAYED for r in results):  # a wheel without its piece holds its last value
            self.c.holes += 1
        self._row(Row(t, int(Flag.ENABLE), tuple(s.last for s in self.wheel_play)), played=True)
        self.play = (t + 1) & 0xFFFF

    def _play(self) -> None:
        if self._end_due:  # the tick after the LAST row
            self._end_due = False
            if not self.playing:
                self._table_end()
        if not self.playing:
            return
        if self.mode == Mode.SEGMENTS:
            self._play_segments()
            return
        slot = self._ring.get(self.play & (self.rows - 1))
        if slot is not None and slot[0] == self.play_epoch and slot[1].seq == self.play:
            self._row(slot[1], played=True)
            if slot[1].flags & Flag.LAST:
                self.playing = False
                self._end_due = True
        elif self.level() > 0:
            self.c.holes += 1
            if self.state == _ARMED:
                self.last_seq = self.play
        else:
            self.c.underruns += 1
            self.playing = False
            self._end_session()
            self._ramp_out(StatusFlag.UNDERRUN)
            return
        self.play = (self.play + 1) & 0xFFFF

    def tick(self) -> None:
        """One control tick (the C's ``omni_rx_tick``)."""
        self.ticks = (self.ticks + 1) & 0xFFFFFFFF
        self._row_this_tick = False
        if self.end_wait:
            self.end_wait -= 1
        events, self._events = self._events, []
        for event in events:
            self._event(event)
        if self._stop_sticky is not None:
            reason, epoch = self._stop_sticky
            self._stop_sticky = None
            self._stop_event(reason, epoch)
        self._play()
        if self.mode == Mode.SEGMENTS:
            self._seg_extend()
        if self.state == _ARMED and not self.playing and not self._row_this_tick:
            self.silent_ticks += 1
            if self.silent_ticks >= self.watchdog_ticks:
                self.c.watchdog_trips += 1
                self._end_session()
                self._ramp_out(StatusFlag.WATCHDOG)
        n = self.cfg.wheels
        target = self.target[:n] if self.state == _ARMED else [0] * n
        moved, reached = ramp_vec(self.out[:n], target, self.cfg.accel_step_lsb)
        self.out[:n] = moved
        if not reached:
            self.c.ramp_ticks += 1
        if self.state == _STOPPING and not any(self.out[:n]):
            self.state = _DISARMED
        self._play_pub = (self.play_epoch, self.play)
        self._seg_publish_bases()
        self._schedule_status()
        self._snapshot = self._publish_value()

    def _publish_value(self) -> Snapshot:
        status = StatusFlag(int(self.status))
        status |= StatusFlag.ENABLED if self.state == _ARMED else 0
        status |= StatusFlag.BUFFERED if self.mode in RING_MODES else 0
        status |= StatusFlag.PLAYING if self.playing else 0
        status |= StatusFlag.FAULT if self.errors_latched else 0
        counters = Counters(**{k: getattr(self.c, k) for k in COUNTER_NAMES})
        counters.serial = self._decoder.errors.total
        return Snapshot(self.ticks, ReceiverState(self.state), self.mode, status, self.playing, self.last_seq,
                        self.play, self.level(), self.session, tuple(self.out[:self.cfg.wheels]),
                        counters.values())

    def _counter_names(self) -> tuple[str, ...]:
        return COUNTER_NAMES

    def _scale_f32(self) -> float:
        return struct.unpack("<f", struct.pack("<f", self.cfg.scale_radps_per_lsb))[0]

    def pending(self) -> bool:
        """Whether the receive side posted events (live rows, STOP, controls) no tick has taken yet."""
        return bool(self._events) or self._stop_sticky is not None

    def snapshot(self) -> Snapshot:
        """What the last tick published (the C's ``omni_rx_snapshot``)."""
        return self._snapshot

    def report_errors(self, error_bits: int) -> None:
        """Drive-error bits (``ErrorFlag``) for the next STATE page, latched until sent."""
        self.errors_latched |= error_bits
