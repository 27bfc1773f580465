"""The pieces of a segments stream, planned before the link opens: the fit, every piece encoded
for the link, and their load on it.

:func:`plan_segments` fits the table's int16 payload (:func:`streamer.segments.fit_payload`:
each wheel's pieces, checked within 1 LSB at every tick by the firmware's own integer
arithmetic), encodes every piece for the link (:func:`firmware_protocol.segstream.encode_segments`:
the frames the sender only indexes, with each piece's ``ring_free``) and computes its worst-case
load (:func:`firmware_protocol.segload.segment_load`: the busiest 100 ms of pieces, STATUS added
on CAN).  The handshake cannot report the firmware's ring, so it is assumed to hold
``SEGMENT_RING_PIECES`` (16) pieces a wheel, the largest the protocol allows.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from firmware_protocol.definition import DEFAULT_BASE_ID, SEGMENT_RING_PIECES
from firmware_protocol.segload import SegmentLoad, ring_lead_ticks, segment_load
from firmware_protocol.segstream import SegmentStream, encode_segments

from .segments import MAX_ERROR_LSB, SegmentFit, fit_payload
from .tableview import StreamTable


@dataclass(frozen=True)
class SegmentPlan:
    """A table as pieces for one link: ``fit`` (per wheel), ``stream`` (every piece's frames, in
    send order), ``load`` on the link (None: bit rate unknown), how long the fit took, and the
    least lead (ticks) the firmware's ring allows at the table's tightest stretch."""

    fit: SegmentFit
    stream: SegmentStream
    load: SegmentLoad | None
    fit_s: float
    ring_lead_ticks: int
    rate_hz: float

    @property
    def pieces(self) -> int:
        return self.stream.pieces

    @property
    def ratio(self) -> float:
        """How many times smaller the pieces' body is than the int16 rows."""
        rows_bytes = 2 * self.fit.rows * self.fit.n_wheels
        return rows_bytes / max(1, self.fit.body_bytes)

    def line(self) -> str:
        """The report's first segments line."""
        load = "" if self.load is None else (
            f"; link: busiest {self.load.window_ticks * 1000 / self.rate_hz:g} ms "
            f"{100 * self.load.load:.1f} %, average {100 * self.load.average.load:.1f} %")
        return (f"segments       {self.pieces} pieces for {self.fit.n_wheels} wheels x {self.fit.rows} "
                f"ticks ({self.fit.body_bytes} bytes, {self.ratio:.1f}x smaller than the rows; "
                f"{self.stream.total_bits} bits on the link), fitted in {self.fit_s * 1000:.0f} ms, every "
                f"tick within {MAX_ERROR_LSB} LSB of the rows{load}")


def plan_segments(table: StreamTable, link: str, bitrate: int | None,
                  base_id: int = DEFAULT_BASE_ID, ring_pieces: int = SEGMENT_RING_PIECES) -> SegmentPlan:
    """Fit ``table``, encode its pieces for ``link`` (``"can"`` or ``"serial"``) and compute
    their load at ``bitrate`` (bit/s or baud; None: unknown)."""
    t0 = time.perf_counter()
    fit = fit_payload(table.payload_lsb())
    fit_s = time.perf_counter() - t0
    stream = encode_segments(fit.wheels, link, base_id=base_id, ring_pieces=ring_pieces)
    load = segment_load(stream, table.rate_hz, bitrate) if bitrate else None
    return SegmentPlan(fit, stream, load, fit_s, ring_lead_ticks(stream), float(table.rate_hz))
