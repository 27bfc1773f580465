"""The firmware's clock as this host sees it: fitted from (firmware tick, host receive stamp) pairs.

Every CLOCK page carries the firmware's free-running tick counter; its arrival stamp
(``time.perf_counter_ns`` when the reader got it) pairs that tick with a host time.  The
stamp is the tick's time plus the link's delay, and the delay is never negative: at
least the link's minimum, more when a page waited (in a UART FIFO, a kernel buffer, a
host thread that was not scheduled, a chunk of pages read at once).  So

* a page is only evidence when it lies near the **lower envelope** of the points: one far
  above the fitted line (more than ``gate_ns`` or ``GATE_SIGMAS`` of the recent scatter)
  waited, and is set aside, unless nothing has been accepted for ``reanchor_s`` (then the
  firmware's clock itself moved: it is taken and the scatter reset);
* the line is a **weighted least-squares fit** of host time on tick over the accepted
  points, the weights decaying with the host time since each point (time constant
  ``tau_s``), so the fit follows a clock that drifts (an RC oscillator warming up, QEMU's
  emulated SysTick) and forgets what happened long ago;
* the offset is the envelope: the line moved down by the smallest recent residual, so
  :meth:`ClockFit.host_ns` is the earliest this host sees a tick, not the average.

:class:`ClockFit` is an immutable snapshot, replaced whole after each accepted page: a
thread that schedules (the buffered sender) reads ``clock.fit`` once and computes with it
while the reader's thread fits on.  Ticks here are unwrapped (:func:`unwrap_tick` turns
the wire's 32-bit counter into a count that never wraps).  The clock error is given as
the firmware's tick period against the nominal one, in ppm: +20000 is a clock 2 % slow
(its ticks 2 % long), as ``python -m firmware_protocol emulate --clock-ppm`` means it.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

TAU_S = 2.0             # the fit's memory: a point's weight is exp(-age / TAU_S)
GATE_NS = 2_000_000     # a page more than this above the line (and GATE_SIGMAS) waited
GATE_SIGMAS = 4.0
REANCHOR_S = 0.3        # nothing accepted for this long: the clock moved, take what comes
MIN_SPAN_S = 0.05       # the slope is fitted once the accepted ticks span this much
ENVELOPE_PAGES = 32     # the envelope at either end of a session: its lowest of this many pages
FLOOR_DECAY = math.exp(-1.0 / ENVELOPE_PAGES)  # per accepted page: the envelope's memory
TICK_MOD = 1 << 32
MAX_RATE_ERROR = 0.2    # a fitted period further than this from the nominal one is no clock's: clamped


def unwrap_tick(tick_u32: int, last: int | None) -> int:
    """The tick count whose value mod 2^32 is ``tick_u32``, nearest to ``last`` (the previous
    unwrapped tick; None: the first).  A result below ``last`` means the counter went back."""
    if last is None:
        return int(tick_u32) % TICK_MOD
    delta = (int(tick_u32) - last) % TICK_MOD
    if delta >= TICK_MOD // 2:
        delta -= TICK_MOD
    return last + delta


@dataclass(frozen=True)
class ClockFit:
    """One fit of the firmware's clock: ``host_ns = host_ref_ns + (tick - tick_ref) * period_ns``."""

    period_ns: float          # the firmware's tick period, measured on the host's clock
    tick_ref: int
    host_ref_ns: float        # the earliest host time of tick ``tick_ref`` (the envelope)
    nominal_period_ns: float
    samples: int              # pages accepted so far
    fitted: bool              # False: the nominal period (too few ticks spanned to fit one)

    def host_ns(self, tick: float) -> float:
        """The host time (perf_counter ns) the firmware reaches ``tick``."""
        return self.host_ref_ns + (tick - self.tick_ref) * self.period_ns

    def tick(self, host_ns: float) -> float:
        """The firmware's tick (fractional) at host time ``host_ns``."""
        return self.tick_ref + (host_ns - self.host_ref_ns) / self.period_ns

    @property
    def rate_hz(self) -> float:
        return 1e9 / self.period_ns

    @property
    def ppm(self) -> float:
        """The tick period's error against the nominal one, in ppm (+: a slow clock)."""
        return (self.period_ns / self.nominal_period_ns - 1.0) * 1e6


