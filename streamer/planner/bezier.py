"""Cubic Bezier path of one segment (paper Eq. 3-12) and its arc-length parametrisation.

The control points come from the waypoint headings (Eq. 7-9).  The paper measures
length with a polyline; here the arc length is the integral of the speed |P'(u)|
by adaptive composite Gauss-Legendre quadrature (relative error <= ~1e-12, far
inside the 1e-9 asked for), kept as a lookup table of breakpoints.  The inverse
s -> u is a piecewise polynomial fitted and checked on that table at plan time
(``arcinverse``, arc-length error <= 1e-13 L); Newton (with a bisection fallback)
inside one short, well-resolved interval remains for the slivers next to a cusp.
:func:`build_paths` does a mission's segments in one vectorised pass.  Pure numpy; no I/O.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InternalError
from .arcinverse import ArcLengthInverse, fit_paths
from .quadrature import d1_power, gauss_legendre_m, speed_rows_m, tangent_norm_m

# Per-interval acceptance: |I(whole) - I(halves)| <= _QUAD_TOL * S * width(u).  Summed over
# the intervals (widths add up to 1) the length is good to ~1e-12 relative.
_QUAD_TOL = 1e-12
_MAX_DEPTH = 50          # bisection levels; a true cusp needs ~40 to resolve the kink
_INITIAL_INTERVALS = 16  # also the coarsest spacing of the s -> u lookup table
# Curvature below this many radians of turn per chord length counts as straight: the
# headings of a straight segment given as 180 deg carry sin(pi) ~ 1e-16 of rounding.
_STRAIGHT_TURN_RAD = 1e-12
# Split points closer than this (in u) to each other or to a break are one break; and an
# interval narrower than twice MIN_WIDTH_U is accepted rather than halved, so every table
# interval is at least MIN_WIDTH_U wide (the breaks strictly increase).
SPLIT_MERGE_U = 1e-9
MIN_WIDTH_U = 1e-14


def control_points(start_m: tuple[float, float], goal_m: tuple[float, float],
                   heading_s_rad: float, heading_g_rad: float, d1: float, d2: float) -> np.ndarray:
    """Control points (4x2, m) of Eq. 7-9: lambda_k = D_k x distance along the end headings."""
    p0 = np.asarray(start_m, dtype=float)
    p3 = np.asarray(goal_m, dtype=float)
    distance_m = float(np.hypot(*(p3 - p0)))
    lambda1_m, lambda2_m = d1 * distance_m, d2 * distance_m
    p1 = p0 + lambda1_m * np.array([math.cos(heading_s_rad), math.sin(heading_s_rad)])
    p2 = p3 - lambda2_m * np.array([math.cos(heading_g_rad), math.sin(heading_g_rad)])
    return np.stack([p0, p1, p2, p3])


@dataclass(frozen=True, eq=False)
class CubicBezier:
    """A planar cubic Bezier curve P(u), u in [0, 1]; all methods are vectorised in u."""

    control_points_m: np.ndarray  # (4, 2)

    def point_m(self, u: np.ndarray) -> np.ndarray:
        """P(u) (Eq. 3, Bernstein form: exact at both ends), shape u.shape + (2,)."""
        u = np.asarray(u, dtype=float)[..., None]
        w = 1.0 - u
        p = self.control_points_m
        return w**3 * p[0] + 3.0 * w * w * u * p[1] + 3.0 * w * u * u * p[2] + u**3 * p[3]

    def d1_m(self, u: np.ndarray) -> np.ndarray:
        """dP/du (m per unit u), shape u.shape + (2,)."""
        u = np.asarray(u, dtype=float)[..., None]
        w = 1.0 - u
        q = np.diff(self.control_points_m, axis=0)
        return 3.0 * (w * w * q[0] + 2.0 * w * u * q[1] + u * u * q[2])

    def point_and_d1_m(self, u: np.ndarray, x_out: np.ndarray | None = None,
                       y_out: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(x, y, dx/du, dy/du) in m at 1-D u: the Bernstein forms of :meth:`point_m` and
        :meth:`d1_m` (exact at both ends) one coordinate at a time, sharing the products;
        x and y are written into ``x_out`` / ``y_out`` when given."""
        u = np.asarray(u, dtype=float)
        w = 1.0 - u
        ww, uu, wu = w * w, u * u, w * u
        basis = (ww * w, 3.0 * ww * u, 3.0 * wu * u, uu * u)
        p, q = self.control_points_m, 3.0 * np.diff(self.control_points_m, axis=0)
        x, y = (_combine(basis, p[:, j], out) for j, out in ((0, x_out), (1, y_out)))
        dx, dy = (_combine((ww, 2.0 * wu, uu), q[:, j]) for j in (0, 1))
        return x, y, dx, dy

    def d2_m(self, u: np.ndarray) -> np.ndarray:
        """d2P/du2, shape u.shape + (2,)."""
        u = np.asarray(u, dtype=float)[..., None]
        r = np.diff(self.control_points_m, n=2, axis=0)
        return 6.0 * ((1.0 - u) * r[0] + u * r[1])

    @functools.cached_property
    def d1_power(self) -> tuple[tuple[float, float], ...]:
        """dP/du = a + b u + c u^2 per coordinate: (a, b, c) as ((ax, ay), ...)."""
        return d1_power(self.control_points_m)

    def speed_m(self, u: np.ndarray) -> np.ndarray:
        """|dP/du| (m per unit u), the integrand of the arc length.

        Horner in the power basis, one coordinate at a time and in place: this is the
        innermost work of the arc-length inverse (8 nodes per sample and iteration),
        about 10x faster than the Bernstein form with a norm over a length-2 axis, and
        equal to it within a few ulps.
        """
        (ax, ay), (bx, by), (cx, cy) = self.d1_power
        return tangent_norm_m(np.asarray(u, dtype=float), ax, ay, bx, by, cx, cy)

    def heading_rad(self, u: np.ndarray) -> np.ndarray:
        """Tangent direction (Eq. 11) with atan2, so the quadrant is kept; in (-pi, pi]."""
        d = self.d1_m(u)
        return np.arctan2(d[..., 1], d[..., 0])

    def curvature_per_m(self, u: np.ndarray) -> np.ndarray:
        """Signed curvature (x'y'' - y'x'') / |P'|^3, > 0 turning anticlockwise; 0 on a straight."""
        d, dd = self.d1_m(u), self.d2_m(u)
        cross = d[..., 0] * dd[..., 1] - d[..., 1] * dd[..., 0]
        speed = np.linalg.norm(d, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = np.where(speed > 0.0, cross / np.where(speed > 0.0, speed, 1.0) ** 3, np.inf)
        chord_m = float(np.hypot(*(self.control_points_m[3] - self.control_points_m[0])))
        return np.where(np.abs(kappa) * chord_m <= _STRAIGHT_TURN_RAD, 0.0, kappa)

    def curvature_radius_m(self, u: np.ndarray) -> np.ndarray:
        """Signed radius of curvature (Eq. 12): +inf on a straight, 0 at a true cusp."""
        return radius_from_curvature_m(self.curvature_per_m(u))

    def speed_minima_u(self) -> np.ndarray:
        """Parameters in (0, 1) where |P'|^2 (a quartic) has a stationary point.

        The sign changes of its derivative, a cubic, found by bisection on the cubic's
        monotone pieces in Python floats (IEEE arithmetic only: no LAPACK eigenvalue solver,
        whose last ulps move with the CPU and the BLAS build); a root of even multiplicity,
        where the sign does not change, is no extremum and is not reported.
        """
        q = np.diff(self.control_points_m, axis=0).tolist()
        # P'/3 = a + b u + c u^2 in the power basis, per coordinate
        a = q[0]
        b = [2.0 * (q[1][j] - q[0][j]) for j in (0, 1)]
        c = [q[0][j] - 2.0 * q[1][j] + q[2][j] for j in (0, 1)]

        def dot(p: list[float], r: list[float]) -> float:
            return p[0] * r[0] + p[1] * r[1]

        # d/du |a + b u + c u^2|^2 / 2 = (a + b u + c u^2) . (b + 2 c u), ascending powers
        cubic = (dot(a, b), dot(b, b) + 2.0 * dot(a, c), 3.0 * dot(b, c), 2.0 * dot(c, c))
        return np.array(sign_changes_01(cubic))


def sign_changes_01(coef: tuple[float, ...]) -> list[float]:
    """The points in (0, 1) where the polynomial sum coef[k] u^k (degree <= 3) changes sign,
    ascending, each to the last bit by bisection between its stationary points."""
    def value(u: float) -> float:
        acc = 0.0
        for ck in reversed(coef):
            acc = acc * u + ck
        return acc

    pieces = [0.0, *[r for r in _quadratic_roots(tuple(k * ck for k, ck in enumerate(coef))[1:])
                     if 0.0 < r < 1.0], 1.0]
    roots = []
    for lo, hi in zip(pieces[:-1], pieces[1:]):
        f_lo, f_hi = value(lo), value(hi)
        if f_lo == 0.0 or f_hi == 0.0 or (f_lo < 0.0) == (f_hi < 0.0):
            continue  # no sign change inside (a zero at a piece's end is its neighbour's)
        while True:
            mid = 0.5 * (lo + hi)
            if not lo < mid < hi:
                break
            f_mid = value(mid)
            if f_mid == 0.0:
                lo = hi = mid
                break
            if (f_mid < 0.0) == (f_lo < 0.0):
                lo, f_lo = mid, f_mid
            else:
                hi = mid
        roots.append(0.5 * (lo + hi))
    return [r for r in roots if 0.0 < r < 1.0]


def _quadratic_roots(coef: tuple[float, ...]) -> list[float]:
    """Real roots, ascending, of coef[0] + coef[1] u + coef[2] u^2 (a lower degree when the
    leading coefficients are zero); the cancellation-free form of the formula."""
    c0, c1, c2 = (tuple(coef) + (0.0, 0.0, 0.0))[:3]
    if c2 == 0.0:
        return [] if c1 == 0.0 else [-c0 / c1]
    disc = c1 * c1 - 4.0 * c2 * c0
    if disc < 0.0:
        return []
    big = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))
    roots = [big / c2] + ([c0 / big] if big != 0.0 else [])
    return sorted(roots)


