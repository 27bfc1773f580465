"""``Receiver``: the firmware's receiver state machine in Python, the twin of ``c/omni_receiver.h``.

The same states (DISARMED, ARMED, STOPPING, LATCHED), counters, outputs and STATUS frames, tick for
tick, for the same inputs: a test feeds both the same event scripts and compares their traces.
PROTOCOL.md ("Receiver") is the specification.  The C splits the work between a receive ISR (the
``feed_*`` methods) and the control tick (``tick``) through an event FIFO of ``EVENTS`` entries;
the twin keeps that FIFO (and its overflow rule) so that both agree even when a burst overflows it.
Integers only (the scale is compared as its binary32 bit pattern).
"""

from __future__ import annotations

import struct
from .crc import crc8
from .definition import (BUFFER_ROWS, MAX_WHEELS, STATUS_PERIOD_MS, WATCHDOG_MS, ConfigResult, Flag, Mode,
                         ReceiverState, StatusFlag, StopReason, frames_per_tick)
from .errors import DecodeError, EncodeError
from .messages import (ControlClear, ControlConfigA, ControlConfigB, ControlHold, ControlPlay, SerialControl,
                       SerialSetpoint, SerialStop)
from .player import ramp_vec
from .receiver_status import StatusPages
from .receiver_types import COUNTER_NAMES, Counters, ReceiverConfig, Row, Snapshot, ms_ticks
from .serial import SerialStreamDecoder
from .variants import pack_variant, unpack_variant

EVENTS = 16  # OMNI_RX_EVENTS
_ARMED, _DISARMED = ReceiverState.ARMED, ReceiverState.DISARMED
_STOPPING, _LATCHED = ReceiverState.STOPPING, ReceiverState.LATCHED


