"""Whole-mission trajectory: splice the segments (G1 at the joints) and sample them.

:func:`plan_trajectory` plans every segment (path, speed law, posture) from the
mission's waypoints; :class:`Trajectory` samples the result at arbitrary times or at
a fixed table rate, vectorised over the samples (one Python loop over segments only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..errors import PlanningError
from ..mission import Mission
from .bezier import ArcLengthPath, CubicBezier, build_paths, control_points
from .fastest import plan_fastest
from .pathposture import PathPosture, plan_path_posture
from .posture import PostureProfile, plan_posture
from .sampling import SEGMENT_COLUMNS, SegmentSampler
from .speedlaw import SpeedLaw
from .velocity import plan_speed


@dataclass(frozen=True, eq=False)
class SegmentPlan:
    """One planned segment, waypoint ``index`` -> ``index + 1``; SI units."""

    index: int
    control_points_m: np.ndarray  # (4, 2)
    length_m: float
    duration_s: float
    t0_s: float
    s0_m: float                   # arc length of the mission before this segment
    posture: str                  # posture method name
    peak_omega_radps: float
    theta_s_rad: float
    theta_g_rad: float
    omega_s_radps: float
    omega_g_radps: float
    path: ArcLengthPath = field(repr=False)
    speed: SpeedLaw = field(repr=False)   # the speed law (its describe() says which, with its numbers)
    profile: PostureProfile | PathPosture = field(repr=False)  # in time, or in s (speed "fastest")

    @property
    def v_s_mps(self) -> float:
        """Path speed at the segment start."""
        return self.speed.v_s_mps

    @property
    def v_g_mps(self) -> float:
        """Path speed at the segment end."""
        return self.speed.v_g_mps


@dataclass(frozen=True, eq=False)
class TrajectorySamples:
    """Sampled trajectory: 1-D arrays of equal length (world frame unless ``_body``)."""

    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    theta_rad: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    omega_radps: np.ndarray
    vx_body_mps: np.ndarray
    vy_body_mps: np.ndarray
    ax_mps2: np.ndarray
    ay_mps2: np.ndarray
    alpha_radps2: np.ndarray
    s_m: np.ndarray                 # arc length from the start of the mission
    speed_mps: np.ndarray
    accel_mps2: np.ndarray          # along the path
    heading_rad: np.ndarray         # velocity direction, atan2, in (-pi, pi]
    curvature_radius_m: np.ndarray  # signed (> 0 anticlockwise), inf on a straight
    segment: np.ndarray             # int64 segment index

    def __len__(self) -> int:
        return int(self.t_s.size)


def _rows_for(duration_s: float, rate_hz: float) -> int:
    """ceil(T * rate) + 1 rows; a product within 1e-9 of an integer is that integer,
    so that the rounding error of T never adds a row."""
    product = duration_s * rate_hz
    nearest = round(product)
    last = nearest if abs(product - nearest) <= 1e-9 * max(1.0, product) else math.ceil(product)
    return int(last) + 1


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The planned mission: segments back to back from t = 0 to ``duration_s``."""

    segments: tuple[SegmentPlan, ...]
    duration_s: float
    posture: str

    def sample(self, t_s: np.ndarray) -> TrajectorySamples:
        """State at the times ``t_s`` (s, 1-D); a time past the end (or before 0) is
        clamped, so it reports the final (initial) waypoint's state.

        Raises :class:`PlanningError` if a time is not finite.
        """
        cols = self.sample_columns(t_s, SEGMENT_COLUMNS)
        return TrajectorySamples(**{**cols, "segment": cols["segment"].astype(np.int64)})

    def sample_columns(self, t_s: np.ndarray, names: Sequence[str]) -> dict[str, np.ndarray]:
        """Only the named columns of :meth:`sample` (plus ``t_s`` and ``segment``, int32),
        as a dict of new arrays; the others are not computed.

        Raises :class:`PlanningError` if a time is not finite, KeyError for an unknown name.
        """
        t = np.array(t_s, dtype=float, ndmin=1).ravel()
        if not np.all(np.isfinite(t)):
            raise PlanningError("sample times must be finite", field="t_s", fix="pass finite times in s")
        unknown = set(names) - set(SEGMENT_COLUMNS)
        if unknown:
            raise KeyError(f"unknown trajectory columns {sorted(unknown)}")
        tc = np.clip(t, 0.0, self.duration_s)
        t0 = np.array([seg.t0_s for seg in self.segments])
        index = np.searchsorted(t0, tc, side="right").astype(np.int32)
        index -= 1
        np.clip(index, 0, len(self.segments) - 1, out=index)
        cols = {name: np.empty(t.size) for name in names}
        for seg, rows in zip(self.segments, _rows_by_segment(index, len(self.segments))):
            if np.size(tc[rows]):
                tau = tc[rows] - seg.t0_s
                np.clip(tau, 0.0, seg.duration_s, out=tau)
                # a table's rows are slices: the columns are computed straight into them
                out = {name: cols[name][rows] for name in names} if isinstance(rows, slice) else None
                for name, values in SegmentSampler(seg, tau, out).columns(names).items():
                    if out is None or values is not out[name]:
                        cols[name][rows] = values
        return {"t_s": t, **cols, "segment": index}

    def sample_at_rate(self, rate_hz: float) -> TrajectorySamples:
        """Rows k = 0..ceil(T * rate) at t = k / rate (one table row each).

        Raises :class:`PlanningError` unless 0 < rate < inf.
        """
        return self.sample(self.times_at_rate_s(rate_hz))

    def times_at_rate_s(self, rate_hz: float) -> np.ndarray:
        """The table's times k / rate (s), k = 0..ceil(T * rate).

        Raises :class:`PlanningError` unless 0 < rate < inf.
        """
        if not (math.isfinite(rate_hz) and rate_hz > 0.0):
            raise PlanningError(f"sample rate must be > 0 and finite, not {rate_hz!r}",
                                field="rate_hz", fix="use a rate such as 1000 Hz")
        return np.arange(_rows_for(self.duration_s, rate_hz)) / rate_hz