def split_points_u(curve: CubicBezier) -> np.ndarray:
    """The initial breaks of a curve's arc-length table: :data:`_INITIAL_INTERVALS` equal
    intervals, with the speed's stationary points as extra breaks (a cusp's kink must fall on
    one).  A stationary point within :data:`SPLIT_MERGE_U` of an end is dropped, one that near
    an interior equal-spacing break takes its place, and stationary points that near each other
    become one, so that no interval is narrower than that and a few ulps of difference in the
    points (another CPU, another numpy) cannot change the table's structure."""
    edges = np.linspace(0.0, 1.0, _INITIAL_INTERVALS + 1).tolist()
    merged: list[float] = []
    for r in curve.speed_minima_u().tolist():
        if merged and r - merged[-1] <= SPLIT_MERGE_U:
            merged[-1] = 0.5 * (merged[-1] + r)
        else:
            merged.append(r)
    for r in merged:
        k = min(range(len(edges)), key=lambda j: abs(edges[j] - r))
        if abs(edges[k] - r) > SPLIT_MERGE_U:
            edges.append(r)
        elif 0 < k < len(edges) - 1 and 0.0 < r < 1.0:
            edges[k] = r
    return np.array(sorted(edges))


def build_paths(curves: list[CubicBezier], *, inverse: bool = True) -> list[ArcLengthPath]:
    """:meth:`ArcLengthPath.build` for many curves in one vectorised pass per bisection level
    (the same intervals, sums and tables as one curve at a time, bit for bit)."""
    edges = [split_points_u(c) for c in curves]
    owner = np.concatenate([np.full(e.size - 1, j) for j, e in enumerate(edges)])
    a, b = np.concatenate([e[:-1] for e in edges]), np.concatenate([e[1:] for e in edges])
    coef = np.array([np.ravel(c.d1_power) for c in curves])
    first = _gauss_rows_m(coef[owner], a, b)
    bounds = np.cumsum([0] + [e.size - 1 for e in edges])
    scale_m = np.array([float(np.sum(first[lo:hi])) for lo, hi in zip(bounds[:-1], bounds[1:])])
    done: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    for depth in range(_MAX_DEPTH + 1):
        mid, rows = 0.5 * (a + b), coef[owner]
        left, right = _gauss_rows_m(rows, a, mid), _gauss_rows_m(rows, mid, b)
        whole = _gauss_rows_m(rows, a, b)
        ok = np.abs(whole - (left + right)) <= _QUAD_TOL * scale_m[owner] * (b - a)
        # too narrow to halve (the bisections next to a true cusp), or the last level: kept
        # whole, so that no interval is narrower than MIN_WIDTH_U (never of zero width)
        whole_kept = (b - a < 2.0 * MIN_WIDTH_U) | (depth == _MAX_DEPTH)
        halved, split = ok & ~whole_kept, ~ok & ~whole_kept
        done += [(owner[halved], a[halved], left[halved]), (owner[halved], mid[halved], right[halved]),
                 (owner[whole_kept], a[whole_kept], whole[whole_kept])]
        a, b = np.concatenate([a[split], mid[split]]), np.concatenate([mid[split], b[split]])
        owner = np.concatenate([owner[split], owner[split]])
        if a.size == 0:
            break
    owners, starts, pieces = (np.concatenate(x) for x in zip(*done))
    order = np.lexsort((starts, owners))
    cut = np.searchsorted(owners[order], np.arange(len(curves) + 1))
    tables = []
    for j, curve in enumerate(curves):
        rows = order[cut[j]:cut[j + 1]]
        table = ArcLengthPath(curve=curve, u_breaks=np.append(starts[rows], 1.0),
                              s_breaks_m=np.concatenate([[0.0], np.cumsum(pieces[rows])]))
        table.check()
        tables.append(table)
    return with_inverses(tables) if inverse else tables