class Receiver(StatusPages):
    """The receiver of one base; methods as in the C API (feed_can, feed_serial, tick, snapshot, ...)."""

    def __init__(self, config: ReceiverConfig, buffer_rows: int = BUFFER_ROWS) -> None:
        if buffer_rows < 2 or buffer_rows & (buffer_rows - 1) or buffer_rows > 32768:
            raise EncodeError(f"buffer_rows = {buffer_rows}; expected a power of two, 2..32768")
        self.cfg, self.rows = config, buffer_rows
        self.watchdog_ticks = ms_ticks(WATCHDOG_MS, config.rate_mhz)
        self.status_ticks = ms_ticks(STATUS_PERIOD_MS, config.rate_mhz)
        self.banks = frames_per_tick(config.wheels)
        self.c = Counters()
        self._latched = [bytes(8)] * 2
        self._received = 0
        self._cfg_a: ControlConfigA | None = None
        self._isr_epoch, self._isr_base, self._isr_head = 1, 0, 0
        self._decoder = SerialStreamDecoder()
        self._events: list[tuple] = []
        self._head_pub = (1, 0)
        self._stop_sticky: tuple[int, int] | None = None
        self._ring: dict[int, tuple[int, Row]] = {}
        self.mode = Mode.LIVE if config.modes & Mode.LIVE else Mode.BUFFERED
        self._play_pub = (1, 0)
        self.state = self.prev_state = _DISARMED
        self.status = StatusFlag(0)
        self.playing = self._unlatch_ok = self._row_this_tick = False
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

    # ---- receive side (the C's receive ISR) ----------------------------------------------

    def _post(self, event: tuple) -> None:
        if len(self._events) >= EVENTS:
            if event[0] == "stop":  # a STOP is never lost; an emergency dominates
                reason = event[1]
                if self._stop_sticky is not None and self._stop_sticky[0] > StopReason.FAULT:
                    reason = self._stop_sticky[0]
                self._stop_sticky = (reason, event[2])
            else:
                self.c.overflow += 1
            return
        self._events.append(event)

    def _isr_window_base(self) -> int:
        epoch, play = self._play_pub
        return play if epoch == self._isr_epoch else self._isr_base

    def _queue(self, row: Row) -> None:
        base = self._isr_window_base()
        dist = (row.seq - base) & 0xFFFF
        if dist >= self.rows:
            self.c.rejected_rows += 1
            return
        self._ring[row.seq & (self.rows - 1)] = (self._isr_epoch, row)
        head_dist = (self._isr_head - base) & 0xFFFF
        if head_dist > self.rows:
            head_dist = 0
        if ((dist + 1) & 0xFFFF) > head_dist:
            self._isr_head = (row.seq + 1) & 0xFFFF
        self._head_pub = (self._isr_epoch, self._isr_head)
        self.c.queued += 1

    def _deliver(self, row: Row) -> None:
        queue = bool(row.flags & Flag.QUEUE)
        if queue != (self._mode_pub == Mode.BUFFERED):
            self.c.rejected_rows += 1
        elif queue:
            self._queue(row)
        else:
            self._post(("row", row))

    @property
    def _mode_pub(self) -> Mode:
        return self.mode

    def _new_epoch(self, base: int) -> int:
        self._isr_epoch = (self._isr_epoch + 1) & 0xFFFF or 1
        self._isr_base = self._isr_head = base
        self._head_pub = (self._isr_epoch, base)
        return self._isr_epoch

    def _stop(self, reason: int) -> None:
        self._post(("stop", reason, self._new_epoch(self._isr_window_base())))

    def _control(self, data: bytes) -> None:
        was_a, self._cfg_a = self._cfg_a, None
        try:
            op = unpack_variant("CONTROL", data)
        except DecodeError:
            self.c.bad_frame += 1
            return
        if isinstance(op, ControlConfigA):
            self._cfg_a = op
        elif isinstance(op, ControlConfigB):
            if was_a is not None and op.token == was_a.token:
                self._post(("config", was_a, op.accel_step, struct.unpack("<I", data[4:8])[0]))
            else:
                self._post(("config_bad",))
        elif isinstance(op, (ControlPlay, ControlHold)):
            self._post(("play" if isinstance(op, ControlPlay) else "hold",))
        elif isinstance(op, ControlClear):
            self._post(("clear", op.seq, self._new_epoch(op.seq)))

    def _sync(self, data: bytes, dlc: int) -> None:
        complete = self._received == (1 << self.banks) - 1
        self._received = 0
        if dlc != 4:
            self.c.bad_frame += 1
        elif not complete:
            self.c.missing += 1
        elif crc8(data[:3], crc8(b"".join(self._latched[:self.banks]))) != data[3]:
            self.c.crc += 1
        else:
            raw = b"".join(self._latched[:self.banks])
            wheels = struct.unpack_from(f"<{self.cfg.wheels}h", raw)
            self._deliver(Row(int.from_bytes(data[:2], "little"), data[2], tuple(wheels)))

    def feed_can(self, can_id: int, extended: bool, remote: bool, dlc: int, data: bytes) -> None:
        """One received CAN frame (the C's ``omni_rx_feed_can``): id, IDE and RTR bits, DLC code 0..15."""
        offset = can_id - self.cfg.base_id
        if not 0 <= offset < 8:
            return
        if extended or remote or dlc > 8:
            self.c.bad_frame += 1
            return
        data = bytes(data[:dlc])
        if offset in (0, 1):
            if dlc != 8:
                self.c.bad_frame += 1
            elif offset < self.banks:
                self._latched[offset] = data
                self._received |= 1 << offset
        elif offset == 2:
            self._sync(data, dlc)
        elif offset == 3:
            if dlc != 1:
                self.c.bad_frame += 1
            self._stop(data[0] if dlc else int(StopReason.EMERGENCY))
        elif offset == 7:
            self._control(data)

    def feed_serial(self, data: bytes) -> None:
        """Raw bytes off the UART, any chunking (the C's ``omni_rx_feed_serial``)."""
        for message in self._decoder.feed(data):
            if isinstance(message, SerialSetpoint):
                if len(message.wheel_lsb) != self.cfg.wheels:
                    self.c.wrong_count += 1
                else:
                    wheels = tuple(message.wheel_lsb) + (0,) * (MAX_WHEELS - self.cfg.wheels)
                    self._deliver(Row(message.seq, int(message.flags), wheels[:self.cfg.wheels]))
            elif isinstance(message, SerialStop):
                self._stop(int(message.reason))
            elif isinstance(message, SerialControl):
                self._control(pack_variant(message.op))

    # ---- control tick -------------------------------------------------------------------

    def _ramp_out(self, why: StatusFlag | int) -> None:
        if self.state == _ARMED:
            self.state, self.playing = _STOPPING, False
            self.status |= why

    def _row(self, row: Row) -> None:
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
            self.last_seq = row.seq
            if not enable:
                return
            self.state = _ARMED
            self.status &= ~(StatusFlag.WATCHDOG | StatusFlag.STOPPED | StatusFlag.UNDERRUN)
        else:
            if row.seq == self.last_seq:
                self.c.duplicates += 1
                return
            if row.seq != (self.last_seq + 1) & 0xFFFF:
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
        self.tx_can |= 3
        self.tx_serial |= 3

    def _config(self, a: ControlConfigA, accel_step: int, scale_bits: int) -> None:
        result = ConfigResult(0)
        if a.wheels != self.cfg.wheels:
            result |= ConfigResult.WHEELS
        if scale_bits != self.cfg.scale_bits:
            result |= ConfigResult.SCALE
        if a.rate_mhz != self.cfg.rate_mhz:
            result |= ConfigResult.RATE
        if accel_step == 0 or accel_step > self.cfg.accel_step_lsb:
            result |= ConfigResult.ACCEL
        if int(a.mode) not in (Mode.LIVE, Mode.BUFFERED) or not int(a.mode) & self.cfg.modes:
            result |= ConfigResult.MODE
        if self.state != _DISARMED or self.playing:
            result |= ConfigResult.BUSY
        if not result:
            self.mode = Mode(int(a.mode))
        self._echo(int(result))

    def _stop_event(self, reason: int, epoch: int) -> None:
        self.c.stops += 1
        self.stop_reason = reason
        self.playing, self.play_epoch = False, epoch
        if reason > StopReason.FAULT:
            self.c.emergencies += 1
            self.state, self._unlatch_ok = _LATCHED, False
            self.status |= StatusFlag.LATCHED
        elif self.state == _LATCHED:
            self._unlatch_ok = True
        else:
            self._ramp_out(StatusFlag.STOPPED)

    def _event(self, event: tuple) -> None:
        kind, buffered = event[0], self.mode == Mode.BUFFERED
        if kind == "row":
            self._row(event[1])
        elif kind == "stop":
            self._stop_event(event[1], event[2])
        elif kind == "config":
            self._config(event[1], event[2], event[3])
        elif kind == "config_bad":
            self._echo(int(ConfigResult.INCOMPLETE))
        elif kind == "play":
            if buffered and self.state in (_DISARMED, _ARMED):
                self.playing = True
            else:
                self.c.ignored += 1
        elif kind == "hold":
            if buffered and self.state != _LATCHED:
                self.playing = False
                self._ramp_out(0)
            else:
                self.c.ignored += 1
        else:  # clear
            self.playing, self.play, self.play_epoch = False, event[1], event[2]
            if buffered and self.state != _LATCHED:
                self._ramp_out(0)
            elif not buffered:
                self.c.ignored += 1

    def level(self) -> int:
        """Rows queued ahead of the play index (holes included); 0 without rows of this epoch."""
        epoch, head = self._head_pub
        level = (head - self.play) & 0xFFFF
        return 0 if epoch != self.play_epoch or level > self.rows else level

    def _play(self) -> None:
        if not self.playing:
            return
        slot = self._ring.get(self.play & (self.rows - 1))
        if slot is not None and slot[0] == self.play_epoch and slot[1].seq == self.play:
            self._row(slot[1])
            if slot[1].flags & Flag.LAST:
                self.playing = False
        elif self.level() > 0:
            self.c.holes += 1
            if self.state == _ARMED:
                self.last_seq = self.play
        else:
            self.c.underruns += 1
            self.playing = False
            self._ramp_out(StatusFlag.UNDERRUN)
            return
        self.play = (self.play + 1) & 0xFFFF

    def tick(self) -> None:
        """One control tick (the C's ``omni_rx_tick``)."""
        self.ticks += 1
        self._row_this_tick = False
        events, self._events = self._events, []
        for event in events:
            self._event(event)
        if self._stop_sticky is not None:
            reason, epoch = self._stop_sticky
            self._stop_sticky = None
            self._stop_event(reason, epoch)
        self._play()
        if self.state == _ARMED and not self.playing and not self._row_this_tick:
            self.silent_ticks += 1
            if self.silent_ticks >= self.watchdog_ticks:
                self.c.watchdog_trips += 1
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
        self._schedule_status()
        self._snapshot = self._publish_value()

    def _publish_value(self) -> Snapshot:
        status = StatusFlag(int(self.status))
        status |= StatusFlag.ENABLED if self.state == _ARMED else 0
        status |= StatusFlag.BUFFERED if self.mode == Mode.BUFFERED else 0
        status |= StatusFlag.PLAYING if self.playing else 0
        status |= StatusFlag.FAULT if self.errors_latched else 0
        counters = Counters(**{k: getattr(self.c, k) for k in COUNTER_NAMES})
        counters.serial = self._decoder.errors.total
        return Snapshot(self.ticks, ReceiverState(self.state), self.mode, status, self.playing, self.last_seq,
                        self.play, self.level(), tuple(self.out[:self.cfg.wheels]), counters.values())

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