def _rows_by_segment(index: np.ndarray, n_segments: int) -> list[slice | np.ndarray]:
    """The rows of each segment: slices when the times are in order (a table), else index arrays."""
    if index.size < 2 or np.all(index[1:] >= index[:-1]):
        bounds = np.searchsorted(index, np.arange(n_segments + 1), side="left")
        return [slice(int(lo), int(hi)) for lo, hi in zip(bounds[:-1], bounds[1:])]
    return [np.flatnonzero(index == i) for i in range(n_segments)]


def _waypoint_rates(mission: Mission, time_scale: Sequence[float] | None) -> tuple[list[float], list[float]]:
    """Waypoint speeds and angular velocities, divided by c_j = max(k_{j-1}, k_j)."""
    n_seg = len(mission.waypoints) - 1
    if time_scale is None:
        k = [1.0] * n_seg
    else:
        k = [float(x) for x in time_scale]
        if len(k) != n_seg or not all(math.isfinite(x) and x >= 1.0 for x in k):
            raise PlanningError(f"time_scale must be {n_seg} finite factors >= 1, not {list(time_scale)!r}",
                                source=mission.source, field="time_scale",
                                fix="give one factor >= 1 per segment")
    c = [max(k[max(j - 1, 0)], k[min(j, n_seg - 1)]) for j in range(n_seg + 1)]
    speeds = [wp.speed_mps / cj for wp, cj in zip(mission.waypoints, c)]
    omegas = [wp.omega_radps / cj for wp, cj in zip(mission.waypoints, c)]
    return speeds, omegas


def _paths(mission: Mission) -> list[ArcLengthPath]:
    """Every segment's Bezier path with its arc-length table and u(s) interpolant."""
    return build_paths([CubicBezier(control_points((a.x_m, a.y_m), (b.x_m, b.y_m), a.heading_rad,
                                                   b.heading_rad, *mission.segment_d(i)))
                        for i, (a, b) in enumerate(zip(mission.waypoints, mission.waypoints[1:]))])


# Called with the mission, every segment's path and speed law, before any posture is
# planned or any sample allocated: raises PlanningError to refuse the plan.
DurationCheck = Callable[[Mission, Sequence[ArcLengthPath], Sequence[SpeedLaw]], None]


def _speed_law(mission: Mission, i: int, v: list[float], path: ArcLengthPath) -> SpeedLaw:
    try:
        return plan_speed(path.length_m, v[i], v[i + 1])
    except PlanningError as err:
        field_name = f"waypoints[{i + 1 if v[i + 1] >= v[i] else i}].v"
        raise _in_segment(err, mission, i, field_name) from err


def _time_posture(mission: Mission, i: int, w: list[float], speed: SpeedLaw,
                  allow_overshoot: bool) -> PostureProfile:
    a, b = mission.waypoints[i], mission.waypoints[i + 1]
    try:
        return plan_posture(mission.path.posture, speed.duration_s, a.theta_rad, b.theta_rad,
                            w[i], w[i + 1], allow_overshoot=allow_overshoot)
    except PlanningError as err:
        why = (f"; speed law {speed.describe()} with S = {speed.length_m:.4g} m, waypoints[{i}].v = "
               f"{speed.v_s_mps:.4g} m/s and waypoints[{i + 1}].v = {speed.v_g_mps:.4g} m/s")
        raise _in_segment(err, mission, i, "path.posture", why) from err


