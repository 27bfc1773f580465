"""Per protocol: a received CAN frame -> (first wheel, measured rad/s at the wheel), or None.

A reader is what a reader thread calls for every frame it receives: the protocol's
decoder (``decoders``), the map from the controller's id to the wheel, and the
conversion to rad/s at the wheel (``units``), all set up before the stream.  Its
result goes straight into :meth:`FeedbackSamples.append`.  Frames of other
controllers, other messages and ids the robot does not use give None.

A protocol's registry entry (``streamer.protocolconf``, ``feedback``) turns the stream's
adapter into a :class:`FeedbackSource`: its reader, what it reads, and whether the
controllers are configured to send it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import firmware_protocol as fp

from .decoders import (CIA402_STATUSWORD_SIZE, CIA402_TPDO1_COB_ID_BASE, decode_cia402_velocity,
                       decode_native_can, decode_odrive_estimates, decode_vesc_status,
                       native_feedback_of)
from .units import WheelConversion

WheelSpeeds = tuple[int, tuple[float, ...]]  # (first wheel, rad/s at that wheel and the next)


class FrameReader(Protocol):
    """What the reader thread calls per received CAN frame."""

    def __call__(self, arbitration_id: int, data: bytes | bytearray | memoryview,
                 is_extended_id: bool = False) -> WheelSpeeds | None: ...


MessageReader = Callable[[Any], "WheelSpeeds | None"]  # a decoded native message -> speeds
StatusReader = Callable[[Any], "tuple[int, str] | None"]  # a frame -> (wheel, fault text)


@dataclass(frozen=True)
class FeedbackSource:
    """What one protocol's controllers say about their speed, and how to read it.

    ``frames`` reads received CAN frames; ``messages`` native messages decoded from a
    serial byte stream.  ``samples_per_s`` is the rate expected, all wheels together (the
    store is sized for it).  ``expected``: True when the controllers are configured to
    send it (``[stream.<name>]``: a rate > 0), False when configured not to (rate 0: not
    read unless ``--feedback``), None when only its arrival tells (native: read, reported
    once some arrived).  ``status`` (optional) names a controller's fault in a frame.
    """

    name: str
    frames: FrameReader | None = None
    messages: MessageReader | None = None
    samples_per_s: float = 0.0
    expected: bool | None = None
    status: StatusReader | None = None


def _wheel_map(ids: Sequence[int], conversion: WheelConversion) -> dict[int, int]:
    if len(ids) != conversion.n_wheels or len(set(ids)) != len(ids):
        raise ValueError(f"need {conversion.n_wheels} distinct controller ids, got {list(ids)}")
    return {ident: wheel for wheel, ident in enumerate(ids)}


class NativeCanReader:
    """Native CAN FEEDBACK_0_3 / FEEDBACK_4_7 of the block at ``base_id``."""

    def __init__(self, conversion: WheelConversion, base_id: int = fp.DEFAULT_BASE_ID) -> None:
        self.conversion, self.base_id = conversion, base_id

    def __call__(self, arbitration_id: int, data: bytes | bytearray | memoryview,
                 is_extended_id: bool = False) -> WheelSpeeds | None:
        if is_extended_id:
            return None
        feedback = decode_native_can(arbitration_id, data, self.base_id)
        if feedback is None or feedback.first_wheel >= self.conversion.n_wheels:
            return None
        return feedback.first_wheel, self.conversion.bank_radps(feedback.first_wheel,
                                                                feedback.wheel_lsb)


def native_message_speeds(message: object, conversion: WheelConversion) -> WheelSpeeds | None:
    """The same for a native message already decoded (the serial link's reader decodes the
    byte stream into messages: FEEDBACK among STATUS pages)."""
    feedback = native_feedback_of(message)
    if feedback is None or feedback.first_wheel >= conversion.n_wheels:
        return None
    return feedback.first_wheel, conversion.bank_radps(feedback.first_wheel, feedback.wheel_lsb)


class OdriveReader:
    """Get_Encoder_Estimates of the axes ``node_ids`` (wheel i = node_ids[i])."""

    def __init__(self, conversion: WheelConversion, node_ids: Sequence[int]) -> None:
        """Raises ValueError unless there is one distinct node id per wheel."""
        self.conversion, self._wheel_of = conversion, _wheel_map(node_ids, conversion)

    def __call__(self, arbitration_id: int, data: bytes | bytearray | memoryview,
                 is_extended_id: bool = False) -> WheelSpeeds | None:
        estimates = decode_odrive_estimates(arbitration_id, data, is_extended_id)
        wheel = None if estimates is None else self._wheel_of.get(estimates.node_id)
        if estimates is None or wheel is None:
            return None
        return wheel, (self.conversion.wheel_radps(wheel, estimates.vel_turns_per_s),)


class VescReader:
    """CAN_PACKET_STATUS of the controllers ``controller_ids`` (wheel i = controller_ids[i])."""

    def __init__(self, conversion: WheelConversion, controller_ids: Sequence[int]) -> None:
        """Raises ValueError unless there is one distinct controller id per wheel."""
        self.conversion, self._wheel_of = conversion, _wheel_map(controller_ids, conversion)

    def __call__(self, arbitration_id: int, data: bytes | bytearray | memoryview,
                 is_extended_id: bool = True) -> WheelSpeeds | None:
        status = decode_vesc_status(arbitration_id, data, is_extended_id)
        wheel = None if status is None else self._wheel_of.get(status.controller_id)
        if status is None or wheel is None:
            return None
        return wheel, (self.conversion.wheel_radps(wheel, status.erpm),)


class Cia402Reader:
    """TPDOs with 0x606C of the nodes ``node_ids`` (wheel i = node_ids[i])."""

    def __init__(self, conversion: WheelConversion, node_ids: Sequence[int], *,
                 cob_id_base: int = CIA402_TPDO1_COB_ID_BASE,
                 offset: int = CIA402_STATUSWORD_SIZE) -> None:
        """Raises ValueError unless there is one distinct node id per wheel."""
        self.conversion, self._wheel_of = conversion, _wheel_map(node_ids, conversion)
        self.cob_id_base, self.offset = cob_id_base, offset

    def __call__(self, arbitration_id: int, data: bytes | bytearray | memoryview,
                 is_extended_id: bool = False) -> WheelSpeeds | None:
        actual = decode_cia402_velocity(arbitration_id, data, is_extended_id,
                                                 cob_id_base=self.cob_id_base,
                                                 offset=self.offset)
        wheel = None if actual is None else self._wheel_of.get(actual.node_id)
        if actual is None or wheel is None:
            return None
        return wheel, (self.conversion.wheel_radps(wheel, actual.velocity),)
