"""What a plan will cost, checked before any sample is allocated.

A mission whose numbers are each plausible can still ask for an absurd table: a
first waypoint at 0.001 cm/s makes a segment last days (hundreds of millions of
rows), ``d1 = 1e6`` makes a path a million times its chord, a speed of 1e9 cm/s
makes a segment shorter than one table period.  :class:`RowBudget` is handed to
the planner, which calls it with every segment's path and speed law before it
plans a posture or samples a row; it refuses (``PlanningError``, exit 2) naming
the segment and the waypoint field that makes the number absurd:

* a segment shorter than one table period (no row would fall inside it);
* a table of more than ``max_rows`` rows (``plan --max-rows`` raises it);
* a table whose arrays would not fit the memory this machine has available.

Rows are ``ceil(T * rate) + 1`` from the planned durations, as the table has them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

from .errors import PlanningError

DEFAULT_MAX_ROWS = 10_000_000   # 2.8 h at 1 kHz, ~1.5 GiB of arrays for three wheels
STATE_COLUMNS = 9               # t, x, y, theta, vx, vy, omega, vx_body, vy_body
WORKING_COLUMNS = 4             # float64 temporaries of the sampler and the limit check
# A segment this much longer than its chord is a loop the scale factors made.
LOOP_RATIO = 5.0
SHORT_SEGMENT_M = 1e-3          # below this the distance, not the speed, is at fault


def bytes_per_row(n_wheels: int) -> int:
    """Estimated peak bytes per table row while a table is built: the float64 state and
    wheel columns, their limit-check accelerations, the int32 segment index, the int16
    payload and a few float64 temporaries."""
    return 8 * (STATE_COLUMNS + WORKING_COLUMNS + 2 * n_wheels) + 4 + 2 * n_wheels


def available_memory_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (bytes), or None where it cannot be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def estimated_rows(duration_s: float, rate_hz: float) -> float:
    """ceil(T * rate) + 1 as a float (inf for an unbounded T), never an int overflow."""
    product = duration_s * rate_hz
    if not math.isfinite(product):
        return math.inf
    return float(math.ceil(product - 1e-9 * max(1.0, product))) + 1.0


@dataclass(frozen=True)
class RowBudget:
    """The planner's duration check for a table at ``rate_hz`` of at most ``max_rows`` rows."""

    rate_hz: float
    max_rows: int = DEFAULT_MAX_ROWS
    max_rows_option: str = "--max-rows"
    stretched: bool = False  # checking a plan stretched in time to hold the wheel limits

    def __call__(self, mission: Any, paths: Sequence[Any], laws: Sequence[Any]) -> None:
        """Raises :class:`PlanningError` naming the segment and the field at fault."""
        period_s = 1.0 / self.rate_hz
        for i, law in enumerate(laws):
            if law.duration_s < period_s:
                raise self._too_short(mission, i, law, period_s)
        total_s = math.fsum(law.duration_s for law in laws)
        rows = estimated_rows(total_s, self.rate_hz)
        n = mission.robot.n_wheels
        need_bytes = rows * bytes_per_row(n)
        if rows > self.max_rows:
            raise self._too_many(mission, paths, laws, rows, need_bytes, total_s,
                                 f"more than {self.max_rows_option} {self.max_rows}",
                                 f"pass {self.max_rows_option} N if the table is meant to be "
                                 "this long")
        free = available_memory_bytes()
        if free is not None and need_bytes > free:
            raise self._too_many(mission, paths, laws, rows, need_bytes, total_s,
                                 f"more than the {free / 2**30:.2f} GiB this machine has available",
                                 "free memory")

    def _too_short(self, mission: Any, i: int, law: Any, period_s: float) -> PlanningError:
        a, b = mission.waypoints[i], mission.waypoints[i + 1]
        what = (f"segment {i} (waypoints[{i}] -> waypoints[{i + 1}]) is {law.length_m:.3g} m long "
                f"at a mean speed of {law.mean_speed_mps:.3g} m/s, so it lasts T = "
                f"{law.duration_s:.3g} s, less than one period of the {self.rate_hz:g} Hz table "
                f"({period_s:.3g} s): no row would fall inside it")
        if law.length_m < SHORT_SEGMENT_M:
            return PlanningError(what, source=mission.source, field=f"waypoints[{i + 1}].x, y",
                                 fix=f"move waypoints[{i + 1}] further from waypoints[{i}] or "
                                     "remove it")
        fast = i + 1 if b.speed_mps >= a.speed_mps else i
        return PlanningError(what, source=mission.source, field=f"waypoints[{fast}].v",
                             fix=f"lower waypoints[{fast}].v, or raise the rate")

    def _too_many(self, mission: Any, paths: Sequence[Any], laws: Sequence[Any], rows: float,
                  need_bytes: float, total_s: float, limit: str, way_out: str) -> PlanningError:
        if self.stretched:
            return PlanningError(
                f"stretching time until the wheel limits hold (--scale-time) makes the mission "
                f"last T = {total_s:.4g} s, so its table at {self.rate_hz:g} Hz would have "
                f"{_count(rows, need_bytes)}, {limit}", source=mission.source,
                field="robot.max_wheel_speed, robot.max_wheel_accel",
                fix=f"check the limits (are they in rad/s and rad/s^2 at the wheel?), or "
                    f"{way_out}")
        i = max(range(len(laws)), key=lambda k: laws[k].duration_s)
        law = laws[i]
        a, b = mission.waypoints[i], mission.waypoints[i + 1]
        chord_m = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
        count = _count(rows, need_bytes)
        head = (f"the mission lasts T = {total_s:.4g} s, so its table at {self.rate_hz:g} Hz "
                f"would have {count}, {limit}; the longest segment, {i} (waypoints[{i}] -> "
                f"waypoints[{i + 1}]), is {law.length_m:.4g} m at a mean speed of "
                f"{law.mean_speed_mps:.3g} m/s (T = {law.duration_s:.4g} s)")
        if law.length_m > LOOP_RATIO * chord_m:
            d1, d2 = mission.segment_d(i)
            key = "d1" if d1 >= d2 else "d2"
            own = getattr(a, key) is not None
            field = f"waypoints[{i}].{key}" if own else f"path.{key}"
            return PlanningError(
                f"{head}, {law.length_m / chord_m:.3g} times its chord of {chord_m:.4g} m "
                f"because {key} = {max(d1, d2):g}", source=mission.source, field=field,
                fix=f"use {key} of about 1/3 (the paper's value), or {way_out}")
        moving = [j for j in (i, i + 1) if mission.waypoints[j].speed_mps > 0] or [i, i + 1]
        field = ", ".join(f"waypoints[{j}].v" for j in moving)
        return PlanningError(head, source=mission.source, field=field,
                             fix=f"raise {field}, lower the rate, or {way_out}")


def _count(rows: float, need_bytes: float) -> str:
    """"10705 rows (~0.0016 GiB)", in words when unbounded."""
    if not math.isfinite(rows):
        return "an unbounded number of rows"
    text = f"{rows:.0f}" if rows < 1e12 else f"{rows:.4g}"
    return f"{text} rows (~{need_bytes / 2**30:.3g} GiB)"
