"""The receiver's outgoing side: STATUS pages due (scheduled each tick), their frames on CAN and
serial, and FEEDBACK builders.  A mixin of ``receiver.Receiver``, the twin of the STATUS part of
``c/omni_receiver.h`` (same pages, same order, same bytes)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from .codec import encode_can_feedback
from .definition import COUNTERS_EVERY, PROTOCOL_VERSION, ConfigResult, ErrorFlag, Mode, ReceiverState, StatusFlag
from .messages import (StatusBuffer, StatusClock, StatusCounters, StatusEchoA, StatusEchoB, StatusFaults,
                       StatusLink, StatusPieces, StatusRows, StatusState)
from .serial import encode_serial_feedback, encode_serial_multiplexed
from .variants import pack_variant

if TYPE_CHECKING:
    from .receiver_types import ReceiverConfig, Snapshot

# OMNI_RX_TX_*, sent lowest bit first
ECHO_A, ECHO_B, STATE, CLOCK, BUFFER, COUNTERS, FAULTS, LINK, ROWS, PIECES = (1 << k for k in range(10))
COUNTER_PAGES = COUNTERS | FAULTS | LINK | ROWS
RX_ERRORS = ("crc", "missing", "bad_frame", "serial", "wrong_count", "rejected_rows", "overflow")


class StatusPages:
    """STATUS scheduling and building; expects the attributes ``Receiver`` defines."""

    ECHO_PAGES = ECHO_A | ECHO_B | STATE | CLOCK  # a handshake answer: the echo, then the session
    cfg: ReceiverConfig
    state: ReceiverState
    prev_state: ReceiverState
    mode: Mode
    modes: Mode
    playing: bool
    session_open: bool
    period_tick: int
    periods: int
    status_ticks: int
    tx_can: int
    tx_serial: int
    errors_latched: int
    echo_result: int
    _snapshot: Snapshot

    def _counter_names(self) -> tuple[str, ...]:
        raise NotImplementedError

    def _scale_f32(self) -> float:
        raise NotImplementedError

    def _schedule_status(self) -> None:
        due = 0
        self.period_tick += 1
        if self.period_tick >= self.status_ticks:
            self.period_tick = 0
            self.periods += 1
            counters = self.periods % COUNTERS_EVERY == 0
            ring = self.mode in (Mode.BUFFERED, Mode.SEGMENTS)
            if self.state != ReceiverState.DISARMED or self.playing or self.session_open:
                due = (STATE | CLOCK | (BUFFER if ring else 0) | (COUNTER_PAGES if counters else 0)
                       | (PIECES if counters and self.mode == Mode.SEGMENTS else 0))
            elif counters:
                due = STATE | CLOCK | COUNTER_PAGES  # heartbeat while DISARMED outside a session
        if self.state != self.prev_state:
            due |= STATE
            self.prev_state = self.state
        self.tx_can |= due
        self.tx_serial |= due

    def _page(self, page: int) -> object:
        o = self._snapshot
        c = dict(zip(self._counter_names(), o.counters))
        if page == ECHO_A:
            return StatusEchoA(PROTOCOL_VERSION, self.cfg.wheels, self.modes, self.cfg.rate_mhz)
        if page == ECHO_B:
            return StatusEchoB(ConfigResult(self.echo_result), self.cfg.accel_step_lsb, self._scale_f32())
        if page == STATE:
            errors, self.errors_latched = self.errors_latched, 0
            status = StatusFlag(int(o.status) | (StatusFlag.FAULT if errors else 0))
            return StatusState(o.state, status, ErrorFlag(errors), self.cfg.boot_id, o.session)
        if page == CLOCK:
            return StatusClock(o.state, o.seq if o.mode == Mode.LIVE else o.play, o.ticks & 0xFFFFFFFF)
        if page == BUFFER:
            return StatusBuffer(o.state, o.play, o.level, c["holes"] & 0xFFFF)
        if page == COUNTERS:
            return StatusCounters(PROTOCOL_VERSION, c["seq_gaps"] & 0xFFFF, c["crc"] & 0xFFFF,
                                  c["missing"] & 0xFFFF)
        if page == FAULTS:
            return StatusFaults(o.state, c["watchdog_trips"] & 0xFFFF, c["underruns"] & 0xFFFF,
                                sum(c[k] for k in RX_ERRORS) & 0xFFFF)
        if page == LINK:
            return StatusLink(o.state, c["bad_frame"] & 0xFFFF, (c["serial"] + c["wrong_count"]) & 0xFFFF,
                              c["overwritten"] & 0xFFFF)
        if page == PIECES:
            return StatusPieces(o.state, c["queued_pieces"] & 0xFFFF,
                                (c["rejected_pieces"] + c["broken_pieces"]) & 0xFFFF, c["skipped_pieces"] & 0xFFFF)
        return StatusRows(o.state, c["applied"] & 0xFFFF, (c["stale"] + c["duplicates"]) & 0xFFFF,
                          c["slot_busy"] & 0xFFFF)

    @staticmethod
    def _take(pending: int) -> tuple[int, int]:
        page = pending & -pending
        return page, pending & ~page

    def poll_can_tx(self) -> tuple[int, bytes] | None:
        """The next STATUS frame due on CAN as (id, data), or None (the C's ``omni_rx_poll_can_tx``)."""
        if not self.tx_can:
            return None
        page, self.tx_can = self._take(self.tx_can)
        return self.cfg.base_id + 6, pack_variant(self._page(page))

    def poll_serial_tx(self) -> bytes:
        """The next serial STATUS frame due (COBS + 0x00), or b"" (the C's ``omni_rx_poll_serial_tx``)."""
        if not self.tx_serial:
            return b""
        page, self.tx_serial = self._take(self.tx_serial)
        return encode_serial_multiplexed(self._snapshot.seq, self._page(page))

    def feedback_can(self, measured_lsb: Sequence[int]) -> list[tuple[int, bytes]]:
        """FEEDBACK frame(s) of the measured speeds (LSB) on CAN."""
        return encode_can_feedback(list(measured_lsb)[:self.cfg.wheels], self.cfg.base_id)

    def feedback_serial(self, measured_lsb: Sequence[int]) -> bytes:
        """A serial FEEDBACK frame (seq = the last applied row)."""
        return encode_serial_feedback(self._snapshot.seq, list(measured_lsb)[:self.cfg.wheels])
