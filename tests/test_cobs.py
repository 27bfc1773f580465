"""COBS framing: round trips, no zero bytes, known vectors, and malformed input."""

from __future__ import annotations

import pytest
from hypothesis import given, settings, strategies as st

from firmware_protocol import DecodeError, cobs_decode, cobs_encode
from firmware_protocol.cobs import cobs_max_overhead


@pytest.mark.parametrize("raw, encoded", [
    (b"", b"\x01"),
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255)) + b"\x01"),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
])
def test_known_vectors(raw, encoded):
    # vectors from the COBS description (Cheshire and Baker 1999 / Wikipedia examples)
    assert cobs_encode(raw) == encoded
    assert cobs_decode(encoded) == raw


@settings(deadline=None)
@given(st.binary(max_size=600))
def test_round_trip_and_no_zero(data):
    encoded = cobs_encode(data)
    assert 0 not in encoded
    assert cobs_decode(encoded) == data
    assert len(encoded) <= len(data) + cobs_max_overhead(len(data))


@pytest.mark.parametrize("bad", [b"\x05\x11\x22", b"\x03\x11\x00", b"\x00", b"\xff\x01"])
def test_malformed_frames_raise(bad):
    with pytest.raises(DecodeError):
        cobs_decode(bad)
