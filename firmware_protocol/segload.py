"""Link load of segments mode, for a host's pre-stream check and ``busload --segments``.

A host sends a table's pieces ahead of their start ticks; a refill then follows the pieces'
density, not the tick rate.  The worst case used here: the busiest ``window_ticks`` of the table
(default 100 ms of ticks, the default lead), every piece starting in it sent within that window, on
top of the firmware's STATUS pages on a shared CAN bus.  The pieces a host sends before PLAY (the
initial fill: those starting within the first window) are counted in that busiest window too.  On a
serial link STATUS travels the other way; :func:`status_serial_load` is that direction.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .busload import UART_8N1_BITS_PER_BYTE, BusLoad, can_frame_bits, status_pages_per_s
from .definition import (CAN_BY_NAME, COUNTERS_EVERY, SERIAL_BY_NAME, SERIAL_DELIMITERS, STATUS_PERIOD_MS)
from .errors import ParameterError
from .segments import Piece
from .segstream import SegmentStream, encode_segments

DEFAULT_WINDOW_MS = 100.0
SERIAL_STATUS_BYTES = SERIAL_BY_NAME["STATUS"].variant_size(CAN_BY_NAME["STATUS"].variants[0]) + 1 + SERIAL_DELIMITERS


def segment_status_pages_per_s() -> float:
    """STATUS pages per second in segments mode: the buffered schedule plus PIECES every
    COUNTERS_EVERY-th period."""
    return status_pages_per_s(buffered=True) + 1000.0 / STATUS_PERIOD_MS / COUNTERS_EVERY


def busiest_window(stream: SegmentStream, window_ticks: int) -> tuple[int, int, int]:
    """(first tick, bits, pieces) of the ``window_ticks`` ticks whose pieces (by start tick) need
    the most bits."""
    if window_ticks < 1:
        raise ParameterError(f"window_ticks = {window_ticks}; expected >= 1")
    best = (0, 0, 0)
    lo, bits, count = 0, 0, 0
    for hi in range(stream.pieces):
        bits, count = bits + stream.bits[hi], count + 1
        while stream.start[hi] - stream.start[lo] >= window_ticks:
            bits, count, lo = bits - stream.bits[lo], count - 1, lo + 1
        if bits > best[1]:
            best = (stream.start[lo], bits, count)
    return best


@dataclass(frozen=True)
class SegmentLoad:
    """The load of streaming ``stream`` at ``rate_hz`` on a link of ``capacity_bps``."""

    link: str
    window_ticks: int
    window_start: int
    window_pieces: int
    peak: BusLoad          # the busiest window (+ STATUS on CAN): the worst case
    average: BusLoad       # every piece once over the table's duration (+ STATUS on CAN)

    @property
    def load(self) -> float:
        return self.peak.load

    def describe(self) -> str:
        return (f"{self.peak.describe()}; busiest {self.window_ticks} ticks from tick {self.window_start}: "
                f"{self.window_pieces} pieces; average {100 * self.average.load:.2f} %")


def _nominal(stream: SegmentStream, bits: int, frames: int) -> float:
    """Bits without CAN's stuff bits (serial: the same bits)."""
    if stream.link != "can":
        return float(bits)
    return float(frames * can_frame_bits(8, stuffing=False))


def segment_load(stream: SegmentStream, rate_hz: float, capacity_bps: float,
                 window_ms: float = DEFAULT_WINDOW_MS) -> SegmentLoad:
    """Worst-case (busiest window) and average load of ``stream`` (host to firmware; on CAN the
    firmware's STATUS pages share the bus and are added).  Raises ``ParameterError``."""
    for name, value in (("rate_hz", rate_hz), ("capacity_bps", capacity_bps), ("window_ms", window_ms)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise ParameterError(f"{name} = {value!r}; expected a positive number")
    window = max(1, round(window_ms * rate_hz / 1000.0))
    first, bits, count = busiest_window(stream, window)
    lo = stream.start.index(first)
    window_frames = sum(len(f) for f in stream.frames[lo:lo + count])
    status_frames = segment_status_pages_per_s() if stream.link == "can" else 0.0
    status = status_frames * can_frame_bits(CAN_BY_NAME["STATUS"].dlc)
    status_nominal = status_frames * can_frame_bits(CAN_BY_NAME["STATUS"].dlc, stuffing=False)
    label = f"segments {stream.link}" + (" + STATUS" if status_frames else "")
    window_s, duration_s = window / rate_hz, stream.rows / rate_hz
    peak = BusLoad(f"{label}, busiest {window_ms:g} ms", window_frames / window_s + status_frames,
                   bits / window_s + status, _nominal(stream, bits, window_frames) / window_s + status_nominal,
                   capacity_bps)
    frames = sum(len(f) for f in stream.frames)
    average = BusLoad(f"{label}, average", frames / duration_s + status_frames,
                      stream.total_bits / duration_s + status,
                      _nominal(stream, stream.total_bits, frames) / duration_s + status_nominal, capacity_bps)
    return SegmentLoad(stream.link, window, first, count, peak, average)


def status_serial_load(baud: float, segments: bool = True) -> BusLoad:
    """The firmware-to-host direction of a UART while streaming buffered or segments: its STATUS
    pages (each 0x00 + COBS frame + 0x00 at 8N1)."""
    pages = segment_status_pages_per_s() if segments else status_pages_per_s(buffered=True)
    bits = pages * SERIAL_STATUS_BYTES * UART_8N1_BITS_PER_BYTE
    return BusLoad("STATUS, firmware to host", pages, bits, bits, float(baud))


def segments_report(wheels: Sequence[Sequence[Piece]], rate_hz: float, bitrate: float, baud: float,
                    window_ms: float = DEFAULT_WINDOW_MS) -> str:
    """The text ``python -m firmware_protocol busload --segments FILE`` prints."""
    lines = []
    for link, capacity in (("can", bitrate), ("serial", baud)):
        stream = encode_segments(wheels, link)
        load = segment_load(stream, rate_hz, capacity, window_ms)
        first = [b for b, s in zip(stream.bits, stream.start) if s < load.window_ticks]
        unit = "bits" if link == "can" else "bytes"
        per_piece = sorted({b if link == "can" else b // UART_8N1_BITS_PER_BYTE for b in stream.bits})
        lines += [f"{link}: {stream.pieces} pieces, {', '.join(map(str, per_piece))} {unit} per piece "
                  f"(worst case), {stream.total_bits} bits in all",
                  f"  {load.peak.describe()}", f"  {load.average.describe()}",
                  f"  before PLAY: the pieces of the first {window_ms:g} ms, {sum(first)} bits = "
                  f"{1000.0 * sum(first) / capacity:.1f} ms of this link"]
        if load.load > 1:
            lines.append("  -> exceeds the link capacity: raise the bit rate")
    lines.append(f"  {status_serial_load(baud).describe()}")
    return "\n".join(lines)


def ring_lead_ticks(stream: SegmentStream) -> int:
    """The most lead (ticks) a firmware ring of ``stream.ring_pieces`` per wheel allows at the
    table's tightest stretch: the least span of ring - 1 consecutive pieces of a wheel (the ring
    holds the piece playing and ring - 1 after it); the table's rows when every wheel fits.  A host
    whose lead is longer cannot keep it there: the check before a stream."""
    ahead = stream.ring_pieces - 1
    least = stream.rows
    for w in set(stream.wheel):
        starts = sorted(s for s, wheel in zip(stream.start, stream.wheel) if wheel == w) + [stream.rows]
        for j in range(len(starts) - 1 - ahead):
            least = min(least, starts[j + ahead] - starts[j])
    return least
