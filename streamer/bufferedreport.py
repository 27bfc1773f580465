"""What a buffered stream reports: the lead, the refills, the host's lateness, and the underrun's advice."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_protocol.definition import STATUS_PERIOD_MS

from .errors import FirmwareError


@dataclass(frozen=True)
class BufferedReport:
    """Statistics of one buffered stream (ms, rows)."""

    lead_target_ms: float
    ring_rows: int
    lead_min_ms: float
    lead_p1_ms: float
    lead_median_ms: float
    refills: int
    resends: int
    holes: int
    underruns: int
    late_max_ms: float
    stalls: int
    stalled_ms: float
    underrun_row: int | None
    rows_sent: int = 0
    queued_at_stop: int = 0  # rows the firmware held ahead of its play index when the STOP went
    last_confirmed: bool = False  # a STATUS page after PLAY showed the LAST row played
    played: int = 0          # the play index of the firmware's last report before the STOP

    def lines(self) -> list[str]:
        return [
            f"buffered       lead target {self.lead_target_ms:g} ms (ring {self.ring_rows} rows): "
            f"min {self.lead_min_ms:.1f} ms, p1 {self.lead_p1_ms:.1f} ms, median "
            f"{self.lead_median_ms:.1f} ms",
            f"buffer         refills {self.refills}, resends {self.resends}, firmware-reported holes "
            f"{self.holes}, underruns {self.underruns}; LAST row "
            f"{'confirmed played' if self.last_confirmed else 'not confirmed played'}",
            f"host late      longest {self.late_max_ms:.1f} ms; {self.stalls} stalls over one "
            f"period ({self.stalled_ms:.1f} ms in all), absorbed by the lead"
            if not self.underruns else
            f"host late      longest {self.late_max_ms:.1f} ms; {self.stalls} stalls over one "
            f"period ({self.stalled_ms:.1f} ms in all); the lead did not cover it",
        ]


def lead_report(lead_rows: np.ndarray, rate_hz: float) -> tuple[float, float, float]:
    """(min, p1, median) of the lead in ms, from the rows queued ahead per firmware tick."""
    lead = lead_rows[lead_rows >= 0]
    if not lead.size:
        return 0.0, 0.0, 0.0
    ms = lead.astype(np.float64) * 1000.0 / rate_hz
    return float(ms.min()), float(np.percentile(ms, 1)), float(np.median(ms))


def underrun_error(row: int, late_ns: np.ndarray, rate_hz: float, period_ns: int,
                   lead_target_ms: float, ring_rows: int) -> FirmwareError:
    """The underrun's one line: the row, what the host stalled, and the lead that would cover it."""
    worst_ms = float(late_ns.max(initial=0)) / 1e6
    # the ring drains while the host stalls: the stalls of the last second had to be covered
    recent = late_ns[-int(rate_hz):]
    stalled_ms = float(recent[recent > period_ns].sum()) / 1e6
    need_ms = max(math.ceil((stalled_ms + STATUS_PERIOD_MS * 2) / 10.0) * 10, lead_target_ms + 10)
    ring_ms = (ring_rows - 1) * 1000.0 / rate_hz
    fits = (f"--lead-ms {need_ms:g}" if need_ms <= ring_ms else
            f"more than the ring's {ring_rows} rows ({ring_ms:.0f} ms) hold: a firmware built with "
            "a larger OMNI_BUFFER_ROWS, or a lower rate")
    return FirmwareError(
        f"underrun at row {row}: the firmware's ring ran dry (the host stalled {stalled_ms:.0f} ms "
        f"in the last second, {worst_ms:.0f} ms at once; lead {lead_target_ms:g} ms); a lead of "
        f"about {need_ms:g} ms would have covered it ({fits}); the firmware ramped to zero")
