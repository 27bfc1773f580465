"""The planner's equations again, one sample at a time in plain Python: the baseline of
tools/bench_planner.py.

Same method as ``streamer.planner`` + ``streamer.kinematics`` + ``streamer.table``,
written with ``math`` on floats and no numpy: Bezier control points (paper Eq. 7-9),
the arc-length table by the same adaptive 8-point Gauss-Legendre quadrature, the
sinusoidal speed law (Eq. 19-24), the posture (Eq. 25-34 solved by Gaussian
elimination, or the cycloidal / quintic closed forms), the body frame, the omni /
mecanum inverse kinematics, the int16 payload and the per-segment wheel peaks; per
row the same eight columns a table keeps (x, y, theta, vx, vy, omega, vx_body, vy_body).

The inverse s -> u comes in two methods (``build_scalar(..., method=...)``):

* ``"fit"``: the planner's own method, the piecewise polynomial u(s) of
  ``streamer.planner.arcinverse`` evaluated per sample (find the interval, Horner of
  degree 7; Newton on the intervals the fit leaves to it).  The polynomials are fitted
  once per segment at plan time; the baseline takes the planner's coefficients
  (:func:`attach_fits`) and evaluates them in plain Python.  Against the numpy rows this
  is the vectorisation gain: same algorithm, scalar against numpy.
* ``"newton"``: Newton-with-bisection on the arc-length integral inside one table
  interval, per sample (the planner's fallback, and what it did before the fit).
  Against ``"fit"`` this is the algorithm gain, both scalar.

Only constants come from numpy (the Gauss-Legendre nodes, the robot's inverse matrix
and, for ``"fit"``, the fitted coefficients), so both sides integrate with the same rule.  The paper posture's overshoot
check is left out (a plan-time validation, not an equation of the table), so the
numpy side does a little more work than this baseline.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from streamer.kinematics import Kinematics
from streamer.mission import Mission

_NODES_AND_WEIGHTS = tuple(zip(*(map(float, a) for a in np.polynomial.legendre.leggauss(8))))
_QUAD_TOL, _MAX_DEPTH, _INITIAL_INTERVALS = 1e-12, 50, 16
_EPS = 2.220446049250313e-16
COLUMNS = ("x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "omega_radps", "vx_body_mps",
           "vy_body_mps")  # the columns a SetpointTable keeps, as build_table samples them
METHODS = ("fit", "newton")


@dataclass
class ScalarFit:
    """One segment's fitted u(s) as plain floats: interval k covers [s_knots[k], s_knots[k+1]],
    u = sum_j coef[k][j] x^j with x = (s - mid[k]) * inv_half[k], or Newton if fallback[k]."""

    s_knots: list[float]
    mid: list[float]
    inv_half: list[float]
    coef: list[list[float]]
    fallback: list[bool]


@dataclass
class ScalarSegment:
    """One planned segment as plain floats (local time 0 at its start)."""

    cp: list[tuple[float, float]]
    u_breaks: list[float]
    s_breaks: list[float]
    length_m: float
    t0_s: float
    s0_m: float
    duration_s: float
    v_lo: float
    v_hi: float
    accel_amp: float
    phi: float
    mean_speed: float
    trig: float
    w: float
    poly: list[float]
    fit: ScalarFit | None = None


def _d1(cp: list[tuple[float, float]], u: float) -> tuple[float, float]:
    w = 1.0 - u
    (x0, y0), (x1, y1), (x2, y2), (x3, y3) = cp
    a, b, c = w * w, 2.0 * w * u, u * u
    return (3.0 * (a * (x1 - x0) + b * (x2 - x1) + c * (x3 - x2)),
            3.0 * (a * (y1 - y0) + b * (y2 - y1) + c * (y3 - y2)))


def _speed(cp: list[tuple[float, float]], u: float) -> float:
    dx, dy = _d1(cp, u)
    return math.sqrt(dx * dx + dy * dy)


def _gauss(cp: list[tuple[float, float]], a: float, b: float) -> float:
    half, mid = 0.5 * (b - a), 0.5 * (a + b)
    return half * sum(wt * _speed(cp, mid + half * x) for x, wt in _NODES_AND_WEIGHTS)


def _speed_minima(cp: list[tuple[float, float]]) -> list[float]:
    """Roots in (0, 1) of d/du |P'|^2 / 2 (the same cubic as the planner), by bisection."""
    q = [(cp[i + 1][0] - cp[i][0], cp[i + 1][1] - cp[i][1]) for i in range(3)]
    a, b = q[0], (2.0 * (q[1][0] - q[0][0]), 2.0 * (q[1][1] - q[0][1]))
    c = (q[0][0] - 2.0 * q[1][0] + q[2][0], q[0][1] - 2.0 * q[1][1] + q[2][1])

    def dot(p: tuple[float, float], r: tuple[float, float]) -> float:
        return p[0] * r[0] + p[1] * r[1]

    k = (2.0 * dot(c, c), 3.0 * dot(b, c), dot(b, b) + 2.0 * dot(a, c), dot(a, b))

    def f(u: float) -> float:
        return ((k[0] * u + k[1]) * u + k[2]) * u + k[3]

    grid = [i / 1024 for i in range(1025)]
    roots = []
    for lo, hi in zip(grid, grid[1:]):
        if f(lo) == 0.0 and 0.0 < lo:
            roots.append(lo)
        elif f(lo) * f(hi) < 0.0:
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if f(lo) * f(mid) > 0.0 else (lo, mid)
            roots.append(0.5 * (lo + hi))
    return roots