def _gauss_rows_m(coef_rows: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The Gauss-Legendre rule with each interval's own curve (power coefficients (m, 6))."""
    return gauss_legendre_m(lambda u: speed_rows_m(coef_rows, u), a, b)


def with_inverses(paths: list[ArcLengthPath]) -> list[ArcLengthPath]:
    """The paths with their u(s) interpolants, fitted together in one vectorised pass."""
    inverses = fit_paths([p.u_breaks for p in paths], [p.s_breaks_m for p in paths],
                         np.array([np.ravel(p.curve.d1_power) for p in paths]))
    return [dataclasses.replace(p, inverse=inv) for p, inv in zip(paths, inverses)]


def _combine(basis: tuple[np.ndarray, ...], coef: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """sum_k basis[k] coef[k] (scalar coefficients), with one temporary; into ``out`` if given."""
    out = np.multiply(basis[0], float(coef[0]), out=out)
    tmp = np.empty_like(out)
    for b, c in zip(basis[1:], coef[1:]):
        out += np.multiply(b, float(c), out=tmp)
    return out


def radius_from_curvature_m(kappa_per_m: np.ndarray) -> np.ndarray:
    """Signed radius 1/kappa (m) from a signed curvature (1/m): +inf where kappa is 0."""
    with np.errstate(divide="ignore"):
        return np.where(kappa_per_m == 0.0, np.inf, 1.0 / np.where(kappa_per_m == 0.0, 1.0, kappa_per_m))


def _gauss_legendre_m(curve: CubicBezier, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Integral of |P'| over each [a_k, b_k] with the fixed Gauss-Legendre rule."""
    return gauss_legendre_m(curve.speed_m, a, b)


@dataclass(frozen=True, eq=False)
class ArcLengthPath:
    """A curve with its arc-length table: breakpoints u_k and cumulative lengths s_k."""

    curve: CubicBezier
    u_breaks: np.ndarray   # (n+1,), 0 .. 1
    s_breaks_m: np.ndarray  # (n+1,), 0 .. length
    inverse: ArcLengthInverse | None = field(default=None, repr=False)  # u(s), fitted by build

    @property
    def length_m(self) -> float:
        """Total arc length (m)."""
        return float(self.s_breaks_m[-1])

    def check(self) -> None:
        """The table's own invariants, checked when it is built: u from 0 to 1 with every
        interval at least MIN_WIDTH_U wide, and each interval's arc length between 0 and its
        width times the largest speed |P'| can have (3 x the longest control-polygon leg: the
        derivative's own Bezier hull), with a 1e-9 relative margin for rounding.

        Raises :class:`InternalError` naming the first interval that breaks one.
        """
        u, s = self.u_breaks, self.s_breaks_m
        width_u, piece_m = np.diff(u), np.diff(s)
        legs = np.diff(self.curve.control_points_m, axis=0)
        bound_m = 3.0 * float(np.max(np.hypot(legs[:, 0], legs[:, 1]))) * width_u
        bad = ((width_u < MIN_WIDTH_U) | (piece_m < 0.0)
               | (piece_m > bound_m * (1.0 + 1e-9) + 1e-15 * self.length_m))
        if u[0] != 0.0 or u[-1] != 1.0 or s[0] != 0.0 or bad.any():
            k = int(np.argmax(bad)) if bad.any() else 0
            raise InternalError(
                f"arc-length table of the path with control points {self.curve.control_points_m.tolist()}: "
                f"interval {k} (u {float(u[k])!r} .. {float(u[k + 1])!r}) has "
                f"{float(piece_m[k]):.6g} m of arc length")

    @classmethod
    def build(cls, curve: CubicBezier, *, inverse: bool = True) -> "ArcLengthPath":
        """Tabulate the arc length by adaptive quadrature (see the module docstring) and,
        with ``inverse``, fit the interpolant of u(s) (:func:`with_inverses` does many at once)."""
        return build_paths([curve], inverse=inverse)[0]

    def arc_length_m(self, u: np.ndarray) -> np.ndarray:
        """Arc length from u = 0 to u (vectorised)."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        k = np.clip(np.searchsorted(self.u_breaks, u, side="right") - 1, 0, self.u_breaks.size - 2)
        return self.s_breaks_m[k] + _gauss_legendre_m(self.curve, self.u_breaks[k], u)

    def u_at(self, s_m: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`arc_length_m`: the u whose arc length is s (clipped to [0, L]).

        By the interpolant fitted at build time (arc-length error <= 1e-13 L, see
        ``arcinverse``), with :meth:`newton_u` on the intervals next to a cusp and on a
        path built without the interpolant.
        """
        s = np.clip(np.asarray(s_m, dtype=float).ravel(), 0.0, self.length_m)
        if self.inverse is None:
            return self.newton_u(s).reshape(np.shape(s_m))
        return self.inverse.u_at(s, self.newton_u).reshape(np.shape(s_m))

    def newton_u(self, s_m: np.ndarray) -> np.ndarray:
        """u at arc lengths s (1-D, m, within [0, L]) by iteration on the integral.

        Newton inside the table interval that holds s, falling back to bisection
        whenever a step leaves the bracket (e.g. near a cusp, where |P'| ~ 0).
        Converged when the arc length is within ~1e-12 L of s or the bracket is one ulp.
        """
        s = np.asarray(s_m, dtype=float)
        k = np.clip(np.searchsorted(self.s_breaks_m, s, side="right") - 1, 0, self.u_breaks.size - 2)
        lo, hi = self.u_breaks[k].copy(), self.u_breaks[k + 1].copy()
        base, target = lo.copy(), s - self.s_breaks_m[k]
        width_s = self.s_breaks_m[k + 1] - self.s_breaks_m[k]
        frac = np.divide(target, width_s, out=np.zeros_like(target), where=width_s > 0)
        u = lo + np.clip(frac, 0.0, 1.0) * (hi - lo)
        tol_m = 1e-12 * self.length_m
        active = np.arange(s.size)
        for _ in range(200):
            ua, la, ha = u[active], lo[active], hi[active]
            err = _gauss_legendre_m(self.curve, base[active], ua) - target[active]
            la, ha = np.where(err < 0.0, ua, la), np.where(err > 0.0, ua, ha)
            lo[active], hi[active] = la, ha
            converged = (np.abs(err) <= tol_m) | (ha - la <= 4.0 * np.finfo(float).eps)
            speed = self.curve.speed_m(ua)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = ua - err / speed
            inside = (speed > 0.0) & (step > la) & (step < ha)
            u[active] = np.where(converged, ua, np.where(inside, step, 0.5 * (la + ha)))
            active = active[~converged]
            if active.size == 0:
                break
        return u
