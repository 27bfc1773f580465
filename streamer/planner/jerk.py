"""``max_wheel_jerk``: the fastest profile smoothed by a moving average in time.

The time-optimal profile is bang-bang: the path acceleration steps between its bounds.  A moving
average of width tau (a box filter, as in FIR-filter trajectory generation) turns every step into
a ramp of length tau: with s(t) the rest-to-rest profile and S(t) = integral of s,

    s_f(t) = (S(t) - S(t - tau)) / tau,  v_f(t) = (s(t) - s(t - tau)) / tau,
    a_f(t) = (v(t) - v(t - tau)) / tau,  |da_f/dt| <= (|a(t)| + |a(t - tau)|) / tau,

exact on the profile's knots (constant acceleration between them), the same path, from rest to
rest, tau longer.  The average of feasible motion is not exactly feasible on a curved path (the
wheels see A(s) v at another s), so the result is checked on a 0.25 ms time grid: wheel speeds,
accelerations (finite differences) and jerks (second differences; not across a waypoint, where
the path's curvature, hence the centripetal acceleration, steps: G1 joints) against the limits,
and every interior waypoint's v; then the limits are derated, tau widened or a waypoint's bound
lowered, and the whole planned again (``ROUNDS`` at most).  Each stop (the ends, an interior
v = 0, a cusp) starts a new leg.  Pure numpy; no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from ..mission import Mission
from .topp import MARGIN, Profile, solve
from .wheelpath import WheelModel

ROUNDS = 12
CHECK_S = 2.5e-4    # the time grid of the check
JOINT_GAP = 2       # check samples either side of a waypoint left out of the jerk check


@dataclass(frozen=True, eq=False)
class LegLaw:
    """One rest-to-rest leg of the unsmoothed profile: constant acceleration between knots."""

    t_s: np.ndarray      # (m + 1,) 0 .. duration
    s_m: np.ndarray      # (m + 1,) 0 .. length
    v_mps: np.ndarray    # (m + 1,)
    a_mps2: np.ndarray   # (m,)
    area_ms: np.ndarray  # (m + 1,) integral of s from 0 to t_k

    @classmethod
    def of(cls, t_s: np.ndarray, s_m: np.ndarray, v_mps: np.ndarray, a_mps2: np.ndarray) -> "LegLaw":
        h = np.diff(t_s)
        pieces = h * (s_m[:-1] + h * (v_mps[:-1] / 2.0 + h * a_mps2 / 6.0))
        return cls(t_s, s_m, v_mps, a_mps2, np.concatenate([[0.0], np.cumsum(pieces)]))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def state(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(integral of s, s, v) at any times: at rest at 0 before the leg, at its length after."""
        t = np.asarray(t_s, dtype=float)
        tc = np.clip(t, 0.0, self.duration_s)
        k = np.clip(np.searchsorted(self.t_s, tc, side="right") - 1, 0, self.a_mps2.size - 1)
        h = tc - self.t_s[k]
        a, v0, s0 = self.a_mps2[k], self.v_mps[k], self.s_m[k]
        s = s0 + h * (v0 + 0.5 * a * h)
        v = np.where(t < self.duration_s, v0 + a * h, 0.0)
        area = self.area_ms[k] + h * (s0 + h * (v0 / 2.0 + h * a / 6.0))
        area = area + np.maximum(t - self.duration_s, 0.0) * self.length_m
        return np.where(t > 0.0, area, 0.0), np.where(t > 0.0, s, 0.0), np.where(t > 0.0, v, 0.0)

    def smoothed(self, t_s: np.ndarray, tau_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s_f, v_f, a_f) of the moving average of width tau at times t (0 .. duration + tau)."""
        area1, s1, v1 = self.state(t_s)
        area0, s0, v0 = self.state(np.asarray(t_s) - tau_s)
        s = np.clip((area1 - area0) / tau_s, 0.0, self.length_m)
        return s, np.maximum((s1 - s0) / tau_s, 0.0), (v1 - v0) / tau_s

    def time_at(self, s_m: np.ndarray, tau_s: float) -> np.ndarray:
        """The times the smoothed leg reaches the distances s (bisection: s_f increases)."""
        lo = np.zeros(np.shape(s_m))
        hi = np.full(np.shape(s_m), self.duration_s + tau_s)
        for _ in range(64):
            mid = 0.5 * (lo + hi)
            below = self.smoothed(mid, tau_s)[0] < s_m
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        return hi


@dataclass(frozen=True, eq=False)
class SmoothedSpeed:
    """One segment's part of the smoothed legs (more than one where a cusp inside it stops the
    base); times local to the segment."""

    legs: tuple[LegLaw, ...]   # the pieces' legs, in order
    tau_s: float
    leg_t0_s: np.ndarray       # (p,) leg time at each piece's start
    seg_t0_s: np.ndarray       # (p + 1,) segment time at each piece's start; the duration last
    offset_m: np.ndarray       # (p,) segment distance = leg distance + offset
    length_m: float

    @property
    def name(self) -> str:
        return "fastest"

    @property
    def duration_s(self) -> float:
        return float(self.seg_t0_s[-1])

    @property
    def v_s_mps(self) -> float:
        return float(self.speed_mps(np.array([0.0]))[0])

    @property
    def v_g_mps(self) -> float:
        return float(self.speed_mps(np.array([self.duration_s]))[0])

    def describe(self) -> str:
        """The law in one line: the smoothing, the peak speed and the largest acceleration."""
        t = np.linspace(0.0, self.duration_s, 2001)
        _, v, a = self._states(t)
        return (f"fastest under the wheel limits, jerk-limited by a {self.tau_s * 1e3:.1f} ms moving "
                f"average: peak {float(v.max()):.4f} m/s, |a| <= {float(np.abs(a).max()):.4f} m/s^2")

    def _states(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        s, v, a = np.empty_like(t), np.empty_like(t), np.empty_like(t)
        piece = np.clip(np.searchsorted(self.seg_t0_s, t, side="right") - 1, 0, len(self.legs) - 1)
        for p, leg in enumerate(self.legs):
            pick = piece == p
            lt = self.leg_t0_s[p] + (t[pick] - self.seg_t0_s[p])
            sp, v[pick], a[pick] = leg.smoothed(lt, self.tau_s)
            s[pick] = sp + self.offset_m[p]
        return np.clip(s, 0.0, self.length_m), v, a

    def distance_and_speed(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, v, _ = self._states(t_s)
        return s, v

    def distance_m(self, t_s: np.ndarray) -> np.ndarray:
        return self._states(t_s)[0]

    def speed_mps(self, t_s: np.ndarray) -> np.ndarray:
        return self._states(t_s)[1]

    def accel_mps2(self, t_s: np.ndarray) -> np.ndarray:
        return self._states(t_s)[2]


def _legs(profile: Profile) -> tuple[list[LegLaw], np.ndarray, np.ndarray]:
    """The profile cut at its stops: the legs, and each leg's start in mission distance and the
    mission point it starts at."""
    x, ds = profile.x, profile.ds_m
    v = np.sqrt(x)
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = 2.0 * ds / (v[:-1] + v[1:])
    a = (x[1:] - x[:-1]) / (2.0 * ds)
    s = np.concatenate([[0.0], np.cumsum(ds)])
    stops = np.flatnonzero(x == 0.0)
    stops = stops[np.concatenate([[True], np.diff(stops) > 1])]  # one stop, however many points
    if stops[-1] != x.size - 1:
        stops = np.append(stops, x.size - 1)
    legs = []
    for lo, hi in zip(stops[:-1], stops[1:]):
        t = np.concatenate([[0.0], np.cumsum(dt[lo:hi])])
        legs.append(LegLaw.of(t, s[lo:hi + 1] - s[lo], v[lo:hi + 1], a[lo:hi]))
    return legs, s[stops], s


def _segment_laws(profile: Profile, legs: list[LegLaw], leg_s0: np.ndarray, s: np.ndarray,
                  tau_s: float) -> list[SmoothedSpeed]:
    """Every segment's law: its boundaries found in the smoothed legs."""
    grid = profile.grid
    n_seg = len(grid.first) - 1
    bounds = np.array([s[profile.segment_steps(i).start] for i in range(n_seg)] + [s[-1]])
    ends = np.append(leg_s0, np.inf)
    # each boundary's leg and its time there; a boundary at a stop starts the next leg
    owner = np.clip(np.searchsorted(leg_s0, bounds, side="right") - 1, 0, len(legs) - 1)
    times = np.array([0.0 if b <= leg_s0[k] else legs[k].time_at(np.array([b - leg_s0[k]]), tau_s)[0]
                      for b, k in zip(bounds.tolist(), owner.tolist())])
    times[-1] = legs[-1].duration_s + tau_s
    out = []
    for i in range(n_seg):
        k0, k1 = int(owner[i]), int(owner[i + 1])
        last = k1 if times[i + 1] > 0.0 else k1 - 1   # a boundary at a stop: the leg before ends it
        pieces = list(range(k0, last + 1))
        leg_t0 = np.array([times[i] if k == k0 else 0.0 for k in pieces])
        leg_t1 = np.array([times[i + 1] if k == k1 and times[i + 1] > 0.0 else legs[k].duration_s + tau_s
                           for k in pieces])
        seg_t0 = np.concatenate([[0.0], np.cumsum(leg_t1 - leg_t0)])
        offset = np.array([leg_s0[k] - bounds[i] for k in pieces])
        out.append(SmoothedSpeed(tuple(legs[k] for k in pieces), tau_s, leg_t0, seg_t0, offset,
                                 float(grid.s_m[grid.segment(i)][-1])))
    return out