@dataclass(frozen=True)
class ClockSummary:
    """The clock over a whole session, for the report."""

    nominal_hz: float
    mean_hz: float | None     # ticks over host time between the first and the last fit
    ppm: float | None         # the mean's error (+: slow), None before a fit
    span_s: float
    pages: int
    set_aside: int            # pages that waited (above the envelope), not used

    def line(self) -> str:
        if self.ppm is None or self.mean_hz is None:
            return (f"clock          not measured ({self.pages} CLOCK pages over {self.span_s:.2f} s: "
                    "too few to fit the firmware's tick)")
        sense = "slow" if self.ppm > 0 else "fast" if self.ppm < 0 else "exact"
        return (f"clock          firmware {self.mean_hz:.2f} ticks/s for {self.nominal_hz:g} Hz: "
                f"{self.ppm:+.0f} ppm ({sense}) over {self.span_s:.1f} s; {self.pages} CLOCK pages, "
                f"{self.set_aside} that waited set aside")


class FirmwareClock:
    """The firmware's tick clock, fitted from (tick, host receive time) pairs (module docstring).

    Fed by one thread (:meth:`add`, the STATUS reader's); read by any (``fit``, a snapshot)."""

    def __init__(self, nominal_rate_hz: float, *, tau_s: float = TAU_S, gate_ns: float = GATE_NS,
                 reanchor_s: float = REANCHOR_S, min_span_s: float = MIN_SPAN_S) -> None:
        self.nominal_period_ns = 1e9 / float(nominal_rate_hz)
        self._tau_ns, self._gate_ns = tau_s * 1e9, float(gate_ns)
        self._reanchor_ns = reanchor_s * 1e9
        self._min_span = min_span_s * 1e9 / self.nominal_period_ns  # in ticks
        self.fit: ClockFit | None = None
        self.pages = 0
        self.set_aside = 0
        self.moves = 0              # times the firmware's clock moved and the fit started over
        self._base: tuple[int, int] | None = None  # (tick, host ns) of the first page: the origin
        self._w = self._mx = self._my = self._sxx = self._sxy = 0.0
        self._var = float(gate_ns) ** 2 / GATE_SIGMAS ** 2
        self._floor = 0.0           # the smallest recent residual (<= 0): the lower envelope
        self._last_ns = 0.0         # host time (from the origin) of the last accepted page
        self._span = (0.0, 0.0)     # accepted ticks from the origin: (lowest, highest)
        # the first and the latest accepted pages (tick, stamp), for the session's mean rate
        self._early: list[tuple[int, int]] = []
        self._recent: collections.deque[tuple[int, int]] = collections.deque(maxlen=ENVELOPE_PAGES)

    # ------------------------------------------------------------------ feeding

    def add(self, tick: int, host_ns: int) -> bool:
        """One CLOCK page: firmware tick ``tick`` (unwrapped) received at ``host_ns``.  Returns
        whether it was used (False: it waited, set aside)."""
        self.pages += 1
        if self._base is None:
            self._base = (int(tick), int(host_ns))
        x, y = float(tick - self._base[0]), float(host_ns - self._base[1])
        residual = y - self._line(x)
        verdict = self._judge(residual, y)
        if verdict == "waited":
            self.set_aside += 1
            return False
        if verdict == "moved":
            self._restart(x, y)
        else:
            self._accept(x, y, residual)
        # the envelope: the smallest recent residual against the updated line (never above 0)
        self._floor = min(0.0, self._floor * FLOOR_DECAY, y - self._line(x))
        if len(self._early) < ENVELOPE_PAGES:
            self._early.append((int(tick), int(host_ns)))
        self._recent.append((int(tick), int(host_ns)))
        self._publish()
        return True

    def _line(self, x: float) -> float:
        """The fitted host time (from the origin) of tick ``x`` (from the origin), no envelope."""
        if self._w == 0.0:
            return x * self.nominal_period_ns
        return self._my + (x - self._mx) * self._slope()

    def _spanned(self) -> bool:
        return self._span[1] - self._span[0] >= self._min_span and self._sxx > 0.0

    def _slope(self) -> float:
        """The fitted period, within ``MAX_RATE_ERROR`` of the nominal one (pages read in one
        chunk share a stamp: a fit over them alone would say the ticks take no time)."""
        if not self._spanned():
            return self.nominal_period_ns
        nominal = self.nominal_period_ns
        return min(max(self._sxy / self._sxx, nominal * (1.0 - MAX_RATE_ERROR)),
                   nominal * (1.0 + MAX_RATE_ERROR))

    def _judge(self, residual: float, y: float) -> str:
        """``ok``; ``waited`` (far above the line: set aside); ``moved`` (the firmware's clock
        itself moved: far below the line, which no delay explains, or far above it for
        ``reanchor_s``): the fit starts over from this page, keeping its period."""
        if self._w == 0.0 or not self._spanned():
            return "ok"  # warming up: every page counts until the ticks span enough to fit
        gate = max(self._gate_ns, GATE_SIGMAS * math.sqrt(self._var))
        if abs(residual) <= gate:
            return "ok"
        if residual > 0.0 and y - self._last_ns < self._reanchor_ns:
            return "waited"
        return "moved"

    def _restart(self, x: float, y: float) -> None:
        """Start the fit over at (x, y), the period kept as a prior worth one fitting span."""
        slope = self._slope()
        self._w, self._mx, self._my = 1.0, x, y
        self._sxx = self._min_span ** 2
        self._sxy = slope * self._sxx
        self._var = self._gate_ns ** 2 / GATE_SIGMAS ** 2
        self._floor = 0.0
        self._last_ns = max(self._last_ns, y)
        self._span = (x - self._min_span, x)
        self.moves += 1

    def _accept(self, x: float, y: float, residual: float) -> None:
        """The weighted incremental regression, older weights decayed by the host time since."""
        decay = math.exp(-max(0.0, y - self._last_ns) / self._tau_ns) if self._w else 0.0
        self._w = self._w * decay + 1.0
        self._sxx *= decay
        self._sxy *= decay
        dx = x - self._mx
        self._mx += dx / self._w
        self._my += (y - self._my) / self._w
        self._sxx += dx * (x - self._mx)
        self._sxy += dx * (y - self._my)
        self._var = self._var * decay + (1.0 - decay) * residual * residual
        self._last_ns = max(self._last_ns, y)
        lo, hi = self._span
        self._span = (min(lo, x), max(hi, x))

    def _publish(self) -> None:
        """A new snapshot: the line through the weighted means, moved down to the envelope."""
        assert self._base is not None
        slope = self._slope()
        tick_ref = int(round(self._mx))
        host_ref = self._my + (tick_ref - self._mx) * slope + self._floor
        fit = ClockFit(period_ns=slope, tick_ref=self._base[0] + tick_ref,
                       host_ref_ns=self._base[1] + host_ref,
                       nominal_period_ns=self.nominal_period_ns, samples=self.pages - self.set_aside,
                       fitted=slope != self.nominal_period_ns)
        self.fit = fit

    # ------------------------------------------------------------------ reading

    def host_ns(self, tick: float) -> float:
        """The host time of firmware tick ``tick`` by the latest fit (ValueError before a page)."""
        return self._current().host_ns(tick)

    def tick(self, host_ns: float) -> float:
        """The firmware tick at host time ``host_ns`` by the latest fit (ValueError before a page)."""
        return self._current().tick(host_ns)

    @property
    def period_ns(self) -> float:
        return self._current().period_ns

    @property
    def ppm(self) -> float:
        return self._current().ppm

    def _current(self) -> ClockFit:
        fit = self.fit
        if fit is None:
            raise ValueError("the firmware's clock has no CLOCK page yet")
        return fit

    def summary(self) -> ClockSummary:
        """The mean rate over the session: ticks over host time between the envelope of its first
        pages and that of its latest (each the lowest of them on the fitted period)."""
        nominal_hz = 1e9 / self.nominal_period_ns
        fit, span_s = self.fit, self._last_ns / 1e9
        if fit is None or not fit.fitted or len(self._recent) < 2:
            return ClockSummary(nominal_hz, None, None, span_s, self.pages, self.set_aside)
        first, last = self._early[0][0], self._recent[-1][0]
        start = min(stamp - (tick - first) * fit.period_ns for tick, stamp in self._early)
        end = min(stamp + (last - tick) * fit.period_ns for tick, stamp in self._recent)
        if last <= first or end <= start:
            return ClockSummary(nominal_hz, None, None, span_s, self.pages, self.set_aside)
        period = (end - start) / (last - first)
        return ClockSummary(nominal_hz, 1e9 / period, (period / self.nominal_period_ns - 1.0) * 1e6,
                            span_s, self.pages, self.set_aside)
