"""Wheel speed and acceleration limits of a sampled table (per segment and overall).

Accelerations are finite differences of the wheel columns (central inside,
one-sided at the ends), so the centripetal and posture terms of the inverse
kinematics are included, not only the path acceleration.  The fix for a
violation is a uniform time stretch per segment (:func:`required_time_scale`):
stretching a segment by k divides its speeds by k and its accelerations by k^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .mission import RobotConfig


@dataclass(frozen=True)
class Peak:
    """The largest |value| of a wheel quantity: where (row, t_s) and on which wheel."""

    value: float
    t_s: float
    wheel: int
    row: int


@dataclass(frozen=True)
class SegmentLimits:
    """Peak |wheel rad/s| and |wheel rad/s^2| over the rows of one segment."""

    index: int
    speed: Peak
    accel: Peak


@dataclass(frozen=True)
class Violation:
    """A segment whose peak wheel speed or acceleration exceeds the robot's limit."""

    segment: int
    quantity: str          # "speed" | "accel"
    value: float           # rad/s or rad/s^2 at the wheel
    limit: float
    t_s: float
    wheel: int

    @property
    def unit(self) -> str:
        return "rad/s" if self.quantity == "speed" else "rad/s^2"

    def describe(self) -> str:
        """One line for people: segment, time, wheel, value against limit."""
        name = "max_wheel_speed" if self.quantity == "speed" else "max_wheel_accel"
        return (f"segment {self.segment}: wheel w{self.wheel} {self.quantity} "
                f"{_num(self.value)} {self.unit} at t = {self.t_s:.3f} s exceeds "
                f"{name} = {self.limit:g} {self.unit} ({_num(self.value / self.limit)}x)")


def _num(value: float) -> str:
    """Three decimals for a number of everyday size, else 4 significant digits (never
    300 digits for an absurd one)."""
    return f"{value:.3f}" if abs(value) < 1e6 else f"{value:.4g}"


@dataclass(frozen=True)
class LimitCheck:
    """Peaks over the whole table and per segment, and the violations among them."""

    max_wheel_speed_radps: float
    max_wheel_accel_radps2: float
    peak_speed: Peak
    peak_accel: Peak
    segments: tuple[SegmentLimits, ...]
    violations: tuple[Violation, ...]

    @property
    def ok(self) -> bool:
        return not self.violations


@dataclass(frozen=True)
class PlanReport:
    """What ``build_table`` found: the limit check and the time stretch applied.

    ``time_scale[i]`` is the factor passed to the planner for segment i (1.0 = as
    planned); :attr:`segment_stretch` is what each segment's duration became.
    ``trajectory`` is the planner's ``Trajectory`` the table was sampled from.
    """

    rate_hz: float
    rows: int
    duration_s: float
    unscaled_durations_s: tuple[float, ...]  # per segment, as planned before any stretch
    limits: LimitCheck
    time_scale: tuple[float, ...]
    unscaled_limits: LimitCheck | None = None  # before stretching, when it was needed
    trajectory: Any = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return self.limits.ok

    @property
    def violations(self) -> tuple[Violation, ...]:
        return self.limits.violations

    @property
    def stretched(self) -> bool:
        return any(k > 1.0 for k in self.time_scale)

    @property
    def unscaled_duration_s(self) -> float:
        return float(sum(self.unscaled_durations_s))

    @property
    def posture_warnings(self) -> tuple[str, ...]:
        """One line per segment whose ``paper`` posture overshoots (planned on request)."""
        if self.trajectory is None:
            return ()
        return tuple(
            f"segment {seg.index} (waypoints[{seg.index}] -> waypoints[{seg.index + 1}]): the "
            f"paper's posture at T = {seg.duration_s:.4g} s overshoots its end values by "
            f"{seg.profile.overshoot_rad:.3g} rad ({math.degrees(seg.profile.overshoot_rad):.3g} "
            f"deg; the overshoot check allows {seg.profile.allowed_rad:.3g} rad), planned as "
            "published (--allow-posture-overshoot)"
            for seg in self.trajectory.segments if getattr(seg.profile, "overshoot_rad", 0.0) > 0)

    @property
    def segment_stretch(self) -> tuple[float, ...]:
        """Duration of each segment over its duration as first planned (1.0 = unchanged)."""
        if self.trajectory is None:
            return self.time_scale
        return tuple(seg.duration_s / before for seg, before
                     in zip(self.trajectory.segments, self.unscaled_durations_s))