def _arc_table(cp: list[tuple[float, float]]) -> tuple[list[float], list[float]]:
    """Breakpoints u_k and cumulative lengths s_k, adaptive quadrature as in the planner."""
    edges = sorted({i / _INITIAL_INTERVALS for i in range(_INITIAL_INTERVALS + 1)} | set(_speed_minima(cp)))
    scale = sum(_gauss(cp, a, b) for a, b in zip(edges, edges[1:]))
    pieces: list[tuple[float, float]] = []

    def refine(a: float, b: float, depth: int) -> None:
        mid = 0.5 * (a + b)
        left, right = _gauss(cp, a, mid), _gauss(cp, mid, b)
        if abs(_gauss(cp, a, b) - (left + right)) <= _QUAD_TOL * scale * (b - a) or depth == _MAX_DEPTH:
            pieces.extend(((a, left), (mid, right)))
        else:
            refine(a, mid, depth + 1)
            refine(mid, b, depth + 1)

    for a, b in zip(edges, edges[1:]):
        refine(a, b, 0)
    pieces.sort()
    s_breaks = [0.0]
    for _, length in pieces:
        s_breaks.append(s_breaks[-1] + length)
    return [a for a, _ in pieces] + [1.0], s_breaks


def _solve(a: list[list[float]], rhs: list[float]) -> list[float]:
    """Gaussian elimination with partial pivoting (the 5x5 system of Eq. 33)."""
    n = len(rhs)
    m = [row[:] + [r] for row, r in zip(a, rhs)]
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(m[r][col]))
        m[col], m[pivot] = m[pivot], m[col]
        for r in range(col + 1, n):
            f = m[r][col] / m[col][col]
            m[r] = [x - f * y for x, y in zip(m[r], m[col])]
    out = [0.0] * n
    for r in range(n - 1, -1, -1):
        out[r] = (m[r][n] - sum(m[r][c] * out[c] for c in range(r + 1, n))) / m[r][r]
    return out