def _path_postures(mission: Mission, paths: Sequence[ArcLengthPath]) -> list[PathPosture]:
    """theta(s) of every segment (speed "fastest"): omega / v at the waypoints."""
    out = []
    for i, (path, a, b) in enumerate(zip(paths, mission.waypoints, mission.waypoints[1:])):
        try:
            out.append(plan_path_posture(mission.path.posture, path.length_m, a.theta_rad,
                                         b.theta_rad, a.omega_radps, a.speed_mps, b.omega_radps,
                                         b.speed_mps))
        except PlanningError as err:
            raise _in_segment(err, mission, i, "path.posture") from err
    return out


def _segment(mission: Mission, i: int, w: list[float], t0_s: float, s0_m: float,
             path: ArcLengthPath, speed: SpeedLaw, profile: PostureProfile | PathPosture
             ) -> SegmentPlan:
    a, b = mission.waypoints[i], mission.waypoints[i + 1]
    if isinstance(profile, PathPosture):
        peak = _peak_path_omega(profile, speed)
    else:
        peak = profile.peak_omega_radps()
    return SegmentPlan(
        index=i, control_points_m=path.curve.control_points_m, length_m=path.length_m,
        duration_s=speed.duration_s, t0_s=t0_s, s0_m=s0_m, posture=profile.method,
        peak_omega_radps=peak, theta_s_rad=a.theta_rad, theta_g_rad=b.theta_rad,
        omega_s_radps=w[i], omega_g_radps=w[i + 1], path=path, speed=speed, profile=profile)


def _peak_path_omega(profile: PathPosture, speed: SpeedLaw) -> float:
    """max |theta'(s) v| over the segment, on the law's own knots (or a dense grid in t)."""
    t = getattr(speed, "t_knots_s", None)
    if t is None:
        t = np.linspace(0.0, speed.duration_s, 4001)
    s, v = speed.distance_and_speed(t)
    return float(np.max(np.abs(profile.rate_radpm(s) * v)))


def _in_segment(err: PlanningError, mission: Mission, i: int, field_name: str,
                why: str = "") -> PlanningError:
    return PlanningError(f"segment {i} (waypoints[{i}] -> waypoints[{i + 1}]): {err.message}{why}",
                         source=mission.source, field=field_name, fix=err.fix)


def plan_trajectory(mission: Mission, *, time_scale: Sequence[float] | None = None,
                    check_durations: DurationCheck | None = None,
                    allow_posture_overshoot: bool = False) -> Trajectory:
    """Plan the mission: Bezier path, sinusoidal speed law and posture per segment.

    ``time_scale[i] >= 1`` stretches segment i in time on the same path: waypoint j's
    speed and angular velocity are divided by c_j = max(k_{j-1}, k_j) and the segments
    replanned.  Where both ends of a segment share the factor k this is exactly a
    uniform stretch t -> k t of its path and speed law (and of a ``cycloidal`` or
    ``quintic`` posture; the paper's posture is not scale-invariant).  Each segment
    then lasts at least k_i times as long.

    ``check_durations`` sees every segment's path and speed law before any posture is
    planned (a row budget, a minimum duration).  With ``allow_posture_overshoot`` an
    overshooting ``paper`` posture is planned as published and its overshoot recorded on
    the segment's profile (``overshoot_rad``) instead of refused.

    Raises :class:`PlanningError` (naming the segment) for a speed law that overflows, a
    singular, ill-conditioned or overshooting ``paper`` posture, a bad ``time_scale``, or
    whatever ``check_durations`` raises.
    """
    fastest = mission.path.speed == "fastest"
    if fastest and time_scale is not None:
        raise PlanningError('time_scale stretches the paper\'s law; speed = "fastest" is planned '
                            "within the wheel limits already", source=mission.source,
                            field="time_scale", fix='drop time_scale, or set [path] speed = "paper"')
    speeds, omegas = _waypoint_rates(mission, time_scale)
    paths = _paths(mission)
    postures: Sequence[PathPosture | None]
    laws: Sequence[SpeedLaw]
    if fastest:
        postures = _path_postures(mission, paths)
        laws = plan_fastest(mission, paths, postures)
    else:
        postures = [None] * len(paths)
        laws = [_speed_law(mission, i, speeds, path) for i, path in enumerate(paths)]
    if check_durations is not None:
        check_durations(mission, paths, laws)
    segments: list[SegmentPlan] = []
    t0_s = s0_m = 0.0
    for i, (path, law, posture) in enumerate(zip(paths, laws, postures)):
        profile = posture or _time_posture(mission, i, omegas, law, allow_posture_overshoot)
        seg = _segment(mission, i, omegas, t0_s, s0_m, path, law, profile)
        segments.append(seg)
        t0_s, s0_m = t0_s + seg.duration_s, s0_m + seg.length_m
    return Trajectory(segments=tuple(segments), duration_s=t0_s, posture=mission.path.posture)
