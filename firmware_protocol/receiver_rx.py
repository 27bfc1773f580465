"""The receiver's receive side (the C's receive ISR): CAN latch and SYNC checks, the serial decoder,
the CONTROL parser (handshake SESSION -> CONFIG_A -> CONFIG_B), the event FIFO with its overflow
rule and the sticky STOP, and the ring of queued rows with its epochs.  A mixin of
``receiver.Receiver``, the twin of the receive part of ``c/omni_receiver.h``.

Epochs cannot alias: each new epoch scrubs one ring slot (round robin), so within the 65535 epochs
before an epoch value comes back every slot has been rewritten or scrubbed (the ring has at most
32768 slots).  A CLEAR that finds the FIFO full is dropped (``overflow``) without starting an epoch.
"""

from __future__ import annotations

import struct

from .crc import crc8
from .definition import MAX_WHEELS, Flag, Mode, StopReason
from .errors import DecodeError
from .messages import (ControlClear, ControlConfigA, ControlConfigB, ControlHold, ControlPlay,
                       ControlSegmentEnd, ControlSession, SerialControl, SerialSegment, SerialSetpoint,
                       SerialStop)
from .receiver_types import Counters, ReceiverConfig, Row
from .serial import SerialStreamDecoder
from .variants import pack_variant, unpack_variant

EVENTS = 16  # OMNI_RX_EVENTS


class ReceiveSide:
    """Feeds (CAN frames, serial bytes) -> events for the tick and rows in the ring."""

    cfg: ReceiverConfig
    c: Counters
    rows: int
    banks: int
    mode: Mode
    _play_pub: tuple[int, int]

    def _init_receive_side(self) -> None:
        self._latched = [bytes(8)] * 2
        self._received = 0
        self._cfg_stage, self._cfg_token, self._cfg_session = 0, 0, 0
        self._cfg_a: ControlConfigA | None = None
        self._isr_epoch, self._isr_base, self._isr_head, self._scrub = 1, 0, 0, 0
        self._decoder = SerialStreamDecoder()
        self._events: list[tuple] = []
        self._head_pub = (1, 0)
        self._stop_sticky: tuple[int, int] | None = None
        self._ring: dict[int, tuple[int, Row]] = {}

    def _room(self) -> bool:
        return len(self._events) < EVENTS

    def _post(self, event: tuple) -> None:
        if self._room():
            self._events.append(event)
        else:
            self.c.overflow += 1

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

    def _seg_new_epoch(self, epoch: int) -> None:
        raise NotImplementedError

    def _seg_control(self, op: object) -> bool:
        raise NotImplementedError

    def _seg_serial(self, tag: int, start: int, head: int, coeff: tuple[int, ...]) -> None:
        raise NotImplementedError

    def _deliver(self, row: Row) -> None:
        queue = bool(row.flags & Flag.QUEUE)
        if self.mode == Mode.SEGMENTS or queue != (self.mode == Mode.BUFFERED):
            self.c.rejected_rows += 1
        elif queue:
            self._queue(row)
        else:
            self._post(("row", row))

    def _new_epoch(self, base: int) -> int:
        self._ring.pop(self._scrub, None)  # the scrub: epoch 0 never plays
        self._scrub = (self._scrub + 1) & (self.rows - 1)
        self._isr_epoch = (self._isr_epoch + 1) & 0xFFFF or 1
        self._isr_base = self._isr_head = base
        self._head_pub = (self._isr_epoch, base)
        self._seg_new_epoch(self._isr_epoch)
        return self._isr_epoch

    def _stop(self, reason: int) -> None:
        epoch = self._new_epoch(self._isr_window_base())
        if self._room():
            self._events.append(("stop", reason, epoch))
            return
        if self._stop_sticky is not None and self._stop_sticky[0] > StopReason.FAULT:
            reason = self._stop_sticky[0]  # a STOP is never lost; an emergency dominates
        self._stop_sticky = (reason, epoch)

    def _control(self, data: bytes) -> None:
        stage, self._cfg_stage = self._cfg_stage, 0
        try:
            op = unpack_variant("CONTROL", data)
        except DecodeError:
            self._seg_control(None)  # drops a partial piece, as any CONTROL but SEGMENT_DATA does
            self.c.bad_frame += 1
            return
        if self._seg_control(op):
            return
        if isinstance(op, ControlSession):
            if op.session:
                self._cfg_stage, self._cfg_token, self._cfg_session = 1, op.token, op.session
        elif isinstance(op, ControlConfigA):
            if stage == 1 and op.token == self._cfg_token:
                self._cfg_stage, self._cfg_a = 2, op
        elif isinstance(op, ControlConfigB):
            if stage == 2 and op.token == self._cfg_token and self._cfg_a is not None:
                self._post(("config", self._cfg_a, op.accel_step, struct.unpack("<I", data[4:8])[0],
                            self._cfg_session))
            else:
                self._post(("config_bad",))
        elif isinstance(op, (ControlPlay, ControlHold)):
            self._post(("play" if isinstance(op, ControlPlay) else "hold",))
        elif isinstance(op, ControlSegmentEnd):
            self._post(("end", op.end, self._isr_epoch))
        elif isinstance(op, ControlClear):
            if self._room():
                self._events.append(("clear", op.seq, self._new_epoch(op.seq)))
            else:
                self.c.overflow += 1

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
            elif isinstance(message, SerialSegment):
                self._seg_serial(message.tag, message.seq, message.head, message.coeff)
