"""Setpoint-table dump formats for firmware: C header and binary blob.

Both take the int16 payload (rows x wheels, controller units), the table rate
and the scale, and return text or bytes; writing files is the caller's job.
The CRC-32 (zlib/IEEE) is always over the payload as int16 little-endian,
row-major, so the firmware can check what it embeds or loads.

Binary layout (little-endian)::

    offset size  field
    0      4     magic b"OMNT"
    4      2     u16 format version (TABLE_BIN_VERSION)
    6      2     u16 wheels
    8      4     u32 rows
    12     4     u32 rate in mHz
    16     4     f32 scale, rad/s per LSB
    20     4     u32 CRC-32 of the payload
    24     2*rows*wheels  int16 payload, row-major
"""

from __future__ import annotations

import math
import struct
import zlib
from typing import Sequence

import numpy as np

from .definition import PROTOCOL_VERSION
from .errors import ProtocolError

TABLE_BIN_MAGIC = b"OMNT"
TABLE_BIN_VERSION = 1
TABLE_BIN_HEADER = struct.Struct("<4sHHIIfI")
REGENERATE = "omnistream export TABLE.npz --format c-header -o FILE"


class DumpError(ProtocolError, ValueError):
    """The payload or its parameters cannot be represented in a dump format."""


def payload_crc32(payload_lsb: np.ndarray) -> int:
    """CRC-32 (zlib/IEEE) of an int16 payload as little-endian bytes, row-major."""
    return zlib.crc32(_payload_bytes(_checked_payload(payload_lsb))) & 0xFFFFFFFF


def c_header(payload_lsb: np.ndarray, *, rate_hz: float, scale_radps_per_lsb: float,
             crc32: int | None = None, protocol_version: int = PROTOCOL_VERSION,
             comments: Sequence[str] = (), guard: str = "OMNI_TABLE_H") -> str:
    """A self-contained C99 header embedding the payload as ``omni_table``.

    ``comments`` are extra lines for the top comment (source, mission hash).
    Raises :class:`DumpError` for a payload that is not 2-D int16, a bad rate
    or scale, or a ``crc32`` that does not match the payload.
    """
    payload = _checked_payload(payload_lsb)
    crc = _checked_crc(payload, crc32)
    rows, wheels = payload.shape
    lines = [*_c_preamble(comments), f"#ifndef {guard}", f"#define {guard}", "",
             "#include <stdint.h>", "", *_c_protocol_version(protocol_version),
             f"#define OMNI_TABLE_RATE_HZ {_c_rate(rate_hz)}",
             f"#define OMNI_TABLE_RATE_MHZ {_rate_mhz(rate_hz)}ul",
             f"#define OMNI_TABLE_ROWS {rows}",
             f"#define OMNI_TABLE_WHEELS {wheels}",
             f"#define OMNI_TABLE_SCALE {_c_float(scale_radps_per_lsb)}",
             f"#define OMNI_TABLE_CRC32 0x{crc:08x}u", "",
             "#if defined(__GNUC__)",
             "#define OMNI_TABLE_UNUSED __attribute__((unused))",
             "#else", "#define OMNI_TABLE_UNUSED", "#endif", "",
             "static const int16_t omni_table[OMNI_TABLE_ROWS][OMNI_TABLE_WHEELS] "
             "OMNI_TABLE_UNUSED = {",
             *_c_rows(payload), "};", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def table_bin(payload_lsb: np.ndarray, *, rate_hz: float, scale_radps_per_lsb: float,
              crc32: int | None = None) -> bytes:
    """The binary blob: 24-byte header (module docstring) then the int16 LE payload.

    Raises :class:`DumpError` as :func:`c_header` does, or when the sizes do not
    fit their header fields.
    """
    payload = _checked_payload(payload_lsb)
    crc = _checked_crc(payload, crc32)
    rows, wheels = payload.shape
    _positive(scale_radps_per_lsb, "scale")
    if wheels > 0xFFFF or rows > 0xFFFFFFFF:
        raise DumpError(f"{rows} rows x {wheels} wheels do not fit the u32/u16 header fields")
    header = TABLE_BIN_HEADER.pack(TABLE_BIN_MAGIC, TABLE_BIN_VERSION, wheels, rows,
                                   _rate_mhz(rate_hz), scale_radps_per_lsb, crc)
    return header + _payload_bytes(payload)


# --------------------------------------------------------------------------- helpers


def _checked_payload(payload_lsb: np.ndarray) -> np.ndarray:
    payload = np.asarray(payload_lsb)
    if payload.ndim != 2 or payload.shape[0] < 1 or payload.shape[1] < 1:
        raise DumpError(f"payload must be (rows >= 1, wheels >= 1), not shape {payload.shape}")
    if payload.dtype != np.int16:
        raise DumpError(f"payload must be int16 controller units, not {payload.dtype}")
    return payload


def _payload_bytes(payload: np.ndarray) -> bytes:
    return np.ascontiguousarray(payload, dtype="<i2").tobytes()


def _checked_crc(payload: np.ndarray, crc32: int | None) -> int:
    actual = zlib.crc32(_payload_bytes(payload)) & 0xFFFFFFFF
    if crc32 is not None and crc32 != actual:
        raise DumpError(f"CRC-32 0x{crc32:08x} does not match the payload (0x{actual:08x})")
    return actual


def _positive(value: float, name: str) -> None:
    if not (math.isfinite(value) and value > 0):
        raise DumpError(f"{name} must be a finite number > 0, not {value!r}")


def _rate_mhz(rate_hz: float) -> int:
    _positive(rate_hz, "rate_hz")
    mhz = round(rate_hz * 1000.0)
    if not 0 < mhz <= 0xFFFFFFFF:
        raise DumpError(f"rate {rate_hz!r} Hz does not fit a u32 in mHz")
    return mhz


def _c_rate(rate_hz: float) -> str:
    _positive(rate_hz, "rate_hz")
    return str(int(rate_hz)) if float(rate_hz).is_integer() else _c_float(rate_hz)


def _c_float(value: float) -> str:
    """A C float literal; ``repr`` always carries a '.' or an exponent."""
    _positive(value, "scale")
    return f"{float(value)!r}f"


def _c_protocol_version(version: int) -> list[str]:
    # Another omnistream header may define it too; agree or stop the build.
    return ["#if defined(OMNI_PROTOCOL_VERSION) && OMNI_PROTOCOL_VERSION != " + str(version),
            '#error "omni_table was generated for another OMNI_PROTOCOL_VERSION"',
            "#endif", "#ifndef OMNI_PROTOCOL_VERSION",
            f"#define OMNI_PROTOCOL_VERSION {version}", "#endif", ""]


def _c_preamble(comments: Sequence[str]) -> list[str]:
    text = ["/* omnistream setpoint table: wheel speeds in controller units (int16).",
            f" * Generated by `{REGENERATE}`; do not edit.",
            " * Row k plays at t = k / OMNI_TABLE_RATE_HZ; rad/s = value * OMNI_TABLE_SCALE.",
            " * OMNI_TABLE_CRC32: CRC-32 (zlib/IEEE) of omni_table as int16 little-endian,",
            " * row-major."]
    text += [f" * {line.replace('*/', '* /')}" for line in comments]
    return [*text, " */", ""]


def _c_rows(payload: np.ndarray) -> list[str]:
    out = []
    for row in payload.tolist():
        cells = ", ".join(str(v) for v in row)
        out.append(f"    {{{cells}}},")
    return out