def _posture(method: str, t: float, th_s: float, th_g: float, w_s: float,
             w_g: float) -> tuple[float, float, list[float]]:
    """(trig, w, ascending poly) with theta(t) = trig sin(w t) + poly(t), as the planner stores it."""
    if method == "paper":
        s, c = math.sin(t), math.cos(t)
        a = [[s, t**2, t, 0.0, 0.0], [-1.0, 0.0, 0.0, 1.0, 0.0], [-c, t**3 / 3.0, t**2 / 2.0, 1.0, 0.0],
             [0.0, 0.0, 0.0, 0.0, 1.0], [-s, t**4 / 12.0, t**3 / 6.0, t, 1.0]]
        m, n, cc, e, f = _solve(a, [0.0, w_s, w_g, th_s, th_g])
        return -m, 1.0, [f, e, 0.0, cc / 6.0, n / 12.0]
    if method == "cycloidal":
        w = 2.0 * math.pi / t
        n = -6.0 * (w_g - w_s) / t**3
        m = w * (th_g - th_s - 0.5 * (w_s + w_g) * t) / t
        return -m / w**2, w, [th_s, w_s + m / w, 0.0, -n * t / 6.0, n / 12.0]
    h, g = th_g - th_s - w_s * t, (w_g - w_s) * t
    c = (th_s, w_s * t, 0.0, 10.0 * h - 4.0 * g, -15.0 * h + 7.0 * g, 6.0 * h - 3.0 * g)
    return 0.0, 0.0, [ck / t**k for k, ck in enumerate(c)]


def plan_segments(mission: Mission) -> list[ScalarSegment]:
    """Every segment of ``mission`` (no time_scale), in plain floats."""
    out, t0, s0 = [], 0.0, 0.0
    wps = mission.waypoints
    for i in range(len(wps) - 1):
        a, b = wps[i], wps[i + 1]
        d1, d2 = mission.segment_d(i)
        dist = math.hypot(b.x_m - a.x_m, b.y_m - a.y_m)
        cp = [(a.x_m, a.y_m),
              (a.x_m + d1 * dist * math.cos(a.heading_rad), a.y_m + d1 * dist * math.sin(a.heading_rad)),
              (b.x_m - d2 * dist * math.cos(b.heading_rad), b.y_m - d2 * dist * math.sin(b.heading_rad)),
              (b.x_m, b.y_m)]
        u_breaks, s_breaks = _arc_table(cp)
        length, vs, vg = s_breaks[-1], a.speed_mps, b.speed_mps
        dur = 2.0 * length / (vs + vg)
        trig, w, poly = _posture(mission.path.posture, dur, a.theta_rad, b.theta_rad,
                                 a.omega_radps, b.omega_radps)
        out.append(ScalarSegment(cp, u_breaks, s_breaks, length, t0, s0, dur, min(vs, vg), max(vs, vg),
                                 math.pi * (vg**2 - vs**2) / (4.0 * length), math.pi / dur,
                                 0.5 * (vs + vg), trig, w, poly))
        t0, s0 = t0 + dur, s0 + length
    return out


def _u_at(seg: ScalarSegment, s: float) -> float:
    s = min(max(s, 0.0), seg.length_m)
    ub, sb, cp = seg.u_breaks, seg.s_breaks, seg.cp
    k = min(max(bisect.bisect_right(sb, s) - 1, 0), len(ub) - 2)
    lo, hi = ub[k], ub[k + 1]
    base, target, width = lo, s - sb[k], sb[k + 1] - sb[k]
    frac = target / width if width > 0.0 else 0.0
    u = lo + min(max(frac, 0.0), 1.0) * (hi - lo)
    tol = 1e-12 * seg.length_m
    for _ in range(200):
        err = _gauss(cp, base, u) - target
        if err < 0.0:
            lo = u
        elif err > 0.0:
            hi = u
        if abs(err) <= tol or hi - lo <= 4.0 * _EPS:
            return u
        speed = _speed(cp, u)
        step = u - err / speed if speed > 0.0 else math.nan
        u = step if speed > 0.0 and lo < step < hi else 0.5 * (lo + hi)
    return u


