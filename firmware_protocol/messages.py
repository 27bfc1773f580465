"""Decoded messages of the native protocol as frozen value objects.

Field names follow ``definition`` (array fields get the ``_lsb`` suffix: raw int16
controller units, physical value = raw * scale rad/s).  Enum-typed fields hold the
enum member when the value is known and the plain int otherwise (reserved codes).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from .definition import ErrorFlag, Flag, StatusFlag, StopReason


@dataclass(frozen=True)
class CanSetpoint:
    """SETPOINT_0_3 (first_wheel 0) or SETPOINT_4_7 (first_wheel 4)."""

    first_wheel: int
    wheel_lsb: tuple[int, int, int, int]


@dataclass(frozen=True)
class CanSync:
    """SYNC: applies the latched setpoints of tick ``seq``."""

    seq: int
    flags: Flag
    crc8: int


@dataclass(frozen=True)
class CanStop:
    """STOP: motors to zero now."""

    reason: StopReason | int


@dataclass(frozen=True)
class CanFeedback:
    """FEEDBACK_0_3 / FEEDBACK_4_7: measured wheel speeds (firmware to host)."""

    first_wheel: int
    wheel_lsb: tuple[int, int, int, int]


@dataclass(frozen=True)
class CanStatus:
    """STATUS: firmware state (firmware to host)."""

    seq: int
    status: StatusFlag
    errors: ErrorFlag
    rx_errors: int
    seq_gaps: int
    watchdog_trips: int
    version: int


@dataclass(frozen=True)
class SerialSetpoint:
    """Serial SETPOINT (type 0x01): all wheels of one tick, applied on receipt."""

    seq: int
    flags: Flag
    wheel_lsb: tuple[int, ...]


@dataclass(frozen=True)
class SerialStop:
    """Serial STOP (type 0x03)."""

    seq: int
    reason: StopReason | int


@dataclass(frozen=True)
class SerialStatus:
    """Serial STATUS (type 0x81): firmware state and measured wheel speeds."""

    seq: int
    status: StatusFlag
    errors: ErrorFlag
    rx_errors: int
    seq_gaps: int
    watchdog_trips: int
    version: int
    wheel_lsb: tuple[int, ...]


CanMessageValue = CanSetpoint | CanSync | CanStop | CanFeedback | CanStatus
SerialMessageValue = SerialSetpoint | SerialStop | SerialStatus

ENUMS: dict[str, type[enum.IntEnum] | type[enum.IntFlag]] = {
    "Flag": Flag, "StopReason": StopReason, "StatusFlag": StatusFlag, "ErrorFlag": ErrorFlag}


def enum_value(enum_name: str, value: int) -> int:
    """``value`` as a member of the named enum when it is a known code, else the int."""
    if not enum_name:
        return value
    try:
        return ENUMS[enum_name](value)
    except ValueError:
        return value
