"""The two passes of reachability analysis on a grid, for one unknown per point (x = sdot^2).

Each step k bounds the next value by a few lines in the current one, y_{k+1} <= m_kr y_k + q_kr
(one line per wheel bound), and by a cap c_{k+1}: the forward pass (accelerate hardest) and, with
the lines inverted, the backward pass (brake hardest) are both

    y_{k+1} = max(0, min(c_{k+1}, min_r (m_kr y_k + q_kr))).

This recursion is inherently sequential, so it runs as a Python loop over the steps; to keep that
loop to a few float operations per step, the lower envelope of each step's lines over the range
its input can take is found beforehand (vectorised): almost always two lines, the lowest at each
end of the range; a step where a third line dips below both where they cross keeps all its lines.
Pure Python floats and numpy; no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_ENVELOPE_RTOL = 1e-12


@dataclass(frozen=True)
class Lines:
    """Per step, the bounds y_next <= slope y + intercept (arrays (steps, rows))."""

    slope: np.ndarray
    intercept: np.ndarray

    def inverted(self) -> "Lines":
        """The bounds on y from y_next: y <= (y_next + q) / m for every line with m > 0 (a line
        with m <= 0 bounds nothing from below and is dropped)."""
        m, q = self.slope, self.intercept
        up = m > 0.0
        safe = np.where(up, m, 1.0)
        return Lines(np.where(up, 1.0 / safe, 0.0), np.where(up, q / safe, np.inf))

    def reversed(self) -> "Lines":
        return Lines(self.slope[::-1], self.intercept[::-1])


def _envelope(lines: Lines, top: np.ndarray) -> tuple[list[float], list[float], list[float], list[float], np.ndarray]:
    """Per step the lines lowest at y = 0 and at y = top, and whether others dip below them."""
    m, q = lines.slope, lines.intercept
    steps = np.arange(m.shape[0])
    with np.errstate(invalid="ignore", over="ignore"):
        i0 = np.argmin(q, axis=1)
        i1 = np.argmin(m * top[:, None] + q, axis=1)
        m0, q0, m1, q1 = m[steps, i0], q[steps, i0], m[steps, i1], q[steps, i1]
        two = (i0 != i1) & (m0 != m1) & np.isfinite(q0) & np.isfinite(q1)
        cross = np.where(two, (q1 - q0) / np.where(two, m0 - m1, 1.0), 0.0)
        level = m0 * cross + q0
        below = (m * cross[:, None] + q).min(axis=1) < level - _ENVELOPE_RTOL * np.abs(level)
    full = two & below
    return m0.tolist(), q0.tolist(), m1.tolist(), q1.tolist(), full


def sweep(lines: Lines, caps: np.ndarray, tops: np.ndarray, y0: float) -> list[float]:
    """y_0 = y0 and y_{k+1} as in the module docstring; ``caps[k]`` is c_{k+1} and ``tops[k]``
    bounds y_k (the range the envelope is found over)."""
    m0, q0, m1, q1, full = _envelope(lines, tops)
    many = {int(k): list(zip(lines.slope[k].tolist(), lines.intercept[k].tolist()))
            for k in np.flatnonzero(full)}
    out = [y0]
    y = y0
    for k, (cap, a, b, c, d) in enumerate(zip(caps.tolist(), m0, q0, m1, q1)):
        best = cap
        first = a * y + b
        if first < best:
            best = first
        second = c * y + d
        if second < best:
            best = second
        if k in many:
            for mr, qr in many[k]:
                other = mr * y + qr
                if other < best:
                    best = other
        y = best if best > 0.0 else 0.0
        out.append(y)
    return out
