"""Consistent Overhead Byte Stuffing (COBS): removes every 0x00 from a frame so 0x00
can delimit frames on a serial byte stream.

Encoding: the frame is split at each 0x00 (plus a virtual 0x00 at its end); each
piece of up to 254 bytes is sent as (len + 1) followed by the piece.  A code byte of
0xFF means 254 data bytes with no implied zero after them.
"""

from __future__ import annotations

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
