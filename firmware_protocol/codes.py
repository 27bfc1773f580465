"""Codes of the native protocol: flags, reasons, states, opcodes, pages and what each means.

Part of the one definition (``definition`` re-exports every name); the generated C header,
DBC and PROTOCOL.md take their names, values and meanings from here.
"""

from __future__ import annotations

import enum


class Flag(enum.IntFlag):
    """Tick flags carried by CAN SYNC and serial SETPOINT frames (u8)."""

    ENABLE = 1
    LAST = 2
    STOP = 4
    QUEUE = 8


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
    LATCHED = 16
    BUFFERED = 32
    PLAYING = 64
    UNDERRUN = 128


class ReceiverState(enum.IntEnum):
    """State of the firmware's receiver (u8 in STATUS)."""

    DISARMED = 0
    ARMED = 1
    STOPPING = 2
    LATCHED = 3


class Mode(enum.IntFlag):
    """Playback modes (u8 bit set): what the firmware supports, one bit in CONFIG."""

    LIVE = 1
    BUFFERED = 2
    SEGMENTS = 4


class ControlOp(enum.IntEnum):
    """Opcode of a CONTROL frame (byte 0), host to firmware."""

    CONFIG_A = 1
    CONFIG_B = 2
    PLAY = 3
    HOLD = 4
    CLEAR = 5
    SESSION = 6
    SEGMENT_HEAD = 7
    SEGMENT_DATA = 8
    SEGMENT_END = 9


class StatusKind(enum.IntEnum):
    """Page of a STATUS frame (byte 0), firmware to host."""

    STATE = 0
    BUFFER = 1
    ECHO_A = 2
    ECHO_B = 3
    COUNTERS = 4
    CLOCK = 5
    FAULTS = 6
    LINK = 7
    ROWS = 8
    PIECES = 9


class ConfigResult(enum.IntFlag):
    """Handshake answer bits in STATUS ECHO_B (u8); 0 = the CONFIG was accepted."""

    WHEELS = 1
    SCALE = 2
    RATE = 4
    ACCEL = 8
    MODE = 16
    INCOMPLETE = 32
    BUSY = 64
    LATCHED = 128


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
        "ENABLE": "drive the motors with this tick's setpoints; clear: ramp to zero (DISARMED)",
        "LAST": "this tick is the final table row",
        "STOP": "this tick is part of the host's safe-stop ramp: the firmware ramps to zero itself",
        "QUEUE": "buffered mode: store this row in the ring at its seq, play it at its own tick",
    },
    StopReason: {
        "END_OF_TABLE": "the table played to its end",
        "OPERATOR_ABORT": "Ctrl-C / SIGTERM on the host",
        "FAULT": "host-side error (bus error, deadline policy, exception)",
        "EMERGENCY": "emergency stop; also how to treat an unknown reason code",
    },
    StatusFlag: {
        "ENABLED": "state ARMED: motors are driven from received setpoints",
        "WATCHDOG": "the last ramp-out was a watchdog trip (cleared on arming)",
        "STOPPED": "the last ramp-out was a STOP (frame, STOP-ramp tick, or a buffered table's end; cleared on arming)",
        "FAULT": "a drive fault is active (see the error bits)",
        "LATCHED": "an EMERGENCY STOP latched the receiver (state LATCHED)",
        "BUFFERED": "the configured mode plays a ring: buffered or segments",
        "PLAYING": "buffered or segments mode: the ring is being played",
        "UNDERRUN": "the last ramp-out was an underrun (cleared on arming)",
    },
    ReceiverState: {
        "DISARMED": "output zero; only the first ENABLE row of a session arms (section 5.2)",
        "ARMED": "output follows the setpoints, at most the accel step per tick",
        "STOPPING": "ramping the output to zero at the accel step, then DISARMED",
        "LATCHED": "EMERGENCY: output ramped to zero, rows ignored until STOP 0..2, then a new handshake "
                   "(or, live, a row without ENABLE)",
    },
    Mode: {
        "LIVE": "live: apply each tick's setpoints at the next firmware tick (v1)",
        "BUFFERED": "buffered: queue rows by seq, play row k at firmware tick k after PLAY (v2)",
        "SEGMENTS": "segments: per-wheel polynomial pieces queued by tick, evaluated by the firmware at each tick "
                    "(firmware built with OMNI_RX_SEGMENTS)",
    },
    ControlOp: {
        "CONFIG_A": "handshake, first half: token, wheel count, mode, rate",
        "CONFIG_B": "handshake, second half (same token): accel step, scale; the firmware answers",
        "PLAY": "buffered: start (or resume) playing at the play index, one row per tick",
        "HOLD": "buffered: stop playing, keep the queue, ramp to zero; PLAY resumes",
        "CLEAR": "buffered: discard the queue, stop playing, set the play index to seq",
        "SESSION": "handshake, first frame (v3): token and the session id the host drew",
        "SEGMENT_HEAD": "segments: a piece's first frame: wheel, piece number, start tick, head word",
        "SEGMENT_DATA": "segments: the next 6 bytes of that piece's coefficients",
        "SEGMENT_END": "segments: the tick after the table's last (playing stops there)",
    },
    StatusKind: {
        "STATE": "receiver state, status and error bits, boot id, session id",
        "BUFFER": "buffered or segments mode: play index, ring level, holes",
        "ECHO_A": "handshake answer, first half: version, wheels, modes, rate",
        "ECHO_B": "handshake answer, second half: result bits, accel step, scale",
        "COUNTERS": "version and the link's first error counters (seq gaps, CRC, missing setpoints)",
        "CLOCK": "the free-running tick counter with the play index (buffered) or last applied seq (live)",
        "FAULTS": "watchdog trips, underruns, rejected frames and rows",
        "LINK": "bad CAN frames, serial errors, overwritten live rows",
        "ROWS": "rows applied, stale rows ignored, ring slots busy at their tick",
        "PIECES": "segments mode: pieces queued, refused or broken, and skipped",
    },
    ConfigResult: {
        "WHEELS": "wheel count differs from the firmware's",
        "SCALE": "scale differs from the firmware's",
        "RATE": "rate differs from the firmware's",
        "ACCEL": "accel step is 0 or above the firmware's",
        "MODE": "mode is not one supported bit",
        "INCOMPLETE": "CONFIG_B without the CONFIG_A of the same token just before it",
        "BUSY": "CONFIG while not DISARMED or while the ring plays, whatever its session (nothing changed)",
        "LATCHED": "CONFIG while an EMERGENCY latches the receiver and no STOP 0..2 followed it (nothing changed)",
    },
    ErrorFlag: {
        "DRIVER": "motor driver reported a fault",
        "OVERCURRENT": "current limit tripped",
        "OVERTEMPERATURE": "driver or motor over temperature",
        "UNDERVOLTAGE": "supply below the driver's minimum",
        "ENCODER": "wheel speed measurement lost",
    },
}

FLAG_ENUMS: tuple[type[enum.IntFlag], ...] = (Flag, StatusFlag, ErrorFlag, Mode, ConfigResult)
REASON_ENUMS: tuple[type[enum.IntEnum], ...] = (StopReason, ReceiverState, ControlOp, StatusKind)
