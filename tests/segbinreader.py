"""An independent reader of the ``export --format bin-segments`` blob, written from the layout in
firmware_protocol/FIRMWARE.md.

It shares no code or constants with ``firmware_protocol``: if the writer drifts from the documented
layout, the tests using this fail.  It reads the layout only (header, CRC-32, per-wheel pieces as
length, degree, shifts and coefficients); what the pieces evaluate to is the C's and Python's
evaluators' business, compared elsewhere.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass


@dataclass(frozen=True)
class RawPiece:
    length: int
    degree: int
    shifts: tuple[int, ...]
    coeffs: tuple[int, ...]


@dataclass(frozen=True)
class SegmentsBlob:
    version: int
    wheels: int
    rows: int
    rate_mhz: int
    scale: float
    crc32: int
    table_crc32: int
    accel_step: int
    pieces: list[list[RawPiece]]


def read_segments_blob(data: bytes) -> SegmentsBlob:
    """Parse "OMNS", u16 version, u16 wheels, u32 rows, u32 rate mHz, f32 scale, u32 body CRC,
    u32 table CRC, u16 accel step, u16 reserved; then per wheel a u32 count and its pieces."""
    if data[:4] != b"OMNS":
        raise ValueError(f"bad magic {data[:4]!r}")
    version, wheels, rows, rate_mhz, scale, crc, table_crc, step, reserved = struct.unpack(
        "<HHIIfIIHH", data[4:32])
    body = data[32:]
    if len(body) % 4 or reserved:
        raise ValueError("the body is not whole words, or the reserved field is set")
    if zlib.crc32(body) != crc:
        raise ValueError("body CRC-32 does not match the header")
    words = list(struct.unpack(f"<{len(body) // 4}I", body))
    at, pieces = 0, []
    for _wheel in range(wheels):
        count, at = words[at], at + 1
        run = []
        for _ in range(count):
            head = words[at]
            degree = (head >> 15) & 0b11
            shifts = tuple((head >> (17 + 5 * j)) & 0b11111 for j in range(degree))
            coeffs = tuple(w - (1 << 32) if w >= 1 << 31 else w for w in words[at + 1:at + 2 + degree])
            run.append(RawPiece(head & 0x7FFF, degree, shifts, coeffs))
            at += 2 + degree
        if sum(p.length for p in run) != rows:
            raise ValueError("a wheel's pieces do not add up to the rows")
        pieces.append(run)
    if at != len(words):
        raise ValueError("words left after the last wheel")
    return SegmentsBlob(version, wheels, rows, rate_mhz, scale, crc, table_crc, step, pieces)
