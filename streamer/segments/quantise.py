"""A real polynomial on a piece's ticks -> the firmware's fixed-point :class:`Piece`.

The value at local tick u is ``p(u) = a0 + a1 u + a2 u^2 + a3 u^3`` (LSB).  Horner's partial values
``H3 = a3``, ``H_{j-1}(u) = a_{j-1} + u H_j(u)`` are held as integers ``h_j ~ H_j(u) 2^S_j`` with
``S_0 = OUT_SHIFT`` and ``S_j = S_{j-1} + k_j``; the coefficients are ``C_j = round(a_j 2^S_j)`` (C_0
also carries the 2^(S_0 - 1) that makes the final floor shift a rounding).  Each S_j is the largest
that keeps ``|h_j|`` and ``|h_j u|`` below 2^30 over the piece (half the int32 range: the float bound
never has to be trusted), so every coefficient keeps as many bits as the 32-bit arithmetic allows.
Whether the result overflows or misses the table is then decided exactly, by
:func:`firmware_protocol.segments.piece_values` (the caller's job).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from firmware_protocol.segments import MAX_SHIFT, OUT_SHIFT, Piece

HEADROOM_LOG2 = 30  # |h_j|, |h_j * u| < 2**30 by the float bound


def quantise(coeffs_u: Sequence[float], length: int) -> Piece | None:
    """The fixed-point piece of the local-tick polynomial ``coeffs_u`` (a0, a1, ...) over
    ``length`` ticks, or None when no choice of shifts keeps it inside the headroom."""
    degree = len(coeffs_u) - 1
    caps = _shift_caps(coeffs_u, length)
    scales = [OUT_SHIFT] * (degree + 1)
    for j in range(degree, 0, -1):  # top down: S_j <= cap_j and S_j <= S_{j+1}
        scales[j] = caps[j] if j == degree else min(caps[j], scales[j + 1])
    if degree and scales[1] < OUT_SHIFT:
        return None
    for j in range(1, degree + 1):  # bottom up: each shift 0..31
        scales[j] = min(scales[j], scales[j - 1] + MAX_SHIFT)
    coeffs = [round(a * 2.0 ** s) for a, s in zip(coeffs_u, scales)]
    coeffs[0] += 1 << (OUT_SHIFT - 1)
    if not all(abs(c) < 1 << 31 for c in coeffs):
        return None
    shifts = tuple(scales[j] - scales[j - 1] for j in range(1, degree + 1))
    return Piece(length, tuple(int(c) for c in coeffs), shifts)


def _shift_caps(coeffs_u: Sequence[float], length: int) -> list[int]:
    """cap_j: the largest S_j with max_u max(|H_j(u)|, |H_j(u) u|) * 2^S_j < 2^HEADROOM_LOG2.

    Over the integer ticks that max is ``max(|a_j|, max |u H_j(u)|)`` (u >= 1 makes the product the
    larger), bounded here by the max of the polynomial u H_j(u) over the real interval [0, L-1]."""
    degree = len(coeffs_u) - 1
    caps = [OUT_SHIFT] * (degree + 1)
    for j in range(1, degree + 1):
        product = [0.0, *coeffs_u[j:]]  # u H_j(u) = a_j u + a_(j+1) u^2 + ...
        caps[j] = _cap(max(abs(float(coeffs_u[j])), _abs_max(product, float(length - 1))))
    return caps


def _abs_max(coeffs: Sequence[float], hi: float) -> float:
    """max |sum c_k u^k| for u in [0, hi] (degree <= 3): the ends and the real critical points."""
    c0, c1, c2, c3 = (list(coeffs) + [0.0, 0.0, 0.0])[:4]
    points = [0.0, hi]
    if c3 != 0.0:  # p' = c1 + 2 c2 u + 3 c3 u^2
        disc = 4.0 * c2 * c2 - 12.0 * c3 * c1
        if disc >= 0.0:
            root = math.sqrt(disc)
            points += [(-2.0 * c2 + root) / (6.0 * c3), (-2.0 * c2 - root) / (6.0 * c3)]
    elif c2 != 0.0:
        points.append(-c1 / (2.0 * c2))
    best = 0.0
    for u in points:
        if 0.0 <= u <= hi:
            best = max(best, abs(((c3 * u + c2) * u + c1) * u + c0))
    return best * (1.0 + 1e-9)


def _cap(bound: float) -> int:
    if bound == 0.0 or not math.isfinite(bound):
        return 10_000 if bound == 0.0 else -10_000  # a zero coefficient takes any scale
    mantissa, exponent = math.frexp(bound)  # bound = m 2^e, 0.5 <= m < 1: bound < 2^e
    return HEADROOM_LOG2 - exponent
