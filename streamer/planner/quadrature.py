"""Arc-length arithmetic shared by the Bezier path and its inverse: Horner, |P'(u)|, Gauss-Legendre.

One Horner (:func:`horner`, in place, the operations of ``numpy.polynomial.polynomial.polyval``
in its order), the speed |P'(u)| of a cubic from its power-basis derivative
(:func:`d1_power`, :func:`tangent_norm_m`, :func:`speed_rows_m`), and the fixed
8-point Gauss-Legendre rule (exact for degree 15) on many intervals at once
(:func:`gauss_legendre_m`, or node by node without the stacked temporary:
:func:`gauss_legendre_nodewise_m`).  Pure numpy; no I/O.
"""

from __future__ import annotations

from typing import Callable, Sequence, Union

import numpy as np

# The 8-point Gauss-Legendre rule, ascending nodes (Abramowitz & Stegun, Table 25.4), written
# out: numpy's leggauss finds them with LAPACK's eigenvalue solver, whose last ulps depend on
# the CPU and the BLAS build, and the arc-length table must not.
_HALF_RULE = ((0.1834346424956498049394761, 0.3626837833783619829651504),
              (0.5255324099163289858177390, 0.3137066458778872873379622),
              (0.7966664774136267395915539, 0.2223810344533744705443560),
              (0.9602898564975362316835609, 0.1012285362903762591525314))
GL_NODES = np.array([-x for x, _ in reversed(_HALF_RULE)] + [x for x, _ in _HALF_RULE])
GL_WEIGHTS = np.array([w for _, w in reversed(_HALF_RULE)] + [w for _, w in _HALF_RULE])
_WEIGHTS = GL_WEIGHTS.tolist()

Coef = Union[np.ndarray, float]  # a power-basis coefficient: scalar or broadcasting array
SpeedFn = Callable[[np.ndarray], np.ndarray]


def horner(coef: Sequence[Coef], x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """sum_k coef[k] x^k (ascending powers), in place (in ``out`` if given).

    The coefficients may be scalars or arrays broadcasting against ``x``.
    """
    if len(coef) == 1:
        acc = np.empty(np.broadcast_shapes(np.shape(x), np.shape(coef[0]))) if out is None else out
        acc[...] = coef[0]
        return acc
    acc = np.multiply(x, coef[-1], out=out)
    acc += coef[-2]
    for c in coef[-3::-1]:
        acc *= x
        acc += c
    return acc


def d1_power(control_points_m: np.ndarray) -> tuple[tuple[float, float], ...]:
    """dP/du = a + b u + c u^2 per coordinate of a cubic Bezier: (a, b, c) as ((ax, ay), ...)."""
    q = np.diff(control_points_m, axis=0)
    a, b, c = 3.0 * q[0], 6.0 * (q[1] - q[0]), 3.0 * (q[0] - 2.0 * q[1] + q[2])
    return tuple((float(v[0]), float(v[1])) for v in (a, b, c))


def tangent_norm_m(u: np.ndarray, ax: Coef, ay: Coef, bx: Coef, by: Coef, cx: Coef,
                   cy: Coef) -> np.ndarray:
    """|P'(u)| for P'(u) = a + b u + c u^2 (power basis, per coordinate): Horner in place.

    The innermost work of the arc length and its inverse; the coefficients may be
    scalars or arrays broadcasting against ``u``.
    """
    dx = horner((ax, bx, cx), u)
    dy = horner((ay, by, cy), u)
    dx *= dx
    dy *= dy
    dx += dy
    return np.sqrt(dx, out=dx) if isinstance(dx, np.ndarray) else np.sqrt(dx)


def speed_rows_m(speed_coef: np.ndarray, u: np.ndarray) -> np.ndarray:
    """|P'(u)| with per-row power coefficients (m, 6: ax ay bx by cx cy), u (m, ...)."""
    shape = (-1,) + (1,) * (u.ndim - 1)
    ax, ay, bx, by, cx, cy = (speed_coef[:, j].reshape(shape) for j in range(6))
    return tangent_norm_m(u, ax, ay, bx, by, cx, cy)


def gauss_legendre_m(speed: SpeedFn, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Integral of ``speed`` over each [a_k, b_k] by the fixed rule, the nodes on a last axis."""
    half = 0.5 * (b - a)
    u = (0.5 * (a + b))[..., None] + half[..., None] * GL_NODES
    values = speed(u)
    # the weighted sum node by node, in a fixed order: a matrix product would go to BLAS,
    # whose kernels (chosen per CPU) sum in another order and move the last ulps
    total = values[..., 0] * _WEIGHTS[0]
    for j in range(1, GL_NODES.size):
        total += values[..., j] * _WEIGHTS[j]
    return half * total


def gauss_legendre_nodewise_m(speed: SpeedFn, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The same rule a node at a time: no (..., 8) temporary, for large grids of intervals."""
    half = 0.5 * (b - a)
    centre = 0.5 * (a + b)
    total = np.zeros(np.broadcast_shapes(np.shape(a), np.shape(b)))
    for node, weight in zip(GL_NODES.tolist(), GL_WEIGHTS.tolist()):
        value = speed(centre + half * node)
        value *= weight
        total += value
    total *= half
    return total
