"""firmware_protocol: the omnistream native wire protocol (PROTOCOL.md), defined once.

``definition`` (with ``codes``) declares every message; the codec (``codec``, ``serial``,
``variants``), the frame-level latch (``latch``), the receiver state machine (``receiver``,
the twin of ``c/omni_receiver.h``) and the generated DBC, C header and PROTOCOL.md derive
from it (``python -m firmware_protocol generate``).  Imports nothing from ``streamer``.
"""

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
                       ControlConfigB, ControlHold, ControlPlay, ControlSegmentData, ControlSegmentEnd,
                       ControlSegmentHead, ControlSession, SerialControl, SerialFeedback, SerialSegment,
                       SerialSetpoint, SerialStatus, SerialStop, StatusBuffer, StatusClock, StatusCounters,
                       StatusEchoA, StatusEchoB, StatusFaults, StatusLink, StatusPieces, StatusRows, StatusState)
from .serial import (SerialErrors, SerialFrameError, SerialStreamDecoder, decode_serial_frame,
                     encode_serial_buffer, encode_serial_feedback, encode_serial_frame,
                     encode_serial_multiplexed, encode_serial_setpoint, encode_serial_stop,
                     encode_serial_ticks)

__all__ = [
    "AppliedSetpoint", "BUFFER_ROWS", "BusLoad", "CAN_FRAME_RECORD_SIZE", "CAN_MESSAGES", "CanFeedback",
    "CanLatch", "CanSetpoint", "CanStop", "CanSync", "CanTickFrames", "ConfigResult", "ControlClear",
    "ControlConfigA", "ControlConfigB", "ControlHold", "ControlOp", "ControlPlay", "ControlSegmentData",
    "ControlSegmentEnd", "ControlSegmentHead", "ControlSession", "SerialSegment", "StatusPieces",
    "DEFAULT_BASE_ID",
    "DEFAULT_CAN_BITRATE",
    "DEFAULT_SCALE_RADPS_PER_LSB", "DEFAULT_SERIAL_BAUD", "DecodeError", "EncodeError", "ErrorFlag", "Flag",
    "INT16_MAX", "INT16_MIN", "LatchErrors", "Mode", "Receiver", "ReceiverConfig", "ReceiverState",
    "SerialControl", "SerialFeedback", "StatusBuffer", "StatusClock", "StatusCounters", "StatusEchoA",
    "StatusEchoB", "StatusFaults", "StatusKind", "StatusLink", "StatusRows", "StatusState", "encode_serial_feedback", "encode_serial_multiplexed",
    "MAX_BASE_ID", "MAX_WHEELS", "PROTOCOL_VERSION", "ProtocolError", "SERIAL_MESSAGES", "SerialErrors",
    "SerialFrameError", "SerialSetpoint", "SerialStatus", "SerialStop", "SerialStreamDecoder",
    "StatusFlag", "StopReason", "WATCHDOG_MS", "can_frame_bits", "can_frame_record", "can_frame_records", "can_id", "can_load",
    "cobs_decode", "cobs_encode", "cobs_encode_rows", "crc16_ccitt_false", "crc8", "decode_can_frame",
    "decode_serial_frame", "encode_can_feedback", "encode_can_frame", "encode_can_stop",
    "encode_can_tick", "encode_can_ticks", "encode_serial_frame", "encode_serial_setpoint",
    "encode_serial_stop", "encode_serial_buffer", "encode_serial_ticks", "native_can_load", "serial_frame_bytes",
    "serial_load",
]
