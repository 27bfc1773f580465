"""Worst-case bus load of the native protocol on classic CAN and on a serial link.

CAN worst case per frame (Davis, Burns, Bril, Lukkien, "Controller Area Network
(CAN) schedulability analysis: Refuted, revisited and revised", Real-Time Systems
35, 2007):  bits = g + 8n + 13 + floor((g + 8n - 1) / 4), g = 34 stuffable
header/CRC bits for an 11-bit id, 54 for a 29-bit id.  That is exactly 55 + 10n
(standard) and 80 + 10n (extended): the frame from SOF to the end of EOF, the 3-bit
intermission, and one stuff bit per 4 bits of the stuffable part (SOF..CRC).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .cobs import cobs_max_overhead
from .definition import (CAN_BY_NAME, COUNTERS_EVERY, MAX_WHEELS, REFILL_ROWS_PER_TICK, SERIAL_BY_NAME,
                         SERIAL_DELIMITERS, STATUS_PERIOD_MS, STATUS_VARIANTS, StatusKind, frames_per_tick)
from .errors import ParameterError

_STUFFABLE_BITS = {False: 34, True: 54}  # SOF .. end of CRC, without data
_FIXED_BITS = 13  # CRC delimiter 1, ACK 2, EOF 7, intermission 3
UART_8N1_BITS_PER_BYTE = 10  # start + 8 data + stop


@dataclass(frozen=True)
class BusLoad:
    """Load of one direction of a link; ``load`` is worst case (stuffing) / capacity."""

    link: str
    frames_per_s: float
    worst_bits_per_s: float
    nominal_bits_per_s: float
    capacity_bps: float

    @property
    def load(self) -> float:
        """Worst-case fraction of the link's capacity (1.0 = saturated)."""
        return self.worst_bits_per_s / self.capacity_bps

    @property
    def nominal_load(self) -> float:
        """Fraction without stuff bits (CAN) / with the actual COBS overhead (serial)."""
        return self.nominal_bits_per_s / self.capacity_bps

    def describe(self) -> str:
        """One line for people: frames/s, bit/s and load in percent."""
        return (f"{self.link}: {self.frames_per_s:.0f} frames/s, worst {self.worst_bits_per_s:.0f} bit/s"
                f" of {self.capacity_bps:.0f} = {100 * self.load:.1f} % "
                f"(nominal {100 * self.nominal_load:.1f} %)")


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ParameterError(f"{name} = {value!r}; expected a positive number")
    return float(value)


def _wheels(n_wheels: int) -> int:
    if isinstance(n_wheels, bool) or not isinstance(n_wheels, int) or not 1 <= n_wheels <= MAX_WHEELS:
        raise ParameterError(f"n_wheels = {n_wheels!r}; expected 1..{MAX_WHEELS}")
    return n_wheels


def can_frame_bits(dlc: int, extended: bool = False, stuffing: bool = True) -> int:
    """Bits on the bus of one classic CAN data frame of ``dlc`` bytes, intermission included.

    Worst-case stuffing: 55 + 10*dlc (11-bit id) or 80 + 10*dlc (29-bit id);
    ``stuffing=False``: 47 + 8*dlc / 67 + 8*dlc.  Raises ``ParameterError`` unless 0 <= dlc <= 8.
    """
    if isinstance(dlc, bool) or not isinstance(dlc, int) or not 0 <= dlc <= 8:
        raise ParameterError(f"dlc = {dlc!r}; classic CAN carries 0..8 bytes")
    stuffable = _STUFFABLE_BITS[bool(extended)] + 8 * dlc
    stuff = (stuffable - 1) // 4 if stuffing else 0
    return stuffable + _FIXED_BITS + stuff


def can_load(dlcs: Sequence[int], rate_hz: float, bitrate: float, extended: bool = False,
             link: str = "CAN") -> BusLoad:
    """Load of sending frames with these DLCs ``rate_hz`` times per second on ``bitrate`` bit/s."""
    rate = _positive("rate_hz", rate_hz)
    worst = sum(can_frame_bits(d, extended) for d in dlcs) * rate
    nominal = sum(can_frame_bits(d, extended, stuffing=False) for d in dlcs) * rate
    return BusLoad(link, len(dlcs) * rate, worst, nominal, _positive("bitrate", bitrate))


def native_can_dlcs(n_wheels: int) -> tuple[int, ...]:
    """DLCs of one native tick: the setpoint frame(s) then SYNC."""
    banks = frames_per_tick(_wheels(n_wheels))
    return (CAN_BY_NAME["SETPOINT_0_3"].dlc,) * banks + (CAN_BY_NAME["SYNC"].dlc,)


def native_can_load(n_wheels: int, rate_hz: float, bitrate: float,
                    feedback_rate_hz: float = 0.0) -> BusLoad:
    """Native protocol on CAN: ticks at ``rate_hz`` plus optional firmware feedback.

    ``feedback_rate_hz`` > 0 adds FEEDBACK frame(s) + STATUS at that rate (same bus).
    Raises ``ParameterError``.
    """
    ticks = can_load(native_can_dlcs(n_wheels), rate_hz, bitrate, link="native CAN")
    if not feedback_rate_hz:
        return ticks
    feedback_dlcs = (8,) * frames_per_tick(n_wheels) + (CAN_BY_NAME["STATUS"].dlc,)
    extra = can_load(feedback_dlcs, feedback_rate_hz, bitrate)
    return BusLoad("native CAN + feedback", ticks.frames_per_s + extra.frames_per_s,
                   ticks.worst_bits_per_s + extra.worst_bits_per_s,
                   ticks.nominal_bits_per_s + extra.nominal_bits_per_s, ticks.capacity_bps)


