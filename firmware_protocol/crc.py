"""CRC-8 (poly 0x07) and CRC-16/CCITT-FALSE, scalar and vectorised over frame tables.

Parameters are in ``definition.CRC8`` / ``definition.CRC16``.  The vectorised forms
apply a 256-entry table column by column, so a whole table of frames is checksummed
with one numpy operation per byte position.
"""

from __future__ import annotations

import binascii

import numpy as np

from .definition import CRC8, CRC16


def _crc8_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint8)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8.poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table[byte] = crc
    return table


def _crc16_table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint16)
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ CRC16.poly) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table[byte] = crc
    return table


CRC8_TABLE = _crc8_table()
CRC16_TABLE = _crc16_table()
_CRC8_LIST = CRC8_TABLE.tolist()


def crc8(data: bytes | bytearray | memoryview, crc: int = CRC8.init) -> int:
    """CRC-8, poly 0x07, init 0x00, no reflection, no xor-out; ``crc`` chains calls.

    ``crc8(b"123456789") == 0xF4``.  Raises nothing.
    """
    table = _CRC8_LIST
    for byte in bytes(data):
        crc = table[crc ^ byte]
    return crc


def crc16_ccitt_false(data: bytes | bytearray | memoryview, crc: int = CRC16.init) -> int:
    """CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no xor-out.

    ``crc16_ccitt_false(b"123456789") == 0x29B1``.  ``binascii.crc_hqx`` is exactly
    this CRC when given init 0xFFFF.  Raises nothing.
    """
    return binascii.crc_hqx(bytes(data), crc)


def crc8_columns(rows: np.ndarray, crc: np.ndarray | int = CRC8.init) -> np.ndarray:
    """CRC-8 of each row of a (rows, k) uint8 array, returned as (rows,) uint8."""
    rows = np.asarray(rows, dtype=np.uint8)
    out = (crc.astype(np.uint8) if isinstance(crc, np.ndarray)
           else np.full(rows.shape[0], crc, dtype=np.uint8))
    for column in range(rows.shape[1]):
        out = CRC8_TABLE[out ^ rows[:, column]]
    return out


def crc16_columns(rows: np.ndarray) -> np.ndarray:
    """CRC-16/CCITT-FALSE of each row of a (rows, k) uint8 array, as (rows,) uint16."""
    rows = np.asarray(rows, dtype=np.uint8)
    out = np.full(rows.shape[0], CRC16.init, dtype=np.uint16)
    for column in range(rows.shape[1]):
        index = (out >> np.uint16(8)) ^ rows[:, column]
        out = (out << np.uint16(8)) ^ CRC16_TABLE[index]
    return out
