"""Segment dump formats: ``c-segments`` (a C header) and ``bin-segments`` (a blob).

Both take a *body* (uint32 words, :mod:`.segments`) and the table's parameters and return text or
bytes; fitting the pieces and writing files is the caller's job.  Before anything is rendered the
body is parsed and every tick evaluated exactly (:func:`.segments.evaluate`), so a dump never holds
a piece that overflows int32.

What the CRC-32s cover (zlib/IEEE, as every omnistream CRC-32):

* the body CRC (``<PREFIX>_SEGMENTS_CRC32``, bin header offset 20): the body words as 32-bit
  little-endian, in order -- the bytes the firmware stores, checked at boot;
* the table CRC (``<PREFIX>_SEGMENTS_TABLE_CRC32``, offset 24): the int16 payload of the table the
  pieces reproduce within 1 LSB (the ``c-header`` / ``bin`` CRC of the same table: provenance);
* the output CRC (``<PREFIX>_SEGMENTS_OUTPUT_CRC32``, c-segments only): every evaluated value, int16
  little-endian, row-major, for a firmware self-test of the evaluator.

Binary layout (little-endian, 32-byte header, then the body)::

    offset size  field
    0      4     magic b"OMNS"
    4      2     u16 format version (SEGMENTS_BIN_VERSION)
    6      2     u16 wheels
    8      4     u32 rows (ticks)
    12     4     u32 rate in mHz
    16     4     f32 scale, rad/s at the motor per LSB
    20     4     u32 CRC-32 of the body
    24     4     u32 CRC-32 of the int16 table the pieces reproduce
    28     2     u16 accel step, LSB per tick
    30     2     u16 reserved, 0
    32     4 x N body: per wheel a u32 piece count, then its pieces (head word, d + 1 coefficients)
"""

from __future__ import annotations

import string
import struct
import zlib
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from .definition import MAX_WHEELS, PROTOCOL_VERSION
from .dumps import (DumpError, _c_float, _c_rate, _comment, _embedded, _positive, _rate_mhz,
                    _template, checked_prefix)
from .segments import MAX_DEGREE, Piece, SegmentError, evaluate, head_fields, parse_body

SEGMENTS_BIN_MAGIC = b"OMNS"
SEGMENTS_BIN_VERSION = 1
SEGMENTS_BIN_HEADER = struct.Struct("<4sHHIIfIIHH")
REGENERATE = "omnistream export TABLE.npz --format c-segments -o FILE"


@dataclass(frozen=True)
class SegmentsDump:
    """What both formats carry: the body and the table's parameters."""

    body: np.ndarray          # uint32 words
    rows: int
    wheels: int
    rate_hz: float
    scale_radps_per_lsb: float
    accel_step_lsb: int
    table_crc32: int


def body_crc32(body: np.ndarray) -> int:
    """CRC-32 of body words as 32-bit little-endian."""
    return zlib.crc32(np.ascontiguousarray(body, dtype="<u4").tobytes()) & 0xFFFFFFFF


def segments_bin(dump: SegmentsDump) -> bytes:
    """The bin-segments blob (module docstring); raises :class:`DumpError` for a bad body or
    parameter."""
    body, values = _checked(dump)
    del values
    header = SEGMENTS_BIN_HEADER.pack(SEGMENTS_BIN_MAGIC, SEGMENTS_BIN_VERSION, dump.wheels, dump.rows,
                                      _rate_mhz(dump.rate_hz), dump.scale_radps_per_lsb,
                                      body_crc32(body), dump.table_crc32, dump.accel_step_lsb, 0)
    return header + np.ascontiguousarray(body, dtype="<u4").tobytes()


def segments_c_header(dump: SegmentsDump, *, max_speed_lsb: int, mission_sha256: str = "",
                      comments: Sequence[str] = (), prefix: str = "omni",
                      protocol_version: int = PROTOCOL_VERSION) -> str:
    """The c-segments header: ``extern const uint32_t <prefix>_segments[]`` defined once behind
    ``<PREFIX>_SEGMENTS_IMPLEMENTATION``, with c/omni_segments.h embedded; raises DumpError."""
    body, values = _checked(dump)
    prefix = checked_prefix(prefix)
    if not (isinstance(max_speed_lsb, int) and max_speed_lsb >= 0):
        raise DumpError(f"max speed must be an integer >= 0 LSB, not {max_speed_lsb!r}")
    pieces = parse_body(body.tolist(), dump.wheels, dump.rows)
    counts = [sum(1 for w in pieces for p in w if p.degree == d) for d in range(MAX_DEGREE + 1)]
    values_le = np.ascontiguousarray(values, dtype="<i2").tobytes()
    fields = dict(
        prefix=prefix, U=prefix.upper(), guard=f"{prefix.upper()}_SEGMENTS_TABLE_H", regenerate=REGENERATE,
        comments="".join(f" * {_comment(line)}\n" for line in comments),
        bytes=4 * len(body), table_bytes=2 * dump.rows * dump.wheels,
        protocol_version=protocol_version, crc32_header=_embedded("omni_crc32.h"),
        player_header=_embedded("omni_player.h"), segments_header=_embedded("omni_segments.h"),
        rate_hz=_c_rate(dump.rate_hz), rate_mhz=_rate_mhz(dump.rate_hz), rows=dump.rows,
        wheels=dump.wheels, scale=_c_float(dump.scale_radps_per_lsb), pieces=sum(counts),
        degrees=", ".join(f"{n} of degree {d}" for d, n in enumerate(counts)), words=len(body),
        crc32=f"{body_crc32(body):08x}", table_crc32=f"{dump.table_crc32:08x}",
        output_crc32=f"{zlib.crc32(values_le) & 0xFFFFFFFF:08x}", accel_step=dump.accel_step_lsb,
        max_speed=max_speed_lsb, peak=int(np.abs(values.astype(np.int32)).max()),
        duration_ms=round((dump.rows - 1) * 1000.0 / dump.rate_hz), mission_sha256=mission_sha256,
        last_row_zero=int(not values[-1].any()), words_text="\n".join(_c_words(body.tolist(), dump.wheels)))
    return string.Template(_template("omni_segments_table.h.in")).substitute(fields)


