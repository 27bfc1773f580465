"""The inverse s -> u of an arc-length table, precomputed: a piecewise polynomial in s.

Sampling a table asks for u(s) at every row; solving the arc-length integral for it
by Newton costs about 18 evaluations of |P'| per sample.  Here u(s) is interpolated
once per segment, at plan time, by a polynomial of degree :data:`DEGREE` on each
interval, through Chebyshev-Lobatto nodes in u whose arc lengths come from the
same quadrature as :meth:`ArcLengthPath.arc_length_m` (so the interpolant follows
the very function the Newton iteration inverts).  Every interval is checked at the
points halfway between its nodes: the arc-length error |u_fit - u| |P'(u)| must be
<= :data:`TOL_REL` times the length, and the fit there must lie between the nodes on either
side (u(s) increases), else the interval is halved and refitted.  An
interval still failing after :data:`MAX_SPLITS` halvings (only next to a cusp, where
|P'| -> 0 and u(s) has a square-root branch), or narrower than :data:`MIN_SPLIT_U`, is
marked for the Newton fallback.  :func:`fit_paths` fits all a mission's segments
together, :data:`CHUNK` intervals at a time.  Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .quadrature import gauss_legendre_nodewise_m, horner, speed_rows_m

DEGREE = 7          # per interval; 8 coefficients, so 8 gathers + 7 fused steps per sample
TOL_REL = 1e-13     # arc-length error bound / length: 10x inside the Newton tolerance
MAX_SPLITS = 12     # halvings of a table interval before it is left to Newton
CHUNK = 64          # intervals fitted together: few numpy calls, temporaries of ~8 kB
MIN_SPLIT_U = 1e-6  # nor is an interval narrower than this in u halved
# Chebyshev-Lobatto nodes on [0, 1] (both ends included) and the midpoints between them
_NODES01 = 0.5 * (1.0 - np.cos(np.pi * np.arange(DEGREE + 1) / DEGREE))
_CHECK01 = 0.5 * (_NODES01[:-1] + _NODES01[1:])


@dataclass(frozen=True, eq=False)
class ArcLengthInverse:
    """u(s) on m intervals [s_k, s_k+1]: u = sum_j c_jk x^j with x = (s - mid_k) / half_k."""

    s_knots_m: np.ndarray        # (m + 1,) ascending, 0 .. length
    s_mid_m: np.ndarray          # (m,)
    inv_half_per_m: np.ndarray   # (m,) 1 / half-width (0 on a fallback interval)
    coef: np.ndarray             # (DEGREE + 1, m) ascending powers of x
    fallback: np.ndarray         # (m,) bool: Newton instead of the polynomial
    length_m: float

    def u_at(self, s_m: np.ndarray, newton: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """u at arc lengths s (1-D, already clipped to [0, length]); ``newton`` solves the
        fallback intervals' samples exactly.  u(0) = 0 and u(length) = 1 exactly."""
        pick = self._picker(s_m)
        x = s_m - pick(self.s_mid_m)
        x *= pick(self.inv_half_per_m)
        u = horner([pick(c) for c in self.coef], x)
        if self.fallback.any():
            slow = pick(self.fallback)
            if slow.any():
                u[slow] = newton(s_m[slow])
        np.clip(u, 0.0, 1.0, out=u)
        u[s_m >= self.length_m] = 1.0
        u[s_m <= 0.0] = 0.0
        return u


    def _picker(self, s_m: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
        """A function giving each sample its interval's value of a per-interval array.

        Ascending s (a table's rows: s(t) is monotone) is cut into runs, one per interval,
        by m - 1 binary searches, and the values repeated run by run; any other order takes
        one binary search per sample (``searchsorted`` with side right, as the runs do)."""
        last = self.s_mid_m.size - 1
        if s_m.size > 1 and bool(np.all(s_m[1:] >= s_m[:-1])):
            ends = np.searchsorted(s_m, self.s_knots_m[1:-1], side="left")
            counts = np.diff(ends, prepend=0, append=s_m.size)
            return lambda values: np.repeat(values, counts)
        k = np.searchsorted(self.s_knots_m, s_m, side="right")
        k -= 1
        np.clip(k, 0, last, out=k)
        return lambda values: values.take(k)


@dataclass(frozen=True, eq=False)
class _Intervals:
    """Intervals [a, b] in u of several paths, fitted together: ``owner`` says whose, and
    each lies inside the table interval starting at (u_base, s_base) of its path."""

    owner: np.ndarray
    a: np.ndarray
    b: np.ndarray
    u_base: np.ndarray
    s_base_m: np.ndarray

    def subset(self, mask: np.ndarray | slice) -> "_Intervals":
        return _Intervals(self.owner[mask], self.a[mask], self.b[mask], self.u_base[mask],
                          self.s_base_m[mask])

    def halves(self, mask: np.ndarray) -> "_Intervals":
        part = self.subset(mask)
        centre = 0.5 * (part.a + part.b)
        return _Intervals(np.tile(part.owner, 2), np.concatenate([part.a, centre]),
                          np.concatenate([centre, part.b]), np.tile(part.u_base, 2),
                          np.tile(part.s_base_m, 2))


def fit_paths(u_breaks: Sequence[np.ndarray], s_breaks_m: Sequence[np.ndarray],
              speed_coef: np.ndarray) -> list[ArcLengthInverse]:
    """The interpolants of several paths' arc-length tables (breakpoints u_k, cumulative
    lengths s_k; |P'| power coefficients (paths, 6): ax ay bx by cx cy), fitted in one
    vectorised pass per halving (a mission's segments at once: the per-call cost of numpy
    is paid once, not per segment)."""
    lengths = np.array([float(s[-1]) for s in s_breaks_m])
    live = _Intervals(np.concatenate([np.full(u.size - 1, j) for j, u in enumerate(u_breaks)]),
                      *(np.concatenate(parts) for parts in zip(*(
                          (u[:-1], u[1:], u[:-1], s[:-1]) for u, s in zip(u_breaks, s_breaks_m)))))
    parts: list[tuple[np.ndarray, ...]] = []
    for depth in range(MAX_SPLITS + 1):
        s_a, mid, inv_half, coef, valid, ok = _fit_chunked(live, speed_coef, TOL_REL * lengths)
        # a failing sliver (the quadrature's ulp-wide intervals at a speed minimum, its deep
        # bisections at a cusp, no arc length at all) goes to Newton at once: halving cannot help
        final = ok | ~valid | (live.b - live.a <= MIN_SPLIT_U) | (depth == MAX_SPLITS)
        parts.append(tuple(x[final] for x in (live.owner, live.a, s_a, mid, inv_half, coef, ~ok)))
        if final.all():
            break
        live = live.halves(~final)
    owner, u_a, s_a, mid, inv_half, coef, fallback = (np.concatenate(c) for c in zip(*parts))
    order = np.lexsort((u_a, owner))
    bounds = np.searchsorted(owner[order], np.arange(len(u_breaks) + 1))
    out = []
    for j, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        rows = order[lo:hi]
        out.append(ArcLengthInverse(
            s_knots_m=np.append(s_a[rows], lengths[j]), s_mid_m=mid[rows],
            inv_half_per_m=inv_half[rows], coef=np.ascontiguousarray(coef[rows].T),
            fallback=fallback[rows], length_m=float(lengths[j])))
    return out


def _fit_chunked(live: _Intervals, speed_coef: np.ndarray, tol_m: np.ndarray
                 ) -> tuple[np.ndarray, ...]:
    """:func:`_fit_intervals` on at most :data:`CHUNK` intervals at a time (bounded memory)."""
    chunks = []
    for lo in range(0, live.a.size, CHUNK):
        part = live.subset(slice(lo, lo + CHUNK))
        chunks.append(_fit_intervals(part, speed_coef[part.owner], tol_m[part.owner]))
    return tuple(np.concatenate(c) for c in zip(*chunks))


def _arc_length_m(live: _Intervals, speed_coef: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Arc length at u (m, K) inside each interval's table interval: s_base + the fixed
    Gauss-Legendre rule from u_base to u, as ArcLengthPath.arc_length_m computes it
    (a node at a time, so that no (m, K, 8) array is held)."""
    total = gauss_legendre_nodewise_m(lambda x: speed_rows_m(speed_coef, x), live.u_base[:, None], u)
    total += live.s_base_m[:, None]
    return total


def _monomial_fit(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Coefficients (m, d+1), ascending, of the polynomials through (x_mj, u_mj): Newton's
    divided differences, then expanded; O(d^2) steps on (m, d+1) arrays, no linear solve."""
    c = u.copy()
    d = x.shape[1] - 1
    for j in range(1, d + 1):
        c[:, j:] = (c[:, j:] - c[:, j - 1:-1]) / (x[:, j:] - x[:, :-j])
    poly = np.zeros_like(c)
    poly[:, 0] = c[:, d]
    for k in range(d - 1, -1, -1):  # poly <- poly (x - x_k) + c_k
        shifted = np.zeros_like(poly)
        shifted[:, 1:] = poly[:, :-1]
        shifted -= x[:, k:k + 1] * poly
        shifted[:, 0] += c[:, k]
        poly = shifted
    return poly


def _fit_intervals(live: _Intervals, speed_coef: np.ndarray, tol_m: np.ndarray
                   ) -> tuple[np.ndarray, ...]:
    """Fit every interval at once; also say which pass the check."""
    a, b = live.a[:, None], live.b[:, None]
    u_all = np.concatenate([a + (b - a) * _NODES01, a + (b - a) * _CHECK01], axis=1)
    u_all[:, 0], u_all[:, DEGREE] = live.a, live.b
    s_all = _arc_length_m(live, speed_coef, u_all)
    nodes, s_nodes = u_all[:, :DEGREE + 1], s_all[:, :DEGREE + 1]
    s_a, s_b = s_nodes[:, 0], s_nodes[:, -1]
    mid, half = 0.5 * (s_a + s_b), 0.5 * (s_b - s_a)
    valid = half > 0.0
    inv_half = np.where(valid, 1.0 / np.where(valid, half, 1.0), 0.0)
    x_all = (s_all - mid[:, None]) * inv_half[:, None]
    x = x_all[:, :DEGREE + 1]
    valid &= np.all(x[:, 1:] > x[:, :-1], axis=1)  # distinct nodes: a solvable system
    x[~valid] = np.linspace(-1.0, 1.0, DEGREE + 1)  # any distinct nodes: these are not kept
    coef = _monomial_fit(x, nodes)
    u_check = u_all[:, DEGREE + 1:]
    u_fit = horner(list(coef.T[:, :, None]), x_all[:, DEGREE + 1:])
    err_m = np.abs(u_fit - u_check) * speed_rows_m(speed_coef, u_check)
    # monotone: the fit at the check points lies between the nodes around it (u(s) increases)
    between = (u_fit >= nodes[:, :-1]) & (u_fit <= nodes[:, 1:])
    ok = valid & np.all(err_m <= tol_m[:, None], axis=1) & np.all(between, axis=1)
    return s_a, mid, inv_half, coef, valid, ok