def attach_fits(segments: list[ScalarSegment], trajectory: Any) -> None:
    """Give each segment the planner's fitted u(s) (``trajectory``: the numpy plan of the
    same mission), converted to Python floats once."""
    for seg, plan in zip(segments, trajectory.segments):
        inv = plan.path.inverse
        seg.fit = ScalarFit(s_knots=inv.s_knots_m.tolist(), mid=inv.s_mid_m.tolist(),
                            inv_half=inv.inv_half_per_m.tolist(), coef=inv.coef.T.tolist(),
                            fallback=inv.fallback.tolist())


def _u_fitted(seg: ScalarSegment, s: float) -> float:
    """u(s) by the fitted polynomial of the interval holding s (as ``ArcLengthInverse.u_at``)."""
    fit = seg.fit
    assert fit is not None, "attach_fits() first"
    s = min(max(s, 0.0), seg.length_m)
    if s >= seg.length_m:
        return 1.0
    if s <= 0.0:
        return 0.0
    k = min(max(bisect.bisect_right(fit.s_knots, s) - 1, 0), len(fit.mid) - 1)
    if fit.fallback[k]:
        return _u_at(seg, s)
    x = (s - fit.mid[k]) * fit.inv_half[k]
    c = fit.coef[k]
    u = c[-1]
    for j in range(len(c) - 2, -1, -1):
        u = u * x + c[j]
    return min(max(u, 0.0), 1.0)


def _polyval(t: float, c: list[float]) -> float:
    acc = 0.0
    for coef in reversed(c):
        acc = acc * t + coef
    return acc


def _polyder(c: list[float]) -> list[float]:
    return [k * ck for k, ck in enumerate(c)][1:] or [0.0]


def sample_row(segments: list[ScalarSegment], t0s: list[float], duration_s: float,
               t: float, method: str = "fit") -> dict[str, float]:
    """The table's columns (:data:`COLUMNS`) at time t (s), world and body frame, with u(s)
    by ``method`` ("fit" or "newton")."""
    tc = min(max(t, 0.0), duration_s)
    seg = segments[min(max(bisect.bisect_right(t0s, tc) - 1, 0), len(segments) - 1)]
    tau = min(max(tc - seg.t0_s, 0.0), seg.duration_s)
    sin_pt, cos_pt = math.sin(seg.phi * tau), math.cos(seg.phi * tau)
    s_local = min(max(seg.mean_speed * tau - seg.accel_amp / seg.phi**2 * sin_pt, 0.0), seg.length_m)
    u = _u_fitted(seg, s_local) if method == "fit" else _u_at(seg, s_local)
    cp, w = seg.cp, 1.0 - u
    px = w**3 * cp[0][0] + 3.0 * w * w * u * cp[1][0] + 3.0 * w * u * u * cp[2][0] + u**3 * cp[3][0]
    py = w**3 * cp[0][1] + 3.0 * w * w * u * cp[1][1] + 3.0 * w * u * u * cp[2][1] + u**3 * cp[3][1]
    dx, dy = _d1(cp, u)
    norm = math.sqrt(dx * dx + dy * dy)
    tx, ty = (dx / norm, dy / norm) if norm > 0.0 else (dx, dy)
    speed = min(max(seg.mean_speed - seg.accel_amp / seg.phi * cos_pt, seg.v_lo), seg.v_hi)
    sin_w, cos_w = math.sin(seg.w * tau), math.cos(seg.w * tau)
    theta = seg.trig * sin_w + _polyval(tau, seg.poly)
    omega = seg.trig * seg.w * cos_w + _polyval(tau, _polyder(seg.poly))
    vx, vy = speed * tx, speed * ty
    c, s = math.cos(theta), math.sin(theta)
    return {"x_m": px, "y_m": py, "theta_rad": theta, "vx_mps": vx, "vy_mps": vy, "omega_radps": omega,
            "vx_body_mps": c * vx + s * vy, "vy_body_mps": -s * vx + c * vy}


