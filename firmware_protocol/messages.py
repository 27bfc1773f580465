"""Decoded messages of the native protocol as frozen value objects.

Field names follow ``definition`` (array fields get the ``_lsb`` suffix: raw int16
controller units, physical value = raw * scale rad/s).  Enum-typed fields hold the
enum member when the value is known and the plain int otherwise (reserved codes).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from .definition import (ConfigResult, ControlOp, ErrorFlag, Flag, Mode, ReceiverState, StatusFlag,
                         StatusKind, StopReason)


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
    """STOP: ramp to zero now (EMERGENCY latches)."""

    reason: StopReason | int


@dataclass(frozen=True)
class CanFeedback:
    """FEEDBACK_0_3 / FEEDBACK_4_7: measured wheel speeds (firmware to host)."""

    first_wheel: int
    wheel_lsb: tuple[int, int, int, int]


@dataclass(frozen=True)
class ControlConfigA:
    """CONTROL CONFIG_A: the host's wheel count, mode and rate (handshake, first half)."""

    token: int
    wheels: int
    mode: Mode | int
    rate_mhz: int


@dataclass(frozen=True)
class ControlConfigB:
    """CONTROL CONFIG_B: the host's accel step and scale (handshake, second half)."""

    token: int
    accel_step: int
    scale: float


@dataclass(frozen=True)
class ControlPlay:
    """CONTROL PLAY: play the ring from the play index."""


@dataclass(frozen=True)
class ControlHold:
    """CONTROL HOLD: stop playing, keep the queue, ramp to zero."""


@dataclass(frozen=True)
class ControlClear:
    """CONTROL CLEAR: discard the queue; the next row to play is ``seq``."""

    seq: int


@dataclass(frozen=True)
class ControlSession:
    """CONTROL SESSION: the session id the host drew for this handshake (protocol 3, first frame)."""

    token: int
    session: int


@dataclass(frozen=True)
class ControlSegmentHead:
    """CONTROL SEGMENT_HEAD: a piece's first frame (segments mode); ``tag`` = wheel | number mod 32 << 3."""

    tag: int
    start: int
    head: int


@dataclass(frozen=True)
class ControlSegmentData:
    """CONTROL SEGMENT_DATA: 6 coefficient bytes of the piece of the SEGMENT_HEAD before it;
    ``tag`` = wheel | fragment (1..3) << 3 | number mod 8 << 5."""

    tag: int
    data: tuple[int, int, int, int, int, int]


@dataclass(frozen=True)
class ControlSegmentEnd:
    """CONTROL SEGMENT_END: the tick after the table's last (segments mode)."""

    end: int


@dataclass(frozen=True)
class StatusState:
    """STATUS page STATE: state, status and error bits, and the firmware's boot and session ids."""

    state: ReceiverState | int
    status: StatusFlag
    errors: ErrorFlag
    boot_id: int
    session: int


@dataclass(frozen=True)
class StatusBuffer:
    """STATUS page BUFFER (buffered playback)."""

    state: ReceiverState | int
    play: int
    level: int
    holes: int


@dataclass(frozen=True)
class StatusEchoA:
    """STATUS page ECHO_A: the firmware's version, wheel count, modes and rate."""

    version: int
    wheels: int
    modes: Mode
    rate_mhz: int


@dataclass(frozen=True)
class StatusEchoB:
    """STATUS page ECHO_B: handshake result bits, the firmware's accel step and scale."""

    result: ConfigResult
    accel_step: int
    scale: float


@dataclass(frozen=True)
class StatusCounters:
    """STATUS page COUNTERS: the firmware's version and three counters (each mod 65536)."""

    version: int
    seq_gaps: int
    crc_errors: int
    missing_setpoint: int


@dataclass(frozen=True)
class StatusClock:
    """STATUS page CLOCK: the tick counter and, at the end of that tick, the play index (buffered)
    or the last applied seq (live)."""

    state: ReceiverState | int
    seq: int
    tick: int


@dataclass(frozen=True)
class StatusFaults:
    """STATUS page FAULTS (counters mod 65536)."""

    state: ReceiverState | int
    watchdog_trips: int
    underruns: int
    rx_errors: int