def _checked(dump: SegmentsDump) -> tuple[np.ndarray, np.ndarray]:
    """The body as uint32 and its evaluated (rows, wheels) int16 values; DumpError if either the
    body or a parameter is not valid."""
    body = np.asarray(dump.body)
    if body.ndim != 1 or body.dtype != np.uint32:
        raise DumpError(f"the body must be 1-D uint32 words, not {body.dtype} {body.shape}")
    if not 1 <= dump.wheels <= MAX_WHEELS:
        raise DumpError(f"wheels must be 1..{MAX_WHEELS}, not {dump.wheels}")
    if not 1 <= dump.rows <= 0xFFFFFFFF:
        raise DumpError(f"rows must be 1..2^32-1, not {dump.rows}")
    if not (isinstance(dump.accel_step_lsb, int) and 1 <= dump.accel_step_lsb <= 0xFFFF):
        raise DumpError(f"accel step must be 1..65535 LSB per tick, not {dump.accel_step_lsb!r}")
    if not 0 <= dump.table_crc32 <= 0xFFFFFFFF:
        raise DumpError(f"table CRC-32 must be a u32, not {dump.table_crc32!r}")
    _positive(dump.scale_radps_per_lsb, "scale")
    _rate_mhz(dump.rate_hz)
    try:
        values = evaluate(parse_body(body.tolist(), dump.wheels, dump.rows))
    except SegmentError as err:
        raise DumpError(f"the segments are not valid: {err}") from err
    return body, values


def _c_words(words: list[int], wheels: int) -> list[str]:
    """The body as C initialiser lines, one line per piece with a comment saying what it is."""
    out, at = [], 0
    for wheel in range(wheels):
        count = words[at]
        out.append(f"    0x{count:08x}u,  /* w{wheel}: {count} pieces */")
        at, tick = at + 1, 0
        for _ in range(count):
            length, degree, _shifts = head_fields(words[at])
            cells = ", ".join(f"0x{w:08x}u" for w in words[at:at + 2 + degree])
            out.append(f"    {cells},  /* w{wheel} ticks {tick}..{tick + length - 1}, degree {degree} */")
            at, tick = at + 2 + degree, tick + length
    return out


@dataclass(frozen=True)
class SegmentsBlob:
    """A bin-segments blob read back: each wheel's pieces and the table's shape and rate."""

    wheels: tuple[tuple[Piece, ...], ...]
    rows: int
    rate_mhz: int
    scale_radps_per_lsb: float
    accel_step_lsb: int


def read_segments_bin(data: bytes) -> SegmentsBlob:
    """Parse a bin-segments blob (header, body CRC-32, body shape); raises :class:`SegmentError`
    naming what is wrong."""
    if len(data) < SEGMENTS_BIN_HEADER.size or len(data) % 4:
        raise SegmentError(f"{len(data)} bytes: not a bin-segments blob (a 32-byte header and whole words)")
    magic, version, wheels, rows, rate_mhz, scale, crc, _table_crc, accel, _reserved = \
        SEGMENTS_BIN_HEADER.unpack_from(data)
    if magic != SEGMENTS_BIN_MAGIC or version != SEGMENTS_BIN_VERSION:
        raise SegmentError(f"magic {magic!r} version {version}: not a bin-segments blob of format "
                           f"{SEGMENTS_BIN_VERSION} (export one with --format bin-segments)")
    body = np.frombuffer(data, dtype="<u4", offset=SEGMENTS_BIN_HEADER.size)
    if body_crc32(body) != crc or not 1 <= wheels <= MAX_WHEELS or rate_mhz == 0:
        raise SegmentError("the body's CRC-32, the wheel count or the rate is wrong: a damaged blob")
    pieces = parse_body(body.tolist(), wheels, rows)
    return SegmentsBlob(tuple(tuple(p) for p in pieces), rows, rate_mhz, scale, accel)
