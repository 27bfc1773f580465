"""An independent reader of the ``export --format bin`` blob, written from the documented layout.

It deliberately shares no code or constants with ``firmware_protocol.dumps``:
if the writer drifts from the documented layout, the tests using this fail.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Blob:
    version: int
    wheels: int
    rows: int
    rate_mhz: int
    scale: float
    crc32: int
    payload: np.ndarray  # (rows, wheels) int16


def read_blob(data: bytes) -> Blob:
    """Parse: "OMNT", u16 version, u16 wheels, u32 rows, u32 rate mHz, f32 scale, u32 CRC, int16s."""
    if data[0:4] != b"OMNT":
        raise ValueError(f"bad magic {data[0:4]!r}")
    version = int.from_bytes(data[4:6], "little")
    wheels = int.from_bytes(data[6:8], "little")
    rows = int.from_bytes(data[8:12], "little")
    rate_mhz = int.from_bytes(data[12:16], "little")
    (scale,) = struct.unpack("<f", data[16:20])
    crc = int.from_bytes(data[20:24], "little")
    body = data[24:]
    if len(body) != 2 * rows * wheels:
        raise ValueError(f"payload is {len(body)} bytes, header promises {2 * rows * wheels}")
    if zlib.crc32(body) != crc:
        raise ValueError("payload CRC-32 does not match the header")
    payload = np.frombuffer(body, dtype="<i2").reshape(rows, wheels)
    return Blob(version, wheels, rows, rate_mhz, scale, crc, payload)