@dataclass
class ScalarTable:
    """What the baseline produces: columns, wheel speeds, payload and per-segment peaks."""

    columns: dict[str, list[float]]
    wheel_radps: list[list[float]]
    payload_lsb: list[list[int]]
    segment: list[int]
    peaks: list[tuple[float, float]]  # per segment: (max |wheel rad/s|, max |wheel rad/s^2|)


def build_scalar(mission: Mission, rate_hz: float, rows: int,
                 segments: list[ScalarSegment] | None = None, method: str = "newton") -> ScalarTable:
    """Plan (unless ``segments`` are given), sample the first ``rows`` rows at ``rate_hz``
    with u(s) by ``method`` (``"fit"`` needs :func:`attach_fits`), inverse kinematics,
    payload and wheel peaks."""
    if method not in METHODS:
        raise ValueError(f"method {method!r}; expected one of {METHODS}")
    segments = plan_segments(mission) if segments is None else segments
    t0s = [seg.t0_s for seg in segments]
    duration = segments[-1].t0_s + segments[-1].duration_s
    matrix = [[float(v) for v in row] for row in Kinematics.from_robot(mission.robot).inverse_matrix]
    robot = mission.robot
    to_lsb = [robot.gear_ratio * d / mission.stream.scale_radps_per_lsb for d in robot.directions]
    cols: dict[str, list[float]] = {name: [] for name in COLUMNS}
    wheels, payload, seg_index = [], [], []
    for k in range(rows):
        row = sample_row(segments, t0s, duration, k / rate_hz, method)
        for name in COLUMNS:
            cols[name].append(row[name])
        vxb, vyb, om = row["vx_body_mps"], row["vy_body_mps"], row["omega_radps"]
        wheel = [m0 * vxb + m1 * vyb + m2 * om for m0, m1, m2 in matrix]
        wheels.append(wheel)
        payload.append([int(round(w * f)) for w, f in zip(wheel, to_lsb)])
        seg_index.append(min(max(bisect.bisect_right(t0s, min(k / rate_hz, duration)) - 1, 0),
                             len(segments) - 1))
    return ScalarTable(cols, wheels, payload, seg_index, _peaks(wheels, seg_index, rate_hz, len(segments)))


def _peaks(wheels: list[list[float]], seg_index: list[int], rate_hz: float,
           n_segments: int) -> list[tuple[float, float]]:
    """Per-segment peak |wheel speed| and |finite-difference acceleration| (as np.gradient)."""
    peaks = [[0.0, 0.0] for _ in range(n_segments)]
    n, dt = len(wheels), 1.0 / rate_hz
    for k in range(n):
        lo, hi = max(k - 1, 0), min(k + 1, n - 1)
        span = (hi - lo) * dt
        p = peaks[seg_index[k]]
        for j, w in enumerate(wheels[k]):
            accel = (wheels[hi][j] - wheels[lo][j]) / span if span > 0 else 0.0
            p[0], p[1] = max(p[0], abs(w)), max(p[1], abs(accel))
    return [(a, b) for a, b in peaks]


def compare(scalar: ScalarTable, samples: Any, wheel_radps: np.ndarray, payload: np.ndarray,
            rows: list[int]) -> float:
    """Largest relative difference over ``rows`` between the baseline and the numpy result.

    Raises AssertionError if any payload value differs (the wire must be bit-identical).
    """
    worst = 0.0
    for name in COLUMNS:
        ours = np.asarray(getattr(samples, name))
        for k in rows:
            a, b = scalar.columns[name][k], float(ours[k])
            if math.isinf(a) or math.isinf(b):
                assert a == b, (name, k, a, b)
                continue
            worst = max(worst, abs(a - b) / max(1.0, abs(b)))
    for k in rows:
        for j, w in enumerate(scalar.wheel_radps[k]):
            worst = max(worst, abs(w - float(wheel_radps[k, j])) / max(1.0, abs(float(wheel_radps[k, j]))))
        assert scalar.payload_lsb[k] == [int(v) for v in payload[k]], (k, scalar.payload_lsb[k], payload[k])
    return worst
