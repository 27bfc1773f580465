"""CAN codec of the native protocol: per-tick frames, the vectorised table encoder,
and decoding of any frame of the protocol's id block.

The ``struct.Struct`` of each message is compiled once from ``definition``.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ._checks import (check_base_id, check_flags_column, check_int, check_seq, check_wheel_table,
                      check_wheels)
from .crc import crc8, crc8_columns
from .definition import (CAN_BY_NAME, CAN_BY_OFFSET, DEFAULT_BASE_ID,
                         WHEELS_PER_CAN_FRAME, CanMessage, frames_per_tick)
from .errors import DecodeError, EncodeError
from .messages import CanFeedback, CanMessageValue, CanSetpoint, CanStop, CanSync, enum_value
from .variants import pack_variant, unpack_variant, variant_of

STRUCTS: dict[str, struct.Struct] = {m.name: struct.Struct(m.struct_format) for m in CAN_BY_NAME.values()
                                     if not m.variants}
_SETPOINT = STRUCTS["SETPOINT_0_3"]
_SYNC_HEAD = struct.Struct("<HB")
_SETPOINT_NAMES = ("SETPOINT_0_3", "SETPOINT_4_7")
_FEEDBACK_NAMES = ("FEEDBACK_0_3", "FEEDBACK_4_7")


def can_id(name: str, base_id: int = DEFAULT_BASE_ID) -> int:
    """Arbitration id of the message ``name`` (e.g. "SYNC") for ``base_id``.

    Raises ``EncodeError`` for an unknown name or a base id out of range.
    """
    if name not in CAN_BY_NAME:
        raise EncodeError(f"no CAN message named {name!r}")
    return check_base_id(base_id) + CAN_BY_NAME[name].id_offset


def _padded_banks(values: tuple[int, ...]) -> list[tuple[int, ...]]:
    count = frames_per_tick(len(values))
    padded = values + (0,) * (count * WHEELS_PER_CAN_FRAME - len(values))
    return [padded[i:i + WHEELS_PER_CAN_FRAME] for i in range(0, len(padded), WHEELS_PER_CAN_FRAME)]


def encode_can_tick(wheel_lsb: Sequence[int], seq: int, flags: int,
                    base_id: int = DEFAULT_BASE_ID) -> list[tuple[int, bytes]]:
    """Frames of one tick: SETPOINT_0_3 [, SETPOINT_4_7], then SYNC with its CRC-8.

    ``wheel_lsb``: 1..8 int16 setpoints (controller LSB); ``seq`` is sent mod 65536.
    Returns (arbitration_id, data) pairs in send order.  Raises ``EncodeError``.
    """
    base = check_base_id(base_id)
    values = check_wheels(wheel_lsb)
    frames = [(base + i, _SETPOINT.pack(*bank)) for i, bank in enumerate(_padded_banks(values))]
    head = _SYNC_HEAD.pack(check_seq(seq), check_int("flags", flags, 0, 0xFF))
    crc = crc8(head, crc8(b"".join(data for _, data in frames)))
    frames.append((base + CAN_BY_NAME["SYNC"].id_offset, head + bytes((crc,))))
    return frames


@dataclass(frozen=True)
class CanTickFrames:
    """Every tick of a table encoded before streaming starts.

    ``data[row, j, :dlcs[j]]`` is the payload of frame j of tick ``row``, sent with
    ``arbitration_ids[j]``; frames of a tick are sent in order j = 0, 1, ...
    """

    arbitration_ids: tuple[int, ...]
    dlcs: tuple[int, ...]
    data: np.ndarray  # (rows, frames_per_tick, 8) uint8, read-only

    @property
    def rows(self) -> int:
        return int(self.data.shape[0])

    @property
    def frames_per_tick(self) -> int:
        return len(self.arbitration_ids)

    def tick(self, row: int) -> list[tuple[int, bytes]]:
        """The (arbitration_id, data) frames of tick ``row``."""
        return [(can_id_, self.data[row, j, :dlc].tobytes())
                for j, (can_id_, dlc) in enumerate(zip(self.arbitration_ids, self.dlcs))]

    def records(self) -> np.ndarray:
        """Every frame as a Linux ``struct can_frame``: (rows, frames_per_tick, 16) uint8, read-only.

        See :func:`can_frame_records`; ``records()[row, j]`` is frame j of tick ``row``.
        """
        return can_frame_records(self.arbitration_ids, self.dlcs, self.data)


CAN_FRAME_RECORD_SIZE = 16  # sizeof(struct can_frame) in <linux/can.h>
_CAN_EFF_FLAG = 0x80000000
_CAN_RECORD_HEAD = struct.Struct("=IBB1xB")  # can_id, len, flags, pad, len8_dlc (host order)


def can_frame_record(arbitration_id: int, data: bytes | bytearray | memoryview,
                     is_extended_id: bool = False) -> bytes:
    """One frame as the 16 bytes of a Linux ``struct can_frame`` (what SocketCAN's CAN_RAW takes).

    Layout: u32 can_id in host byte order (little-endian on x86 and ARM; bit 31 set for an
    extended id), u8 len, u8 flags = 0, u8 pad = 0, u8 len8_dlc = len (as python-can packs
    it), 8 data bytes padded with zeros.  Raises ``EncodeError`` for more than 8 data bytes
    or an id out of range.
    """
    payload = bytes(data)
    if len(payload) > 8:
        raise EncodeError(f"{len(payload)} data bytes; a classical CAN frame carries at most 8")
    limit = 0x1FFFFFFF if is_extended_id else 0x7FF
    ident = check_int("arbitration_id", arbitration_id, 0, limit)
    head = _CAN_RECORD_HEAD.pack(ident | (_CAN_EFF_FLAG if is_extended_id else 0), len(payload), 0,
                                 len(payload))
    return head + payload.ljust(8, b"\x00")


def can_frame_records(arbitration_ids: Sequence[int], dlcs: Sequence[int],
                      data: np.ndarray) -> np.ndarray:
    """Vectorised :func:`can_frame_record` for standard ids: one array of raw frames.

    ``data`` is (rows, frames, 8) uint8 (bytes past a frame's DLC must be zero), frame j
    of every row is sent with ``arbitration_ids[j]`` and ``dlcs[j]``.  Returns
    (rows, frames, 16) uint8, C-contiguous and read-only.  Raises ``EncodeError``.
    """
    rows, frames, width = data.shape
    if width != 8 or len(arbitration_ids) != frames or len(dlcs) != frames:
        raise EncodeError(f"data {data.shape} does not match {len(arbitration_ids)} ids and "
                          f"{len(dlcs)} DLCs of 8-byte frames")
    head = np.frombuffer(b"".join(can_frame_record(ident, bytes(dlc))[:8]
                                  for ident, dlc in zip(arbitration_ids, dlcs)), dtype=np.uint8)
    out = np.empty((rows, frames, CAN_FRAME_RECORD_SIZE), dtype=np.uint8)
    out[:, :, :8] = head.reshape(frames, 8)
    out[:, :, 8:] = data
    out.flags.writeable = False
    return out


def encode_can_ticks(wheel_lsb: np.ndarray, seq0: int, flags: np.ndarray | int,
                     base_id: int = DEFAULT_BASE_ID) -> CanTickFrames:
    """Vectorised ``encode_can_tick`` for a (rows, n) int16 table; row k gets seq0 + k.

    ``flags`` is (rows,) uint8 or one value for all rows.  Raises ``EncodeError``.
    """
    base = check_base_id(base_id)
    table = check_wheel_table(wheel_lsb)
    rows, n_wheels = table.shape
    flag_column = check_flags_column(flags, rows)
    banks = frames_per_tick(n_wheels)
    padded = np.zeros((rows, banks * WHEELS_PER_CAN_FRAME), dtype="<i2")
    padded[:, :n_wheels] = table
    payload = padded.view(np.uint8).reshape(rows, banks * 8)
    seq = (np.arange(rows, dtype=np.int64) + check_seq(seq0)) & 0xFFFF
    sync = np.zeros((rows, 8), dtype=np.uint8)
    sync[:, 0] = seq & 0xFF
    sync[:, 1] = seq >> 8
    sync[:, 2] = flag_column
    sync[:, 3] = crc8_columns(sync[:, :3], crc8_columns(payload))
    data = np.concatenate([payload.reshape(rows, banks, 8), sync[:, None, :]], axis=1)
    data.flags.writeable = False
    sync_msg = CAN_BY_NAME["SYNC"]
    ids = tuple(base + CAN_BY_NAME[name].id_offset for name in _SETPOINT_NAMES[:banks])
    return CanTickFrames(ids + (base + sync_msg.id_offset,), (8,) * banks + (sync_msg.dlc,), data)


def encode_can_stop(reason: int, base_id: int = DEFAULT_BASE_ID) -> tuple[int, bytes]:
    """The STOP frame with u8 ``reason`` (a ``StopReason``).  Raises ``EncodeError``."""
    return (can_id("STOP", base_id), STRUCTS["STOP"].pack(check_int("reason", reason, 0, 0xFF)))


def encode_can_feedback(wheel_lsb: Sequence[int], base_id: int = DEFAULT_BASE_ID) -> list[tuple[int, bytes]]:
    """FEEDBACK_0_3 [, FEEDBACK_4_7] frames of measured speeds (firmware side)."""
    base = check_base_id(base_id)
    banks = _padded_banks(check_wheels(wheel_lsb))
    return [(base + CAN_BY_NAME[_FEEDBACK_NAMES[i]].id_offset, _SETPOINT.pack(*bank))
            for i, bank in enumerate(banks)]


def _message_for(message: CanMessageValue) -> CanMessage:
    if isinstance(message, (CanSetpoint, CanFeedback)):
        names = _SETPOINT_NAMES if isinstance(message, CanSetpoint) else _FEEDBACK_NAMES
        if message.first_wheel not in (0, WHEELS_PER_CAN_FRAME):
            raise EncodeError(f"first_wheel {message.first_wheel}; expected 0 or 4")
        return CAN_BY_NAME[names[message.first_wheel // WHEELS_PER_CAN_FRAME]]
    by_type = {CanSync: "SYNC", CanStop: "STOP"}
    if type(message) not in by_type:
        raise EncodeError(f"not a CAN message: {message!r}")
    return CAN_BY_NAME[by_type[type(message)]]


def encode_can_frame(message: CanMessageValue, base_id: int = DEFAULT_BASE_ID) -> tuple[int, bytes]:
    """Any decoded CAN message back to (arbitration_id, data); inverse of ``decode_can_frame``.

    Raises ``EncodeError`` if a field does not fit its wire type.
    """
    multiplexed = variant_of(message)
    if multiplexed is not None:
        return (check_base_id(base_id) + CAN_BY_NAME[multiplexed[0]].id_offset, pack_variant(message))
    spec = _message_for(message)
    values: list[int] = []
    for field in spec.fields:
        raw = getattr(message, "wheel_lsb" if field.count > 1 else field.name)
        items = tuple(raw) if field.count > 1 else (raw,)
        if len(items) != field.count:
            raise EncodeError(f"{spec.name}.{field.name}: {len(items)} values, expected {field.count}")
        values += [check_int(f"{spec.name}.{field.name}", v, int(field.wire.min_value), int(field.wire.max_value))
                   for v in items]
    return (check_base_id(base_id) + spec.id_offset, STRUCTS[spec.name].pack(*values))


def decode_can_frame(arbitration_id: int, data: bytes | bytearray | memoryview,
                     base_id: int = DEFAULT_BASE_ID) -> CanMessageValue:
    """Decode a frame of the protocol's id block (base_id .. base_id + 7).

    Raises ``DecodeError`` for an id outside the block, a length other than the
    message's DLC (the variant's, for STATUS and CONTROL) or an unknown opcode/kind.
    The SYNC CRC is not checked here (it spans several frames): the receiver checks it.
    """
    spec = CAN_BY_OFFSET.get(arbitration_id - base_id)
    if spec is None:
        raise DecodeError(f"id 0x{arbitration_id:X} is outside the block of base 0x{base_id:X}")
    if spec.variants:
        return unpack_variant(spec.name, bytes(data))
    if len(data) != spec.dlc:
        raise DecodeError(f"{spec.name}: {len(data)} data bytes, expected DLC {spec.dlc}")
    raw = STRUCTS[spec.name].unpack(bytes(data))
    if spec.name in _SETPOINT_NAMES or spec.name in _FEEDBACK_NAMES:
        cls = CanSetpoint if spec.name in _SETPOINT_NAMES else CanFeedback
        return cls(spec.fields[0].index_base, raw)
    values = {f.name: enum_value(f.enum_name, v) for f, v in zip(spec.fields, raw)}
    return {"SYNC": CanSync, "STOP": CanStop}[spec.name](**values)
