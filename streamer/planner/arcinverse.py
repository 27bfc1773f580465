"""The inverse s -> u of an arc-length table, precomputed: a piecewise polynomial in s.

Sampling a table asks for u(s) at every row; solving the arc-length integral for it
by Newton costs about 18 evaluations of |P'| per sample.  Here u(s) is interpolated
once per segment, at plan time, by a polynomial of degree :data:`DEGREE` on each
interval, through Chebyshev-Lobatto nodes in u whose arc lengths come from the
same quadrature as :meth:`ArcLengthPath.arc_length_m` (so the interpolant follows
the very function the Newton iteration inverts).  Every interval is checked at the
points halfway between its nodes: the arc-length error |u_fit - u| |P'(u)| must be
<= :data:`TOL_REL` times the length, else the interval is halved and refitted.  An
interval still failing after :data:`MAX_SPLITS` halvings (only next to a cusp, where
|P'| -> 0 and u(s) has a square-root branch) is marked for the Newton fallback.
Pure numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .bezier import ArcLengthPath

DEGREE = 7          # per interval; 8 coefficients, so 8 gathers + 7 fused steps per sample
TOL_REL = 1e-13     # arc-length error bound / length: 10x inside the Newton tolerance
MAX_SPLITS = 12     # halvings of a table interval before it is left to Newton
MIN_SPLIT_U = 1e-6  # nor is an interval narrower than this in u halved
# Chebyshev-Lobatto nodes on [0, 1] (both ends included) and the midpoints between them
_NODES01 = 0.5 * (1.0 - np.cos(np.pi * np.arange(DEGREE + 1) / DEGREE))
_CHECK01 = 0.5 * (_NODES01[:-1] + _NODES01[1:])
_POWERS = np.arange(DEGREE + 1)


@dataclass(frozen=True, eq=False)
class ArcLengthInverse:
    """u(s) on m intervals [s_k, s_k+1]: u = sum_j c_jk x^j with x = (s - mid_k) / half_k."""

    s_knots_m: np.ndarray        # (m + 1,) ascending, 0 .. length
    s_mid_m: np.ndarray          # (m,)
    inv_half_per_m: np.ndarray   # (m,) 1 / half-width (0 on a fallback interval)
    coef: np.ndarray             # (DEGREE + 1, m) ascending powers of x
    fallback: np.ndarray         # (m,) bool: Newton instead of the polynomial
    length_m: float

    @classmethod
    def fit(cls, path: "ArcLengthPath") -> "ArcLengthInverse":
        """Fit and check the interpolant of ``path`` (see the module docstring)."""
        tol_m = TOL_REL * path.length_m
        a, b = path.u_breaks[:-1], path.u_breaks[1:]
        parts: list[tuple[np.ndarray, ...]] = []
        for depth in range(MAX_SPLITS + 1):
            s_a, s_b, mid, inv_half, coef, ok = _fit_intervals(path, a, b, tol_m)
            # a failing sliver (the quadrature's ulp-wide intervals at a speed minimum, or
            # its deep bisections at a cusp) goes to Newton at once: halving cannot help
            final = ok | (b - a <= MIN_SPLIT_U) | (depth == MAX_SPLITS)
            parts.append((a[final], s_a[final], mid[final], inv_half[final], coef[final], ~ok[final]))
            split = ~final
            centre = 0.5 * (a[split] + b[split])
            a, b = np.concatenate([a[split], centre]), np.concatenate([centre, b[split]])
            if a.size == 0:
                break
        u_a, s_a, mid, inv_half, coef, fallback = (np.concatenate(c) for c in zip(*parts))
        order = np.argsort(u_a, kind="stable")
        knots = np.append(s_a[order], path.length_m)
        return cls(s_knots_m=knots, s_mid_m=mid[order], inv_half_per_m=inv_half[order],
                   coef=np.ascontiguousarray(coef[order].T), fallback=fallback[order],
                   length_m=path.length_m)

    def u_at(self, s_m: np.ndarray, newton: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        """u at arc lengths s (1-D, already clipped to [0, length]); ``newton`` solves the
        fallback intervals' samples exactly.  u(0) = 0 and u(length) = 1 exactly."""
        k = np.searchsorted(self.s_knots_m, s_m, side="right")
        k -= 1
        np.clip(k, 0, self.s_mid_m.size - 1, out=k)
        x = s_m - self.s_mid_m.take(k)
        x *= self.inv_half_per_m.take(k)
        u = _horner([c.take(k) for c in self.coef], x)
        if self.fallback.any():
            slow = self.fallback.take(k)
            if slow.any():
                u[slow] = newton(s_m[slow])
        np.clip(u, 0.0, 1.0, out=u)
        u[s_m >= self.length_m] = 1.0
        u[s_m <= 0.0] = 0.0
        return u


def _horner(coef: list[np.ndarray], x: np.ndarray) -> np.ndarray:
    """sum_j coef[j] x^j, in place on a copy of the highest coefficient."""
    u = np.empty(np.shape(x))
    u[...] = coef[-1]
    for c in coef[-2::-1]:
        u *= x
        u += c
    return u


def _fit_intervals(path: "ArcLengthPath", a: np.ndarray, b: np.ndarray, tol_m: float
                   ) -> tuple[np.ndarray, ...]:
    """Fit every interval [a_i, b_i] (in u) at once; also say which pass the check."""
    nodes = a[:, None] + (b - a)[:, None] * _NODES01
    nodes[:, 0], nodes[:, -1] = a, b
    s_nodes = path.arc_length_m(nodes)
    s_a, s_b = s_nodes[:, 0], s_nodes[:, -1]
    mid, half = 0.5 * (s_a + s_b), 0.5 * (s_b - s_a)
    x = s_nodes - mid[:, None]
    valid = half > 0.0
    inv_half = np.where(valid, 1.0 / np.where(valid, half, 1.0), 0.0)
    x *= inv_half[:, None]
    valid &= np.all(np.diff(x, axis=1) > 0.0, axis=1)  # distinct nodes: a solvable system
    vander = x[:, :, None] ** _POWERS
    vander[~valid] = np.eye(DEGREE + 1)
    coef = np.linalg.solve(vander, nodes[:, :, None])[:, :, 0]
    u_check = a[:, None] + (b - a)[:, None] * _CHECK01
    x_check = (path.arc_length_m(u_check) - mid[:, None]) * inv_half[:, None]
    u_fit = _horner(list(coef.T[:, :, None]), x_check)
    with np.errstate(invalid="ignore"):
        err_m = np.abs(u_fit - u_check) * path.curve.speed_m(u_check)
        ok = valid & np.all(err_m <= tol_m, axis=1)
    return s_a, s_b, mid, inv_half, coef, ok