@dataclass(frozen=True)
class _Check:
    """The smoothed plan against the limits: ratios (> 1: over) and the interior bounds broken."""

    speed: float
    accel: float
    jerk: float
    bounds: dict[int, float]   # waypoint -> its speed there over its v (> 1 only)

    @property
    def ok(self) -> bool:
        return max(self.speed, self.accel, self.jerk) <= 1.0 and not self.bounds


def _check(mission: Mission, model: WheelModel, laws: list[SmoothedSpeed]) -> _Check:
    """Wheel speed, acceleration and jerk on a CHECK_S grid of every segment (not the jerk across
    a waypoint: the path's curvature steps there), and the speed at every interior waypoint."""
    robot = mission.robot
    speed = accel = jerk = 0.0
    for i, law in enumerate(laws):
        t = np.linspace(0.0, law.duration_s, max(3, int(math.ceil(law.duration_s / CHECK_S)) + 1))
        s, v = law.distance_and_speed(t)
        path = model.paths[i]
        owner = np.full(t.size, i)
        a, _, _ = model.coefficients(owner, path.u_at(s), s)
        w = a * v[:, None]
        h = t[1] - t[0]
        speed = max(speed, float(np.abs(w).max()))
        dw = np.diff(w, axis=0) / h
        accel = max(accel, float(np.abs(dw).max()))
        d2w = np.diff(dw, axis=0)[JOINT_GAP:-JOINT_GAP] / h
        if d2w.size:
            jerk = max(jerk, float(np.abs(d2w).max()))
    bounds = {}
    for j, wp in enumerate(mission.waypoints[1:-1], start=1):
        v_here = laws[j].v_s_mps
        if v_here > wp.speed_mps * (1.0 + 1e-9):
            bounds[j] = v_here / wp.speed_mps if wp.speed_mps > 0.0 else math.inf
    head = 1.0 - 0.5 * MARGIN
    assert robot.max_wheel_jerk_radps3 is not None
    return _Check(speed / (robot.max_wheel_speed_radps * head), accel / (robot.max_wheel_accel_radps2 * head),
                  jerk / robot.max_wheel_jerk_radps3, bounds)


