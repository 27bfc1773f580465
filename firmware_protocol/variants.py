"""Multiplexed payloads (CONTROL opcodes, STATUS pages): byte 0 selects the variant.

The same bytes travel in a CAN frame (B+6, B+7) and after the type and seq of a serial
frame (0x81, 0x05); both codecs pack and unpack them here, from ``definition``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import fields as dataclass_fields
from typing import Any

from ._checks import check_int
from .definition import CAN_BY_NAME, Field, Variant
from .errors import DecodeError, EncodeError
from .messages import VARIANT_CLASSES, ControlValue, StatusValue, enum_value

_MESSAGES = ("CONTROL", "STATUS")
VARIANTS: dict[str, dict[int, Variant]] = {
    name: {int(v.code): v for v in CAN_BY_NAME[name].variants} for name in _MESSAGES}
STRUCTS: dict[tuple[str, int], struct.Struct] = {
    (name, code): struct.Struct(v.struct_format) for name in _MESSAGES for code, v in VARIANTS[name].items()}
_BY_CLASS: dict[type, tuple[str, Variant]] = {
    VARIANT_CLASSES[name][v.name]: (name, v) for name in _MESSAGES for v in VARIANTS[name].values()}

for _cls, (_name, _variant) in _BY_CLASS.items():  # the value classes follow the definition
    if [f.name for f in dataclass_fields(_cls)] != [f.name for f in _variant.fields]:
        raise ImportError(f"messages.{_cls.__name__} does not match {_name} {_variant.name}")


def variant_of(value: object) -> tuple[str, Variant] | None:
    """(message name, variant) of a CONTROL or STATUS value object, else None."""
    return _BY_CLASS.get(type(value))


def _check_field(where: str, field: Field, value: object) -> float | int:
    if field.wire.is_float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or abs(value) > field.wire.max_value:
            raise EncodeError(f"{where} = {value!r} is not a finite binary32 number")
        return float(value)
    return check_int(where, value, int(field.wire.min_value), int(field.wire.max_value))


def pack_variant(value: object) -> bytes:
    """The payload bytes (selector first) of a CONTROL or STATUS value.  Raises ``EncodeError``."""
    found = variant_of(value)
    if found is None:
        raise EncodeError(f"not a CONTROL or STATUS value: {value!r}")
    name, variant = found
    values: list[float | int] = []
    for f in variant.fields:
        where, raw = f"{name} {variant.name}.{f.name}", getattr(value, f.name)
        if f.count == 1:
            values.append(_check_field(where, f, raw))
            continue
        items = tuple(raw) if isinstance(raw, (tuple, list, bytes, bytearray)) else ()
        if len(items) != f.count:
            raise EncodeError(f"{where}: {raw!r} is not {f.count} values")
        values += [_check_field(f"{where}[{i}]", f, v) for i, v in enumerate(items)]
    return STRUCTS[(name, int(variant.code))].pack(int(variant.code), *values)


def unpack_variant(name: str, data: bytes) -> ControlValue | StatusValue:
    """Decode the payload of message ``name`` ("CONTROL" or "STATUS").

    Raises ``DecodeError`` for an empty payload, an unknown selector or a length other
    than the variant's.
    """
    if not data:
        raise DecodeError(f"{name}: empty payload")
    variant = VARIANTS[name].get(data[0])
    if variant is None:
        raise DecodeError(f"{name}: unknown {CAN_BY_NAME[name].selector} {data[0]}")
    if len(data) != variant.size:
        raise DecodeError(f"{name} {variant.name}: {len(data)} bytes, expected {variant.size}")
    raw = STRUCTS[(name, data[0])].unpack(bytes(data))[1:]
    cls: type[ControlValue | StatusValue] = VARIANT_CLASSES[name][variant.name]
    values: dict[str, Any] = {}
    at = 0
    for f in variant.fields:
        if f.count == 1:
            values[f.name] = enum_value(f.enum_name, raw[at])
        else:
            values[f.name] = tuple(raw[at:at + f.count])
        at += f.count
    return cls(**values)
