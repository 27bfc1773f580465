"""Serial frames of the native protocol and the streaming decoder.

On the wire each frame is 0x00, COBS(type, seq, payload, CRC-16 LE), 0x00 (protocol 3: the
leading 0x00 ends whatever line noise came before, so the frame after it survives; the decoder
takes the empty piece between two 0x00 as idle fill).  ``SerialStreamDecoder`` accepts arbitrary chunks, resynchronises on the next 0x00
after any bad frame, and counts each kind of error.  Checks run in a fixed order
(PROTOCOL.md, "Serial receiver"): COBS, length, CRC, type.
"""

from __future__ import annotations

import struct
from typing import Any
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from ._checks import check_flags_column, check_int, check_seq, check_wheel_table, check_wheels
from .cobs import cobs_decode, cobs_encode, cobs_encode_rows
from .crc import crc16_columns, crc16_ccitt_false
from .definition import (SEGMENT_MAX_COEFFS, SERIAL_BY_NAME, SERIAL_BY_TYPE, SERIAL_CRC_SIZE,
                         SERIAL_MAX_ENCODED, SerialMessage)
from .errors import DecodeError, EncodeError
from .messages import (SerialControl, SerialFeedback, SerialMessageValue, SerialSegment, SerialSetpoint,
                       SerialStatus, SerialStop, enum_value)
from .variants import VARIANTS, pack_variant, unpack_variant, variant_of

FIXED: dict[str, struct.Struct] = {m.name: struct.Struct(m.fixed_format) for m in SERIAL_BY_NAME.values()}
_CRC = struct.Struct("<H")
_CLASSES = {"SETPOINT": SerialSetpoint, "STOP": SerialStop, "FEEDBACK": SerialFeedback,
            "SEGMENT": SerialSegment}
_WRAPPERS = {"CONTROL": (SerialControl, "op"), "STATUS": (SerialStatus, "page")}
ERROR_KINDS = ("cobs", "truncated", "oversize", "crc", "unknown_type")


