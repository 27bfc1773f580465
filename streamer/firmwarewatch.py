"""What the firmware confirms during a session: who it is, its clock, that it lives, its counts.

A :class:`SessionWatch` is handed every STATUS page the reader decodes (on the reader's
thread), with its arrival time, and after every poll of the link the time the reader was
awake.  It raises nothing; it records the first :class:`Fault` and calls ``on_fault``:

* **restart**: a STATE page with another boot id than the handshake's, a CLOCK page whose
  tick counter went back, or STATE pages of another session (another host, a reboot);
* **silence**: no STATUS page while the reader was awake for ``silence_ns`` (three STATUS
  periods, at least 50 ms); a host stall is not silence (a reader poll that returned late
  counts for at most ``COUNTED_POLL_NS``: the pages of the stall are in the kernel's buffer);
* **trip**: the watchdog tripped after the session armed (STATE's WATCHDOG bit, or the
  FAULTS counter moved), or an EMERGENCY latched it.

Without a handshake (``--no-handshake``: firmware of protocol 1, which sends no STATUS) the
watch is passive: it trusts pages only after a COUNTERS page of this protocol version (a
protocol-1 STATUS frame is laid out otherwise), learns the boot id from the first STATE page,
and silence is no fault.  The CLOCK pages feed the :class:`~streamer.fwclock.FirmwareClock`;
the counter pages become counts since the session's first page (:class:`SessionCounters`,
16-bit counters unwrapped page by page), which the report and the verdict read.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import firmware_protocol as fp
from firmware_protocol.definition import STATUS_PERIOD_MS

from .defaults import DEFAULT_SILENCE_MS
from .errors import FirmwareError, FirmwareRestart, FirmwareSilent, FirmwareTrip
from .fwclock import FirmwareClock, unwrap_tick

SILENCE_NS = int(max(3 * STATUS_PERIOD_MS, DEFAULT_SILENCE_MS) * 1_000_000)  # --silence-ms
SILENCE_MIN_MS = 3 * STATUS_PERIOD_MS  # --silence-ms: never less than three STATUS periods
COUNTED_POLL_NS = 10_000_000  # a reader poll that returned later than this was a stall of this host
COUNTER_FIELDS: dict[type, tuple[str, ...]] = {
    fp.StatusRows: ("applied", "stale", "slot_busy"),
    fp.StatusFaults: ("watchdog_trips", "underruns", "rx_errors"),
    fp.StatusCounters: ("seq_gaps", "crc_errors", "missing_setpoint"),
    fp.StatusLink: ("bad_frames", "serial_errors", "overwritten"),
    fp.StatusBuffer: ("holes",),
}
_ERRORS = {"restart": FirmwareRestart, "silence": FirmwareSilent, "trip": FirmwareTrip,
           "latch": FirmwareTrip}


@dataclass(frozen=True)
class Fault:
    """What the firmware's pages (or their absence) showed: ``kind`` restart, silence, trip or
    latch; ``what`` the one-line account; ``at_ns`` when the reader saw it."""

    kind: str
    what: str
    at_ns: int

    def error(self, reached: int, rows: int, played: int | None) -> FirmwareError:
        """The exception of the stream's end: the account, the row the table reached and the rows
        the firmware last said it played."""
        said = ("nothing played by its last report" if played is None or played <= 0
                else f"{played} played by its last report")
        return _ERRORS[self.kind](f"{self.what}: the table reached row {reached} of {rows}, {said}")


class SessionCounters:
    """The counter pages as counts since the session's first page of each kind (16 bits
    unwrapped page by page: pages come at least every 100 ms, long before a wrap)."""

    def __init__(self) -> None:
        self._last: dict[str, int] = {}
        self.total: dict[str, int] = {}
        self.arrived: dict[type, int] = {}  # page kind -> arrival of its latest page

    def update(self, page: Any, now_ns: int) -> str | None:
        """Count one page; returns, without counting it, what went back if a counter did (counts
        since boot go back only when the firmware restarted: a page moves one by far less than
        half of 65536)."""
        fields = COUNTER_FIELDS[type(page)]
        raws = [int(getattr(page, name)) & 0xFFFF for name in fields]
        for name, raw in zip(fields, raws):
            if name in self._last and (raw - self._last[name]) % 65536 >= 32768:
                return f"its {name} counter went back from {self._last[name]} to {raw}"
        for name, raw in zip(fields, raws):
            if name in self._last:
                self.total[name] += (raw - self._last[name]) % 65536
            else:
                self.total[name] = 0
            self._last[name] = raw
        self.arrived[type(page)] = now_ns
        return None

    def get(self, name: str) -> int:
        return self.total.get(name, 0)

    @property
    def ready(self) -> bool:
        """Whether the session's baseline of rows and faults is known (before its first row)."""
        return fp.StatusRows in self.arrived and fp.StatusFaults in self.arrived

    def after(self, t_ns: int) -> bool:
        """Whether the rows and faults counts came in pages that arrived after ``t_ns``."""
        return all(self.arrived.get(kind, -1) > t_ns for kind in (fp.StatusRows, fp.StatusFaults))