def check_limits(t_s: np.ndarray, wheel_radps: np.ndarray, segment: np.ndarray,
                 rate_hz: float, robot: RobotConfig) -> LimitCheck:
    """Peak wheel speed (rad/s) and finite-difference acceleration (rad/s^2) against the robot."""
    by_segment = _segment_rows(np.asarray(segment))
    slices = [(index, rows) for index, rows in by_segment if isinstance(rows, slice)]
    if by_segment and len(slices) == len(by_segment):
        # rows in segment order (every table): the acceleration a segment at a time, so the
        # whole (rows, n) array is never held, and the overall peaks from the segments' ones
        wheels = np.asarray(wheel_radps, dtype=np.float64)
        segments = tuple(SegmentLimits(index, peak(wheels, t_s, rows),
                                       peak(_accel_rows(wheels, rate_hz, rows), t_s, rows, offset=True))
                         for index, rows in slices)
        overall = (max((s.speed for s in segments), key=lambda p: p.value),
                   max((s.accel for s in segments), key=lambda p: p.value))
    else:
        accel = wheel_accel_radps2(wheel_radps, rate_hz)
        segments = segment_limits(t_s, wheel_radps, accel, segment)
        overall = (peak(wheel_radps, t_s), peak(accel, t_s))
    return LimitCheck(robot.max_wheel_speed_radps, robot.max_wheel_accel_radps2, *overall,
                      segments, violations(segments, robot))


def _accel_rows(wheels: np.ndarray, rate_hz: float, rows: slice) -> np.ndarray:
    """:func:`wheel_accel_radps2` on ``rows`` only, bit for bit: np.gradient on the rows
    and one neighbour each side (central differences inside, one-sided at the table's ends)."""
    n = wheels.shape[0]
    if n < 2:
        return np.zeros_like(wheels[rows])
    lo, hi = max(rows.start - 1, 0), min(rows.stop + 1, n)
    block = np.gradient(wheels[lo:hi], 1.0 / rate_hz, axis=0)
    return block[rows.start - lo:rows.stop - lo]


def wheel_accel_radps2(wheel_radps: np.ndarray, rate_hz: float) -> np.ndarray:
    """Finite-difference wheel acceleration (rows, n) in rad/s^2 from rows at ``rate_hz``."""
    wheels = np.asarray(wheel_radps, dtype=np.float64)
    if wheels.shape[0] < 2:
        return np.zeros_like(wheels)
    return np.gradient(wheels, 1.0 / rate_hz, axis=0)


def peak(values: np.ndarray, t_s: np.ndarray, rows: np.ndarray | slice | None = None,
         offset: bool = False) -> Peak:
    """Largest |values| (rows, n) over the selected rows: all, a slice, or row indices.
    With ``offset``, ``values`` holds the selected rows only (rows must then be a slice)."""
    if rows is None:
        rows = slice(0, values.shape[0])
    block = np.abs(values if offset else values[rows])
    flat = int(np.argmax(block))
    r, wheel = divmod(flat, values.shape[1])
    if isinstance(rows, slice):
        row = int(rows.start or 0) + r if offset else int(range(values.shape[0])[rows][r])
    else:
        row = int(rows[r])
    return Peak(float(block[r, wheel]), float(t_s[row]), int(wheel), row)


def segment_limits(t_s: np.ndarray, wheel_radps: np.ndarray, accel_radps2: np.ndarray,
                   segment: np.ndarray) -> tuple[SegmentLimits, ...]:
    """Per-segment peaks; ``segment`` (rows,) is each row's segment index."""
    out = []
    for index, rows in _segment_rows(np.asarray(segment)):
        out.append(SegmentLimits(index, peak(wheel_radps, t_s, rows),
                                 peak(accel_radps2, t_s, rows)))
    return tuple(out)


def _segment_rows(segment: np.ndarray) -> list[tuple[int, np.ndarray | slice]]:
    """(segment index, its rows) in index order: slices when the rows are in segment order
    (every table), which saves a gather of the wheel columns per segment."""
    if segment.size == 0:
        return []
    if bool(np.all(segment[1:] >= segment[:-1])):
        starts = np.flatnonzero(np.concatenate([[True], segment[1:] != segment[:-1]]))
        ends = np.append(starts[1:], segment.size)
        return [(int(segment[a]), slice(int(a), int(b))) for a, b in zip(starts, ends)]
    return [(int(i), np.flatnonzero(segment == i)) for i in np.unique(segment)]


def violations(segments: Sequence[SegmentLimits], robot: RobotConfig) -> tuple[Violation, ...]:
    """The segments whose peaks exceed ``max_wheel_speed`` / ``max_wheel_accel``."""
    found = []
    for seg in segments:
        for quantity, p, limit in (("speed", seg.speed, robot.max_wheel_speed_radps),
                                   ("accel", seg.accel, robot.max_wheel_accel_radps2)):
            if p.value > limit:
                found.append(Violation(seg.index, quantity, p.value, limit, p.t_s, p.wheel))
    return tuple(found)


def required_time_scale(segments: Sequence[SegmentLimits], robot: RobotConfig,
                        n_segments: int, margin: float = 1e-6) -> list[float]:
    """Per-segment stretch factor (>= 1) that brings each segment within the limits.

    Speeds scale as 1/k and accelerations as 1/k^2 under a uniform time stretch;
    ``margin`` covers the sampling grid moving under the stretched curve.
    """
    need = [1.0] * n_segments
    for seg in segments:
        k = max(seg.speed.value / robot.max_wheel_speed_radps,
                math.sqrt(seg.accel.value / robot.max_wheel_accel_radps2))
        if k > 1.0:
            need[seg.index] = k * (1.0 + margin)
    return need
