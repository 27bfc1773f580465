"""CRC-8 and CRC-16/CCITT-FALSE against the catalogue check values and a bitwise reference."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from firmware_protocol import crc8, crc16_ccitt_false
from firmware_protocol.crc import crc8_columns, crc16_columns
from firmware_protocol.definition import CRC8, CRC16, CRC_CHECK_INPUT


def bitwise_crc(data: bytes, width: int, poly: int, init: int) -> int:
    """Textbook MSB-first CRC, one bit at a time (independent of the table code)."""
    top, mask, crc = 1 << (width - 1), (1 << width) - 1, init
    for byte in data:
        crc ^= byte << (width - 8)
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & mask if crc & top else (crc << 1) & mask
    return crc


@pytest.mark.parametrize("func, expected", [(crc8, 0xF4), (crc16_ccitt_false, 0x29B1)])
def test_check_value_of_123456789(func, expected):
    assert func(b"123456789") == expected


@pytest.mark.parametrize("spec", [CRC8, CRC16])
def test_definition_check_values(spec):
    func = crc8 if spec.width == 8 else crc16_ccitt_false
    assert func(CRC_CHECK_INPUT) == spec.check


@settings(deadline=None)
@given(st.binary(max_size=64))
def test_crc8_matches_bitwise_reference(data):
    assert crc8(data) == bitwise_crc(data, 8, 0x07, 0x00)


@settings(deadline=None)
@given(st.binary(max_size=64))
def test_crc16_matches_bitwise_reference(data):
    assert crc16_ccitt_false(data) == bitwise_crc(data, 16, 0x1021, 0xFFFF)


@settings(deadline=None)
@given(st.binary(max_size=32), st.binary(max_size=32))
def test_crc8_chains(head, tail):
    assert crc8(tail, crc8(head)) == crc8(head + tail)


@settings(deadline=None)
@given(st.lists(st.binary(min_size=11, max_size=11), min_size=1, max_size=20))
def test_vectorised_crcs_equal_scalar(rows):
    table = np.frombuffer(b"".join(rows), dtype=np.uint8).reshape(len(rows), 11)
    assert crc8_columns(table).tolist() == [crc8(r) for r in rows]
    assert crc16_columns(table).tolist() == [crc16_ccitt_false(r) for r in rows]


def test_crc8_detects_every_single_bit_flip_of_a_sync_span():
    data = bytes(range(1, 12))
    good = crc8(data)
    for bit in range(8 * len(data)):
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        assert crc8(bytes(flipped)) != good


def undetected_error_pairs(span_bytes: int) -> int:
    """2-bit errors inside a span that CRC-8 does not detect (by linearity: equal syndromes)."""
    def syndrome(bit: int) -> int:
        data = bytearray(span_bytes)
        data[bit // 8] |= 0x80 >> (bit % 8)
        return crc8(bytes(data))
    syndromes = [syndrome(bit) for bit in range(8 * span_bytes)]
    return sum(a == b for i, a in enumerate(syndromes) for b in syndromes[i + 1:])


@pytest.mark.parametrize("span_bytes, detects_all", [(11, True), (19, False)])
def test_crc8_two_bit_coverage_claimed_in_the_doc(span_bytes, detects_all):
    # PROTOCOL.md: all 2-bit errors detected over the 4-wheel SYNC span, not over the 8-wheel one
    assert (undetected_error_pairs(span_bytes) == 0) == detects_all