@dataclass(frozen=True)
class StatusLink:
    """STATUS page LINK (counters mod 65536)."""

    state: ReceiverState | int
    bad_frames: int
    serial_errors: int
    overwritten: int


@dataclass(frozen=True)
class StatusRows:
    """STATUS page ROWS (counters mod 65536)."""

    state: ReceiverState | int
    applied: int
    stale: int
    slot_busy: int


@dataclass(frozen=True)
class StatusPieces:
    """STATUS page PIECES (segments mode; counters mod 65536)."""

    state: ReceiverState | int
    queued: int
    refused: int
    skipped: int


ControlValue = (ControlConfigA | ControlConfigB | ControlPlay | ControlHold | ControlClear | ControlSession
                | ControlSegmentHead | ControlSegmentData | ControlSegmentEnd)
StatusValue = (StatusState | StatusBuffer | StatusEchoA | StatusEchoB | StatusCounters | StatusClock
               | StatusFaults | StatusLink | StatusRows | StatusPieces)
VARIANT_CLASSES: dict[str, dict[str, type]] = {
    "CONTROL": {"CONFIG_A": ControlConfigA, "CONFIG_B": ControlConfigB, "PLAY": ControlPlay,
                "HOLD": ControlHold, "CLEAR": ControlClear, "SESSION": ControlSession,
                "SEGMENT_HEAD": ControlSegmentHead, "SEGMENT_DATA": ControlSegmentData,
                "SEGMENT_END": ControlSegmentEnd},
    "STATUS": {"STATE": StatusState, "BUFFER": StatusBuffer, "ECHO_A": StatusEchoA,
               "ECHO_B": StatusEchoB, "COUNTERS": StatusCounters, "CLOCK": StatusClock,
               "FAULTS": StatusFaults, "LINK": StatusLink, "ROWS": StatusRows, "PIECES": StatusPieces},
}


@dataclass(frozen=True)
class SerialSetpoint:
    """Serial SETPOINT (type 0x01): all wheels of one tick (live) or one queued row (QUEUE)."""

    seq: int
    flags: Flag
    wheel_lsb: tuple[int, ...]


@dataclass(frozen=True)
class SerialStop:
    """Serial STOP (type 0x03)."""

    seq: int
    reason: StopReason | int


@dataclass(frozen=True)
class SerialSegment:
    """Serial SEGMENT (type 0x06): one whole piece; ``seq`` is its start tick, ``tag`` = wheel |
    number mod 32 << 3, ``head`` its head word, ``coeff`` C0..Cd."""

    seq: int
    tag: int
    head: int
    coeff: tuple[int, ...]


@dataclass(frozen=True)
class SerialControl:
    """Serial CONTROL (type 0x05): one CONTROL opcode and its fields."""

    seq: int
    op: ControlValue


@dataclass(frozen=True)
class SerialStatus:
    """Serial STATUS (type 0x81): one STATUS page."""

    seq: int
    page: StatusValue


@dataclass(frozen=True)
class SerialFeedback:
    """Serial FEEDBACK (type 0x82): measured wheel speeds."""

    seq: int
    wheel_lsb: tuple[int, ...]


CanMessageValue = CanSetpoint | CanSync | CanStop | CanFeedback | StatusValue | ControlValue
SerialMessageValue = SerialSetpoint | SerialStop | SerialControl | SerialStatus | SerialFeedback | SerialSegment

ENUMS: dict[str, type[enum.IntEnum] | type[enum.IntFlag]] = {
    "Flag": Flag, "StopReason": StopReason, "StatusFlag": StatusFlag, "ErrorFlag": ErrorFlag,
    "ReceiverState": ReceiverState, "Mode": Mode, "ControlOp": ControlOp, "StatusKind": StatusKind,
    "ConfigResult": ConfigResult}


def enum_value(enum_name: str, value: int) -> int:
    """``value`` as a member of the named enum when it is a known code, else the int."""
    if not enum_name:
        return value
    try:
        return ENUMS[enum_name](value)
    except ValueError:
        return value
