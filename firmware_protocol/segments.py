"""Polynomial segments: the fixed-point piece format and its evaluators, the twin of
``c/omni_segments.h``.

A wheel's setpoints are a run of *pieces*; piece p covers ``length`` consecutive ticks and gives, at
its local tick u = 0 .. length-1, the value (Horner's rule in 32-bit two's-complement integers)::

    h = C[d]
    for j = d .. 1:   h = C[j-1] + asr(h * u, k[j])      # asr = arithmetic shift right (floor)
    value = saturate_int16(asr(h, OUT_SHIFT))

with d <= 3 the degree, C[0..d] int32 coefficients and k[1..d] shifts 0..31.  The rounding of the
final shift is folded into C[0] by the fitter.  There is no float, no 64-bit arithmetic and no
division: a Cortex-M0 does it with three MULS per wheel and tick.  A valid piece never overflows
int32 at any tick it covers (the fitter proves it by evaluating every tick with :func:`piece_values`);
the C uses unsigned (wrapping) arithmetic, so a corrupted piece gives a wrong value, never undefined
behaviour, and :func:`eval_words` wraps the same way.

Words (uint32; little-endian in files, CRCs and messages)::

    head  bits 0..14  length (1..32767 ticks)
          bits 15..16 degree d (0..3)
          bits 17..21 k1, 22..26 k2, 27..31 k3 (0 when unused)
    then  C[0] .. C[d]  (d + 1 words, two's complement)

A *body* is, for each wheel in order, a u32 piece count followed by that many pieces; every wheel's
lengths add up to the table's rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ProtocolError

OUT_SHIFT = 14              # fraction bits of the degree-0 Horner value (h = value * 2**14)
MAX_DEGREE = 3
MAX_PIECE_TICKS = 0x7FFF    # 15-bit length field
MAX_SHIFT = 31
INT32_MIN, INT32_MAX = -(1 << 31), (1 << 31) - 1
_M32 = 0xFFFFFFFF


class SegmentError(ProtocolError, ValueError):
    """Segment words or pieces that are not valid (shape, length, degree, coefficient range)."""


class SegmentOverflow(SegmentError):
    """A piece whose 32-bit evaluation leaves the int32 range at some tick."""


@dataclass(frozen=True)
class Piece:
    """One polynomial piece: ``length`` ticks, coefficients C[0..d] and shifts k[1..d]."""

    length: int
    coeffs: tuple[int, ...]
    shifts: tuple[int, ...]

    def __post_init__(self) -> None:
        if not 1 <= self.length <= MAX_PIECE_TICKS:
            raise SegmentError(f"piece length {self.length} is outside 1..{MAX_PIECE_TICKS} ticks")
        if not 1 <= len(self.coeffs) <= MAX_DEGREE + 1 or len(self.shifts) != len(self.coeffs) - 1:
            raise SegmentError(f"a piece needs 1..4 coefficients and one shift fewer, not "
                               f"{len(self.coeffs)} and {len(self.shifts)}")
        if any(not INT32_MIN <= c <= INT32_MAX for c in self.coeffs):
            raise SegmentError(f"coefficients {self.coeffs} do not all fit int32")
        if any(not 0 <= k <= MAX_SHIFT for k in self.shifts):
            raise SegmentError(f"shifts {self.shifts} are not all 0..{MAX_SHIFT}")

    @property
    def degree(self) -> int:
        return len(self.coeffs) - 1

    @property
    def head(self) -> int:
        word = self.length | self.degree << 15
        for j, k in enumerate(self.shifts):
            word |= k << (17 + 5 * j)
        return word

    def words(self) -> tuple[int, ...]:
        """The piece as uint32 words: head, then the coefficients' two's-complement bits."""
        return (self.head, *(c & _M32 for c in self.coeffs))

    @property
    def size_bytes(self) -> int:
        return 4 * (2 + self.degree)


def head_fields(head: int) -> tuple[int, int, tuple[int, ...]]:
    """(length, degree, shifts) of a head word."""
    degree = head >> 15 & 3
    return head & MAX_PIECE_TICKS, degree, tuple(head >> (17 + 5 * j) & 31 for j in range(degree))


def piece_from_words(words: Sequence[int], at: int = 0) -> tuple[Piece, int]:
    """The piece whose head is ``words[at]`` and the index after it; SegmentError if cut short."""
    length, degree, shifts = head_fields(int(words[at]))
    if at + 2 + degree > len(words):
        raise SegmentError(f"word {at}: a degree-{degree} piece needs {2 + degree} words, "
                           f"{len(words) - at} are left")
    if length == 0:
        raise SegmentError(f"word {at}: a piece of length 0")
    coeffs = tuple(_signed(int(w)) for w in words[at + 1:at + 2 + degree])
    return Piece(length, coeffs, shifts), at + 2 + degree


_U64 = np.arange(MAX_PIECE_TICKS, dtype=np.int64)


def piece_values(piece: Piece) -> np.ndarray:
    """The piece's value at each of its ticks (int64 array), computed exactly as the firmware does.

    Raises :class:`SegmentOverflow` (naming the tick and the step) if any product or sum leaves
    int32: a returned array is the proof that the 32-bit evaluation is exact at every tick.
    """
    u = _U64[:piece.length]
    steps = np.empty((2 * piece.degree, piece.length), dtype=np.int64)  # every h_j * u and h_(j-1)
    h = np.full(piece.length, piece.coeffs[-1], dtype=np.int64)
    for i, j in enumerate(range(piece.degree, 0, -1)):
        np.multiply(h, u, out=steps[2 * i])
        h = steps[2 * i + 1]
        np.right_shift(steps[2 * i], piece.shifts[j - 1], out=h)  # the floor shift
        h += piece.coeffs[j - 1]
    if steps.size and (np.minimum.reduce(steps, axis=None) < INT32_MIN
                       or np.maximum.reduce(steps, axis=None) > INT32_MAX):
        _overflow(steps, piece)
    out = h >> OUT_SHIFT
    np.minimum(out, 32767, out=out)  # saturate_int16 (np.clip does the same, slower)
    np.maximum(out, -32768, out=out)
    return out


def _overflow(steps: np.ndarray, piece: Piece) -> None:
    for i, row in enumerate(steps):
        bad = np.flatnonzero((row < INT32_MIN) | (row > INT32_MAX))
        if bad.size:
            j = piece.degree - i // 2
            step = f"h{j} * u" if i % 2 == 0 else f"h{j - 1}"
            raise SegmentOverflow(f"{step} = {int(row[bad[0]])} leaves int32 at tick {int(bad[0])} "
                                  f"of a degree-{piece.degree} piece of {piece.length} ticks")


def eval_words(piece: Sequence[int], u: int) -> int:
    """``omni_seg_eval``: the value of the piece whose words start ``piece`` at local tick ``u``,
    in wrapping 32-bit arithmetic (equal to :func:`piece_values` for a valid piece)."""
    length, degree, shifts = head_fields(int(piece[0]))
    h = int(piece[1 + degree]) & _M32
    for j in range(degree, 0, -1):
        h = (int(piece[j]) + _asr32((h * u) & _M32, shifts[j - 1])) & _M32
    return max(-32768, min(32767, _signed(_asr32(h, OUT_SHIFT))))


def _asr32(bits: int, k: int) -> int:
    """Arithmetic shift right of a uint32 bit pattern, as the C's ``omni_seg_asr``."""
    return (~((~bits & _M32) >> k)) & _M32 if bits & 0x80000000 else bits >> k