def serial_frame_bytes(n_wheels: int) -> int:
    """Bytes on the wire of one serial SETPOINT: 0x00 + decoded size + COBS overhead + 0x00."""
    decoded = SERIAL_BY_NAME["SETPOINT"].size(_wheels(n_wheels))
    return decoded + cobs_max_overhead(decoded) + SERIAL_DELIMITERS


def serial_load(n_wheels: int, rate_hz: float, baud: float,
                bits_per_byte: int = UART_8N1_BITS_PER_BYTE) -> BusLoad:
    """Native protocol on a UART (host to firmware): one SETPOINT per tick at 8N1.

    COBS overhead is exact (one byte) for these frame sizes, so worst = nominal.
    Raises ``ParameterError``.
    """
    rate = _positive("rate_hz", rate_hz)
    bits = serial_frame_bytes(n_wheels) * bits_per_byte * rate
    return BusLoad("native serial", rate, bits, bits, _positive("baud", baud))


def _rows(rows_per_tick: int) -> int:
    if isinstance(rows_per_tick, bool) or not isinstance(rows_per_tick, int) or rows_per_tick < 1:
        raise ParameterError(f"rows_per_tick = {rows_per_tick!r}; expected an integer >= 1")
    return rows_per_tick


# pages of every STATUS period while streaming (BUFFER only in buffered mode), and of every
# COUNTERS_EVERY-th period (the receiver's schedule, c/omni_receiver.h)
PERIOD_PAGES = (StatusKind.STATE, StatusKind.CLOCK)
COUNTER_PAGES = (StatusKind.COUNTERS, StatusKind.FAULTS, StatusKind.LINK, StatusKind.ROWS)
assert {int(k) for k in PERIOD_PAGES + COUNTER_PAGES} <= {int(v.code) for v in STATUS_VARIANTS}


def status_pages_per_s(buffered: bool = True) -> float:
    """STATUS frames per second of a receiver while streaming (STATE + CLOCK [+ BUFFER] every period,
    COUNTERS + FAULTS + LINK + ROWS every COUNTERS_EVERY-th)."""
    periods = 1000.0 / STATUS_PERIOD_MS
    return periods * (len(PERIOD_PAGES) + (1 if buffered else 0)) + periods / COUNTERS_EVERY * len(COUNTER_PAGES)


def buffered_refill_can_load(n_wheels: int, rate_hz: float, bitrate: float,
                             rows_per_tick: int = REFILL_ROWS_PER_TICK) -> BusLoad:
    """Worst case of buffered mode on CAN: the host refilling at ``rows_per_tick`` queued rows
    (setpoint frames + SYNC QUEUE each) every tick period, plus the firmware's STATUS pages.

    Raises ``ParameterError``.
    """
    rows = can_load(native_can_dlcs(n_wheels) * _rows(rows_per_tick), rate_hz, bitrate)
    status = can_load((CAN_BY_NAME["STATUS"].dlc,), status_pages_per_s(), bitrate)
    return BusLoad(f"buffered CAN refill ({rows_per_tick} rows/tick) + STATUS",
                   rows.frames_per_s + status.frames_per_s, rows.worst_bits_per_s + status.worst_bits_per_s,
                   rows.nominal_bits_per_s + status.nominal_bits_per_s, rows.capacity_bps)


def buffered_refill_serial_load(n_wheels: int, rate_hz: float, baud: float,
                                rows_per_tick: int = REFILL_ROWS_PER_TICK,
                                bits_per_byte: int = UART_8N1_BITS_PER_BYTE) -> BusLoad:
    """Worst case of buffered mode on a UART, host to firmware: ``rows_per_tick`` SETPOINTs per tick."""
    one = serial_load(n_wheels, rate_hz, baud, bits_per_byte)
    k = _rows(rows_per_tick)
    return BusLoad(f"buffered serial refill ({k} rows/tick)", one.frames_per_s * k,
                   one.worst_bits_per_s * k, one.nominal_bits_per_s * k, one.capacity_bps)


def busload_report(n_wheels: int, rate_hz: float, bitrate: float, baud: float,
                   feedback_rate_hz: float = 0.0, refill_rows: int = REFILL_ROWS_PER_TICK) -> str:
    """The text ``python -m firmware_protocol busload`` prints (also quoted in PROTOCOL.md)."""
    dlcs = native_can_dlcs(n_wheels)
    frames = " + ".join(f"{can_frame_bits(d)} (DLC {d})" for d in dlcs)
    can = native_can_load(n_wheels, rate_hz, bitrate, feedback_rate_hz)
    serial = serial_load(n_wheels, rate_hz, baud)
    def verdict(load: float) -> str:
        return "  -> exceeds the link capacity: lower the rate or raise the bit rate" if load > 1 else ""

    lines = [
        f"native protocol, {n_wheels} wheels at {rate_hz:g} Hz",
        f"CAN per tick: {frames} = {sum(can_frame_bits(d) for d in dlcs)} bits worst case "
        f"(11-bit id, stuffing, 3-bit intermission)",
        f"  {can.describe()}", verdict(can.load),
        f"serial per tick: {serial_frame_bytes(n_wheels)} bytes (0x00 + COBS + 0x00) x 10 bits (8N1)",
        f"  {serial.describe()}", verdict(serial.load),
        f"buffered mode, worst case: a refill of {refill_rows} queued rows every tick period",
        f"  {(refill_can := buffered_refill_can_load(n_wheels, rate_hz, bitrate, refill_rows)).describe()}",
        verdict(refill_can.load),
        f"  {(refill_serial := buffered_refill_serial_load(n_wheels, rate_hz, baud, refill_rows)).describe()}",
        verdict(refill_serial.load),
    ]
    return "\n".join(line for line in lines if line)
