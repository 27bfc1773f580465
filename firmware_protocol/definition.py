"""The one definition of the native wire protocol v1 (SPEC 6.1).

Every message, field, identifier offset, flag and reason code is declared here
once.  The Python codec builds its ``struct.Struct`` objects from these
declarations, and the DBC file, the C header and PROTOCOL.md are generated from
them (``python -m firmware_protocol generate``), so none of them can drift.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

PROTOCOL_VERSION = 1
DEFAULT_BASE_ID = 0x100
DEFAULT_SCALE_RADPS_PER_LSB = 0.01
WATCHDOG_MS = 20
MAX_WHEELS = 8
WHEELS_PER_CAN_FRAME = 4
MAX_STANDARD_ID = 0x7FF
DEFAULT_SERIAL_BAUD = 1_000_000
INT16_MIN, INT16_MAX = -32768, 32767  # the range of a wheel setpoint (int16 LSB)

HOST = "HOST"
FIRMWARE = "FIRMWARE"


class Flag(enum.IntFlag):
    """Tick flags carried by CAN SYNC and serial SETPOINT frames (u8)."""

    ENABLE = 1
    LAST = 2
    STOP = 4


class StopReason(enum.IntEnum):
    """Reason code of a STOP frame (u8)."""

    END_OF_TABLE = 0
    OPERATOR_ABORT = 1
    FAULT = 2
    EMERGENCY = 3


class StatusFlag(enum.IntFlag):
    """Firmware state bits reported in STATUS frames (u8)."""

    ENABLED = 1
    WATCHDOG = 2
    STOPPED = 4
    FAULT = 8


class ErrorFlag(enum.IntFlag):
    """Firmware error bits reported in STATUS frames (u8); causes are latched until sent."""

    DRIVER = 1
    OVERCURRENT = 2
    OVERTEMPERATURE = 4
    UNDERVOLTAGE = 8
    ENCODER = 16


# What each code means, for the generated docs and header comments.
MEANINGS: dict[type[enum.Enum], dict[str, str]] = {
    Flag: {
        "ENABLE": "drive the motors with this tick's setpoints; clear: motors to zero",
        "LAST": "this tick is the final table row (informational)",
        "STOP": "this tick is part of the host's safe-stop ramp (apply it as usual)",
    },
    StopReason: {
        "END_OF_TABLE": "the table played to its end",
        "OPERATOR_ABORT": "Ctrl-C / SIGTERM on the host",
        "FAULT": "host-side error (bus error, deadline policy, exception)",
        "EMERGENCY": "emergency stop; also how to treat an unknown reason code",
    },
    StatusFlag: {
        "ENABLED": "motors are driven from received setpoints",
        "WATCHDOG": "watchdog expired: motors held at zero until the next valid tick",
        "STOPPED": "a STOP was received: motors at zero until a valid tick with ENABLE",
        "FAULT": "a drive fault is active (see the error bits)",
    },
    ErrorFlag: {
        "DRIVER": "motor driver reported a fault",
        "OVERCURRENT": "current limit tripped",
        "OVERTEMPERATURE": "driver or motor over temperature",
        "UNDERVOLTAGE": "supply below the driver's minimum",
        "ENCODER": "wheel speed measurement lost",
    },
}

FLAG_ENUMS: tuple[type[enum.IntFlag], ...] = (Flag, StatusFlag, ErrorFlag)
REASON_ENUMS: tuple[type[enum.IntEnum], ...] = (StopReason,)


@dataclass(frozen=True)
class WireType:
    """A little-endian integer type on the wire."""

    name: str
    struct_code: str
    size: int
    signed: bool
    c_type: str

    @property
    def min_value(self) -> int:
        return -(1 << (8 * self.size - 1)) if self.signed else 0

    @property
    def max_value(self) -> int:
        return (1 << (8 * self.size - (1 if self.signed else 0))) - 1


U8 = WireType("u8", "B", 1, False, "uint8_t")
U16 = WireType("u16", "H", 2, False, "uint16_t")
I16 = WireType("i16", "h", 2, True, "int16_t")


@dataclass(frozen=True)
class Field:
    """One field of a message; ``count > 1`` is an array of consecutive elements.

    ``index_base`` numbers the elements (wheels 4..7 of SETPOINT_4_7), ``scaled``
    marks wheel speeds whose physical value is raw * scale in ``unit``.
    """

    name: str
    wire: WireType
    doc: str
    count: int = 1
    index_base: int = 0
    scaled: bool = False
    unit: str = ""
    enum_name: str = ""

    @property
    def size(self) -> int:
        return self.wire.size * self.count

    def element_names(self) -> tuple[str, ...]:
        """Signal names of the elements (``wheel4`` .. ``wheel7``), or the field name."""
        if self.count == 1:
            return (self.name,)
        return tuple(f"{self.name}{self.index_base + i}" for i in range(self.count))


@dataclass(frozen=True)
class CanMessage:
    """A classic CAN frame with an 11-bit id ``base_id + id_offset``."""

    name: str
    id_offset: int
    dlc: int
    sender: str
    fields: tuple[Field, ...]
    doc: str

    def __post_init__(self) -> None:
        if sum(f.size for f in self.fields) != self.dlc:
            raise ValueError(f"{self.name}: fields do not fill DLC {self.dlc}")

    @property
    def struct_format(self) -> str:
        return "<" + "".join(f.wire.struct_code * f.count for f in self.fields)



@dataclass(frozen=True)
class SerialMessage:
    """A serial frame: u8 type, u16 seq, the fixed fields, then an optional i16 array.

    ``array`` (if any) has ``count`` elements, where ``count`` is the last fixed field.
    """

    name: str
    type_code: int
    sender: str
    seq_doc: str
    fields: tuple[Field, ...]
    array: Field | None
    doc: str

    @property
    def fixed_format(self) -> str:
        return "<BH" + "".join(f.wire.struct_code * f.count for f in self.fields)

    @property
    def fixed_size(self) -> int:
        return 3 + sum(f.size for f in self.fields)

    def size(self, n: int = 0) -> int:
        """Decoded frame size in bytes, CRC included, for an array of ``n`` elements."""
        return self.fixed_size + (self.array.wire.size * n if self.array else 0) + SERIAL_CRC_SIZE

    @property
    def max_size(self) -> int:
        return self.size(MAX_WHEELS)


def _wheels(first: int, what: str) -> Field:
    return Field("wheel", I16, f"{what} of the wheel (LSB = scale, rad/s)", count=4,
                 index_base=first, scaled=True, unit="rad/s")


_SEQ_DOC = ("tick counter mod 65536: the table row index while the table plays, "
            "continuing +1 per tick through the safe-stop ramp")
_FLAGS = Field("flags", U8, "bit0 ENABLE, bit1 LAST (final table row), bit2 STOP "
               "(safe-stop ramp tick); other bits 0", enum_name="Flag")
_REASON = Field("reason", U8, "0 end of table, 1 operator abort, 2 fault, 3 emergency",
                enum_name="StopReason")
_STATUS_FIELDS = (
    Field("status", U8, "StatusFlag bits: ENABLED, WATCHDOG, STOPPED, FAULT", enum_name="StatusFlag"),
    Field("errors", U8, "ErrorFlag bits latched since the previous STATUS", enum_name="ErrorFlag"),
    Field("rx_errors", U8, "frames rejected since boot (CRC, length, missing setpoint, "
          "framing), mod 256"),
    Field("seq_gaps", U8, "discontinuities in applied seq since boot, mod 256"),
    Field("watchdog_trips", U8, "watchdog expiries since boot, mod 256"),
    Field("version", U8, "OMNI_PROTOCOL_VERSION of the firmware"),
)

CAN_MESSAGES: tuple[CanMessage, ...] = (
    CanMessage("SETPOINT_0_3", 0, 8, HOST, (_wheels(0, "speed setpoint"),),
               "Setpoints of wheels 0..3 for the coming SYNC; unused slots 0."),
    CanMessage("SETPOINT_4_7", 1, 8, HOST, (_wheels(4, "speed setpoint"),),
               "Setpoints of wheels 4..7; sent only when the robot has more than 4 wheels."),
    CanMessage("SYNC", 2, 4, HOST, (
        Field("seq", U16, _SEQ_DOC),
        _FLAGS,
        Field("crc8", U8, "CRC-8 over this tick's setpoint payload bytes then SYNC bytes 0..2"),
    ), "Applies the latched setpoints of this tick if the CRC-8 matches."),
    CanMessage("STOP", 3, 1, HOST, (_REASON,),
               "Motors to zero now; sent after the safe-stop ramp."),
    CanMessage("FEEDBACK_0_3", 4, 8, FIRMWARE, (_wheels(0, "measured speed"),),
               "Measured speeds of wheels 0..3 (controller units); unused slots 0."),
    CanMessage("FEEDBACK_4_7", 5, 8, FIRMWARE, (_wheels(4, "measured speed"),),
               "Measured speeds of wheels 4..7; only with more than 4 wheels."),
    CanMessage("STATUS", 6, 8, FIRMWARE, (
        Field("seq", U16, "seq of the last applied SYNC"),
        *_STATUS_FIELDS,
    ), "Firmware state, sent after the FEEDBACK frame(s) of the same sample."),
)

SERIAL_CRC_SIZE = 2
SERIAL_MESSAGES: tuple[SerialMessage, ...] = (
    SerialMessage("SETPOINT", 0x01, HOST, _SEQ_DOC, (
        _FLAGS,
        Field("n", U8, "wheel count n (1..8)"),
    ), Field("wheel", I16, "speed setpoint of each wheel (LSB = scale, rad/s)", count=MAX_WHEELS,
             scaled=True, unit="rad/s"),
        "Setpoints of all n wheels, applied on receipt if the CRC-16 matches."),
    SerialMessage("STOP", 0x03, HOST, "seq of the tick after the last setpoint sent", (_REASON,),
                  None, "Motors to zero now; sent after the safe-stop ramp."),
    SerialMessage("STATUS", 0x81, FIRMWARE, "seq of the last applied SETPOINT", (
        *_STATUS_FIELDS,
        Field("n", U8, "wheel count n (1..8)"),
    ), Field("wheel", I16, "measured speed of each wheel (LSB = scale, rad/s)", count=MAX_WHEELS,
             scaled=True, unit="rad/s"),
        "Firmware state and measured wheel speeds."),
)
SERIAL_RESERVED_TYPES = {0x02: "reserved (a serial SETPOINT applies on receipt; no SYNC needed)"}
SERIAL_MAX_DECODED = max(m.max_size for m in SERIAL_MESSAGES)
# COBS adds one code byte per started run of 254 bytes; every frame here is < 254.
SERIAL_MAX_ENCODED = SERIAL_MAX_DECODED + 1

CAN_BY_NAME = {m.name: m for m in CAN_MESSAGES}
CAN_BY_OFFSET = {m.id_offset: m for m in CAN_MESSAGES}
SERIAL_BY_NAME = {m.name: m for m in SERIAL_MESSAGES}
SERIAL_BY_TYPE = {m.type_code: m for m in SERIAL_MESSAGES}
CAN_ID_SPAN = max(m.id_offset for m in CAN_MESSAGES) + 1
# ids B..B+7 belong to the protocol; those not defined above are reserved.
RESERVED_ID_SPAN = 8
# the highest base id whose whole block B..B+7 still has 11-bit ids
MAX_BASE_ID = MAX_STANDARD_ID + 1 - max(CAN_ID_SPAN, RESERVED_ID_SPAN)


@dataclass(frozen=True)
class CrcSpec:
    """Rocksoft-model parameters of a CRC, with its check value over b"123456789"."""

    name: str
    width: int
    poly: int
    init: int
    refin: bool
    refout: bool
    xorout: int
    check: int


CRC8 = CrcSpec("CRC-8 (SMBus)", 8, 0x07, 0x00, False, False, 0x00, 0xF4)
CRC16 = CrcSpec("CRC-16/CCITT-FALSE", 16, 0x1021, 0xFFFF, False, False, 0x0000, 0x29B1)
CRC_CHECK_INPUT = b"123456789"


def frames_per_tick(n_wheels: int) -> int:
    """Setpoint frames per CAN tick for ``n_wheels`` (1..8), SYNC not counted."""
    return (n_wheels + WHEELS_PER_CAN_FRAME - 1) // WHEELS_PER_CAN_FRAME