def plan_smoothed(mission: Mission, model: WheelModel) -> list[SmoothedSpeed]:
    """The jerk-limited fastest law of every segment (see the module docstring).

    Raises :class:`PlanningError` unless the first and last waypoints are at rest, or when no
    round holds every limit."""
    wps, robot = mission.waypoints, mission.robot
    jmax = robot.max_wheel_jerk_radps3
    assert jmax is not None
    for j in (0, len(wps) - 1):
        if wps[j].speed_mps != 0.0:
            raise PlanningError("max_wheel_jerk smooths a profile from rest to rest, and this "
                                f"waypoint's v is {wps[j].speed_mps:g} m/s", source=mission.source,
                                field=f"waypoints[{j}].v",
                                fix="set v = 0 at the first and last waypoints, or drop [robot] max_wheel_jerk")
    scale, tau = 1.0, 2.0 * robot.max_wheel_accel_radps2 / jmax
    bounds = [wp.speed_mps for wp in wps]
    for _ in range(ROUNDS):
        profile = solve(mission, model, scale, bounds)
        legs, leg_s0, s = _legs(profile)
        laws = _segment_laws(profile, legs, leg_s0, s, tau)
        verdict = _check(mission, model, laws)
        if verdict.ok:
            return laws
        over = max(verdict.speed, verdict.accel)
        if over > 1.0:
            scale /= over * 1.001
        if verdict.jerk > 1.0:
            tau *= verdict.jerk * 1.02
            scale /= verdict.jerk ** (1.0 / 3.0)  # the centripetal jerk grows with v a and v^3
        for j, ratio in verdict.bounds.items():  # the average passes a waypoint faster than its v
            bounds[j] = bounds[j] / min(ratio * 1.002, 2.0) if math.isfinite(ratio) else 0.0
    raise PlanningError(f"found no profile within max_wheel_jerk = {jmax:g} rad/s^3 and the other "
                        f"wheel limits in {ROUNDS} rounds of derating", source=mission.source,
                        field="robot.max_wheel_jerk",
                        fix="raise max_wheel_jerk (the path's tight curves need more), or drop it")
