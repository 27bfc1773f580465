"""Consistent Overhead Byte Stuffing (COBS): removes every 0x00 from a frame so 0x00
can delimit frames on a serial byte stream.

Encoding: the frame is split at each 0x00 (plus a virtual 0x00 at its end); each
piece of up to 254 bytes is sent as (len + 1) followed by the piece.  A code byte of
0xFF means 254 data bytes with no implied zero after them.
"""

from __future__ import annotations

import numpy as np

from .errors import DecodeError


def cobs_encode(data: bytes | bytearray | memoryview) -> bytes:
    """COBS-encode ``data``; the result contains no 0x00 and no delimiter.

    Overhead is one byte per started block of 254 bytes (one byte for any frame of
    this protocol).  Raises nothing.
    """
    out = bytearray()
    block = bytearray()
    for byte in bytes(data):
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block.clear()
            continue
        block.append(byte)
        if len(block) == 254:
            out.append(0xFF)
            out += block
            block.clear()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data: bytes | bytearray | memoryview) -> bytes:
    """Decode one COBS frame (without its 0x00 delimiter).

    Raises ``DecodeError`` if it contains 0x00 or a code byte runs past its end.
    """
    data = bytes(data)
    out = bytearray()
    at = 0
    while at < len(data):
        code = data[at]
        if code == 0:
            raise DecodeError(f"COBS: 0x00 inside a frame at byte {at}")
        end = at + code
        if end > len(data):
            raise DecodeError(f"COBS: code byte {code} at {at} runs past the frame end {len(data)}")
        block = data[at + 1:end]
        if 0 in block:
            raise DecodeError("COBS: 0x00 inside a frame")
        out += block
        at = end
        if code != 0xFF and at < len(data):
            out.append(0)
    return bytes(out)


def cobs_max_overhead(length: int) -> int:
    """Worst-case COBS overhead in bytes for a frame of ``length`` bytes (delimiter not counted)."""
    return max(1, -(-length // 254))


def cobs_encode_rows(rows: np.ndarray) -> np.ndarray:
    """COBS-encode every row of a (n, width) uint8 array at once; width <= 253.

    A frame shorter than 254 bytes is one COBS block, so every encoded row is
    ``width + 1`` bytes: row r of the result equals ``cobs_encode(rows[r])``.
    Raises ``ValueError`` for a wider array.
    """
    data = np.asarray(rows, dtype=np.uint8)
    count, width = data.shape
    if width > 253:
        raise ValueError(f"rows of {width} bytes need more than one COBS block")
    column = np.arange(width, dtype=np.int64)
    # index of the first 0x00 at or after each position (width: none, the virtual zero at the end)
    zero_at = np.where(data == 0, column, width)
    next_zero = np.minimum.accumulate(zero_at[:, ::-1], axis=1)[:, ::-1]
    out = np.empty((count, width + 1), dtype=np.uint8)
    out[:, 0] = next_zero[:, 0] + 1 if width else 1
    # after a zero at i, the code byte is the distance from i to the next zero (or the end)
    after = np.concatenate([next_zero[:, 1:], np.full((count, 1), width, dtype=np.int64)], axis=1)
    out[:, 1:] = np.where(data == 0, after - column, data)
    return out