def _signed(bits: int) -> int:
    return bits - (1 << 32) if bits & 0x80000000 else bits


# --------------------------------------------------------------------------- bodies


def body_words(wheels: Sequence[Sequence[Piece]]) -> np.ndarray:
    """The body (uint32 array): per wheel, its piece count then its pieces' words."""
    out: list[int] = []
    for pieces in wheels:
        out.append(len(pieces))
        for piece in pieces:
            out.extend(piece.words())
    return np.array(out, dtype=np.uint32)


def parse_body(words: Sequence[int], wheels: int, rows: int) -> list[list[Piece]]:
    """The pieces of each wheel; SegmentError unless the body is exactly ``wheels`` runs of pieces
    whose lengths add up to ``rows`` (the checks of ``omni_seg_start``)."""
    if wheels < 1:
        raise SegmentError(f"a body needs at least one wheel, not {wheels}")
    at, out = 0, []
    for wheel in range(wheels):
        if at >= len(words):
            raise SegmentError(f"wheel {wheel}: the body ends before its piece count")
        count, at = int(words[at]), at + 1
        pieces: list[Piece] = []
        for _ in range(count):
            if at >= len(words):
                raise SegmentError(f"wheel {wheel}: the body ends after {len(pieces)} of {count} pieces")
            piece, at = piece_from_words(words, at)
            pieces.append(piece)
        ticks = sum(p.length for p in pieces)
        if ticks != rows:
            raise SegmentError(f"wheel {wheel}: the pieces cover {ticks} ticks, the table has {rows}")
        out.append(pieces)
    if at != len(words):
        raise SegmentError(f"{len(words) - at} words are left after the last wheel")
    return out


