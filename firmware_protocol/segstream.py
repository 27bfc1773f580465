"""Segment streaming, host side: a fit's pieces as SEGMENT frames, encoded before the stream starts
(as the row ticks are), with what a host needs to schedule them (PROTOCOL.md 5.8).

``encode_segments(wheels, link)`` takes each wheel's pieces (``SegmentFit.wheels`` of
``streamer.segments``, or :func:`firmware_protocol.segments.parse_body` of a body) and gives a
:class:`SegmentStream`: every piece in send order (by start tick, then wheel) with its frames in the
transport's form (CAN: Linux ``struct can_frame`` records; serial: 0x00, COBS bytes, 0x00), its
wheel, number, start tick, length, worst-case bits on the link, and ``ring_free``: the play index
from which the firmware's ring of ``ring_pieces`` per wheel takes it.

On CAN a piece is a CONTROL SEGMENT_HEAD (tag = wheel | number mod 32 << 3, start, head word)
followed by 1..3 SEGMENT_DATA frames of 6 coefficient bytes each (tag = wheel | fragment << 3 |
number mod 8 << 5); on serial one SEGMENT frame (seq = start, tag, head, n, C0..C(n-1)).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ._checks import check_base_id, check_int, check_seq
from .busload import UART_8N1_BITS_PER_BYTE, can_frame_bits
from .codec import can_frame_record, encode_can_frame
from .definition import (DEFAULT_BASE_ID, MAX_WHEELS, SEGMENT_FRAGMENT_BYTES, SEGMENT_NUMBER_MOD,
                         SEGMENT_RING_PIECES)
from .errors import EncodeError
from .messages import ControlSegmentData, ControlSegmentEnd, ControlSegmentHead, SerialControl
from .segments import Piece
from .serial import encode_serial_frame, encode_serial_segment

LINKS = ("can", "serial")


def piece_tag(wheel: int, number: int) -> int:
    """The tag of SEGMENT_HEAD and serial SEGMENT: wheel (bits 0..2), number mod 32 (bits 3..7)."""
    return check_int("wheel", wheel, 0, MAX_WHEELS - 1) | (check_int("number", number, 0, (1 << 63) - 1)
                                                           % SEGMENT_NUMBER_MOD) << 3


def coefficient_bytes(piece: Piece) -> bytes:
    """C0..Cd as int32 little-endian, in order: the bytes SEGMENT_DATA frames carry."""
    return b"".join(c.to_bytes(4, "little", signed=True) for c in piece.coeffs)


def encode_segment_can(wheel: int, number: int, start: int, piece: Piece,
                       base_id: int = DEFAULT_BASE_ID) -> list[tuple[int, bytes]]:
    """The CONTROL frames of one piece: SEGMENT_HEAD, then 1..3 SEGMENT_DATA, as (id, data) pairs.
    ``start`` is sent mod 65536.  Raises ``EncodeError``."""
    tag = piece_tag(wheel, number)
    frames = [encode_can_frame(ControlSegmentHead(tag, check_seq(start), piece.head), base_id)]
    data = coefficient_bytes(piece)
    for fragment, at in enumerate(range(0, len(data), SEGMENT_FRAGMENT_BYTES), start=1):
        chunk = data[at:at + SEGMENT_FRAGMENT_BYTES].ljust(SEGMENT_FRAGMENT_BYTES, b"\x00")
        frames.append(encode_can_frame(ControlSegmentData(wheel | fragment << 3 | (number % 8) << 5,
                                                          tuple(chunk)), base_id))  # type: ignore[arg-type]
    return frames


def encode_segment_serial(wheel: int, number: int, start: int, piece: Piece) -> bytes:
    """One framed serial SEGMENT of a piece (0x00, COBS bytes, 0x00).  Raises ``EncodeError``."""
    return encode_serial_segment(start, piece_tag(wheel, number), piece.head, piece.coeffs)


def encode_segment_end(end: int, link: str, base_id: int = DEFAULT_BASE_ID) -> tuple[int, bytes] | bytes:
    """CONTROL SEGMENT_END(end mod 65536): (id, data) on CAN, the framed CONTROL on serial."""
    op = ControlSegmentEnd(check_seq(end))
    if _link(link) == "can":
        return encode_can_frame(op, base_id)
    return encode_serial_frame(SerialControl(0, op))


def _link(link: str) -> str:
    if link not in LINKS:
        raise EncodeError(f"link {link!r}; expected one of {', '.join(LINKS)}")
    return link


@dataclass(frozen=True)
class SegmentStream:
    """Every piece of a table, encoded, in send order (by start tick, then wheel).

    Ticks are relative to the table's row 0 (the wire carries ``seq0 + tick`` mod 65536).  Piece
    ``i`` is ``frames[i]`` (a tuple of transport frames), of wheel ``wheel[i]``, number
    ``number[i]`` in that wheel's run, covering ticks ``start[i]`` .. ``start[i] + length[i] - 1``;
    the firmware's ring takes it once its play index is at least ``ring_free[i]`` (0: at once,
    after CLEAR: the first ``ring_pieces`` of each wheel); ``bits[i]`` is its worst case on the
    link.  ``end`` is the SEGMENT_END frame (``seq0 + rows``), sent after the last piece.
    """

    link: str
    rows: int
    seq0: int
    ring_pieces: int
    wheel: tuple[int, ...]
    number: tuple[int, ...]
    start: tuple[int, ...]
    length: tuple[int, ...]
    ring_free: tuple[int, ...]
    bits: tuple[int, ...]
    messages: tuple[tuple[tuple[int, bytes], ...] | tuple[bytes], ...]  # CAN: (id, data); serial: frame
    frames: tuple[tuple[bytes, ...], ...]
    end: tuple[bytes, ...]

    @property
    def pieces(self) -> int:
        return len(self.wheel)

    @property
    def total_bits(self) -> int:
        return sum(self.bits)


def _order(wheels: Sequence[Sequence[Piece]]) -> list[tuple[int, int, int, Piece]]:
    """(start, wheel, number, piece) of every piece, by start tick, then wheel."""
    out = []
    for w, pieces in enumerate(wheels):
        start = 0
        for number, piece in enumerate(pieces):
            out.append((start, w, number, piece))
            start += piece.length
    return sorted(out, key=lambda item: (item[0], item[1]))


def _ring_free(wheels: Sequence[Sequence[Piece]], ring: int) -> dict[tuple[int, int], int]:
    """(wheel, number) -> the play index from which a ring of ``ring`` pieces takes that piece: the
    firmware's window starts at the piece it plays, so piece j fits once piece j - ring + 1 has
    started playing (its start tick has been played: play index > start)."""
    free = {}
    for w, pieces in enumerate(wheels):
        starts = [0]
        for piece in pieces:
            starts.append(starts[-1] + piece.length)
        for j in range(len(pieces)):
            free[(w, j)] = starts[j - ring + 1] + 1 if j >= ring else 0
    return free


def encode_segments(wheels: Sequence[Sequence[Piece]], link: str, seq0: int = 0,
                    base_id: int = DEFAULT_BASE_ID, ring_pieces: int = SEGMENT_RING_PIECES) -> SegmentStream:
    """Every piece of ``wheels`` (one run of pieces per wheel, each adding up to the table's rows)
    encoded for ``link`` ("can" or "serial").  Raises ``EncodeError``."""
    link, base = _link(link), check_base_id(base_id)
    if not 1 <= len(wheels) <= MAX_WHEELS:
        raise EncodeError(f"{len(wheels)} wheels; the protocol carries 1..{MAX_WHEELS}")
    rows = {sum(p.length for p in pieces) for pieces in wheels}
    if len(rows) != 1:
        raise EncodeError(f"the wheels' pieces cover {sorted(rows)} ticks: every wheel must cover the table's rows")
    ring = check_int("ring_pieces", ring_pieces, 2, SEGMENT_RING_PIECES)
    free = _ring_free(wheels, ring)
    order = _order(wheels)
    seq = check_seq(seq0)
    messages: list = []
    frames: list[tuple[bytes, ...]] = []
    bits: list[int] = []
    for start, w, number, piece in order:
        if link == "can":
            pairs = tuple(encode_segment_can(w, number, seq + start, piece, base))
            messages.append(pairs)
            frames.append(tuple(can_frame_record(i, d) for i, d in pairs))
            bits.append(sum(can_frame_bits(len(d)) for _, d in pairs))
        else:
            frame = encode_segment_serial(w, number, seq + start, piece)
            messages.append((frame,))
            frames.append((frame,))
            bits.append(len(frame) * UART_8N1_BITS_PER_BYTE)
    (n_rows,) = rows
    end = encode_segment_end(seq + n_rows, link, base)
    return SegmentStream(link, n_rows, seq0, ring, tuple(o[1] for o in order), tuple(o[2] for o in order),
                         tuple(o[0] for o in order), tuple(o[3].length for o in order),
                         tuple(free[(o[1], o[2])] for o in order), tuple(bits), tuple(messages),
                         tuple(frames), (can_frame_record(*end),) if isinstance(end, tuple) else (end,))
