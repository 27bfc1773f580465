"""Exception tree of ``firmware_protocol`` (independent of ``streamer.errors``)."""

from __future__ import annotations


class ProtocolError(Exception):
    """Root of every error raised by ``firmware_protocol``."""


class EncodeError(ProtocolError, ValueError):
    """A value cannot be put on the wire (out of range, wrong wheel count, bad id)."""


class DecodeError(ProtocolError, ValueError):
    """Bytes received are not a valid frame (unknown id, wrong length, bad CRC or COBS)."""


class ParameterError(ProtocolError, ValueError):
    """A parameter of a calculation is out of range (wheel count, rate, bitrate)."""
