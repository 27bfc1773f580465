"""What the firmware says: STATUS pages read off the link, off the real-time loop.

The native firmware answers on CAN id B+6 (serial type 0x81) with STATUS pages
(STATE, BUFFER, ECHO_A, ECHO_B, COUNTERS, CLOCK, FAULTS, LINK, ROWS, PIECES;
``firmware_protocol/PROTOCOL.md`` section 5.4).  :class:`StatusReader` decodes them: the handshake calls
:meth:`StatusReader.poll` itself, then :meth:`StatusReader.start` runs a daemon
thread that keeps the latest page of each kind with its arrival time (the
sender thread only reads these references: no lock, no allocation on its
side).  :class:`FirmwareSummary` is the end-of-stream account of what the
firmware reported (state, errors, counters since the session began).  A
:class:`~streamer.firmwarewatch.SessionWatch`, once set (``watch``), sees every page and every
poll: restarts, silence, trips, the clock and the session's counts.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import firmware_protocol as fp

from .errors import TransportError
from .transport.base import Transport

if TYPE_CHECKING:
    from .firmwarewatch import SessionWatch
    from .fwclock import ClockSummary

DRAIN_S = 0.05  # the longest a drain before a request reads
POLL_S = 0.010  # the reader thread's receive timeout: how soon it sees stop() (a page wakes it at once)
WAIT_POLL_S = 0.002  # how often a wait for a page (the handshake's answer) looks again
Stamped = tuple[Any, int]  # (page, perf_counter_ns at arrival)
KERNEL_STAMP_MAX_AGE_S = 5.0  # a receive stamp older than this (or in the future) is not used


def arrival_ns(item: Any, now_ns: int, wall_s: float) -> int:
    """When ``item`` arrived, on the reader's clock (``now_ns`` read at ``wall_s`` of the wall
    clock): the kernel's receive stamp of a CAN frame (python-can's ``timestamp``: SocketCAN's
    SO_TIMESTAMP, a virtual bus's send time, both on the wall clock) where it has one, so a
    reader thread that falls behind (a loaded host, a slow VM) does not make the firmware's
    pages look late to the clock fit; else ``now_ns`` (serial bytes: read as they come)."""
    stamp = getattr(item, "timestamp", None)
    if not isinstance(stamp, float) or stamp <= 0.0:
        return now_ns
    age_s = wall_s - stamp
    if not 0.0 <= age_s < KERNEL_STAMP_MAX_AGE_S:
        return now_ns
    return now_ns - int(age_s * 1e9)


class StatusReader:
    """Decodes the STATUS pages arriving on ``transport`` (CAN or serial) for base ``base_id``."""

    def __init__(self, transport: Transport, base_id: int,
                 clock_ns: Callable[[], int] = time.perf_counter_ns) -> None:
        self._transport = transport
        self._status_id = fp.can_id("STATUS", base_id)
        self._base_id = base_id
        self._serial = transport.kind == "serial"
        self._decoder = fp.SerialStreamDecoder()
        self._clock_ns = clock_ns
        self.state: Stamped | None = None
        self.buffer: Stamped | None = None
        self.counters: Stamped | None = None
        self.clock: Stamped | None = None   # the latest CLOCK page (firmware tick + play position)
        self.faults: Stamped | None = None
        self.rows: Stamped | None = None
        self.pieces: Stamped | None = None  # segments mode: the latest PIECES page
        self.first_pieces: Any = None
        self.error_bits = fp.ErrorFlag(0)   # every ErrorFlag a STATE page carried
        self.status_bits = fp.StatusFlag(0)  # every StatusFlag a STATE page carried
        self.underrun_ns: int | None = None  # arrival of the first STATE page saying UNDERRUN
        self.pages = 0
        self.bad_pages = 0
        self.error: TransportError | None = None
        # every other message of the link (serial: decoded; CAN: the received frame), with its
        # arrival time, on the reader's thread: FEEDBACK and the like (None: dropped)
        self.on_message: Callable[[Any, int], None] | None = None
        self.watch: SessionWatch | None = None  # the session's watch (set after the handshake)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        if not self._serial:  # the firmware's STATUS and FEEDBACK only: the bus's other traffic
            # (another host's rows, other nodes) never queues up in front of them
            transport.receive_only([self._status_id, *(fp.can_id(name, base_id)
                                                       for name in ("FEEDBACK_0_3", "FEEDBACK_4_7"))])

    def drain(self, limit_s: float = DRAIN_S) -> int:
        """Discard what waited on the link unread when this was called (before a request whose
        answer must not queue behind a backlog: a full receive queue drops what comes next);
        the frames or chunks discarded.  It stops at the first frame the kernel received after
        the call (caught up), when nothing is left, or after ``limit_s`` (a bus busier than
        this host can read: what waits then is cut short, never waited out)."""
        wall_s, end_s, count = time.time(), time.monotonic() + limit_s, 0
        while time.monotonic() < end_s:
            item = self._transport.receive(0.0)
            if item is None:
                break
            count += 1
            stamp = getattr(item, "timestamp", None)
            if isinstance(stamp, float) and stamp >= wall_s:
                break
        self._decoder = fp.SerialStreamDecoder()  # a frame cut by the drain is no frame
        return count

    # ------------------------------------------------------------------ decoding

    def _decode(self, item: Any, now_ns: int) -> list[Any]:
        if item is None:
            return []
        sink = self.on_message
        if self._serial:
            pages = []
            for m in self._decoder.feed(item):
                if isinstance(m, fp.SerialStatus):
                    pages.append(m.page)
                elif sink is not None:
                    sink(m, now_ns)
            return pages
        if (item.arbitration_id != self._status_id or item.is_extended_id or item.is_remote_frame
                or item.is_error_frame):
            if sink is not None:
                sink(item, now_ns)
            return []
        try:
            return [fp.decode_can_frame(item.arbitration_id, bytes(item.data), self._base_id)]
        except fp.DecodeError:
            self.bad_pages += 1
            return []

    def _keep(self, page: Any, now_ns: int) -> None:
        self.pages += 1
        if isinstance(page, fp.StatusState):
            self.error_bits |= fp.ErrorFlag(int(page.errors))
            self.status_bits |= fp.StatusFlag(int(page.status))
            if page.status & fp.StatusFlag.UNDERRUN and self.underrun_ns is None:
                self.underrun_ns = now_ns
            self.state = (page, now_ns)
        elif isinstance(page, fp.StatusBuffer):
            self.buffer = (page, now_ns)
        elif isinstance(page, fp.StatusCounters):
            self.counters = (page, now_ns)
        elif isinstance(page, fp.StatusClock):
            self.clock = (page, now_ns)
        elif isinstance(page, fp.StatusFaults):
            self.faults = (page, now_ns)
        elif isinstance(page, fp.StatusRows):
            self.rows = (page, now_ns)
        elif isinstance(page, fp.StatusPieces):
            if self.first_pieces is None:
                self.first_pieces = page
            self.pieces = (page, now_ns)
        watch = self.watch
        if watch is not None:
            watch.page(page, now_ns)

    def begin(self, watch: SessionWatch) -> None:
        """The session begins: ``watch`` sees every page from now on; the error and status bits
        and the underrun stamp start afresh (what came before was another session's)."""
        self.error_bits, self.status_bits, self.underrun_ns = fp.ErrorFlag(0), fp.StatusFlag(0), None
        self.first_pieces = None
        self.watch = watch

    def poll(self, timeout_s: float) -> list[Any]:
        """One receive (up to ``timeout_s``): the pages it completed, also kept as the latest.

        Raises :class:`TransportError` if the link fails.
        """
        item = self._transport.receive(timeout_s)
        now_ns = self._clock_ns()
        if self._clock_ns is time.perf_counter_ns:  # a test's own clock has no wall time to match
            now_ns = arrival_ns(item, now_ns, time.time())
        pages = self._decode(item, now_ns)
        for page in pages:
            self._keep(page, now_ns)
        return pages

    # ------------------------------------------------------------------ thread

    def start(self) -> "StatusReader":
        """Read on in a daemon thread until :meth:`stop`."""
        self._thread = threading.Thread(target=self._run, name="status-reader", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.poll(POLL_S)
            except TransportError as err:  # the sender sees the link fail on its own
                self.error = err
                return
            watch = self.watch
            if watch is not None:
                watch.idle(self._clock_ns())

    def wait_for(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Wait (up to ``timeout_s``, the reader's thread reading on) until ``done()``; its value."""
        end_ns = self._clock_ns() + int(timeout_s * 1e9)
        while not done():
            if self._clock_ns() >= end_ns:
                return False
            time.sleep(WAIT_POLL_S)
        return True

    def __enter__(self) -> "StatusReader":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def stop(self) -> None:
        """Stop the thread (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None

    def wait_state_after(self, t_ns: int, timeout_s: float,
                         done: Callable[[Any], bool] = lambda page: True) -> Any:
        """The latest STATE page that arrived after ``t_ns`` once ``done(page)`` holds for it,
        waiting up to ``timeout_s``; else the latest page after ``t_ns``, or None."""
        end_ns = self._clock_ns() + int(timeout_s * 1e9)
        while True:
            latest = self.state
            if latest is not None and latest[1] > t_ns and done(latest[0]):
                return latest[0]
            if self._clock_ns() >= end_ns:
                return latest[0] if latest is not None and latest[1] > t_ns else None
            time.sleep(WAIT_POLL_S)

    def summary(self, after_ns: int | None = None) -> "FirmwareSummary":
        """What the firmware reported over the session (``after_ns``: when the stream stopped, to
        say whether its counts came after it)."""
        return FirmwareSummary.of(self, after_ns)


@dataclass(frozen=True)
class FirmwareSummary:
    """The firmware's own account: final state, error bits, counts since the session began."""

    pages: int
    state: str | None
    errors: fp.ErrorFlag
    watchdog_trips: int = 0
    rx_errors: int = 0
    holes: int = 0
    underruns: int = 0
    seq_gaps: int = 0
    crc_errors: int = 0
    applied: int | None = None  # rows the firmware applied in the session (None: no ROWS page)
    stale: int = 0
    overwritten: int = 0
    slot_busy: int = 0
    final: bool = False         # the counts came in pages sent after the stream stopped
    clock: ClockSummary | None = None

    @classmethod
    def of(cls, reader: StatusReader, after_ns: int | None = None) -> "FirmwareSummary":
        state = reader.state[0] if reader.state else None
        name = None if state is None else _state_name(state.state)
        watch = reader.watch
        if watch is None:
            return cls(pages=reader.pages, state=name, errors=reader.error_bits)
        c = watch.counters
        return cls(
            pages=reader.pages, state=name, errors=reader.error_bits,
            watchdog_trips=c.get("watchdog_trips"), rx_errors=c.get("rx_errors"),
            holes=c.get("holes"), underruns=c.get("underruns"), seq_gaps=c.get("seq_gaps"),
            crc_errors=c.get("crc_errors"),
            applied=c.get("applied") if fp.StatusRows in c.arrived else None,
            stale=c.get("stale"), overwritten=c.get("overwritten"), slot_busy=c.get("slot_busy"),
            final=after_ns is not None and c.after(after_ns), clock=watch.clock.summary())

    @property
    def errors_text(self) -> str:
        if not self.errors:
            return "none"
        return ", ".join(f.name.lower() for f in fp.ErrorFlag if f & self.errors and f.name)

    def lines(self) -> list[str]:
        """The report's firmware lines."""
        if self.pages == 0:
            return ["firmware       no STATUS received during the stream: nothing it applied is "
                    "confirmed"]
        since = ("since the session began" if self.final else
                 "since the session began; its last counts did not come after the stop")
        rows = ("no ROWS page" if self.applied is None else
                f"applied {self.applied}, stale {self.stale}, overwritten {self.overwritten}, "
                f"holes {self.holes} (slot busy {self.slot_busy})")
        lines = [f"firmware       {self.pages} STATUS pages; final state {self.state or 'unknown'}; "
                 f"drive errors {self.errors_text}",
                 f"firmware rows  {rows} ({since})",
                 f"firmware rx    watchdog trips {self.watchdog_trips}, underruns {self.underruns}, "
                 f"rejected {self.rx_errors}, seq gaps {self.seq_gaps}, CRC errors {self.crc_errors}"]
        if self.clock is not None and self.clock.pages:
            lines.append(self.clock.line())
        return lines


def _state_name(code: int) -> str:
    try:
        return fp.ReceiverState(int(code)).name
    except ValueError:
        return f"unknown state {code}"
