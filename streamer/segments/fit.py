"""The greedy fitter: a table's int16 payload -> per-wheel fixed-point pieces within 1 LSB.

For each wheel, from its first tick on, the fitter takes the longest cubic whose least-squares fit
stays within :data:`FIT_TOLERANCE_LSB` of the payload (found by growing and bisecting the length
from the previous piece's, to within 1/16), stored at the lowest degree that fits the same ticks
(a flat stretch costs 8 bytes, not 20), and makes it fixed point (:mod:`.quantise`).  Then all of
the wheel's pieces are evaluated at every tick exactly as the firmware will
(:func:`firmware_protocol.segments.run_values`, which also proves that no 32-bit step overflows);
a piece that misses the payload by more than 1 LSB, or would overflow, is replaced by shorter ones
over the same ticks, each checked the same way.  A one-tick piece is exact, so the fit always ends.
The first and the last value of every wheel are the payload's exactly (a table that starts or ends
at rest still does).  Rows that are not smooth (joints between planned segments, the ramps) simply
get shorter pieces.

Why 1.45 LSB for the float fit: the firmware rounds the polynomial, so a value within 1.5 of the
payload's integer gives an output within 1 LSB; 0.05 LSB is left for the fixed-point arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from firmware_protocol.segments import (MAX_DEGREE, MAX_PIECE_TICKS, Piece, SegmentOverflow,
                                        body_words, evaluate, piece_values, run_values)

from .lsq import GramFit, fit_pinned, gram_fit
from .quantise import quantise

FIT_TOLERANCE_LSB = 1.45   # |least-squares polynomial - payload| accepted while searching
MAX_ERROR_LSB = 1          # |firmware output - payload|, checked exactly at every tick
GROW, SHRINK, SHRINK_FAR, TIGHT = 1.5, 0.8, 0.5, 16  # the length search (see _longest)
FIRST_GUESS_TICKS = 64


@dataclass(frozen=True)
class SegmentFit:
    """Per-wheel pieces of a (rows, wheels) int16 payload."""

    rows: int
    wheels: tuple[tuple[Piece, ...], ...]

    @property
    def n_wheels(self) -> int:
        return len(self.wheels)

    @property
    def pieces(self) -> int:
        return sum(len(w) for w in self.wheels)

    def degree_counts(self) -> tuple[int, ...]:
        """How many pieces of degree 0, 1, 2, 3."""
        counts = [0] * (MAX_DEGREE + 1)
        for pieces in self.wheels:
            for p in pieces:
                counts[p.degree] += 1
        return tuple(counts)

    def words(self) -> np.ndarray:
        """The body (uint32): per wheel, its piece count, then its pieces."""
        return body_words(self.wheels)

    @property
    def body_bytes(self) -> int:
        return 4 * self.n_wheels + sum(p.size_bytes for w in self.wheels for p in w)

    def values(self) -> np.ndarray:
        """(rows, wheels) int16: what the firmware outputs at every tick."""
        return evaluate(self.wheels)


def fit_payload(payload_lsb: np.ndarray, max_degree: int = MAX_DEGREE) -> SegmentFit:
    """Fit every column of a (rows, wheels) int16 payload; the result is within
    :data:`MAX_ERROR_LSB` of it at every tick (each piece checked exactly, tick by tick, as it is
    made)."""
    payload = np.asarray(payload_lsb)
    if payload.ndim != 2 or payload.dtype != np.int16 or payload.shape[0] < 1 or payload.shape[1] < 1:
        raise ValueError(f"payload must be (rows >= 1, wheels >= 1) int16, not {payload.dtype} "
                         f"{payload.shape}")
    if not 0 <= max_degree <= MAX_DEGREE:
        raise ValueError(f"max_degree must be 0..{MAX_DEGREE}, not {max_degree}")
    wheels = tuple(tuple(fit_wheel(payload[:, w], max_degree)) for w in range(payload.shape[1]))
    return SegmentFit(int(payload.shape[0]), wheels)


def fit_wheel(column: np.ndarray, max_degree: int = MAX_DEGREE) -> list[Piece]:
    """The pieces of one wheel's int16 column, first tick to last: found greedily, then all
    evaluated at once exactly as the firmware will, and any piece that misses (rare: the float fit
    leaves 0.05 LSB for the fixed point) replaced by shorter ones covering the same ticks."""
    wheel = _Wheel(np.asarray(column).astype(np.int64))
    pieces: list[Piece] = []
    start, guess = 0, FIRST_GUESS_TICKS
    while start < len(wheel.y):
        piece = wheel.next_piece(start, guess, max_degree)
        pieces.append(piece)
        start += piece.length
        guess = max(piece.length, FIRST_GUESS_TICKS // 4)
    return wheel.verified(pieces)


class _Wheel:
    """One column being fitted: the payload as integers and floats, and the fits of this piece's
    search (the longest length's fit is used three times: search, degree, coefficients)."""

    def __init__(self, exact: np.ndarray) -> None:
        self.exact, self.y = exact, exact.astype(np.float64)
        self._fits: dict[tuple[int, int], GramFit] = {}

    def fit(self, start: int, length: int, degree: int) -> GramFit:
        key = (length, degree)
        if key not in self._fits:
            self._fits[key] = gram_fit(self.y[start:start + length], degree)
        return self._fits[key]

    def error(self, start: int, length: int, degree: int) -> float:
        return self.fit(start, length, degree).err

    def next_piece(self, start: int, guess: int, max_degree: int) -> Piece:
        """The longest piece of ``max_degree`` from ``start``, at the lowest degree that fits it,
        in fixed point (checked tick by tick later, by :meth:`verified`; the wheel's first and last
        piece, fitted through its end value, now)."""
        self._fits.clear()
        limit = min(len(self.y) - start, MAX_PIECE_TICKS)
        length = _longest(self, start, limit, max_degree, guess)
        bounds = self.fit(start, length, max_degree).lower_degree_bounds(max_degree)
        degree = next(d for d, b in enumerate(bounds) if b <= FIT_TOLERANCE_LSB or d == max_degree)
        if start == 0 or start + length == len(self.y):  # pinned: shorten it here, not split it
            return self.exact_piece(start, degree, length)
        while True:
            piece = self.fixed_point(start, degree, length)
            if piece is not None:
                return piece
            length = max(1, length - max(1, length // TIGHT))

    def fixed_point(self, start: int, degree: int, length: int) -> Piece | None:
        """The quantised least-squares piece (through the first or last value when it holds one)."""
        first, last = start == 0, start + length == len(self.y)
        if first or last:
            coeffs, _err = fit_pinned(self.y[start:start + length], degree, at_end=last and not first)
        else:
            coeffs = self.fit(start, length, degree).coefficients()
        return quantise(coeffs, length)

    def verified(self, pieces: list[Piece]) -> list[Piece]:
        """``pieces`` with every one that overflows, misses by more than MAX_ERROR_LSB or misses the
        wheel's first or last value replaced by exact shorter pieces over the same ticks."""
        values, overflow = run_values(pieces)
        lengths = np.array([p.length for p in pieces])
        firsts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        miss = np.maximum.reduceat(np.abs(values - self.exact), firsts) > MAX_ERROR_LSB
        bad = overflow | miss
        bad[0] |= values[0] != self.exact[0]
        bad[-1] |= values[-1] != self.exact[-1]
        out: list[Piece] = []
        for piece, start, wrong in zip(pieces, firsts.tolist(), bad.tolist()):
            out += self.exact_cover(start, piece.length, piece.degree) if wrong else [piece]
        return out

    def exact_cover(self, start: int, length: int, degree: int) -> list[Piece]:
        """Pieces over exactly [start, start + length), each checked at every tick."""
        end, out = start + length, []
        while start < end:
            self._fits.clear()
            piece = self.exact_piece(start, degree, end - start)
            out.append(piece)
            start += piece.length
        return out

    def exact_piece(self, start: int, degree: int, length: int) -> Piece:
        """The fixed-point piece at ``start``: ``length`` ticks, or fewer until it is exact within
        MAX_ERROR_LSB with no 32-bit overflow -- and equal to the payload at the wheel's first and
        last tick (its least-squares fit then passes through that value)."""
        while True:
            first, last = start == 0, start + length == len(self.y)
            piece = self.fixed_point(start, degree, length)
            if piece is not None and _acceptable(piece, self.exact[start:start + length], first, last):
                return piece
            length = max(1, length - max(1, length // TIGHT))


def _longest(wheel: _Wheel, start: int, limit: int, degree: int, guess: int) -> int:
    """About the longest window from ``start`` (within 1/TIGHT) that ``degree`` fits: grow (x1.5)
    or shrink (x0.8, or x0.5 when far off) from ``guess`` to a bracket, then bisect."""
    good = min(degree + 1, limit)  # interpolation: always fits
    length = min(max(guess, good), limit)
    bad: int | None = None
    err = wheel.error(start, length, degree) if length > good else 0.0
    if err > FIT_TOLERANCE_LSB:
        bad = length
        while True:
            length = max(good, int(bad * (SHRINK_FAR if err > 2 * FIT_TOLERANCE_LSB else SHRINK)))
            if length <= good:
                break
            err = wheel.error(start, length, degree)
            if err <= FIT_TOLERANCE_LSB:
                good = length
                break
            bad = length
    else:
        good = length
        while good < limit:
            length = min(limit, int(good * GROW) + 1)
            if wheel.error(start, length, degree) > FIT_TOLERANCE_LSB:
                bad = length
                break
            good = length
    while bad is not None and bad - good > max(1, good // TIGHT):
        mid = (good + bad) // 2
        if wheel.error(start, mid, degree) <= FIT_TOLERANCE_LSB:
            good = mid
        else:
            bad = mid
    return good


def _acceptable(piece: Piece, target: np.ndarray, first: bool, last: bool) -> bool:
    try:
        values = piece_values(piece)
    except SegmentOverflow:
        return False
    return (int(np.max(np.abs(values - target))) <= MAX_ERROR_LSB
            and (not first or values[0] == target[0]) and (not last or values[-1] == target[-1]))