class SerialFrameError(DecodeError):
    """A rejected serial frame; ``kind`` is one of ``ERROR_KINDS``."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


def _frame(spec: SerialMessage, seq: int, fixed: Sequence[int], array: tuple[int, ...],
           payload: bytes = b"") -> bytes:
    body = FIXED[spec.name].pack(spec.type_code, check_seq(seq), *fixed)
    if array:
        assert spec.array is not None
        body += struct.pack(f"<{len(array)}{spec.array.wire.struct_code}", *array)
    body += payload
    return b"\x00" + cobs_encode(body + _CRC.pack(crc16_ccitt_false(body))) + b"\x00"


def encode_serial_setpoint(seq: int, flags: int, wheel_lsb: Sequence[int]) -> bytes:
    """A framed SETPOINT (0x00, COBS bytes, 0x00).  ``seq`` is sent mod 65536.

    Raises ``EncodeError`` for 0 or more than 8 wheels, a value outside int16, or flags > 0xFF.
    """
    wheels = check_wheels(wheel_lsb)
    return _frame(SERIAL_BY_NAME["SETPOINT"], seq, (check_int("flags", flags, 0, 0xFF), len(wheels)),
                  wheels)


def encode_serial_stop(seq: int, reason: int) -> bytes:
    """A COBS-framed STOP with u8 ``reason`` (a ``StopReason``).  Raises ``EncodeError``."""
    return _frame(SERIAL_BY_NAME["STOP"], seq, (check_int("reason", reason, 0, 0xFF),), ())


def encode_serial_multiplexed(seq: int, value: object) -> bytes:
    """A COBS-framed CONTROL (0x05) or STATUS (0x81) carrying the CONTROL/STATUS value ``value``.

    Raises ``EncodeError`` if ``value`` is neither or a field does not fit.
    """
    found = variant_of(value)
    if found is None:
        raise EncodeError(f"not a CONTROL or STATUS value: {value!r}")
    return _frame(SERIAL_BY_NAME[found[0]], seq, (), (), pack_variant(value))


def encode_serial_feedback(seq: int, wheel_lsb: Sequence[int]) -> bytes:
    """A COBS-framed FEEDBACK of 1..8 measured wheel speeds (firmware side).  Raises ``EncodeError``."""
    wheels = check_wheels(wheel_lsb)
    return _frame(SERIAL_BY_NAME["FEEDBACK"], seq, (len(wheels),), wheels)


def encode_serial_segment(start: int, tag: int, head: int, coeffs: Sequence[int]) -> bytes:
    """A framed SEGMENT: the piece whose head word is ``head`` and coefficients ``coeffs`` (1..4
    int32), ``tag`` = wheel | (number mod 32) << 3, first tick ``start`` (sent mod 65536).  The
    coefficient count is not checked against the head's degree (the receiver does).  Raises
    ``EncodeError``."""
    spec = SERIAL_BY_NAME["SEGMENT"]
    values = tuple(check_int(f"coeffs[{i}]", c, -(1 << 31), (1 << 31) - 1) for i, c in enumerate(coeffs))
    if not 1 <= len(values) <= SEGMENT_MAX_COEFFS:
        raise EncodeError(f"{len(values)} coefficients; a piece has 1..{SEGMENT_MAX_COEFFS}")
    return _frame(spec, start, (check_int("tag", tag, 0, 0xFF), check_int("head", head, 0, 0xFFFFFFFF),
                                len(values)), values)


def encode_serial_frame(message: SerialMessageValue) -> bytes:
    """Any decoded serial message back to its framed bytes.  Raises ``EncodeError``."""
    if isinstance(message, SerialSetpoint):
        return encode_serial_setpoint(message.seq, message.flags, message.wheel_lsb)
    if isinstance(message, SerialStop):
        return encode_serial_stop(message.seq, message.reason)
    if isinstance(message, SerialControl):
        return encode_serial_multiplexed(message.seq, message.op)
    if isinstance(message, SerialStatus):
        return encode_serial_multiplexed(message.seq, message.page)
    if isinstance(message, SerialFeedback):
        return encode_serial_feedback(message.seq, message.wheel_lsb)
    if isinstance(message, SerialSegment):
        return encode_serial_segment(message.seq, message.tag, message.head, message.coeff)
    raise EncodeError(f"not a serial message: {message!r}")


def encode_serial_buffer(wheel_lsb: np.ndarray, seq0: int,
                         flags: np.ndarray | int) -> tuple[bytes, np.ndarray]:
    """Framed SETPOINTs of a whole (rows, n) int16 table in ONE buffer, row k with seq0 + k.

    Returns ``(buffer, offsets)``: frame k is ``buffer[offsets[k]:offsets[k + 1]]``
    (``offsets`` is (rows + 1,) int64).  Header, CRC-16 and COBS are computed for all
    rows at once (a SETPOINT is one COBS block, so every frame has the same length).
    Raises ``EncodeError``.
    """
    table = check_wheel_table(wheel_lsb)
    rows, n_wheels = table.shape
    body = np.zeros((rows, 5 + 2 * n_wheels), dtype=np.uint8)
    seq = (np.arange(rows, dtype=np.int64) + check_seq(seq0)) & 0xFFFF
    body[:, 0] = SERIAL_BY_NAME["SETPOINT"].type_code
    body[:, 1] = seq & 0xFF
    body[:, 2] = seq >> 8
    body[:, 3] = check_flags_column(flags, rows)
    body[:, 4] = n_wheels
    body[:, 5:] = table.view(np.uint8).reshape(rows, 2 * n_wheels)
    crc = crc16_columns(body).astype("<u2").view(np.uint8).reshape(rows, 2)
    encoded = cobs_encode_rows(np.concatenate([body, crc], axis=1))
    zeros = np.zeros((rows, 1), dtype=np.uint8)
    framed = np.concatenate([zeros, encoded, zeros], axis=1)
    width = framed.shape[1]
    return framed.tobytes(), np.arange(rows + 1, dtype=np.int64) * width


def encode_serial_ticks(wheel_lsb: np.ndarray, seq0: int, flags: np.ndarray | int) -> list[bytes]:
    """Framed SETPOINTs of a whole (rows, n) int16 table, row k with seq0 + k: one bytes per row.

    The frames of :func:`encode_serial_buffer`, split.  Raises ``EncodeError``.
    """
    buffer, offsets = encode_serial_buffer(wheel_lsb, seq0, flags)
    bounds = offsets.tolist()
    return [buffer[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def _check_multiplexed_length(spec: SerialMessage, frame: bytes) -> None:
    shortest = spec.fixed_size + 1 + SERIAL_CRC_SIZE
    if len(frame) < shortest:
        raise SerialFrameError("truncated", f"{spec.name}: {len(frame)} bytes, header needs {shortest}")
    variant = VARIANTS[spec.name].get(frame[spec.fixed_size])
    expected = spec.variant_size(variant) if variant else spec.max_size
    if (variant is not None and len(frame) != expected) or len(frame) > expected:
        kind = "truncated" if len(frame) < expected else "oversize"
        raise SerialFrameError(kind, f"{spec.name}: {len(frame)} bytes, expected {expected}")


def _check_length(spec: SerialMessage, frame: bytes) -> None:
    if spec.variants:
        _check_multiplexed_length(spec, frame)
        return
    if len(frame) < spec.size(0):
        raise SerialFrameError("truncated", f"{spec.name}: {len(frame)} bytes, header needs {spec.size(0)}")
    n = frame[spec.fixed_size - 1] if spec.array else 0
    if spec.array and n > spec.array.count:
        raise SerialFrameError("oversize", f"{spec.name}: count n = {n} > {spec.array.count}")
    expected = spec.size(n)
    if len(frame) != expected:
        kind = "truncated" if len(frame) < expected else "oversize"
        raise SerialFrameError(kind, f"{spec.name}: {len(frame)} bytes, expected {expected}")


def decode_serial_payload(frame: bytes) -> SerialMessageValue:
    """Decode one COBS-decoded frame (type, seq, payload, CRC).

    Raises ``SerialFrameError`` (kind truncated, oversize, crc or unknown_type; an unknown
    CONTROL opcode or STATUS kind is ``unknown_type`` too).
    """
    if len(frame) < 3 + SERIAL_CRC_SIZE:
        raise SerialFrameError("truncated", f"{len(frame)} bytes is shorter than any frame")
    spec = SERIAL_BY_TYPE.get(frame[0])
    if spec is not None:
        _check_length(spec, frame)
    (crc,) = _CRC.unpack_from(frame, len(frame) - SERIAL_CRC_SIZE)
    if crc16_ccitt_false(frame[:-SERIAL_CRC_SIZE]) != crc:
        raise SerialFrameError("crc", f"CRC-16 mismatch (got 0x{crc:04X})")
    if spec is None:
        raise SerialFrameError("unknown_type", f"unknown frame type 0x{frame[0]:02X}")
    raw = FIXED[spec.name].unpack_from(frame)
    if spec.variants:
        try:
            value = unpack_variant(spec.name, frame[spec.fixed_size:-SERIAL_CRC_SIZE])
        except DecodeError as err:  # the length was checked: an unknown opcode or kind
            raise SerialFrameError("unknown_type", str(err)) from err
        cls, attribute = _WRAPPERS[spec.name]
        return cls(raw[1], **{attribute: value})
    values: dict[str, Any] = {f.name: enum_value(f.enum_name, v) for f, v in zip(spec.fields, raw[2:])}
    if spec.array:
        n = values.pop("n")
        key = f"{spec.array.name}_lsb" if spec.array.scaled else spec.array.name
        values[key] = struct.unpack_from(f"<{n}{spec.array.wire.struct_code}", frame, spec.fixed_size)
    return _CLASSES[spec.name](seq=raw[1], **values)


def decode_serial_frame(encoded: bytes | bytearray | memoryview) -> SerialMessageValue:
    """Decode one frame as received, without its 0x00 delimiter.

    Raises ``SerialFrameError`` (kind cobs, truncated, oversize, crc or unknown_type).
    """
    try:
        frame = cobs_decode(encoded)
    except DecodeError as err:
        raise SerialFrameError("cobs", str(err)) from err
    return decode_serial_payload(frame)


@dataclass
class SerialErrors:
    """Rejected frames by kind (mutable counters)."""

    cobs: int = 0  # a COBS code byte runs past the end of the frame
    truncated: int = 0  # shorter than its type and wheel count require
    oversize: int = 0  # longer than required, or no 0x00 within SERIAL_MAX_ENCODED bytes
    crc: int = 0  # CRC-16 mismatch
    unknown_type: int = 0  # valid CRC, type not defined

    @property
    def total(self) -> int:
        return self.cobs + self.truncated + self.oversize + self.crc + self.unknown_type

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class SerialStreamDecoder:
    """Byte-stream decoder: ``feed`` chunks, get the valid messages completed by them."""

    def __init__(self) -> None:
        self.errors = SerialErrors()
        self.frames = 0  # valid frames delivered
        self._pending = bytearray()
        self._discarding = False

    def feed(self, data: bytes | bytearray | memoryview) -> list[SerialMessageValue]:
        """Messages completed by ``data``; bad frames are counted in ``errors``, never raised.

        Empty frames (consecutive 0x00) are idle fill and are skipped silently.
        """
        pieces = bytes(data).split(b"\x00")
        out: list[SerialMessageValue] = []
        for piece in pieces[:-1]:
            self._pending += piece
            message = self._complete()
            if message is not None:
                out.append(message)
        self._pending += pieces[-1]
        if len(self._pending) > SERIAL_MAX_ENCODED:
            if not self._discarding:
                self.errors.oversize += 1
            self._discarding = True
            self._pending.clear()
        return out

    def _complete(self) -> SerialMessageValue | None:
        encoded, discarding = bytes(self._pending), self._discarding
        self._pending.clear()
        self._discarding = False
        if discarding or not encoded:
            return None
        if len(encoded) > SERIAL_MAX_ENCODED:
            self.errors.oversize += 1
            return None
        try:
            message = decode_serial_frame(encoded)
        except SerialFrameError as err:
            setattr(self.errors, err.kind, getattr(self.errors, err.kind) + 1)
            return None
        self.frames += 1
        return message
