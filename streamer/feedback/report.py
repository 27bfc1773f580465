"""The feedback part of the end-of-stream report: per wheel error, lag and gain, and the
odometry against the plan.

:func:`analyse` takes what the stream collected (the samples store, the plan, the send
time of row 0) and returns a :class:`FeedbackReport`; its ``lines()`` are what the
stream prints.  The odometry is compared with the plan at every sample (the plan
interpolated at the sample's time; after the last row, the plan's end pose) and at the
last sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..kinematics import Kinematics
from .analysis import DEFAULT_MAX_LAG_S, DEFAULT_MIN_LAG_S, WheelTracking, track_wheel
from .odometry import integrate_odometry
from .plan import CommandedPlan
from .samples import FeedbackSamples

LABEL = "{:<15}"


@dataclass(frozen=True)
class OdometryReport:
    """The pose integrated from the measured speeds against the plan (m, rad; errors mm, deg)."""

    final_pose: tuple[float, float, float]
    planned_pose: tuple[float, float, float]  # the plan at the last sample (held after its end)
    final_error_mm: float
    final_heading_error_deg: float
    max_error_mm: float
    max_error_t_s: float
    max_heading_error_deg: float


@dataclass(frozen=True)
class FeedbackReport:
    """What the wheels did, beside what they were told."""

    source: str                        # e.g. "native FEEDBACK", "odrive Get_Encoder_Estimates"
    wheels: tuple[WheelTracking, ...]
    received: int                      # samples stored
    dropped: int                       # samples that found the store full
    odometry: OdometryReport | None    # None without samples

    def lines(self) -> list[str]:
        """The report lines (each starts with a 15-character label, as the stream's)."""
        if not self.received:
            return [LABEL.format("feedback") + f"none received from {self.source} (is the "
                    "controllers' feedback enabled? streamer/protocols/CONTROLLERS.md)"]
        dropped = f", {self.dropped} dropped (store full)" if self.dropped else ""
        lines = [LABEL.format("feedback") + f"{self.received} samples from {self.source}"
                 f"{dropped}; error = measured - commanded, rad/s at the wheel"]
        lines += [LABEL.format(f"  wheel {i}") + _wheel_text(w) for i, w in enumerate(self.wheels)]
        if self.odometry is not None:
            lines += _odometry_lines(self.odometry)
        return lines


def _wheel_text(w: WheelTracking) -> str:
    if not w.samples:
        return "no samples"
    lag = ("lag n/a" if w.lag_s is None else f"lag {1e3 * w.lag_s:.1f} ms")
    gain = "" if w.gain is None else f", gain {w.gain:.4f}"
    return f"rms {w.rms_radps:.3f}, max {w.max_radps:.3f} ({w.samples} samples), {lag}{gain}"


def _odometry_lines(o: OdometryReport) -> list[str]:
    x, y, th = o.final_pose
    px, py, pth = o.planned_pose
    return [LABEL.format("odometry") + f"x {x:.4f} m, y {y:.4f} m, theta {math.degrees(th):.3f} deg"
            f" (plan x {px:.4f} m, y {py:.4f} m, theta {math.degrees(pth):.3f} deg)",
            LABEL.format("odometry error") + f"{o.final_error_mm:.1f} mm, "
            f"{o.final_heading_error_deg:.3f} deg at the end; max {o.max_error_mm:.1f} mm "
            f"(t {o.max_error_t_s:.3f} s), {o.max_heading_error_deg:.3f} deg"]


def wrap_rad(angle_rad: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % (2.0 * math.pi) - math.pi


def _pose(row: np.ndarray) -> tuple[float, float, float]:
    return float(row[0]), float(row[1]), float(row[2])


def odometry_report(plan: CommandedPlan, t_s: np.ndarray, poses: np.ndarray) -> OdometryReport:
    """The odometry poses (k, 3) at the samples' times ``t_s`` (k >= 1) against the plan."""
    planned = plan.pose_at(t_s)
    distance_mm = 1e3 * np.hypot(poses[:, 0] - planned[:, 0], poses[:, 1] - planned[:, 1])
    heading_deg = np.degrees(np.abs(wrap_rad(poses[:, 2] - planned[:, 2])))
    worst = int(np.argmax(distance_mm))
    return OdometryReport(final_pose=_pose(poses[-1]), planned_pose=_pose(planned[-1]),
                          final_error_mm=float(distance_mm[-1]),
                          final_heading_error_deg=float(heading_deg[-1]),
                          max_error_mm=float(distance_mm[worst]), max_error_t_s=float(t_s[worst]),
                          max_heading_error_deg=float(np.max(heading_deg)))


def analyse(samples: FeedbackSamples, plan: CommandedPlan, kinematics: Kinematics,
            origin_ns: int, source: str, *, max_lag_s: float = DEFAULT_MAX_LAG_S,
            min_lag_s: float = DEFAULT_MIN_LAG_S) -> FeedbackReport:
    """The report of a finished stream: ``samples`` (receive times on the clock of
    ``origin_ns``, the send time of row 0), against ``plan``.  Raises ValueError when the
    plan, the kinematics and the store disagree on the wheel count."""
    if not samples.n_wheels == plan.n_wheels == kinematics.n_wheels:
        raise ValueError(f"wheel counts differ: samples {samples.n_wheels}, plan "
                         f"{plan.n_wheels}, kinematics {kinematics.n_wheels}")
    t_ns, radps = samples.rows()
    t_s = (t_ns - origin_ns) * 1e-9
    wheels = []
    for wheel in range(plan.n_wheels):
        have = ~np.isnan(radps[:, wheel])
        wheels.append(track_wheel(plan, wheel, t_s[have], radps[have, wheel],
                                  max_lag_s=max_lag_s, min_lag_s=min_lag_s))
    odometry = None
    if t_s.size:
        t_rows, _, poses = integrate_odometry(kinematics, plan.start_pose, t_s, radps)
        odometry = odometry_report(plan, t_rows, poses)
    return FeedbackReport(source, tuple(wheels), int(t_s.size), samples.dropped, odometry)
