"""Setpoint-table dump formats for firmware: C header (with its player) and binary blob.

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
import re
import string
import struct
import zlib
from importlib import resources
from typing import Sequence

import numpy as np

from .definition import PROTOCOL_VERSION
from .errors import ProtocolError

TABLE_BIN_MAGIC = b"OMNT"
TABLE_BIN_VERSION = 1
TABLE_BIN_HEADER = struct.Struct("<4sHHIIfI")
REGENERATE = "omnistream export TABLE.npz --format c-header -o FILE"
DEFAULT_PREFIX = "omni"


class DumpError(ProtocolError, ValueError):
    """The payload or its parameters cannot be represented in a dump format."""


def payload_crc32(payload_lsb: np.ndarray) -> int:
    """CRC-32 (zlib/IEEE) of an int16 payload as little-endian bytes, row-major."""
    return zlib.crc32(_payload_bytes(_checked_payload(payload_lsb))) & 0xFFFFFFFF


def accel_step_lsb(max_wheel_accel_radps2: float, gear_ratio: float, rate_hz: float,
                   scale_radps_per_lsb: float) -> int:
    """The largest output change per firmware tick in LSB: the wheel acceleration limit at the motor
    (``max_wheel_accel * gear_ratio``) over one tick, in LSB, rounded down, at least 1."""
    for value, name in ((max_wheel_accel_radps2, "max_wheel_accel"), (gear_ratio, "gear_ratio"),
                        (rate_hz, "rate_hz"), (scale_radps_per_lsb, "scale")):
        _positive(value, name)
    ratio = max_wheel_accel_radps2 * gear_ratio / rate_hz / scale_radps_per_lsb
    step = math.floor(ratio * (1 + 1e-12))  # a whole ratio (0.5 / 1e-5) is not lost to rounding
    return min(max(step, 1), 0xFFFF)


def c_header(payload_lsb: np.ndarray, *, rate_hz: float, scale_radps_per_lsb: float,
             accel_step_lsb: int, max_speed_lsb: int, mission_sha256: str = "",
             crc32: int | None = None, protocol_version: int = PROTOCOL_VERSION,
             comments: Sequence[str] = (), prefix: str = DEFAULT_PREFIX,
             guard: str | None = None) -> str:
    """A self-contained C99 (and C++) header: the table declared ``extern``, defined once.

    Names are ``<prefix>_table``, ``<PREFIX>_TABLE_*`` and ``<prefix>_table_*`` (player, CRC);
    the array is defined only in the file that defines ``<PREFIX>_TABLE_IMPLEMENTATION`` before
    the include.  ``comments`` are extra lines for the top comment (source, mission).
    Raises :class:`DumpError` for a payload that is not 2-D int16, a bad rate, scale, step,
    prefix, or a ``crc32`` that does not match the payload.
    """
    payload = _checked_payload(payload_lsb)
    crc = _checked_crc(payload, crc32)
    prefix = checked_prefix(prefix)
    rows, wheels = payload.shape
    if not (isinstance(accel_step_lsb, int) and 1 <= accel_step_lsb <= 0xFFFF):
        raise DumpError(f"accel step must be 1..65535 LSB per tick, not {accel_step_lsb!r}")
    if not (isinstance(max_speed_lsb, int) and max_speed_lsb >= 0):
        raise DumpError(f"max speed must be an integer >= 0 LSB, not {max_speed_lsb!r}")
    if not re.fullmatch(r"[0-9a-f]{64}|", mission_sha256):
        raise DumpError(f"mission hash must be 64 lowercase hex digits, not {mission_sha256!r}")
    values = dict(
        prefix=prefix, U=prefix.upper(), guard=guard or f"{prefix.upper()}_TABLE_H",
        regenerate=REGENERATE, comments="".join(f" * {_comment(line)}\n" for line in comments),
        bytes=2 * payload.size, protocol_version=protocol_version,
        crc32_header=_embedded("omni_crc32.h"), player_header=_embedded("omni_player.h"),
        rate_hz=_c_rate(rate_hz), rate_mhz=_rate_mhz(rate_hz), rows=rows, wheels=wheels,
        scale=_c_float(scale_radps_per_lsb), crc32=f"{crc:08x}", accel_step=accel_step_lsb,
        max_speed=max_speed_lsb, peak=int(np.abs(payload.astype(np.int32)).max()),
        duration_ms=round((rows - 1) * 1000.0 / rate_hz), mission_sha256=mission_sha256,
        last_row_zero=int(not payload[-1].any()), rows_text="\n".join(_c_rows(payload)))
    return string.Template(_template("omni_table.h.in")).substitute(values)


def checked_prefix(prefix: str) -> str:
    """``prefix`` if it makes valid C names (a lowercase C identifier), else :class:`DumpError`."""
    if not re.fullmatch(r"[a-z_][a-z0-9_]{0,30}", prefix or ""):
        raise DumpError(f"prefix {prefix!r} is not a lowercase C identifier (letters, digits, _)")
    return prefix


def last_row_nonzero(payload_lsb: np.ndarray) -> list[tuple[int, int]]:
    """(wheel, value) of every non-zero value in the payload's last row (empty: ends at rest)."""
    last = _checked_payload(payload_lsb)[-1]
    return [(i, int(v)) for i, v in enumerate(last.tolist()) if v != 0]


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


def _comment(line: str) -> str:
    return line.replace("*/", "* /")


def _template(name: str) -> str:
    return resources.files(__package__).joinpath("templates").joinpath(name).read_text("utf-8")


def _embedded(name: str) -> str:
    """A hand-written header of ``c/``, verbatim (its own include guard keeps one copy)."""
    return resources.files(__package__).joinpath("c").joinpath(name).read_text("utf-8")


def _c_rows(payload: np.ndarray) -> list[str]:
    out = []
    for row in payload.tolist():
        cells = ", ".join(str(v) for v in row)
        out.append(f"    {{{cells}}},")
    return out
