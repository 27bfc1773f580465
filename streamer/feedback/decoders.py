"""What each controller says about its speed, decoded from the frame: pure functions.

Bytes in, measured values out, in the controller's own units (``units`` turns them
into rad/s at the wheel); None when the frame is not that message.  No state, no
I/O: the protocol registry points a protocol at its decoder, and a reader thread
calls it per received frame.

* native FEEDBACK: CAN ``FEEDBACK_0_3`` / ``FEEDBACK_4_7`` (ids B+4 / B+5), serial type
  0x82; int16 LSB per wheel, decoded by ``firmware_protocol`` (its one definition).
* ODrive CANSimple ``Get_Encoder_Estimates`` (cmd 0x009, 11-bit id ``node << 5 | cmd``):
  float32 LE Pos_Estimate (turns) at byte 0, Vel_Estimate (turns/s) at byte 4.
* VESC ``CAN_PACKET_STATUS`` (9; 29-bit id ``controller | 9 << 8``): int32 ERPM, int16
  current x 10 (A), int16 duty x 1000, big-endian (the firmware's ``buffer_append_*``).
* CiA 402 TPDO carrying 0x606C velocity actual value (INTEGER32, little-endian, at the
  byte offset the drive's TPDO mapping puts it; in the unit of 0x60FF).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import firmware_protocol as fp

ODRIVE_CMD_GET_ENCODER_ESTIMATES = 0x009
ODRIVE_NODE_SHIFT, ODRIVE_CMD_MASK = 5, 0x1F
VESC_CAN_PACKET_STATUS = 9
CIA402_VELOCITY_ACTUAL = 0x606C
CIA402_TPDO1_COB_ID_BASE = 0x180  # CiA 301 default: TPDO1 COB-ID = 0x180 + node id
CIA402_STATUSWORD_SIZE = 2        # the usual mapping: statusword 0x6041, then 0x606C
_ODRIVE = struct.Struct("<ff")
_VESC = struct.Struct(">ihh")
_I32 = struct.Struct("<i")
_FEEDBACK_IDS = tuple(m.id_offset for m in fp.CAN_MESSAGES if m.name.startswith("FEEDBACK_"))


@dataclass(frozen=True, slots=True)
class NativeFeedback:
    """Measured speeds of wheels ``first_wheel ..`` in LSB (motor side, ``scale`` rad/s each)."""

    first_wheel: int
    wheel_lsb: tuple[int, ...]


@dataclass(frozen=True, slots=True)
class OdriveEstimates:
    node_id: int
    pos_turns: float
    vel_turns_per_s: float


@dataclass(frozen=True, slots=True)
class VescStatus:
    controller_id: int
    erpm: int
    current_a: float
    duty: float


@dataclass(frozen=True, slots=True)
class Cia402Velocity:
    node_id: int
    velocity: int  # 0x606C, in the drive's velocity unit (rpm or counts/s at the motor)


def native_feedback_of(message: object) -> NativeFeedback | None:
    """The FEEDBACK among already decoded native messages (CAN or serial), else None."""
    if isinstance(message, fp.CanFeedback):
        return NativeFeedback(message.first_wheel, tuple(message.wheel_lsb))
    if isinstance(message, fp.SerialFeedback):
        return NativeFeedback(0, tuple(message.wheel_lsb))
    return None


def decode_native_can(arbitration_id: int, data: bytes | bytearray | memoryview,
                      base_id: int = fp.DEFAULT_BASE_ID) -> NativeFeedback | None:
    """A native CAN FEEDBACK frame (B+4: wheels 0..3, B+5: wheels 4..7), else None.

    A frame with a FEEDBACK id but the wrong length is not feedback (None).
    """
    if arbitration_id - base_id not in _FEEDBACK_IDS:
        return None
    try:
        return native_feedback_of(fp.decode_can_frame(arbitration_id, data, base_id))
    except fp.DecodeError:
        return None


def decode_native_serial(encoded: bytes | bytearray | memoryview) -> NativeFeedback | None:
    """A native serial frame as received (COBS, without its 0x00 delimiter): its FEEDBACK
    (type 0x82), else None (another type, or a frame that does not decode)."""
    try:
        return native_feedback_of(fp.decode_serial_frame(encoded))
    except fp.DecodeError:
        return None


def decode_odrive_estimates(arbitration_id: int, data: bytes | bytearray | memoryview,
                            is_extended_id: bool = False) -> OdriveEstimates | None:
    """An ODrive ``Get_Encoder_Estimates`` frame, else None."""
    if (is_extended_id or arbitration_id > 0x7FF or len(data) != 8
            or arbitration_id & ODRIVE_CMD_MASK != ODRIVE_CMD_GET_ENCODER_ESTIMATES):
        return None
    pos, vel = _ODRIVE.unpack(bytes(data))
    return OdriveEstimates(arbitration_id >> ODRIVE_NODE_SHIFT, pos, vel)


def decode_vesc_status(arbitration_id: int, data: bytes | bytearray | memoryview,
                       is_extended_id: bool = True) -> VescStatus | None:
    """A VESC ``CAN_PACKET_STATUS`` frame, else None."""
    if not is_extended_id or arbitration_id >> 8 != VESC_CAN_PACKET_STATUS or len(data) != 8:
        return None
    erpm, current_x10, duty_x1000 = _VESC.unpack(bytes(data))
    return VescStatus(arbitration_id & 0xFF, erpm, current_x10 / 10.0, duty_x1000 / 1000.0)


def decode_cia402_velocity(arbitration_id: int, data: bytes | bytearray | memoryview,
                           is_extended_id: bool = False, *,
                           cob_id_base: int = CIA402_TPDO1_COB_ID_BASE,
                           offset: int = CIA402_STATUSWORD_SIZE) -> Cia402Velocity | None:
    """A TPDO (COB-ID ``cob_id_base + node``, node 1..127) with 0x606C at byte ``offset``,
    else None (another id, or too short to hold it)."""
    node = arbitration_id - cob_id_base
    if is_extended_id or not 1 <= node <= 127 or len(data) < offset + _I32.size:
        return None
    (value,) = _I32.unpack_from(bytes(data), offset)
    return Cia402Velocity(node, value)