def run_values(pieces: Sequence[Piece]) -> tuple[np.ndarray, np.ndarray]:
    """One wheel's run of pieces evaluated at every tick at once, as :func:`piece_values` would
    piece by piece: (int64 values of every tick, per piece whether a step left int32)."""
    lengths = np.array([p.length for p in pieces], dtype=np.int64)
    firsts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    u = np.arange(int(lengths.sum()), dtype=np.int64) - np.repeat(firsts, lengths)
    table = np.zeros((len(pieces), 7), dtype=np.int64)  # C0..C3, k1..k3; unused = 0
    for i, p in enumerate(pieces):
        table[i, :len(p.coeffs)] = p.coeffs
        table[i, 4:4 + len(p.shifts)] = p.shifts
    per_tick = np.repeat(table, lengths, axis=0).T
    h = per_tick[3].copy()  # a zero top coefficient stays zero: a lower degree is the same sum
    bad = np.zeros(u.size, dtype=bool)
    for j in (3, 2, 1):
        h *= u
        bad |= (h < INT32_MIN) | (h > INT32_MAX)
        h >>= per_tick[3 + j]
        h += per_tick[j - 1]
        bad |= (h < INT32_MIN) | (h > INT32_MAX)
    h >>= OUT_SHIFT
    np.minimum(h, 32767, out=h)
    np.maximum(h, -32768, out=h)
    return h, np.logical_or.reduceat(bad, firsts) if len(pieces) else np.zeros(0, dtype=bool)


def evaluate(wheels: Sequence[Sequence[Piece]]) -> np.ndarray:
    """(rows, wheels) int16: every tick of every wheel, exact; raises :class:`SegmentOverflow`
    when a step of a piece leaves int32 (naming it, as :func:`piece_values` does)."""
    columns = []
    for pieces in wheels:
        values, overflow = run_values(pieces)
        if overflow.any():
            piece_values(pieces[int(np.argmax(overflow))])  # raises, naming the tick and step
        columns.append(values)
    return np.column_stack(columns).astype(np.int16)


# --------------------------------------------------------------------------- tick by tick


@dataclass
class WheelCursor:
    """One wheel's place in its pieces (``omni_seg_wheel_t``): the piece playing, the local tick,
    and the last value, held when no piece is loaded (end of the table, or a queue run dry)."""

    piece: tuple[int, ...] | None = None
    u: int = 0
    last: int = 0

    def load(self, piece: Sequence[int] | None) -> None:
        """Play ``piece`` (its words) from its tick 0 on; None = nothing to play (hold)."""
        self.piece, self.u = (None if piece is None else tuple(int(w) for w in piece)), 0

    def tick(self) -> tuple[int, bool]:
        """This tick's value and whether the piece has ended (load the next one before the next
        tick).  Without a piece: the last value, and True."""
        if self.piece is None:
            return self.last, True
        self.last = eval_words(self.piece, self.u)
        self.u += 1
        return self.last, self.u >= self.piece[0] & MAX_PIECE_TICKS


class SegmentPlayer:
    """``omni_seg_state_t``: a body played one tick at a time (``omni_seg_start`` / ``omni_seg_next``).

    :meth:`next` gives each wheel's value at this tick; after the last tick it holds the last values
    and returns ``playing`` False.  Integers only: the C gives the same values, tick for tick.
    """

    def __init__(self, words: Sequence[int], wheels: int, rows: int) -> None:
        parse_body(words, wheels, rows)  # the checks of omni_seg_start
        self.words = [int(w) for w in words]
        self.rows, self.tick_index = rows, 0
        self.cursors = [WheelCursor() for _ in range(wheels)]
        self._next_at: list[int] = []
        self._left: list[int] = []
        at = 0
        for cursor in self.cursors:
            count, at = self.words[at], at + 1
            self._left.append(count)
            self._next_at.append(at)
            for _ in range(count):
                at += 2 + (self.words[at] >> 15 & 3)
            self._advance(len(self._left) - 1)

    def _advance(self, wheel: int) -> None:
        if self._left[wheel] == 0:
            self.cursors[wheel].load(None)
            return
        at = self._next_at[wheel]
        size = 2 + (self.words[at] >> 15 & 3)
        self.cursors[wheel].load(self.words[at:at + size])
        self._next_at[wheel], self._left[wheel] = at + size, self._left[wheel] - 1

    def next(self) -> tuple[bool, tuple[int, ...]]:
        """(playing, values): the values of this tick, then the tick counter moves on."""
        if self.tick_index >= self.rows:
            return False, tuple(c.last for c in self.cursors)
        values = []
        for wheel, cursor in enumerate(self.cursors):
            value, ended = cursor.tick()
            values.append(value)
            if ended:
                self._advance(wheel)
        self.tick_index += 1
        return True, tuple(values)
