"""firmware_protocol: the omnistream native wire protocol (PROTOCOL.md), defined once.

``definition`` (with ``codes``) declares every message; the codec (``codec``, ``serial``,
``variants``), the frame-level latch (``latch``), the receiver state machine (``receiver``,
the twin of ``c/omni_receiver.h``) and the generated DBC, C header and PROTOCOL.md derive
from it (``python -m firmware_protocol generate``).  Imports nothing from ``streamer``.

The names below are imported from their modules on first use (PEP 562), so that
``import firmware_protocol`` costs only what a command uses: ``omnistream plan`` reads a
few constants of ``definition`` and never loads the codec, the receiver or the latch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .busload import BusLoad, can_frame_bits, can_load, native_can_load, serial_frame_bytes, serial_load
    from .cobs import cobs_decode, cobs_encode, cobs_encode_rows
    from .codec import (CAN_FRAME_RECORD_SIZE, CanTickFrames, can_frame_record, can_frame_records, can_id,
                        decode_can_frame, encode_can_feedback, encode_can_frame, encode_can_stop,
                        encode_can_tick, encode_can_ticks)
    from .crc import crc8, crc16_ccitt_false
    from .definition import (BUFFER_ROWS, CAN_MESSAGES, DEFAULT_BASE_ID, DEFAULT_CAN_BITRATE,
                             DEFAULT_SCALE_RADPS_PER_LSB, DEFAULT_SERIAL_BAUD, INT16_MAX, INT16_MIN,
                             MAX_BASE_ID, MAX_WHEELS, PROTOCOL_VERSION,
                             SERIAL_MESSAGES, WATCHDOG_MS, ConfigResult, ControlOp, ErrorFlag, Flag, Mode,
                             ReceiverState, StatusFlag, StatusKind, StopReason)
    from .errors import DecodeError, EncodeError, ProtocolError
    from .latch import AppliedSetpoint, CanLatch, LatchErrors
    from .receiver import Receiver, ReceiverConfig
    from .messages import (CanFeedback, CanSetpoint, CanStop, CanSync, ControlClear, ControlConfigA,
                           ControlConfigB, ControlHold, ControlPlay, ControlSegmentData,
                           ControlSegmentEnd, ControlSegmentHead, ControlSession, SerialControl,
                           SerialFeedback, SerialSegment, SerialSetpoint, SerialStatus, SerialStop,
                           StatusBuffer, StatusClock, StatusCounters, StatusEchoA, StatusEchoB,
                           StatusFaults, StatusLink, StatusPieces, StatusRows, StatusState)
    from .serial import (SerialErrors, SerialFrameError, SerialStreamDecoder, decode_serial_frame,
                         encode_serial_buffer, encode_serial_feedback, encode_serial_frame,
                         encode_serial_multiplexed, encode_serial_setpoint, encode_serial_stop,
                         encode_serial_ticks)

# module -> the public names it gives the package
_EXPORTS: dict[str, tuple[str, ...]] = {
    "busload": ("BusLoad", "can_frame_bits", "can_load", "native_can_load", "serial_frame_bytes",
                "serial_load"),
    "cobs": ("cobs_decode", "cobs_encode", "cobs_encode_rows"),
    "codec": ("CAN_FRAME_RECORD_SIZE", "CanTickFrames", "can_frame_record", "can_frame_records",
              "can_id", "decode_can_frame", "encode_can_feedback", "encode_can_frame",
              "encode_can_stop", "encode_can_tick", "encode_can_ticks"),
    "crc": ("crc8", "crc16_ccitt_false"),
    "definition": ("BUFFER_ROWS", "CAN_MESSAGES", "DEFAULT_BASE_ID", "DEFAULT_CAN_BITRATE",
                   "DEFAULT_SCALE_RADPS_PER_LSB", "DEFAULT_SERIAL_BAUD", "INT16_MAX", "INT16_MIN",
                   "MAX_BASE_ID", "MAX_WHEELS", "PROTOCOL_VERSION", "SERIAL_MESSAGES",
                   "WATCHDOG_MS", "ConfigResult", "ControlOp", "ErrorFlag", "Flag", "Mode",
                   "ReceiverState", "StatusFlag", "StatusKind", "StopReason"),
    "errors": ("DecodeError", "EncodeError", "ProtocolError"),
    "latch": ("AppliedSetpoint", "CanLatch", "LatchErrors"),
    "receiver": ("Receiver", "ReceiverConfig"),
    "messages": ("CanFeedback", "CanSetpoint", "CanStop", "CanSync", "ControlClear",
                 "ControlConfigA", "ControlConfigB", "ControlHold", "ControlPlay",
                 "ControlSegmentData", "ControlSegmentEnd", "ControlSegmentHead", "ControlSession",
                 "SerialControl", "SerialFeedback", "SerialSegment", "SerialSetpoint", "SerialStatus",
                 "SerialStop", "StatusBuffer", "StatusClock", "StatusCounters", "StatusEchoA",
                 "StatusEchoB", "StatusFaults", "StatusLink", "StatusPieces", "StatusRows",
                 "StatusState"),
    "serial": ("SerialErrors", "SerialFrameError", "SerialStreamDecoder", "decode_serial_frame",
               "encode_serial_buffer", "encode_serial_feedback", "encode_serial_frame",
               "encode_serial_multiplexed", "encode_serial_setpoint", "encode_serial_stop",
               "encode_serial_ticks"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = sorted(_MODULE_OF)


def __getattr__(name: str) -> Any:
    """Import the module that defines ``name`` (once), then hand out its value."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
