"""Least-squares polynomials on a window of ticks, in closed form (no LAPACK, no BLAS).

On the uniform grid u = 0 .. L-1 the discrete Chebyshev (Gram) polynomials in v = u - (L-1)/2 ::

    P0 = 1,  P1 = v,  P2 = v^2 - (L^2-1)/12,  P3 = v^3 - v (3L^2-7)/20

are orthogonal, so the least-squares coefficient of each is one projection, ``sum(y P_k) / |P_k|^2``,
with no system to solve.  The sums ``sum(y u^k)`` come from one ``einsum`` with precomputed rows
of u^k (then re-centred in Python: the cancellation costs ~1e-9 LSB), and the fitted values from
one more: a trial length costs a handful of numpy calls.  ``einsum`` without ``optimize`` runs
numpy's own loops, not BLAS.  The same elementwise operations in the same order on every machine: the
fitted pieces do not move by an ulp with the BLAS build (``np.linalg`` and float ``@`` would).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from firmware_protocol.segments import MAX_PIECE_TICKS

_U = np.arange(MAX_PIECE_TICKS + 1, dtype=np.float64)
_POWERS = np.vstack([_U ** 0, _U, _U * _U, _U * _U * _U])  # u^k, exact in float64 (u < 2^15)
_POWERS.setflags(write=False)


class GramFit(NamedTuple):
    """A least-squares fit: Gram coefficients g, the same polynomial as sum b_k v^k, max error."""

    length: int
    g: list[float]
    b: list[float]
    err: float

    def coefficients(self) -> list[float]:
        """a0..a_d in the local tick u."""
        return _uncentred(self.b, (self.length - 1) / 2.0)

    def lower_degree_bounds(self, degree: int) -> list[float]:
        """For d = 0 .. degree: an upper bound of the max error of the degree-d least-squares fit
        (the Gram expansion truncated: the triangle inequality)."""
        n, m = float(self.length), (self.length - 1) / 2.0
        beta = max((3.0 * n * n - 7.0) / 20.0, 0.0)
        peaks = [1.0, m, max(m * m - (n * n - 1.0) / 12.0, (n * n - 1.0) / 12.0),
                 max(abs(m ** 3 - beta * m), 2.0 * (beta / 3.0) ** 1.5)]  # max |P_k| on the grid
        bounds = [self.err] * len(self.g)
        for d in range(len(self.g) - 2, -1, -1):
            bounds[d] = bounds[d + 1] + abs(self.g[d + 1]) * peaks[d + 1]
        return bounds + [self.err] * (degree + 1 - len(self.g))


def gram_fit(y: np.ndarray, degree: int) -> GramFit:
    """The least-squares fit of degree ``min(degree, len(y) - 1)`` to ``y`` (float64)."""
    return GramFit(len(y), *_fit(y, degree))


def fit_window(y: np.ndarray, degree: int) -> tuple[list[float], float]:
    """(a0..a_d in the local tick u, max |p(u) - y(u)|) of the least-squares fit of degree
    ``min(degree, len(y) - 1)`` to ``y`` (float64)."""
    fit = gram_fit(y, degree)
    return fit.coefficients(), fit.err


def fit_pinned(y: np.ndarray, degree: int, at_end: bool) -> tuple[list[float], float]:
    """As :func:`fit_window`, with the polynomial through ``y[0]`` (or ``y[-1]`` when ``at_end``)
    exactly: p = y_pin + sum c_j x^j, x = (u - u_pin) / (L - 1), c by least squares (normal
    equations, Gaussian elimination in Python floats)."""
    length = len(y)
    degree = min(degree, length - 1)
    pin = float(y[-1] if at_end else y[0])
    if degree == 0:
        return [pin], float(np.max(np.abs(y - pin)))
    span = length - 1
    x = _U[:length] / span - (1.0 if at_end else 0.0)
    powers = np.empty((degree, length))
    powers[0] = x
    for j in range(1, degree):
        np.multiply(powers[j - 1], x, out=powers[j])
    matrix = [[float(np.sum(powers[r] * powers[c])) for c in range(degree)] for r in range(degree)]
    rhs = [float(v) for v in np.sum(powers * (y - pin), axis=1)]
    c = _solve(matrix, rhs)
    fitted = np.full(length, c[-1])
    for k in range(degree - 2, -1, -1):
        fitted *= x
        fitted += c[k]
    fitted *= x
    fitted += pin - y
    err = float(np.max(np.abs(fitted)))
    shift = -float(span) if at_end else 0.0  # x = (u + shift) / span
    b = [pin] + [cj / span ** (j + 1) for j, cj in enumerate(c)]
    return _uncentred(b, -shift), err


def window_error(y: np.ndarray, degree: int) -> float:
    """max |p(u) - y(u)| of the least-squares fit (as :func:`fit_window`, without the coefficients)."""
    return _fit(y, degree)[2]


def lower_degree_bounds(y: np.ndarray, degree: int) -> list[float]:
    """:meth:`GramFit.lower_degree_bounds` of the degree-``degree`` fit to ``y``."""
    return gram_fit(y, degree).lower_degree_bounds(degree)


def _fit(y: np.ndarray, degree: int) -> tuple[list[float], list[float], float]:
    """(Gram coefficients g, the same polynomial as sum b_k v^k, max error)."""
    length = len(y)
    degree = min(degree, length - 1)
    powers = _POWERS[:degree + 1, :length]
    raw = np.einsum("kl,l->k", powers, y, optimize=False).tolist()  # sum y u^k (no BLAS)
    mid = (length - 1) / 2.0
    s0, s1, s2, s3 = raw + [0.0] * (3 - degree)
    m2 = mid * mid
    centred = [s0, s1 - mid * s0, s2 - 2.0 * mid * s1 + m2 * s0,
               s3 - 3.0 * mid * s2 + 3.0 * m2 * s1 - m2 * mid * s0]  # sum y v^k
    g = _gram_coefficients(centred, length, degree)
    b = _centred(g, length)
    a = np.array(_uncentred(b, mid))
    residual = np.einsum("k,kl->l", a, powers, optimize=False)
    residual -= y
    return g, b, max(float(np.maximum.reduce(residual)), -float(np.minimum.reduce(residual)))


def _gram_coefficients(sums: list[float], length: int, degree: int) -> list[float]:
    """g_k = sum(y P_k) / |P_k|^2 (k = 0..degree) from the sums of y v^k."""
    n = float(length)
    g = [sums[0] / n, 0.0, 0.0, 0.0]
    alpha, beta = (n * n - 1.0) / 12.0, (3.0 * n * n - 7.0) / 20.0
    if degree >= 1:
        g[1] = sums[1] / (n * (n * n - 1.0) / 12.0)
    if degree >= 2:
        g[2] = (sums[2] - alpha * sums[0]) / (n * (n * n - 1.0) * (n * n - 4.0) / 180.0)
    if degree >= 3:
        g[3] = (sums[3] - beta * sums[1]) / (n * (n * n - 1.0) * (n * n - 4.0) * (n * n - 9.0) / 2800.0)
    return g[:degree + 1]


def _centred(g: list[float], length: int) -> list[float]:
    """b_k with p = sum b_k v^k, from the Gram coefficients g_k (P2, P3 expanded)."""
    n = float(length)
    alpha, beta = (n * n - 1.0) / 12.0, (3.0 * n * n - 7.0) / 20.0
    full = g + [0.0] * (4 - len(g))
    b = [full[0] - alpha * full[2], full[1] - beta * full[3], full[2], full[3]]
    return b[:len(g)]


def _uncentred(b: list[float], mid: float) -> list[float]:
    """sum b_k (u - mid)^k as coefficients of u^j (degree <= 3)."""
    b0, b1, b2, b3 = b + [0.0] * (4 - len(b))
    m2 = mid * mid
    a = [b0 - b1 * mid + b2 * m2 - b3 * m2 * mid, b1 - 2.0 * b2 * mid + 3.0 * b3 * m2,
         b2 - 3.0 * b3 * mid, b3]
    return a[:len(b)]


def _solve(a: list[list[float]], b: list[float]) -> list[float]:
    """a x = b by Gaussian elimination with partial pivoting (a few unknowns)."""
    n = len(b)
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(a[r][col]))
        a[col], a[pivot], b[col], b[pivot] = a[pivot], a[col], b[pivot], b[col]
        for r in range(col + 1, n):
            f = a[r][col] / a[col][col]
            for c in range(col, n):
                a[r][c] -= f * a[col][c]
            b[r] -= f * b[col]
    x = [0.0] * n
    for r in range(n - 1, -1, -1):
        x[r] = (b[r] - sum(a[r][c] * x[c] for c in range(r + 1, n))) / a[r][r]
    return x