@dataclass(frozen=True)
class Expect:
    """What the session's pages must show: the handshake's boot id and session (None: learnt
    from the pages / not checked, without a handshake), the silence that is a fault (None: none
    is) and whether a trip is one (a real stream; a dry run's simulated firmware only reports)."""

    boot_id: int | None
    session: int | None
    silence_ns: int | None
    rate_hz: float
    trips: bool = True


class SessionWatch:
    """Watches one session's STATUS pages (module docstring); fed on the reader's thread."""

    def __init__(self, expect: Expect, on_fault: Callable[[Fault], None] | None = None) -> None:
        self.expect = expect
        self.on_fault = on_fault
        self.clock = FirmwareClock(expect.rate_hz)
        self.counters = SessionCounters()
        self.fault: Fault | None = None
        self.boot_id = expect.boot_id
        self.trusted = expect.session is not None  # after a handshake: its echo said protocol 3
        self.armed_seen = False
        # buffered: the play index past the LAST row (the table's rows); a trip after it is the
        # firmware ending the table by itself (the STOP came late), not a fault of the stream
        self.end_position: int | None = None
        self.ended = False
        self.baseline: bool | None = None  # the counts' baseline came before the first row
        self.last_tick: int | None = None
        self.position: int | None = None  # the CLOCK page's seq, unwrapped: rows played (buffered)
        # the latest CLOCK page as one tuple (another thread reads it whole): (tick unwrapped,
        # seq as sent (16 bits), state, arrival ns)
        self.clock_point: tuple[int, int, int, int] | None = None
        self.last_page_ns: int | None = None
        self._quiet_ns = 0
        self._last_poll_ns: int | None = None
        self._pending: tuple[int, int] | None = None  # the poll's latest CLOCK page, for the fit

    # ------------------------------------------------------------------ feeding (reader thread)

    def page(self, page: Any, now_ns: int) -> None:
        """One decoded STATUS page, arrived at ``now_ns``."""
        self._quiet_ns, self.last_page_ns = 0, now_ns
        if isinstance(page, fp.StatusCounters) and page.version == fp.PROTOCOL_VERSION:
            self.trusted = True
        if not self.trusted or (self.fault is not None and self.fault.kind == "restart"):
            return  # after a restart: the new boot's pages are no count of this session
        if isinstance(page, fp.StatusState):
            self._state(page, now_ns)
        elif isinstance(page, fp.StatusClock):
            self._clock(page, now_ns)
        if type(page) in COUNTER_FIELDS:
            back = self.counters.update(page, now_ns)
            if back is not None:
                self._flag("restart", f"the firmware restarted mid-stream ({back})", now_ns)
                return
            if (isinstance(page, fp.StatusFaults) and self.counters.get("watchdog_trips")
                    and not self.past_end):
                self._flag("trip", "the firmware's watchdog tripped (its FAULTS page counts "
                           f"{self.counters.get('watchdog_trips')} since the session began)", now_ns)
        state = getattr(page, "state", None)
        if state == fp.ReceiverState.ARMED:
            self.armed_seen = True
        elif state == fp.ReceiverState.LATCHED:
            self._flag("latch", "the firmware latched an EMERGENCY stop", now_ns)

    def _state(self, page: fp.StatusState, now_ns: int) -> None:
        if self.boot_id is None:
            self.boot_id = page.boot_id
        elif page.boot_id != self.boot_id:
            self._flag("restart", f"the firmware restarted mid-stream (boot id 0x{self.boot_id:04x}, "
                       f"now 0x{page.boot_id:04x})", now_ns)
        elif self.expect.session is not None and page.session != self.expect.session:
            self._flag("restart", f"another session took the firmware mid-stream (its STATE pages "
                       f"name session {page.session}, ours is {self.expect.session}: another host "
                       "on this link, or a restart)", now_ns)
        if page.status & fp.StatusFlag.WATCHDOG and self.armed_seen and not self.past_end:
            self._flag("trip", "the firmware's watchdog tripped (no fresh row for "
                       f"{fp.WATCHDOG_MS} ms: the host stalled or the link dropped rows); it ramped "
                       "to zero and arms again only in a new session", now_ns)

    def _clock(self, page: fp.StatusClock, now_ns: int) -> None:
        tick = unwrap_tick(page.tick, self.last_tick)
        if self.last_tick is not None and tick < self.last_tick:
            self._flag("restart", f"the firmware restarted mid-stream (its tick counter went back "
                       f"from {self.last_tick % (1 << 32)} to {page.tick})", now_ns)
            return
        self.last_tick = tick
        near = 0 if self.position is None else self.position
        self.position = near + ((page.seq - near + 32768) % 65536) - 32768
        self.clock_point = (tick, int(page.seq), int(page.state), now_ns)
        # pages read in one chunk share its stamp: only the chunk's latest tick is evidence of
        # when the firmware reached it (the earlier ones waited); the fit gets it after the poll
        self._pending = (tick, now_ns)

    @property
    def past_end(self) -> bool:
        """Whether a CLOCK page showed the ring's play index past the LAST row (buffered)."""
        return (self.end_position is not None and self.position is not None
                and self.position >= self.end_position)

    def idle(self, now_ns: int) -> None:
        """After each poll of the link: silence counts the time the reader was awake without a
        page (a poll that returned late was a stall of this host: it counts one poll's worth)."""
        last, self._last_poll_ns = self._last_poll_ns, now_ns
        pending, self._pending = self._pending, None
        if pending is not None and self.fault is None:
            self.clock.add(*pending)
        if last is None or self.expect.silence_ns is None or self.ended:
            return
        self._quiet_ns += min(max(0, now_ns - last), COUNTED_POLL_NS)
        if self._quiet_ns > self.expect.silence_ns:
            self._flag("silence", f"the firmware went silent: no STATUS for "
                       f"{self._quiet_ns / 1e6:.0f} ms while streaming (one is due every "
                       f"{STATUS_PERIOD_MS} ms): it reset, hung or lost power, or the link is cut",
                       now_ns)

    def _flag(self, kind: str, what: str, now_ns: int) -> None:
        if self.fault is not None or (self.ended and kind != "restart"):
            return
        if kind in ("trip", "latch") and not self.expect.trips:
            return
        self.fault = Fault(kind, what, now_ns)
        if self.on_fault is not None:
            self.on_fault(self.fault)

    # ------------------------------------------------------------------ the stream's side

    def mark_start(self) -> None:
        """The stream's first row is about to be applied (live) or played (buffered): whether the
        session's counts have their baseline by then (else what they say applied is not the
        session's alone)."""
        if self.baseline is None:
            self.baseline = self.counters.ready

    def end(self) -> None:
        """The stream is over (the end confirmed, or the stop sent): a trip or silence from now on
        is no fault of the stream (the report counts it)."""
        self.ended = True

    def fault_before(self, t_ns: int | None) -> Fault | None:
        """The fault, if the reader saw it before ``t_ns`` (None: any time)."""
        fault = self.fault
        if fault is None or (t_ns is not None and fault.at_ns >= t_ns and fault.kind != "restart"):
            return None
        return fault
