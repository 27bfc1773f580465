"""DBC file of the native protocol's CAN messages, built with cantools from ``definition``.

cantools is the optional ``dbc`` extra and is imported only when a DBC is made.
Wheel signals carry factor = scale (rad/s per LSB) and unit rad/s.
"""

from __future__ import annotations

import enum

from .definition import (CAN_MESSAGES, DEFAULT_BASE_ID, DEFAULT_SCALE_RADPS_PER_LSB, FIRMWARE, HOST,
                         PROTOCOL_VERSION, CanMessage, Field)
from .errors import ProtocolError
from .messages import ENUMS

GENERATED_NOTE = "GENERATED from firmware_protocol/definition.py by `python -m firmware_protocol generate`; do not edit."


def _cantools():  # noqa: ANN202 - the module object
    try:
        import cantools.database.can as can_db
        from cantools.database.conversion import BaseConversion
    except ImportError as err:
        raise ProtocolError("making a DBC file needs cantools: pip install 'omnistream[dbc]'") from err
    return can_db, BaseConversion


def _field_signals(fields: tuple[Field, ...], bit: int, receiver: str, scale: float, prefix: str = "",
                   mux: tuple[str, int] | None = None) -> list:
    can_db, conversion = _cantools()
    signals = []
    for field in fields:
        for name in field.element_names():
            signals.append(can_db.Signal(
                prefix + name, bit, 8 * field.wire.size, "little_endian", field.wire.signed,
                conversion=_conversion(conversion, field, scale),
                minimum=field.wire.min_value * (scale if field.scaled else 1),
                maximum=field.wire.max_value * (scale if field.scaled else 1),
                unit=field.unit or None, comment=field.doc, receivers=[receiver],
                multiplexer_ids=[mux[1]] if mux else None, multiplexer_signal=mux[0] if mux else None))
            bit += 8 * field.wire.size
    return signals


def _signals(message: CanMessage, scale: float) -> list:
    receiver = FIRMWARE if message.sender == HOST else HOST
    if not message.variants:
        return _field_signals(message.fields, 0, receiver, scale)
    can_db, conversion = _cantools()
    choices = {int(v.code): v.name for v in message.variants}
    selector = can_db.Signal(message.selector, 0, 8, "little_endian", False,
                             conversion=conversion.factory(scale=1, offset=0, choices=choices),
                             minimum=0, maximum=255, is_multiplexer=True,
                             comment=f"{message.selector_enum}: selects the layout of bytes 1..",
                             receivers=[receiver])
    signals = [selector]
    for v in message.variants:
        signals += _field_signals(v.fields, 8, receiver, scale, f"{v.name}_", (message.selector, int(v.code)))
    return signals


def _conversion(conversion, field: Field, scale: float):  # noqa: ANN001, ANN202
    enum_type = ENUMS.get(field.enum_name)
    # Value names only for codes; bit sets (IntFlag) are described in the signal comment.
    coded = enum_type is not None and not issubclass(enum_type, enum.IntFlag)
    choices = {int(m): m.name for m in enum_type} if enum_type is not None and coded else None
    return conversion.factory(scale=scale if field.scaled else 1, offset=0, choices=choices,
                              is_float=field.wire.is_float)


def build_database(base_id: int = DEFAULT_BASE_ID, scale_radps_per_lsb: float = DEFAULT_SCALE_RADPS_PER_LSB):
    """A ``cantools.database.can.Database`` of every CAN message for this base id and scale.

    Raises ``ProtocolError`` if cantools is not installed.
    """
    can_db, _ = _cantools()
    messages = [can_db.Message(base_id + m.id_offset, m.name, m.dlc, _signals(m, scale_radps_per_lsb),
                               comment=m.doc, senders=[m.sender], strict=True)
                for m in CAN_MESSAGES]
    nodes = [can_db.Node(HOST, "omnistream host tool"), can_db.Node(FIRMWARE, "motor-controller firmware")]
    # The VERSION line is the first line of a DBC file, so the notice goes there too.
    version = f"omnistream native protocol v{PROTOCOL_VERSION}; GENERATED, do not edit: python -m firmware_protocol generate"
    return can_db.Database(messages, nodes, version=version)


def dbc_text(base_id: int = DEFAULT_BASE_ID, scale_radps_per_lsb: float = DEFAULT_SCALE_RADPS_PER_LSB) -> str:
    """The DBC file as text, with the generated-file notice as a general ``CM_`` comment."""
    text = build_database(base_id, scale_radps_per_lsb).as_dbc_string().replace("\r\n", "\n")
    notice = (f'CM_ "{GENERATED_NOTE} Base id 0x{base_id:X}, '
              f'scale {scale_radps_per_lsb!r} rad/s per LSB.";\n')
    at = text.index("CM_ ")
    return text[:at] + notice + text[at:]
