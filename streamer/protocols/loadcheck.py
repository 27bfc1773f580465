"""The bus-load check before a stream: a table that cannot fit the link is bad input.

The load is the adapter's worst case (bit stuffing included) for the table
phase, plus, for the controller protocols, the frames the controllers send on
the same bus.  Above 100 % the stream would fall behind from its first second,
so it is refused (exit 2) with the numbers and two fixes: the highest rate
that fits, and a standard bit rate that carries this rate.

Buffered playback (native) sends more than live: a refill of up to
``REFILL_ROWS_PER_TICK`` queued rows per tick period plus the firmware's STATUS
pages (about 488 bits per tick period for 3 wheels at 1 kHz on CAN).  On CAN the native
firmware's FEEDBACK frames (``[stream] feedback_rate_hz``) share the bus and are counted in
both loads.  Its load is
checked before the first frame too (:func:`check_buffered_load`): asked for with
``--mode buffered`` and above 100 %, the stream is refused; with no mode asked the
stream plays live, which the link carries.

Segments (the table as polynomial pieces, :mod:`streamer.segplan`) need a fraction of
the rows' load.  :func:`choose_mode` decides a native stream's mode before the link
opens: the one asked for, its load checked (a refusal names ``--mode segments`` and
the pieces' load when rows do not fit); with no mode asked, rows as before when the
link carries them, else segments when the pieces fit (the handshake then asks the
firmware for SEGMENTS, the rows' mode kept as the fallback when the link carries it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import firmware_protocol as fp
from firmware_protocol.busload import buffered_refill_can_load, buffered_refill_serial_load
from firmware_protocol.definition import REFILL_ROWS_PER_TICK

from ..errors import InputError
from .controller import ControllerAdapter

if TYPE_CHECKING:
    from ..segplan import SegmentPlan

STANDARD_BITRATES = (125_000, 250_000, 500_000, 1_000_000)
MAX_LOAD = 1.0


def max_rate_hz(adapter: Any, bitrate: int | None) -> float:
    """The highest table rate whose load fits the link (controller frames kept as they are)."""
    load = adapter.bus_load(bitrate)
    rate = float(adapter.table.rate_hz)
    if not isinstance(adapter, ControllerAdapter):
        return rate / load
    total = adapter.load(bitrate)
    per_tick_bits = sum(fp.can_frame_bits(dlc, adapter.extended_id) for dlc in adapter.tick_dlcs())
    feedback_bits = total.worst_bits_per_s - per_tick_bits * rate
    return max(0.0, (total.capacity_bps * MAX_LOAD - feedback_bits) / per_tick_bits)


def _bitrate_that_fits(adapter: Any, bitrate: int | None) -> int | None:
    for candidate in STANDARD_BITRATES:
        if candidate > (bitrate or 0) and adapter.bus_load(candidate) <= MAX_LOAD:
            return candidate
    return None


def check_bus_load(adapter: Any, bitrate: int | None, also: str = "") -> float | None:
    """The load of ``adapter``'s stream on ``bitrate`` (None: unknown for this protocol).

    Raises :class:`InputError` (exit 2) when it exceeds 100 %, naming the load,
    the bit rate and where it came from, the highest rate that fits and a bit
    rate that would carry this one (and ``also``, another fix).
    """
    load = adapter.bus_load(bitrate)
    if load is None or load <= MAX_LOAD:
        return load
    controller = isinstance(adapter, ControllerAdapter)
    used = adapter.link_bitrate(bitrate) if controller else int(bitrate or 0)
    serial = adapter.transport_kind == "serial"
    origin = ("{baud}" if serial else "{bitrate} or the python-can configuration" if bitrate else
              f"assumed from [stream.{adapter.name}] bitrate, the controllers' factory default")
    n, rate = adapter.table.n_wheels, float(adapter.table.rate_hz)
    fits = None if serial else _bitrate_that_fits(adapter, used)
    bitrate_fix = ("raise {baud}" if serial else
                   f"run the bus and the controllers at {fits} bit/s ({{bitrate}} {fits})" if fits
                   else "no classic CAN bit rate carries this rate")
    link = (f"{used} baud serial link ({origin}; 8N1 and COBS framing" if serial else
            f"{used} bit/s bus ({origin}; worst-case bit stuffing")
    raise InputError(
        f"protocol {adapter.name}: {n} wheels at {rate:g} Hz need {load * 100:.1f} % of a "
        f"{link}{', controller feedback frames included' if controller else ''})",
        source=f"{{protocol}} {adapter.name}", field="bus load",
        fix=f"lower the rate to at most {int(max_rate_hz(adapter, used))} Hz "
            f"({{rate}} or [stream] rate_hz), or {bitrate_fix}{also}")


def buffered_load(adapter: Any, bitrate: int | None, rate_hz: float | None = None,
                  rows_per_tick: int = REFILL_ROWS_PER_TICK) -> float | None:
    """The load of buffered playback (refills + STATUS + FEEDBACK) on the link, or None when the
    bit rate is unknown (``rate_hz``: another table rate than the adapter's).  By default the
    worst case, a refill burst of ``REFILL_ROWS_PER_TICK`` rows every tick (what the check before
    the stream holds to); ``rows_per_tick=1`` is the sustained load of a stream that keeps its
    lead, one row per tick on average (what the report and the verdict give)."""
    if not bitrate:
        return None
    n = adapter.table.n_wheels
    rate = float(adapter.table.rate_hz if rate_hz is None else rate_hz)
    if adapter.transport_kind == "serial":
        return float(buffered_refill_serial_load(n, rate, bitrate, rows_per_tick).load)
    feedback = getattr(adapter, "feedback_load", None)  # the firmware's FEEDBACK on the same bus
    return (float(buffered_refill_can_load(n, rate, bitrate, rows_per_tick).load)
            + (feedback(bitrate) if feedback is not None else 0.0))


def check_buffered_load(adapter: Any, bitrate: int | None, mode: str | None, also: str = "") -> str | None:
    """The mode to ask the firmware for, after the buffered refill's load is checked.

    ``mode`` ``"buffered"`` whose load is above 100 % raises :class:`InputError` (exit 2) with
    the numbers, the live load and the highest rate that fits; ``None`` (buffered if the
    firmware has it) becomes ``"live"`` then (the live load was checked by
    :func:`check_bus_load`).  Any other case returns ``mode``.
    """
    load = buffered_load(adapter, bitrate) if mode != "live" else None
    if load is None or load <= MAX_LOAD:
        return mode
    if mode is None:
        return "live"
    rate = float(adapter.table.rate_hz)
    per_hz = (buffered_load(adapter, bitrate, 2 * rate) or 0.0) - load  # load of one more Hz x rate
    fits = int((MAX_LOAD - (load - per_hz)) / per_hz * rate) if per_hz > 0 else 0
    live = adapter.bus_load(bitrate) or 0.0
    serial = adapter.transport_kind == "serial"
    link = "{baud}" if serial else "{bitrate}"
    framing = "8N1 and COBS framing" if serial else "the firmware's STATUS, worst-case bit stuffing"
    raise InputError(
        f"buffered playback of {adapter.table.n_wheels} wheels at {rate:g} Hz needs "
        f"{load * 100:.1f} % of a {bitrate} {'baud' if serial else 'bit/s'} link (a refill of "
        f"{REFILL_ROWS_PER_TICK} rows per tick period, {framing}); live needs "
        f"{live * 100:.1f} %", source="{mode} buffered", field="bus load",
        fix=f"stream live ({{mode}} live), lower the rate to at most {fits} Hz, or raise {link}{also}")


@dataclass(frozen=True)
class ModeChoice:
    """A native stream's mode, decided before the link opens: ``mode`` to ask the firmware for
    (None: buffered if it has a ring, else live); ``segments`` the pieces when they may play;
    for segments chosen because the rows do not fit, ``rows_need`` says so and ``fallback`` is
    the rows' mode the link still carries (None: none)."""

    mode: str | None
    segments: SegmentPlan | None = None
    fallback: str | None = None
    rows_need: str = ""


def _segments_fix(plan: SegmentPlan | None) -> str:
    if plan is None or plan.load is None or plan.load.load > MAX_LOAD:
        return ""
    return (f"; as polynomial segments the table needs {100 * plan.load.load:.1f} % of this "
            f"link: {{mode}} segments")


def check_segment_load(adapter: Any, plan: SegmentPlan, bitrate: int | None) -> None:
    """Raises :class:`InputError` (exit 2) when the pieces' busiest window exceeds the link."""
    if plan.load is None or plan.load.load <= MAX_LOAD:
        return
    link = "{baud}" if adapter.transport_kind == "serial" else "{bitrate}"
    raise InputError(
        f"segments of {adapter.table.n_wheels} wheels at {adapter.table.rate_hz:g} Hz need "
        f"{100 * plan.load.load:.1f} % of a {bitrate} bit/s link ({plan.load.describe()})",
        source="{mode} segments", field="bus load", fix=f"raise {link}, or lower the rate ({{rate}})")


def choose_mode(adapter: Any, bitrate: int | None, mode: str | None,
                plan: Callable[[], SegmentPlan]) -> ModeChoice:
    """The mode of a native stream that shakes hands, its load checked (``plan`` fits and encodes
    the segments, called only when they may be needed).  Raises :class:`InputError` (exit 2)
    for a mode whose load exceeds the link."""
    if mode == "segments":
        pieces = plan()
        check_segment_load(adapter, pieces, bitrate)
        return ModeChoice("segments", pieces)
    live = adapter.bus_load(bitrate)
    rows = buffered_load(adapter, bitrate) if mode != "live" else live
    if live is None or rows is None or rows <= MAX_LOAD:
        return ModeChoice(mode)
    pieces = plan()
    also = _segments_fix(pieces)
    if mode is not None or not also:
        check_bus_load(adapter, bitrate, also)
        return ModeChoice(check_buffered_load(adapter, bitrate, mode, also))
    fallback = "live" if live <= MAX_LOAD else None
    need = (f"rows of {adapter.table.n_wheels} wheels at {adapter.table.rate_hz:g} Hz need "
            f"{100 * (live if fallback is None else rows):.1f} % of a {bitrate} bit/s link "
            f"({'live' if fallback is None else 'buffered'}), segments {100 * pieces.load.load:.1f} %"
            if pieces.load is not None else "")
    return ModeChoice("segments", pieces, fallback, need)
